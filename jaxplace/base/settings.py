"""Every setting of jaxplace, declared once: its group, kind, type, default, range, unit
and one line of doc (``SETTINGS``).

Everything else is derived from this table: the planner's ``core.params.Params`` and
``FieldConfig``, the closed loop's ``sim.settings.SimParams`` and ``Sampling`` (their
fields, order and defaults: ``group_tuple``), the static settings of
``sim.settings.SimStatic``, the keys and checks of ``--set`` and of sweep grids
(``check``, ``parse``), the sweep's grouping (``kind``), the keys and bounds of a
scenario's ``params`` (``PARAMS_KEYS``), the parameters ``jaxplace tune`` fits
(``TUNED``) and the table of docs/settings.md (``markdown_table``). A test checks that
each of them agrees with this declaration.

**Kinds** (the configuration rule of docs/architecture.md):

* ``dynamic``: an array leaf of a pytree passed as an ordinary argument, vmapped over
  by a sweep and differentiable (``Params``, ``SimParams``);
* ``fields``: baked into the cached fields of a map (``FieldConfig``): a change
  recomputes the fields (``planner.prepare``), not the compiled loop;
* ``static``: sets a shape, a loop bound or a choice of program: a change compiles a
  new program (``SimStatic``; ``f_update``, a leaf of ``Params``, is static to the
  closed loop because it sets the loop's steps per planner update);
* ``host``: read by the numpy code before anything is compiled (``Sampling``).

Why each default is what it is: docs/settings.md.
"""

from __future__ import annotations

import math
import typing
from typing import NamedTuple

#: The horizon of the belief (SPEC 7), and the longest one accepted (``n_max`` sets shapes).
N_MAX = 4
MAX_N_MAX = 64
#: Largest magnitude a float32 holds (every dynamic setting becomes a float32).
FLOAT32_MAX = 3.4028234663852886e38
#: Most trajectories one run simulates: ``evaluate --trajectories``, and a sweep's
#: ``trajectories`` x combinations (below that, what fits the memory decides).
MAX_TRAJECTORIES = 10_000_000

KINDS = ("dynamic", "fields", "static", "host")
#: The pytree (or static tuple) each group of settings forms.
GROUPS = {
    "planner": "core.params.Params",
    "fields": "core.params.FieldConfig",
    "sim": "sim.settings.SimParams",
    "static": "sim.settings.SimStatic",
    "sampling": "sim.settings.Sampling",
    "online": "robot.online.OnlineSettings",
    "perception": "robot.perception.PerceptionSettings",
}
#: The groups of the closed loop (``--set``, sweep grids, ``sim.settings.Protocol``);
#: ``online`` and ``perception`` are the robot's (``jaxplace.robot``).
CLOSED_LOOP_GROUPS = ("planner", "fields", "sim", "static", "sampling")


class Tuned(NamedTuple):
    """How ``jaxplace tune`` fits a setting."""

    transform: str  # how it is kept in range: "exp" (> 0), "softplus" (>= 0), "angle" ((0, pi))
    box: tuple[float, float, str]  # where random search draws it: (low, high, "lin" or "log")


class Setting(NamedTuple):
    """One setting (module doc)."""

    group: str  # a key of GROUPS
    kind: str  # a value of KINDS
    type: type  # float or int
    default: float | int | None
    low: float | None  # lower bound
    low_open: bool  # the lower bound is excluded
    high: float | None  # upper bound (included)
    unit: str  # "" for a pure number
    doc: str  # one line
    optional: bool = False  # None is a value (what it means is in ``doc``)
    tuned: Tuned | None = None  # fitted by ``jaxplace tune``


def _s(group, kind, type_, default, low, high, unit, doc, *, low_open=False, optional=False, tuned=None):
    return Setting(group, kind, type_, default, low, low_open, high, unit, doc, optional, tuned)


def _planner(default, low, high, unit, doc, *, tuned=None, kind="dynamic"):
    return _s("planner", kind, float, default, low, high, unit, doc, tuned=tuned)


def _sim(default, low, high, unit, doc, *, low_open=False, type_=float):
    return _s("sim", "dynamic", type_, default, low, high, unit, doc, low_open=low_open)


def _base(default, unit, doc, *, low_open=True):
    """A setting of the ``mjx`` backend's simulated base (the kinematic backend ignores it)."""
    return _sim(default, 0.0, None, unit, doc, low_open=low_open)


def _sampling(default, low, high, unit, doc, *, low_open=False, type_=float, optional=False):
    return _s("sampling", "host", type_, default, low, high, unit, doc, low_open=low_open, optional=optional)


def _online(default, low, high, unit, doc, *, low_open=False):
    return _s("online", "dynamic", float, default, low, high, unit, doc, low_open=low_open)


def _perception(default, low, high, unit, doc, *, low_open=False):
    return _s("perception", "host", float, default, low, high, unit, doc, low_open=low_open)


#: Every setting, by key (``--set KEY=VALUE``, sweep grids, a scenario's ``params``).
#: Lower ends of the planner's scales keep float32 away from its subnormals (which
#: CPUs flush to 0: an ``eps`` of 1e-45 would put a pole back into Eq. 9); upper ends
#: keep every term of the likelihood and the utility inside float32.
SETTINGS: dict[str, Setting] = {
    # ---- the planner (core.params.Params): the order of Params' fields
    "alpha_a": _planner(1.0, 0.0, 1e3, "", "exponent of the angle term of Eq. 9", tuned=Tuned("softplus", (0.0, 3.0, "lin"))),
    "alpha_t": _planner(1.0, 0.0, 1e3, "", "exponent of the time term of Eq. 9", tuned=Tuned("softplus", (0.0, 3.0, "lin"))),
    "eps_a": _planner(0.1, 1e-6, 1e3, "rad", "angle regulariser of Eq. 9", tuned=Tuned("exp", (0.01, 1.0, "log"))),
    "eps_t": _planner(0.1, 1e-6, 1e6, "s", "time regulariser of Eq. 9", tuned=Tuned("exp", (0.01, 2.0, "log"))),
    "away_angle": _planner(
        math.pi / 2, 0.0, math.pi, "rad", "'moving away' threshold (SPEC 6)", tuned=Tuned("angle", (0.3, 3.1, "lin"))
    ),
    "f_update": _planner(
        2.0, 1e-3, 1e3, "Hz", "planner update rate: the likelihood's 1 / f_update and the loop's steps per update",
        kind="static",
    ),
    "min_speed": _planner(0.2, 1e-3, 100.0, "m/s", "speed floor of the observation (SPEC 5)", tuned=Tuned("exp", (0.05, 1.0, "log"))),
    "sig_k": _planner(
        1.0, 0.0, 1e3, "", "significance threshold of w(n): bel > mean + sig_k * std (SPEC 8)",
        tuned=Tuned("softplus", (0.0, 3.0, "lin")),
    ),
    # ---- the cached fields of a map (core.params.FieldConfig); lookahead and snap_radius
    # are also at most the diagonal of the map they are used on
    "lookahead": _s("fields", "fields", float, 1.0, 0.0, 1e6, "m", "heading lookahead of theta_opt (0: one step, as in the paper)"),
    "snap_radius": _s("fields", "fields", float, 1.0, 0.0, 1e6, "m", "how far a position off the free space is snapped"),
    "eps_d": _s(
        "fields", "fields", float, None, 1e-6, 1e6, "m", "utility regulariser (none: one cell, the resolution)",
        optional=True, tuned=Tuned("exp", (0.1, 20.0, "log")),
    ),
    # ---- the closed loop (sim.settings.SimParams)
    "robot_speed": _sim(0.6, 0.0, 100.0, "m/s", "robot top speed", low_open=True),
    "assist_radius": _sim(0.5, 0.0, 100.0, "m", "distance at which the robot counts as there"),
    "follow_distance": _sim(1.0, 0.0, 100.0, "m", "Follower's distance behind the person"),
    "heading_noise": _sim(0.2, 0.0, 10.0, "rad", "std of the observed torso heading's noise while walking"),
    "q_beta": _sim(2.0, 0.0, 1e3, "1/m", "rationality of the Q-learning baseline's goal posterior"),
    "base_accel": _base(1.0, "m/s^2", "linear acceleration limit of the mjx base"),
    "base_yaw_rate": _base(2.0, "rad/s", "yaw-rate limit of the mjx base"),
    "base_yaw_accel": _base(4.0, "rad/s^2", "yaw acceleration limit of the mjx base"),
    "base_mass": _base(30.0, "kg", "mass of the mjx base"),
    "base_inertia": _base(1.0, "kg m^2", "yaw inertia of the mjx base"),
    "base_force": _base(200.0, "N", "force limit of the mjx base's x/y velocity actuators"),
    "base_torque": _base(20.0, "N m", "torque limit of the mjx base's yaw velocity actuator"),
    "base_kv": _base(600.0, "N s/m", "gain of the mjx base's x/y velocity actuators"),
    "base_kv_yaw": _base(20.0, "N m s", "gain of the mjx base's yaw velocity actuator"),
    "base_damping": _base(5.0, "N s/m", "damping of the mjx base's x/y joints", low_open=False),
    "base_damping_yaw": _base(0.5, "N m s", "damping of the mjx base's yaw joint", low_open=False),
    "base_lookahead": _sim(1.2, 0.0, 4.0, "cells", "lead of the point the mjx base tracks on its path", low_open=True),
    "base_heading_gain": _base(4.0, "1/s", "yaw-rate command per rad of heading error of the mjx base"),
    "base_diff_drive": _sim(0, 0, 1, "", "mjx base type: 0 holonomic, 1 differential drive", type_=int),
    # ---- static (sim.settings.SimStatic: the settings a user sets; the loop bounds are derived)
    "dt": _s("static", "static", float, 0.1, 1e-3, 10.0, "s", "simulation step (SPEC 10)"),
    "max_time": _s("static", "static", float, 600.0, 0.0, None, "s", "horizon of one trajectory", low_open=True),
    "n_max": _s("static", "static", int, N_MAX, 1, MAX_N_MAX, "", "planner horizon: objects ahead in the belief (SPEC 7)"),
    "base_substeps": _s("static", "static", int, 4, 1, 100, "", "MuJoCo steps per dt of the mjx base"),
    "base_brake_steps": _s(
        "static", "static", int, 8, 0, 1000, "", "grid steps of straight path past its tracked point the mjx base may brake into"
    ),
    # ---- trajectory sampling (sim.settings.Sampling)
    "speed_mean": _sampling(1.0, 0.0, 100.0, "m/s", "mean walking speed of a leg", low_open=True),
    "speed_std": _sampling(0.2, 0.0, 100.0, "m/s", "std of the walking speed"),
    "speed_min": _sampling(0.5, 0.0, 100.0, "m/s", "slowest walking speed", low_open=True),
    "speed_max": _sampling(1.5, 0.0, 100.0, "m/s", "fastest walking speed", low_open=True),
    "dwell_mean": _sampling(25.0, 0.0, 1e5, "s", "mean dwell at an object (lognormal)", low_open=True),
    "dwell_std": _sampling(15.0, 0.0, 1e5, "s", "std of the dwell"),
    "dwell_min": _sampling(5.0, 0.0, 1e5, "s", "shortest sampled dwell", low_open=True),
    "dwell_max": _sampling(60.0, 0.0, 1e5, "s", "longest sampled dwell", low_open=True),
    "detour_prob": _sampling(0.2, 0.0, 1.0, "", "chance a leg goes through a random waypoint"),
    "min_objects": _sampling(4, 2, 1000, "", "fewest objects of a sampled trajectory", type_=int),
    "max_objects": _sampling(12, 2, 1000, "", "most objects of a trajectory (its padded length)", type_=int),
    "time_margin": _sampling(5.0, 0.0, 1e5, "s", "slack kept below the horizon for discretisation"),
    "record_dwell_min": _sampling(
        None, 0.0, None, "s", "recorded dwells shorter than this are raised to it (none: as recorded)", optional=True
    ),
    "record_dwell_max": _sampling(
        None, 0.0, None, "s", "recorded dwells longer than this are cut to it (none: as recorded)",
        low_open=True, optional=True,
    ),
    # ---- the online planner on a robot (robot.online.OnlineSettings)
    "track_window": _online(1.0, 0.0, 60.0, "s", "span of the newest track samples smoothed into position, heading and speed", low_open=True),
    "heading_min_speed": _online(
        0.3, 0.0, 10.0, "m/s", "slowest smoothed speed whose velocity gives the heading (below: the track's orientation, else the last heading)"
    ),
    "track_lost_after": _online(2.0, 0.0, 3600.0, "s", "a track unseen for this long is lost: the goal holds until it is seen again", low_open=True),
    "goal_margin": _online(0.1, 0.0, 100.0, "", "a new goal must beat the current goal's utility by this fraction"),
    "goal_interval": _online(1.0, 0.0, 3600.0, "s", "shortest time between two goals sent (0: any rate)"),
    # ---- perception of the person (robot.perception.PerceptionSettings)
    "facing_angle": _perception(
        math.pi / 4, 0.0, math.pi, "rad", "an interaction needs the torso to face the object within this angle", low_open=True
    ),
    "hand_distance": _perception(0.3, 0.0, 10.0, "m", "... and a hand within this distance of the object", low_open=True),
    "event_radius": _perception(
        0.5, 0.0, 100.0, "m", "an interaction from a track alone: the person stays within this distance of an object ...", low_open=True
    ),
    "event_dwell": _perception(2.0, 0.0, 3600.0, "s", "... for at least this long", low_open=True),
    "detection_debounce": _perception(
        0.2, 0.0, 60.0, "s", "an interaction from keypoints: detections of one object must last at least this long"
    ),
    "keypoint_std": _perception(
        0.02, 0.0, 1.0, "m", "std of a keypoint's position noise per axis (sets the torso yaw's variance)", low_open=True
    ),
}

#: The closed loop's settings (``--set``, sweep grids, ``sim.settings.Protocol``).
CLOSED_LOOP: dict[str, Setting] = {k: s for k, s in SETTINGS.items() if s.group in CLOSED_LOOP_GROUPS}

#: The keys of a scenario's ``params`` and of a parameters file (``--params``).
PARAMS_KEYS: tuple[str, ...] = tuple(k for k, s in SETTINGS.items() if s.group in ("planner", "fields")) + ("n_max",)
#: The parameters ``jaxplace tune`` fits, and how each is kept in its range.
TUNED: dict[str, str] = {k: s.tuned.transform for k, s in SETTINGS.items() if s.tuned is not None}


def keys(group: str) -> tuple[str, ...]:
    """The keys of ``group``, in table order."""
    return tuple(k for k, s in SETTINGS.items() if s.group == group)


def defaults(group: str) -> dict:
    """``{key: default}`` of ``group``."""
    return {k: SETTINGS[k].default for k in keys(group)}


def group_tuple(name: str, group: str):
    """A ``NamedTuple`` class named ``name`` with a field per setting of ``group`` (in
    table order, with its default): the base class of the group's pytree."""
    fields = [(k, (SETTINGS[k].type | None) if SETTINGS[k].optional else SETTINGS[k].type) for k in keys(group)]
    cls = typing.NamedTuple(name, fields)
    cls.__new__.__defaults__ = tuple(SETTINGS[k].default for k in keys(group))
    return cls


def describe(group: str) -> str:
    """One line per setting of ``group`` (for docstrings)."""
    return "\n".join(f"* ``{k}`` ({_unit(SETTINGS[k])}default {_fmt(SETTINGS[k].default)}): {SETTINGS[k].doc}" for k in keys(group))


def kind(key: str) -> str:
    """The kind of setting ``key`` (``KeyError`` for an unknown key)."""
    return SETTINGS[key].kind


def check(key: str, value) -> None:
    """``ValueError`` ``"KEY: reason"`` if ``value`` is of the wrong type or outside
    ``key``'s range."""
    s = SETTINGS[key]
    if value is None and s.optional:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{key}: must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise ValueError(f"{key}: must be within float32's range (|x| <= {FLOAT32_MAX:.3g}), got a larger number") from None
    if not math.isfinite(v):
        raise ValueError(f"{key}: must be finite, got {value!r}")
    if abs(v) > FLOAT32_MAX:
        raise ValueError(f"{key}: must be within float32's range (|x| <= {FLOAT32_MAX:.3g}), got {v:g}")
    if s.type is int and v != math.floor(v):
        raise ValueError(f"{key}: must be a whole number, got {value!r}")
    if s.low is not None and (v < s.low or (s.low_open and v == s.low)):
        raise ValueError(f"{key}: must be {'>' if s.low_open else '>='} {s.low:g}, got {value!r}")
    if s.high is not None and v > s.high:
        raise ValueError(f"{key}: must be <= {s.high:g}, got {value!r}")


def parse(key: str, text: str):
    """A value of ``key`` from text (``--set KEY=VALUE``): of its type, checked;
    ``none`` for an optional one. ``ValueError`` otherwise."""
    s = SETTINGS[key]
    if s.optional and text.strip().lower() in ("none", "null"):
        return None
    try:
        v = int(text) if s.type is int else float(text)
    except ValueError:
        raise ValueError(f"{key}: must be {'a whole number' if s.type is int else 'a number'}, got {text!r}") from None
    check(key, v)
    return v


def _fmt(x) -> str:
    if x is None:
        return "none"
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def _unit(s: Setting) -> str:
    return f"{s.unit}, " if s.unit else ""


def _range(s: Setting) -> str:
    lo = "-inf" if s.low is None else _fmt(s.low)
    hi = "inf" if s.high is None else _fmt(s.high)
    return f"{'(' if s.low_open else '['}{lo}, {hi}{']' if s.high is not None else ')'}"


def markdown_table() -> str:
    """docs/settings.md's table: one row per setting."""
    lines = [
        "| key | group | kind | type | default | range | unit | tuned | what it is |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, s in SETTINGS.items():
        tuned = s.tuned.transform if s.tuned else ""
        lines.append(
            f"| `{k}` | {s.group} | {s.kind} | {s.type.__name__} | {_fmt(s.default)} | {_range(s)} | {s.unit} | "
            f"{tuned} | {s.doc} |"
        )
    return "\n".join(lines) + "\n"


__all__ = [
    "CLOSED_LOOP",
    "CLOSED_LOOP_GROUPS",
    "FLOAT32_MAX",
    "GROUPS",
    "KINDS",
    "MAX_N_MAX",
    "MAX_TRAJECTORIES",
    "N_MAX",
    "PARAMS_KEYS",
    "SETTINGS",
    "TUNED",
    "Setting",
    "Tuned",
    "check",
    "defaults",
    "describe",
    "group_tuple",
    "keys",
    "kind",
    "markdown_table",
    "parse",
]
