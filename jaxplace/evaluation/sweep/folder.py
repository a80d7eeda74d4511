"""A sweep's output folder: whether a run may write into it and what it already holds
(``check_out``: resume), and its files as the run goes (``start``, ``append``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import NamedTuple

from jaxplace.base.errors import InputError
from jaxplace.evaluation.sweep.config import RESULTS_CSV, RESULTS_JSON, STATE_FILE, Config, combinations
from jaxplace.evaluation.sweep.report import csv_header, csv_text, format_value
from jaxplace.formats import jsonio
from jaxplace.formats.files import append_file, check_output_dir, truncate_file, write_file
from jaxplace.formats.tables import csv_rows
from jaxplace.sim.metrics import METRICS


class Resume(NamedTuple):
    """What a folder holds of this sweep (``check_out``)."""

    exists: bool  # the folder holds this sweep's sweep.json
    done: frozenset  # indices of finished combinations
    keep: int | None  # bytes of results.csv to keep (None: no results.csv yet)


def _out_error(out, message: str) -> InputError:
    return InputError(message, file=str(out), field="--out")


def output_names() -> tuple[str, ...]:
    """Every file a sweep writes into its folder."""
    return (STATE_FILE, RESULTS_CSV, RESULTS_JSON) + tuple(f"{m}.png" for m in METRICS)


def _is_temporary(name: str) -> bool:
    """A temporary of ``formats.files.write_file`` left by a killed run."""
    return name.startswith(".") and ".tmp." in name and name[1:].split(".tmp.")[0] in output_names()


def check_out(cfg: Config, out) -> Resume:
    """Whether the sweep can run into ``out`` (nothing is written): absent, empty, or
    holding this very sweep (then what is done). ``InputError`` naming ``--out``."""
    p = check_output_dir(out)
    if not p.exists():
        return Resume(False, frozenset(), None)
    names = [n for n in os.listdir(p) if not _is_temporary(n)]
    other = sorted(set(names) - set(output_names()))
    if other:
        raise _out_error(
            out, f"the folder holds files a sweep does not write (e.g. {other[0]!r}); give a new or empty folder"
        )
    if not names:
        return Resume(False, frozenset(), None)
    if STATE_FILE not in names:
        raise _out_error(out, f"the folder holds sweep outputs but no {STATE_FILE}: it cannot be resumed")
    try:
        state = jsonio.read_json(p / STATE_FILE)
        theirs = state["fingerprint"]
    except (InputError, KeyError, TypeError):
        raise _out_error(out, f"{STATE_FILE} is not a sweep's record; give a new folder") from None
    if theirs != cfg.fingerprint:
        raise _out_error(
            out,
            f"the folder holds another sweep's results (config fingerprint {str(theirs)[:12]}, "
            f"{cfg.file} has {cfg.fingerprint[:12]}); give a new folder",
        )
    if RESULTS_CSV not in names:
        return Resume(True, frozenset(), None)
    done, keep = _finished(cfg, p / RESULTS_CSV, out)
    return Resume(True, done, keep)


def _finished(cfg: Config, path: Path, out) -> tuple[frozenset, int]:
    """The finished combinations of a ``results.csv`` and how many of its bytes to
    keep: every complete line up to the last combination with all its rows (a kill
    can leave a half-written line, or some rows of a combination, at the end)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise _out_error(out, f"cannot read {RESULTS_CSV}: {e.strerror}") from None
    header = csv_header(cfg.keys)
    index = {tuple(format_value(v) for v in c.values()): i for i, c in enumerate(combinations(cfg.grid))}
    lines = data.split(b"\n")[:-1]  # the part after the last newline is a torn line
    if not lines:
        return frozenset(), 0
    try:
        rows = [row for _, row in csv_rows((line.decode() for line in lines), str(path))]
    except (UnicodeDecodeError, InputError):
        raise _out_error(out, f"{RESULTS_CSV} is not a sweep's table; give a new folder") from None
    if rows[0] != header:
        raise _out_error(out, f"{RESULTS_CSV} has other columns than this sweep writes; give a new folder")
    done, keep, offset = set(), len(lines[0]) + 1, len(lines[0]) + 1
    current, seen = None, []
    for line, row in zip(lines[1:], rows[1:]):
        offset += len(line) + 1
        combo = index.get(tuple(row[: len(cfg.keys)]))
        if len(row) != len(header) or combo is None or combo in done:
            raise _out_error(out, f"{RESULTS_CSV} holds a row this sweep does not write: {line[:60]!r}")
        if combo != current:
            if current is not None:  # only the last combination may be incomplete
                raise _out_error(out, f"{RESULTS_CSV}: the rows of a combination are incomplete before its end")
            current, seen = combo, []
        seen.append(row[len(cfg.keys)])
        if seen == list(cfg.approaches):
            done.add(combo)
            keep, current = offset, None
        elif seen != list(cfg.approaches)[: len(seen)]:
            raise _out_error(out, f"{RESULTS_CSV}: the rows of a combination are out of order")
    return frozenset(done), keep


def append(path: Path, text: str) -> None:
    """A combination's rows added to ``results.csv`` whole or not at all
    (``files.append_file``): a failed write leaves no torn row behind."""
    append_file(path, text)


def start(cfg: Config, out, resume: Resume) -> Path:
    """Create the folder's ``sweep.json`` and ``results.csv`` header, or cut a torn end."""
    p = Path(out)
    try:
        p.mkdir(parents=True, exist_ok=True)
        for name in os.listdir(p):
            if _is_temporary(name):
                (p / name).unlink(missing_ok=True)
    except OSError as e:
        raise _out_error(out, f"cannot write: {e.strerror}") from None
    if not resume.exists:
        state = {"command": "jaxplace sweep", "fingerprint": cfg.fingerprint, "config": cfg.to_dict()}
        write_file(p / STATE_FILE, json.dumps(state, indent=1) + "\n")
    csv_path = p / RESULTS_CSV
    if resume.keep is None:
        write_file(csv_path, csv_text([csv_header(cfg.keys)]))
    elif resume.keep != csv_path.stat().st_size:
        truncate_file(csv_path, resume.keep)
    return csv_path


__all__ = ["Resume", "append", "check_out", "output_names", "start"]
