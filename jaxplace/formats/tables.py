"""CSV tables with comments, read with the line number of every row.

Lines starting with ``#`` and blank lines are skipped; the first remaining line is
the header; a row with more fields than the header is an error naming its line.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import NamedTuple

from jaxplace.base.errors import InputError
from jaxplace.formats.files import read_text


class Rows(NamedTuple):
    """A parsed table."""

    header: list[str]  # column names, stripped
    line: int  # line number of the header (1-based)
    rows: list[tuple[int, dict]]  # (line number, {column: value stripped}); short rows padded with ""


def parse_rows(text: str, file: str = "<csv>") -> Rows:
    """A table's text (module doc)."""
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError("no header line", file=file)
    reader = csv.reader(io.StringIO("\n".join(ln for _, ln in lines)))
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    out = []
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        if len(row) > len(header):
            raise InputError(f"{len(row)} fields, header has {len(header)}", file=file, line=lineno)
        out.append((lineno, {h: (row[i].strip() if i < len(row) else "") for i, h in enumerate(header)}))
    return Rows(header, lines[0][0], out)


def read_rows(path: Path) -> list[tuple[int, dict]]:
    """CSV rows of a file as dicts (values stripped) with their 1-based line numbers."""
    return parse_rows(read_text(path), str(path)).rows


__all__ = ["Rows", "parse_rows", "read_rows"]
