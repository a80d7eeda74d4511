"""CSV tables with comments, read with the line number of every row.

Lines starting with ``#`` and blank lines are skipped; the first remaining line is
the header; a row with more fields than the header is an error naming its line.
Every CSV text jaxplace reads goes through ``csv_rows``: what the ``csv`` module
refuses (a field longer than ``csv.field_size_limit()``, 128 KiB by default, a NUL
byte, a torn quote) is an ``InputError`` naming the file and the line, never a
``csv.Error``. A file's lines are counted before it is parsed, and its rows
(``BYTES_PER_ROW`` each) sized against half the available memory.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

from jaxplace.base.errors import InputError
from jaxplace.formats.files import decode_text, read_bytes

#: Memory of one parsed row (bytes): a log's row and its use take 843
#: (``experiments/converter_memory.py``), rounded up.
BYTES_PER_ROW = 1536


class Rows(NamedTuple):
    """A parsed table."""

    header: list[str]  # column names, stripped
    line: int  # line number of the header (1-based)
    rows: list[tuple[int, dict]]  # (line number, {column: value stripped}); short rows padded with ""


def csv_rows(lines: Iterable[str], file: str = "<csv>", numbers: list[int] | None = None) -> Iterator[tuple[int, list]]:
    """The rows of CSV ``lines`` (``csv.reader``), each with the 1-based number of the
    line it begins on (``numbers[i]``: the number of ``lines[i]`` where given); what
    ``csv`` refuses is an ``InputError`` naming the file and the line (module doc)."""
    reader = csv.reader(lines)
    start = 1
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as e:
            at = reader.line_num if reader.line_num else 1
            at = numbers[at - 1] if numbers is not None and at <= len(numbers) else at
            limit = csv.field_size_limit()
            msg = f"a field longer than {limit:,} characters" if "field limit" in str(e) else f"not CSV ({e})"
            raise InputError(msg, file=file, line=at) from None
        yield (numbers[start - 1] if numbers is not None else start), row
        start = reader.line_num + 1


def parse_rows(text: str, file: str = "<csv>") -> Rows:
    """A table's text (module doc)."""
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError("no header line", file=file)
    rows = list(csv_rows(io.StringIO("\n".join(ln for _, ln in lines)), file, [n for n, _ in lines]))
    header = [h.strip() for h in rows[0][1]]
    out = []
    for lineno, row in rows[1:]:
        if len(row) > len(header):
            raise InputError(f"{len(row)} fields, header has {len(header)}", file=file, line=lineno)
        out.append((lineno, {h: (row[i].strip() if i < len(row) else "") for i, h in enumerate(header)}))
    return Rows(header, lines[0][0], out)


def count_lines(data: bytes) -> int:
    """Lines of a text (the last one counted without its line break)."""
    return data.count(b"\n") + (1 if data and not data.endswith(b"\n") else 0)


def read_table_text(path, max_rows: int | None = None, unit: str = "rows", flag: str = "") -> str:
    """The text of a CSV file, sized before it is parsed: more lines after its first
    than ``max_rows`` (``unit`` of work, raised with ``flag``:
    ``formats.memory.check_count``), or rows (``BYTES_PER_ROW`` each) beyond half the
    available memory, are refused."""
    from jaxplace.formats.memory import check_count, check_memory

    data = read_bytes(path)
    rows = max(count_lines(data) - 1, 0)
    if max_rows is not None:
        check_count(rows, max_rows, unit, flag, file=str(path))
    check_memory(rows * BYTES_PER_ROW + 4 * len(data), f"reading {rows:,} {unit}", "give a smaller table",
                 file=str(path), field=flag or None)  # fmt: skip
    return decode_text(data, str(path))


def read_rows(path: Path, max_rows: int | None = None, unit: str = "rows", flag: str = "") -> list[tuple[int, dict]]:
    """CSV rows of a file as dicts (values stripped) with their 1-based line numbers,
    sized first (``read_table_text``)."""
    return parse_rows(read_table_text(path, max_rows, unit, flag), str(path)).rows


__all__ = ["BYTES_PER_ROW", "Rows", "count_lines", "csv_rows", "parse_rows", "read_rows", "read_table_text"]
