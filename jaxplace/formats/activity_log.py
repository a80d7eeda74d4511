"""Activity logs: time-stamped object uses, converted into recorded trajectories.

A log is a CSV file (``#`` comment lines and blank lines skipped) with the columns
``start,end,object`` (``LOG_COLUMNS``; any other column is an error naming it)::

    start,end,object
    2003-04-03T08:12:00,2003-04-03T08:13:00,toilet
    2003-04-03T08:14:10,2003-04-03T08:14:22.5,fridge 1

* ``start``, ``end``: ISO times with a date (``2003-04-03T08:12:00``, a time zone
  allowed) or seconds from any origin (``125.5``), the same kind in every row;
  ``end`` not before ``start``;
* ``object``: the name of an object of the environment;
* uses are taken in the order of their start (ties in file order); overlapping
  uses are replayed one after the other;
* a new trajectory begins when a use starts more than ``gap_min`` minutes after the
  latest end of the uses before it in the current trajectory;
* within a trajectory, consecutive uses of the same object are one use, from the
  first start to the last end;
* dwell = end - start (a dwell shorter than the simulation step is raised to it
  when replayed, ``sim.sampling.recorded_dwells``);
* a stretch left with fewer than 2 objects is no trajectory: it is left out (and
  counted);
* a trajectory's ``start`` is the ISO time of its first use (none for a log in
  seconds);
* ``split``: the trajectories that begin before a time, and the others (training
  and test data).

Every error names the file, the line and the field. Before a log is parsed its lines
after the first are counted: more than ``max_rows`` (``MAX_ROWS`` by default; ``convert-log
--max-rows``), or more than half the available memory at ``BYTES_PER_ROW`` each, is
refused (``formats.memory``; ``tables.BYTES_PER_ROW``).
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from jaxplace.base.errors import InputError, Where
from jaxplace.formats.trajectories import Recorded

#: The columns of a log.
LOG_COLUMNS = ("start", "end", "object")
#: Default gap that starts a new trajectory, minutes.
DEFAULT_GAP_MIN = 5.0
#: Most lines of a log read by default (``convert-log --max-rows``): years of a home's
#: sensor events (the MIT data's two weeks are a few thousand).
MAX_ROWS = 1_000_000


class Use(NamedTuple):
    """One object use of a log."""

    line: int  # line of the log
    start: float  # s from the log's origin (its first row's start)
    end: float  # s from the log's origin
    object: int  # object index in the environment
    stamp: _dt.datetime | None  # the start as a time (ISO logs), else None


class Converted(NamedTuple):
    """A log converted: its trajectories and what the conversion did."""

    trajectories: list  # Recorded
    begins: list  # float: s from the log's origin at which each trajectory begins
    counts: dict  # uses, merged, trajectories, stretches dropped (< 2 objects), their uses
    kind: str  # "seconds", "naive" or "aware": what the log's times are
    origin: object  # the log's origin: 0.0 or a datetime


def parse_time(text: str, where: Where) -> tuple[str, float | _dt.datetime]:
    """``(kind, value)``: ``("seconds", s)`` for a number, ``("naive"|"aware", datetime)``
    for an ISO time (module doc)."""
    try:
        v = float(text)
    except ValueError:
        pass
    else:
        if not math.isfinite(v):
            raise where.error(f"must be a finite number of seconds, got {text!r}")
        return "seconds", v
    try:
        t = _dt.datetime.fromisoformat(text)
    except ValueError:
        raise where.error(
            f"unparseable time {text!r} (give an ISO time such as 2003-04-03T08:12:00, or seconds)"
        ) from None
    return ("naive" if t.tzinfo is None else "aware"), t


def _kind_name(kind: str) -> str:
    return {"seconds": "seconds", "naive": "ISO times without a time zone", "aware": "ISO times with a time zone"}[kind]


def parse_log(text: str, env, file: str = "<log>") -> tuple[list[Use], str, object]:
    """A log's uses in file order, its kind of time and its origin (module doc)."""
    from jaxplace.formats.tables import parse_rows

    table = parse_rows(text, file)
    for col in table.header:
        if col not in LOG_COLUMNS:
            raise InputError(
                f"unknown column (allowed: {', '.join(LOG_COLUMNS)})", file=file, field=col, line=table.line
            )
    for col in LOG_COLUMNS:
        if col not in table.header:
            raise InputError("missing required column", file=file, field=col, line=table.line)
    if not table.rows:
        raise InputError("no object use (the log has a header only)", file=file)
    kind = origin = None
    uses = []
    for lineno, row in table.rows:
        w = Where(file=file, line=lineno)
        times = []
        for col in ("start", "end"):
            k, t = parse_time(row[col], w.at(col))
            if kind is None:
                kind, origin = k, t
            elif k != kind:
                raise w.at(col).error(f"{_kind_name(k)}, but the log's first row has {_kind_name(kind)}")
            times.append(t - origin if kind == "seconds" else (t - origin).total_seconds())
        if times[1] < times[0]:
            raise w.at("end").error(f"{row['end']!r} is before the start {row['start']!r}")
        if not row["object"]:
            raise w.at("object").error("empty: give the object's name")
        o = env.object_index(row["object"], w.at("object"))
        stamp = None if kind == "seconds" else parse_time(row["start"], w)[1]
        uses.append(Use(lineno, times[0], times[1], o, stamp))
    return uses, kind, origin


def load_log(path, env, max_rows: int = MAX_ROWS) -> tuple[list[Use], str, object]:
    """``parse_log`` of a file, its lines counted and sized first (module doc)."""
    from jaxplace.formats.tables import read_table_text

    text = read_table_text(path, max_rows, "rows (lines after the first)", "--max-rows")
    return parse_log(text, env, str(path))


def segments(uses: Sequence[Use], gap_s: float) -> list[list[Use]]:
    """The uses in start order (ties in file order), cut where a use starts more than
    ``gap_s`` after the latest end before it in its stretch."""
    ordered = sorted(uses, key=lambda u: (u.start, u.line))
    out: list[list[Use]] = []
    latest = -math.inf
    for u in ordered:
        if not out or u.start - latest > gap_s:
            out.append([])
            latest = -math.inf
        out[-1].append(u)
        latest = max(latest, u.end)
    return out


def merge_repeats(stretch: Sequence[Use]) -> list[Use]:
    """Consecutive uses of one object as one use, from the first start to the last end."""
    out: list[Use] = []
    for u in stretch:
        if out and out[-1].object == u.object:
            out[-1] = out[-1]._replace(end=max(out[-1].end, u.end))
        else:
            out.append(u)
    return out


def convert(uses: Sequence[Use], kind: str, origin, gap_min: float = DEFAULT_GAP_MIN, env_index: int = 0) -> Converted:
    """A log's uses as recorded trajectories on environment ``env_index`` (module doc)."""
    recorded, begins = [], []
    merged = dropped = dropped_uses = 0
    for stretch in segments(uses, gap_min * 60.0):
        m = merge_repeats(stretch)
        merged += len(stretch) - len(m)
        if len(m) < 2:
            dropped += 1
            dropped_uses += len(stretch)
            continue
        start = None if m[0].stamp is None else m[0].stamp.isoformat()
        recorded.append(Recorded(env_index, tuple(u.object for u in m), tuple(u.end - u.start for u in m), start))
        begins.append(m[0].start)
    counts = {
        "uses": len(uses),
        "merged_repeats": merged,
        "trajectories": len(recorded),
        "stretches_dropped_fewer_than_2_objects": dropped,
        "uses_dropped": dropped_uses,
    }
    return Converted(recorded, begins, counts, kind, origin)


def split(conv: Converted, at: str, where: Where) -> tuple[list[Recorded], list[Recorded]]:
    """(the trajectories that begin before ``at``, the others); ``at`` a time of the
    log's kind."""
    kind, t = parse_time(at, where)
    if kind != conv.kind:
        raise where.error(f"{at!r} is {_kind_name(kind)}, but the log has {_kind_name(conv.kind)}")
    cut = t - conv.origin if kind == "seconds" else (t - conv.origin).total_seconds()
    before = [r for r, b in zip(conv.trajectories, conv.begins) if b < cut]
    after = [r for r, b in zip(conv.trajectories, conv.begins) if b >= cut]
    return before, after


def split_paths(out) -> tuple[Path, Path]:
    """The two files a split writes for ``--out OUT``: ``OUT``'s stem plus ``.train``
    and ``.test`` (``home.json`` -> ``home.train.json``, ``home.test.json``)."""
    p = Path(out)
    return p.with_name(f"{p.stem}.train{p.suffix}"), p.with_name(f"{p.stem}.test{p.suffix}")


__all__ = [
    "DEFAULT_GAP_MIN",
    "LOG_COLUMNS",
    "MAX_ROWS",
    "Converted",
    "Use",
    "convert",
    "load_log",
    "merge_repeats",
    "parse_log",
    "parse_time",
    "segments",
    "split",
    "split_paths",
]
