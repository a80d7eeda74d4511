"""The MIT activity recognition data, subject 1: real object-use sequences.

Data (E. Munguia Tapia, S. S. Intille, K. Larson, Pervasive 2004; recorded in two
single-person apartments, not in the later MIT PlaceLab): ``activities_data.csv``
holds blocks of five lines per labelled activity instance::

    LABEL,MM/DD/YYYY,START,END
    SENSOR_ID,...            # sensors used, in any order
    OBJECT,...               # their object names
    ACTIVATION,...           # h:m:s, fields not zero-padded (``21:5:23``)
    DEACTIVATION,...

Quirks handled: unpadded times; deactivations after the activity's end (a door left
open) and times past midnight (a time more than 12 h before the start is taken as the
next day); trailing commas / blank fields at line ends. A block whose sensor lines
have different lengths, a bad time or a missing line raises ``InputError`` naming the
line number.

- Class sequences: per instance, the sensors in activation order, mapped to the 17
  classes by ``envs/data/mitlab/class_map.csv`` (unmapped sensors skipped),
  consecutive repeats of a class merged.
- Week split: week 1 = instances dated within 7 days of the first date (3/27-4/2/2003),
  week 2 = the rest (4/3-4/11/2003). ``I`` is learned on week 1 only.
- The replay goes through the general path of a user's own data: ``trajectory_file``
  writes week 2's instances as a trajectory file (the JSON structure of
  ``formats.trajectories``: objects through the environment's ``sensor_ids``, uses
  of one cell merged, dwells clipped to ``[dwell_min, dwell_max]``), and
  ``training_file`` week 1's as the training file (every sensor use, as recorded);
  both are read back by ``formats.trajectories.parse_trajectories`` like any user's
  file (``jaxplace evaluate --trajectories real`` is ``--trajectories FILE`` with the
  first and ``--train FILE`` with the second).
- ``training_sequences()``: the training file's class sequences
  (``formats.trajectories.class_sequences``: repeats merged, at least 2 classes);
  ``interaction_model()``: ``I`` learned from them with ``learn_interaction``.
- ``recorded_trajectories(env, dwell_min, dwell_max)``: the trajectory file read back
  (``formats.trajectories.Recorded``), replayed by ``sim.sampling.replay``.
"""

from __future__ import annotations

import datetime as _dt
import re
from functools import cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxplace.base.errors import InputError
from jaxplace.core.interaction import CLASSES, learn_interaction

DATA_DIR = Path(__file__).resolve().parents[1] / "envs" / "data" / "mitlab"
#: The subject-1 CSV files ship with the package (see subject1/SOURCE.md there).
DEFAULT_DATA = DATA_DIR
ACTIVITIES_FILE = "subject1/activities_data.csv"
_TIME = re.compile(r"^(\d{1,2}):(\d{1,2}):(\d{1,2})$")


class Instance(NamedTuple):
    """One labelled activity instance; times in seconds since midnight of ``date``."""

    label: str
    date: _dt.date
    start: float
    end: float
    sensors: tuple[str, ...]  # in activation order
    objects: tuple[str, ...]
    activation: tuple[float, ...]
    deactivation: tuple[float, ...]
    line: int  # line number of the header


# --------------------------------------------------------------------------- parsing


def _fields(line: str) -> list[str]:
    out = [f.strip() for f in line.split(",")]
    while out and out[-1] == "":
        out.pop()
    return out


def _time(text: str, lineno: int, path: str) -> float:
    m = _TIME.match(text)
    if not m:
        raise InputError(f"line {lineno}: bad time {text!r} (expected h:m:s)", file=path)
    h, mi, s = (int(g) for g in m.groups())
    if h > 23 or mi > 59 or s > 59:
        raise InputError(f"line {lineno}: bad time {text!r}", file=path)
    return float(h * 3600 + mi * 60 + s)


def _after(t: float, start: float) -> float:
    """A time of day relative to the instance start: past midnight if > 12 h before it."""
    return t + 86400.0 if t < start - 43200.0 else t


def parse_activities_text(text: str, path: str = "<activities_data.csv>") -> list[Instance]:
    """Parse the five-line blocks (module doc). Raises ``InputError`` naming the line."""
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if len(lines) % 5:
        last = lines[-(len(lines) % 5)][0]
        raise InputError(f"line {last}: incomplete activity block (5 lines per activity)", file=path)
    out = []
    for b in range(0, len(lines), 5):
        (l0, hdr), (l1, ids), (l2, objs), (l3, act), (l4, deact) = lines[b : b + 5]
        h = _fields(hdr)
        if len(h) != 4:
            raise InputError(f"line {l0}: expected LABEL,DATE,START,END, got {len(h)} fields", file=path)
        try:
            mo, d, y = (int(x) for x in h[1].split("/"))
            date = _dt.date(y, mo, d)
        except ValueError:
            raise InputError(f"line {l0}: bad date {h[1]!r} (expected mm/dd/yyyy)", file=path) from None
        start = _time(h[2], l0, path)
        end = _after(_time(h[3], l0, path), start)
        rows = [_fields(ids), _fields(objs), _fields(act), _fields(deact)]
        n = len(rows[0])
        for lineno, r in zip((l1, l2, l3, l4), rows):
            if len(r) != n:
                raise InputError(f"line {lineno}: {len(r)} fields, the sensor line {l1} has {n}", file=path)
        for lineno, s in ((l1, x) for x in rows[0]):
            if not s.isdigit():
                raise InputError(f"line {lineno}: bad sensor id {s!r}", file=path)
        a = [_after(_time(t, l3, path), start) for t in rows[2]]
        e = [_after(_time(t, l4, path), start) for t in rows[3]]
        e = [ei + 86400.0 if ei < ai else ei for ai, ei in zip(a, e)]  # deactivation past midnight
        order = sorted(range(n), key=lambda i: a[i])  # stable: ties keep file order
        out.append(
            Instance(
                label=h[0],
                date=date,
                start=start,
                end=end,
                sensors=tuple(rows[0][i] for i in order),
                objects=tuple(rows[1][i] for i in order),
                activation=tuple(a[i] for i in order),
                deactivation=tuple(e[i] for i in order),
                line=l0,
            )
        )
    return out


def parse_activities(path) -> list[Instance]:
    """``parse_activities_text`` of a file."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", file=str(path)) from None
    return parse_activities_text(text, str(path))


def split_weeks(instances: list[Instance]) -> tuple[list[Instance], list[Instance]]:
    """(week 1, week 2): dated within 7 days of the first date, and the rest."""
    if not instances:
        return [], []
    first = min(i.date for i in instances)
    cut = first + _dt.timedelta(days=7)
    return [i for i in instances if i.date < cut], [i for i in instances if i.date >= cut]


# --------------------------------------------------------------------------- classes


@cache
def class_map(path: str | None = None) -> dict[str, str]:
    """sensor id -> class name ("" = dropped), from ``class_map.csv``."""
    from jaxplace.formats.tables import read_rows

    p = Path(path) if path else DATA_DIR / "class_map.csv"
    return {row["sensor_id"]: row.get("class", "") for _, row in read_rows(p)}


def class_sequence(inst: Instance, cmap: dict[str, str]) -> list[str]:
    """The instance's classes in activation order, unmapped skipped, repeats merged."""
    out: list[str] = []
    for s in inst.sensors:
        c = cmap.get(s, "")
        if c and (not out or out[-1] != c):
            out.append(c)
    return out


def class_sequences(instances: list[Instance], cmap: dict[str, str] | None = None) -> list[list[str]]:
    cmap = class_map() if cmap is None else cmap
    return [class_sequence(i, cmap) for i in instances]


@cache
def _instances(data: str) -> tuple[Instance, ...]:
    return tuple(parse_activities(Path(data) / ACTIVITIES_FILE))


def instances(data=None) -> list[Instance]:
    """All of subject 1's instances (``data`` = the mitlab folder)."""
    return list(_instances(str(data or DEFAULT_DATA)))


def interaction_model(data=None, alpha: float = 1.0) -> np.ndarray:
    """``I`` [17, 17] learned from subject 1's first week (``learn_interaction``)."""
    return learn_interaction(training_sequences(data), alpha)


def compare_interaction(a: np.ndarray, b: np.ndarray, top: int = 5) -> dict:
    """How two ``I`` differ: total variation per row, its mean and max, and each
    model's top transitions (off-diagonal included)."""
    tv = 0.5 * np.abs(a - b).sum(axis=1)

    def tops(m):
        flat = np.argsort(m, axis=None)[::-1][:top]
        return [f"{CLASSES[i // m.shape[1]]} -> {CLASSES[i % m.shape[1]]}: {m.flat[i]:.2f}" for i in flat]

    return {
        "total_variation_per_row": {c: round(float(t), 3) for c, t in zip(CLASSES, tv)},
        "mean_total_variation": round(float(tv.mean()), 3),
        "max_total_variation": round(float(tv.max()), 3),
        "top_transitions_a": tops(a),
        "top_transitions_b": tops(b),
    }


def training_sequences(data=None) -> list[list[str]]:
    """Week 1's class sequences with at least 2 classes (the real home's training
    data): ``training_file`` read back by ``formats.trajectories.parse_trajectories``
    and turned into classes by ``formats.trajectories.class_sequences``, as a user's
    ``--train`` file is."""
    from jaxplace.base.errors import Where
    from jaxplace.formats.trajectories import class_sequences as recorded_classes
    from jaxplace.formats.trajectories import parse_trajectories

    env = _mitlab1(None)
    recorded = parse_trajectories(training_file(env, 1, data), [env], Where(file=TRAJECTORY_LABEL.format(week=1)))
    return recorded_classes(recorded, [env])


# --------------------------------------------------------------------------- replay


def sensor_ids(env) -> list[str]:
    """The sensor of each object of a converted plan (its ``sensor_ids`` metadata)."""
    ids = env.metadata.get("sensor_ids")
    if not isinstance(ids, list) or len(ids) != env.num_objects:
        raise InputError(
            "has no 'sensor_ids' per object (not a plan converted from the MIT activity data)",
            file=f"environment {env.name!r}",
            field="sensor_ids",
        )
    return [str(x) for x in ids]


class Replay(NamedTuple):
    objects: list[int]
    dwell: list[float]


def _clip(x: float, low: float | None, high: float | None) -> float:
    if low is not None:
        x = max(x, low)
    if high is not None:
        x = min(x, high)
    return float(x)


def replay_objects(
    inst: Instance,
    sensor_to_object: dict[str, int],
    cells: np.ndarray,
    dwell_min: float | None,
    dwell_max: float | None,
) -> Replay:
    """The instance's object chain: mapped sensors in activation order, consecutive uses
    of the same cell merged (dwell from the first activation to the last deactivation),
    dwell = deactivation - activation clipped to ``[dwell_min, dwell_max]`` (a bound
    that is ``None`` does not clip)."""
    objs: list[int] = []
    span: list[list[float]] = []
    for s, a, e in zip(inst.sensors, inst.activation, inst.deactivation):
        o = sensor_to_object.get(s)
        if o is None:
            continue
        if objs and tuple(cells[objs[-1]]) == tuple(cells[o]):
            span[-1][1] = max(span[-1][1], e)
            continue
        objs.append(o)
        span.append([a, e])
    dwell = [_clip(e - a, dwell_min, dwell_max) for a, e in span]
    return Replay(objs, dwell)


def uses(inst: Instance, sensor_to_object: dict[str, int]) -> Replay:
    """Every use of a mapped sensor in activation order, as recorded: dwell =
    deactivation - activation, nothing merged or clipped."""
    pairs = [
        (sensor_to_object[s], float(e - a))
        for s, a, e in zip(inst.sensors, inst.activation, inst.deactivation)
        if s in sensor_to_object
    ]
    return Replay([o for o, _ in pairs], [d for _, d in pairs])


#: The dwell clip of the replay, s: the simulation's sampled dwell range.
DWELL_CLIP = (5.0, 60.0)
#: How the files written here are named in error messages.
TRAJECTORY_LABEL = "<the MIT activity data, subject 1, week {week}>"


def _mitlab1(env):
    if env is not None:
        return env
    from jaxplace.envs import load_builtin

    return load_builtin("mitlab1")


def _start(inst: Instance) -> str:
    return f"{inst.date.isoformat()}T{_clock(inst.start)}"


def trajectory_file(
    env=None, week: int = 2, dwell_min: float | None = None, dwell_max: float | None = None, data=None
) -> dict:
    """Subject 1's week-``week`` instances as a trajectory file (the JSON structure of
    ``formats.trajectories``) on ``env`` (default the shipped ``mitlab1``), in file
    order: objects through the environment's ``sensor_ids``, consecutive uses of one
    cell merged (``replay_objects``), dwells clipped to ``[dwell_min, dwell_max]``
    where given (activation spans of reed switches, from a 2 s cabinet opening to a
    door left open), ``start`` the instance's start; instances with fewer than 2
    objects are left out."""
    from jaxplace.formats.trajectories import Recorded, to_json

    env = _mitlab1(env)
    s2o = {s: i for i, s in enumerate(sensor_ids(env))}
    recorded = []
    for inst in split_weeks(instances(data))[week - 1]:
        r = replay_objects(inst, s2o, env.obj_cell, dwell_min, dwell_max)
        if len(r.objects) >= 2:
            recorded.append(Recorded(0, tuple(r.objects), tuple(r.dwell), _start(inst)))
    clip = "not clipped" if dwell_min is None and dwell_max is None else f"clipped to [{dwell_min}, {dwell_max}] s"
    return to_json(
        recorded,
        [env],
        source=f"MIT activity recognition data (Munguia Tapia, Intille and Larson, Pervasive 2004), "
        f"subject 1, week {week}, "
        f"uses of one cell merged, dwells {clip} (jaxplace.datasets.mitlab)",
    )


def training_file(env=None, week: int = 1, data=None) -> dict:
    """Subject 1's week-``week`` instances as a trajectory file of every use of a
    mapped sensor (``uses``: in activation order, nothing merged or clipped), the
    instances with at least 2 such uses; their classes (``class_sequences``) are the
    real home's training sequences."""
    from jaxplace.formats.trajectories import Recorded, to_json

    env = _mitlab1(env)
    s2o = {s: i for i, s in enumerate(sensor_ids(env))}
    recorded = []
    for inst in split_weeks(instances(data))[week - 1]:
        r = uses(inst, s2o)
        if len(r.objects) >= 2:
            recorded.append(Recorded(0, tuple(r.objects), tuple(r.dwell), _start(inst)))
    return to_json(
        recorded,
        [env],
        source=f"MIT activity recognition data (Munguia Tapia, Intille and Larson, Pervasive 2004), "
        f"subject 1, week {week}, every sensor use "
        "(jaxplace.datasets.mitlab)",
    )


def recorded_trajectories(
    env,
    dwell_min: float | None = DWELL_CLIP[0],
    dwell_max: float | None = DWELL_CLIP[1],
    data=None,
    env_index: int = 0,
    week: int = 2,
):
    """``trajectory_file`` read back by ``formats.trajectories.parse_trajectories``, as
    any user's trajectory file is: ``Recorded`` trajectories on ``env`` (their ``env``
    set to ``env_index``)."""
    from jaxplace.base.errors import Where
    from jaxplace.formats.trajectories import parse_trajectories

    obj = trajectory_file(env, week, dwell_min, dwell_max, data)
    recorded = parse_trajectories(obj, [env], Where(file=TRAJECTORY_LABEL.format(week=week)))
    return [r._replace(env=env_index) for r in recorded]


def _clock(seconds: float) -> str:
    s = int(seconds) % 86400
    return f"{s // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def replay_report(data=None) -> dict:
    """Counts for the report: instances per week, kept / dropped (< 2 objects)."""
    from jaxplace.envs import load_builtin

    env = load_builtin("mitlab1")
    s2o = {s: i for i, s in enumerate(sensor_ids(env))}
    w1, w2 = split_weeks(instances(data))
    reps = [replay_objects(i, s2o, env.obj_cell, *DWELL_CLIP) for i in w2]
    lens = np.array([len(r.objects) for r in reps])
    seqs = class_sequences(w1)
    return {
        "week1_instances": len(w1),
        "week1_dates": f"{min(i.date for i in w1)}..{max(i.date for i in w1)}",
        "week1_transitions": int(sum(max(len(s) - 1, 0) for s in seqs)),
        "week2_instances": len(w2),
        "week2_dates": f"{min(i.date for i in w2)}..{max(i.date for i in w2)}",
        "week2_kept": int((lens >= 2).sum()),
        "week2_dropped_fewer_than_2_objects": int((lens < 2).sum()),
        "week2_longer_than_12_objects": int((lens > 12).sum()),
        "week2_objects_mean": round(float(lens[lens >= 2].mean()), 2),
    }


__all__ = [
    "DATA_DIR",
    "DWELL_CLIP",
    "DEFAULT_DATA",
    "Instance",
    "TRAJECTORY_LABEL",
    "class_map",
    "class_sequence",
    "class_sequences",
    "compare_interaction",
    "instances",
    "interaction_model",
    "parse_activities",
    "parse_activities_text",
    "recorded_trajectories",
    "replay_objects",
    "replay_report",
    "sensor_ids",
    "split_weeks",
    "trajectory_file",
    "training_file",
    "training_sequences",
    "uses",
]
