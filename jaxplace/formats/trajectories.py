"""Recorded trajectories: the objects a person used, in order, and how long at each.

The one type every source of recorded data is converted to (a user's trajectory
file, a converted activity log, the replay of the MIT activity data): ``sim.sampling.replay``
turns them into simulated trajectories, ``class_sequences`` into the training
sequences of the interaction model and the Q-learning baseline.

Trajectory files (JSON; docs/own-data.md)::

    {"trajectories": [
        {"environment": "my_home",              # optional when there is one environment
         "objects": ["toilet", "fridge 1", 3],  # by name or by index, at least 2
         "dwell_s": [60.0, 12.5, 30.0],         # s at each object: finite, >= 0
         "start": "2003-04-03T08:12:00"},       # optional ISO time, kept in the outputs
        ...],
     "description": "...", "source": "..."}     # optional (``FILE_METADATA_KEYS``), kept, not used

or the same as CSV (a file ending in ``.csv``), one row per object use, the rows of
a trajectory consecutive::

    trajectory,environment,object,dwell_s,start
    0,my_home,toilet,60.0,2003-04-03T08:12:00
    0,my_home,fridge 1,12.5,
    1,my_home,3,30.0,

``trajectory`` (any label) groups the rows; ``environment`` and ``start`` are
optional columns, read from a trajectory's first row (later rows leave them empty
or repeat them). In CSV an ``object`` that is the name of an object is that object,
else a whole number is an index. An object may follow itself (the person does not
move and, if it needs help, calls again). Any other key or column is an error naming
it; every error names the file, the trajectory (``trajectories[i]`` or the CSV line)
and the field.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from jaxplace.base.errors import InputError, Where
from jaxplace.core.interaction import CLASSES
from jaxplace.formats.jsonio import as_dict, as_list, as_str, check_keys, number, read_json, require

#: Keys of a trajectory file the loader uses.
FILE_KEYS = ("trajectories",)
#: Top-level keys kept as documentation (not used).
FILE_METADATA_KEYS = ("description", "source")
#: Keys of one trajectory.
TRAJECTORY_KEYS = ("environment", "objects", "dwell_s", "start")
#: Columns of the CSV form; the first three of ``CSV_REQUIRED`` must be there.
CSV_COLUMNS = ("trajectory", "environment", "object", "dwell_s", "start")
CSV_REQUIRED = ("trajectory", "object", "dwell_s")


class Recorded(NamedTuple):
    """One recorded trajectory."""

    env: int  # index into the environments
    objects: tuple[int, ...]  # object indices (at least 2)
    dwell: tuple[float, ...]  # s at each object
    start: str | None = None  # when it began (ISO time), if known


# --------------------------------------------------------------------------- fields


def env_index(name, envs: Sequence, where: Where) -> int:
    """The environment named ``name`` (``None``: the only one)."""
    names = [e.name for e in envs]
    if name is None:
        if len(envs) == 1:
            return 0
        raise where.error(f"missing: {len(envs)} environments are given ({', '.join(names)}); name one")
    name = as_str(name, where)
    if name not in names:
        raise where.error(f"no environment named {name!r} (environments given: {', '.join(names)})")
    return names.index(name)


def check_start(x, where: Where) -> str:
    """An ISO time (``2003-04-03T08:12:00``), returned as written."""
    text = as_str(x, where)
    try:
        _dt.datetime.fromisoformat(text)
    except ValueError:
        raise where.error(f"not an ISO time (such as 2003-04-03T08:12:00): {text!r}") from None
    return text


def _dwell(x, where: Where) -> float:
    return number(x, where, low=0.0)


def _check_lengths(n_obj: int, n_dwell: int, w_obj: Where, w_dwell: Where) -> None:
    if n_obj < 2:
        raise w_obj.error(f"{n_obj} object(s): a trajectory needs at least 2")
    if n_dwell != n_obj:
        raise w_dwell.error(f"{n_dwell} dwell(s) for {n_obj} objects: give one dwell per object")


# --------------------------------------------------------------------------- JSON


def parse_trajectory(obj, envs: Sequence, where: Where) -> Recorded:
    """One trajectory's JSON object (module doc)."""
    obj = as_dict(obj, where)
    check_keys(obj, TRAJECTORY_KEYS, where)
    e = env_index(obj.get("environment"), envs, where.at("environment"))
    env = envs[e]
    wo, wd = where.at("objects"), where.at("dwell_s")
    objects = as_list(require(obj, "objects", where), wo)
    dwell = as_list(require(obj, "dwell_s", where), wd)
    _check_lengths(len(objects), len(dwell), wo, wd)
    idx = tuple(object_index(o, env, wo.at(i)) for i, o in enumerate(objects))
    dw = tuple(_dwell(d, wd.at(i)) for i, d in enumerate(dwell))
    start = None if obj.get("start") is None else check_start(obj["start"], where.at("start"))
    return Recorded(e, idx, dw, start)


def parse_trajectories(obj, envs: Sequence, where: Where) -> list[Recorded]:
    """A trajectory file's JSON (module doc) against ``envs`` (``Environment``s)."""
    obj = as_dict(obj, where)
    check_keys(obj, FILE_KEYS + FILE_METADATA_KEYS, where)
    wt = where.at("trajectories")
    items = as_list(require(obj, "trajectories", where), wt, nonempty=True)
    for k in FILE_METADATA_KEYS:
        if k in obj:
            as_str(obj[k], where.at(k))
    return [parse_trajectory(t, envs, wt.at(i)) for i, t in enumerate(items)]


# --------------------------------------------------------------------------- CSV


def object_index(ref, env, where: Where) -> int:
    """An object by name or index (``Environment.object_index``); an empty name is an error."""
    if isinstance(ref, str) and not ref:
        raise where.error("empty: give the object's name or index")
    return env.object_index(ref, where)


def _csv_object(text: str, env, where: Where) -> int:
    if not text:
        return object_index(text, env, where)
    if text in env.obj_name:
        return env.object_index(text, where)
    try:
        i = int(text)
    except ValueError:
        return env.object_index(text, where)  # the error naming the unknown object
    return env.object_index(i, where)


def parse_trajectory_csv(text: str, envs: Sequence, file: str = "<csv>") -> list[Recorded]:
    """The CSV form of a trajectory file (module doc)."""
    from jaxplace.formats.tables import parse_rows

    rows = parse_rows(text, file)
    header = rows.header
    where = Where(file=file)
    for col in header:
        if col not in CSV_COLUMNS:
            raise InputError(
                f"unknown column (allowed: {', '.join(CSV_COLUMNS)})", file=file, field=col, line=rows.line
            )
    for col in CSV_REQUIRED:
        if col not in header:
            raise InputError("missing required column", file=file, field=col, line=rows.line)
    if not rows.rows:
        raise where.at("trajectories").error("no trajectory (the file has a header only)")
    groups: list[list[tuple[int, dict]]] = []
    seen: dict[str, int] = {}
    for lineno, row in rows.rows:
        label = row["trajectory"]
        if not label:
            raise InputError("empty: give the trajectory's label", file=file, field="trajectory", line=lineno)
        if groups and groups[-1][0][1]["trajectory"] == label:
            groups[-1].append((lineno, row))
            continue
        if label in seen:
            raise InputError(
                f"trajectory {label!r} continues after another one (its rows must be consecutive; it began on "
                f"line {seen[label]})",
                file=file,
                field="trajectory",
                line=lineno,
            )
        seen[label] = lineno
        groups.append([(lineno, row)])
    out = []
    for group in groups:
        first_line, first = group[0]
        w0 = Where(file=file, line=first_line)
        for col in ("environment", "start"):
            for lineno, row in group[1:]:
                if row.get(col, "") not in ("", first.get(col, "")):
                    raise InputError(
                        f"{row[col]!r} differs from the trajectory's first row (line {first_line}: "
                        f"{first.get(col, '')!r})",
                        file=file,
                        field=col,
                        line=lineno,
                    )
        e = env_index(first.get("environment") or None, envs, w0.at("environment"))
        env = envs[e]
        objs, dwell = [], []
        for lineno, row in group:
            w = Where(file=file, line=lineno)
            objs.append(_csv_object(row["object"], env, w.at("object")))
            try:
                d = float(row["dwell_s"])
            except ValueError:
                raise w.at("dwell_s").error(f"must be a number, got {row['dwell_s']!r}") from None
            dwell.append(_dwell(d, w.at("dwell_s")))
        if len(objs) < 2:
            raise w0.at("object").error(
                f"trajectory {first['trajectory']!r} has 1 object: a trajectory needs at least 2"
            )
        start = first.get("start") or None
        out.append(
            Recorded(e, tuple(objs), tuple(dwell), None if start is None else check_start(start, w0.at("start")))
        )
    return out


# --------------------------------------------------------------------------- files


def load_trajectories(path, envs: Sequence) -> list[Recorded]:
    """A trajectory file: CSV if its name ends in ``.csv``, else JSON (module doc)."""
    from jaxplace.formats.tables import read_table_text

    path = Path(path)
    if path.suffix.lower() == ".csv":
        return parse_trajectory_csv(read_table_text(path), envs, str(path))
    return parse_trajectories(read_json(path), envs, Where(file=str(path)))


def object_ref(env, o: int) -> str | int:
    """How a file names object ``o``: by its name where that is given and unique, else by index."""
    names = env.obj_name
    if o < len(names) and names[o] and names.count(names[o]) == 1:
        return names[o]
    return int(o)


def to_json(recorded: Sequence[Recorded], envs: Sequence, **metadata: str) -> dict:
    """The JSON structure of a trajectory file (objects named by ``object_ref``);
    ``metadata``: ``FILE_METADATA_KEYS``."""
    bad = set(metadata) - set(FILE_METADATA_KEYS)
    if bad:
        raise ValueError(f"to_json: unknown metadata key {sorted(bad)[0]!r}")
    items = []
    for r in recorded:
        env = envs[r.env]
        item = {
            "environment": env.name,
            "objects": [object_ref(env, o) for o in r.objects],
            "dwell_s": [float(d) for d in r.dwell],
        }
        if r.start is not None:
            item["start"] = r.start
        items.append(item)
    return {**metadata, "trajectories": items}


def dumps(obj: dict) -> str:
    """A trajectory file's JSON text, one trajectory per line (strict JSON)."""
    head = {k: v for k, v in obj.items() if k != "trajectories"}
    lines = [f"  {json.dumps(k)}: {json.dumps(v, allow_nan=False)}," for k, v in head.items()]
    body = ",\n".join("    " + json.dumps(t, allow_nan=False) for t in obj["trajectories"])
    return "{\n" + "\n".join(lines) + ("\n" if lines else "") + '  "trajectories": [\n' + body + "\n  ]\n}\n"


def to_csv(recorded: Sequence[Recorded], envs: Sequence) -> str:
    """The CSV form of a trajectory file (one row per object use)."""
    import csv

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for i, r in enumerate(recorded):
        env = envs[r.env]
        for k, (o, d) in enumerate(zip(r.objects, r.dwell)):
            first = k == 0
            w.writerow(
                [i, env.name if first else "", object_ref(env, o), repr(float(d)), (r.start or "") if first else ""]
            )
    return buf.getvalue()


# --------------------------------------------------------------------------- training sequences


def class_sequences(recorded: Sequence[Recorded], envs: Sequence) -> list[list[str]]:
    """The training sequences of recorded trajectories: the classes of each one's
    objects in order, consecutive repeats of a class merged (``I`` counts changes of
    class, as in the sequences of the MIT activity data); a trajectory left with fewer than 2
    classes teaches no transition and is left out."""
    out = []
    for r in recorded:
        seq: list[str] = []
        for o in r.objects:
            c = CLASSES[int(envs[r.env].obj_class[o])]
            if not seq or seq[-1] != c:
                seq.append(c)
        if len(seq) >= 2:
            out.append(seq)
    return out


__all__ = [
    "CSV_COLUMNS",
    "CSV_REQUIRED",
    "FILE_KEYS",
    "FILE_METADATA_KEYS",
    "Recorded",
    "TRAJECTORY_KEYS",
    "check_start",
    "class_sequences",
    "dumps",
    "env_index",
    "load_trajectories",
    "object_index",
    "object_ref",
    "parse_trajectories",
    "parse_trajectory",
    "parse_trajectory_csv",
    "to_csv",
    "to_json",
]
