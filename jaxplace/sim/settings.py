"""The closed loop's settings (SPEC 10) as the pytrees and static tuple it runs on.

Every setting is declared once in ``base.settings.SETTINGS`` (its group, kind, type,
default, range, unit and doc); this module assembles them: ``SimParams`` (dynamic:
vmap and grad over them), ``SimStatic`` (static: the user's ``dt``, ``n_max`` and the
mjx base's step counts, and the loop bounds derived from them, ``fit_bounds``),
``Sampling`` (host) and ``Protocol``, one of each plus the planner's ``Params`` and
``FieldConfig``. ``protocol(...)`` builds a checked ``Protocol`` from ``SETTINGS``
keys. The planner's update rate ``f_update`` is one setting: ``Params.f_update`` (the
likelihood's ``1 / f_update``), and the loop's static ``steps_per_update`` is derived
from it. Nothing is read from a module global while tracing.

Why each default is what it is: docs/settings.md.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxplace.base import settings as declared
from jaxplace.base.settings import Setting
from jaxplace.core.params import FieldConfig, Params

#: The closed loop's settings, by key (``base.settings.CLOSED_LOOP``: the robot's
#: ``online`` and ``perception`` settings are not the closed loop's).
SETTINGS: dict[str, Setting] = declared.CLOSED_LOOP

#: Largest number of simulation steps of one trajectory.
MAX_STEPS = 10**6
#: Settings whose value may be ``None`` (``--set KEY=none``): what ``None`` means is in their doc.
OPTIONAL = tuple(k for k, s in SETTINGS.items() if s.optional)
#: Events of the simulated person within one step: a dwell ends, a waypoint and an
#: object are reached, a dwell starts (a dwell lasts at least ``dt``, so a second one
#: cannot end in the step).
PERSON_EVENTS = 4

_STATIC = declared.defaults("static")


class SimParams(declared.group_tuple("SimParams", "sim")):
    """Dynamic settings of the closed loop (float32 leaves; vmap and grad over them)."""

    __slots__ = ()

    def as_arrays(self) -> SimParams:
        return SimParams(*(jnp.asarray(x, jnp.float32) for x in self))


class Sampling(declared.group_tuple("Sampling", "sampling")):
    """Host-side settings of trajectory sampling (numpy, before anything is compiled)."""

    __slots__ = ()


SimParams.__doc__ += "\n\n" + declared.describe("sim")
Sampling.__doc__ += "\n\n" + declared.describe("sampling")


class SimStatic(NamedTuple):
    """Static settings: shapes and loop bounds of the compiled loop (hashable). The
    user's static settings (``base.settings``, kind ``static``) and what is derived
    from the settings and the data (``protocol``, ``fit_bounds``)."""

    dt: float = _STATIC["dt"]  # s, simulation step
    steps_per_update: int = 5  # dt steps per planner update: 1 / (f_update * dt)
    num_updates: int = 1200  # planner updates per trajectory: max_time / update period
    n_max: int = _STATIC["n_max"]  # planner horizon
    person_moves: int = 4  # iterations of motion.advance per person event (fit_bounds)
    robot_moves: int = 4  # iterations of motion.advance per robot step (fit_bounds)
    follow_steps: int = 6  # iterations of the Follower's walk back along the path (fit_bounds)
    base_substeps: int = _STATIC["base_substeps"]  # MuJoCo steps per dt of the mjx base
    base_brake_steps: int = _STATIC["base_brake_steps"]  # straight grid steps past the tracked point it may brake into
    person_events: int = PERSON_EVENTS  # events of the person within one step

    @property
    def num_steps(self) -> int:
        return self.steps_per_update * self.num_updates

    @property
    def horizon_s(self) -> float:
        return self.num_steps * self.dt


class Protocol(NamedTuple):
    """One evaluation's settings, each in the type of its kind (module doc)."""

    planner: Params = Params()  # dynamic
    fields: FieldConfig = FieldConfig()  # dynamic, baked into the world's fields
    sim: SimParams = SimParams()  # dynamic
    static: SimStatic = SimStatic()  # static
    sampling: Sampling = Sampling()  # host

    @property
    def max_time(self) -> float:
        return self.static.horizon_s

    def to_dict(self) -> dict:
        """Every setting by its ``SETTINGS`` key (for the JSON record)."""
        return {key: setting_value(self, key) for key in SETTINGS}


def setting_value(p: Protocol, key: str):
    """The value of setting ``key`` in ``p``."""
    if key == "f_update":
        return float(p.planner.f_update)
    if key == "max_time":
        return p.static.horizon_s
    if key == "eps_d" and p.fields.eps_d is None:
        return None
    group = getattr(p, SETTINGS[key].group)
    return getattr(group, key)


def loop_bounds(dt: float, person_speed: float, robot_speed: float, follow_distance: float, resolution: float) -> dict:
    """Static bounds of the motion loops (``SimStatic``) for the largest speeds and
    follow distance used on grids of at least ``resolution`` metres.

    An iteration of ``motion.advance`` starts an edge or moves along one, and an edge
    is at least one cell long, so ``D`` metres take at most ``2 floor(D / r) + 4``
    iterations (the rest of the current edge, two per edge crossed, the last partial
    edge and the stop). The Follower's walk takes a step of at least one cell per
    iteration and one more to stop."""
    person_cells = float(person_speed) * dt / resolution
    robot_cells = float(robot_speed) * dt / resolution
    return {
        "person_moves": 2 * int(math.floor(person_cells + 1e-6)) + 4,
        "robot_moves": 2 * int(math.floor(robot_cells + 1e-6)) + 4,
        "follow_steps": int(math.floor(float(follow_distance) / resolution + 1e-6)) + 2,
    }


#: The fields of ``SimStatic`` that ``fit_bounds`` derives.
BOUNDS = ("person_moves", "robot_moves", "follow_steps")


def fit_bounds(
    static: SimStatic, *, person_speed: float, robot_speed, follow_distance, resolution: float
) -> SimStatic:
    """``static`` with its motion loops' bounds (``BOUNDS``) for the fastest person,
    the largest robot speed and follow distance (each may be a batch of values) and
    the finest grid: the one place the bounds are computed."""
    bounds = loop_bounds(
        static.dt,
        float(person_speed),
        float(np.max(np.asarray(robot_speed))),
        float(np.max(np.asarray(follow_distance))),
        float(resolution),
    )
    return static._replace(**bounds)


def without_bounds(static: SimStatic) -> SimStatic:
    """``static`` with its derived loop bounds zeroed: what two protocols must share to
    run in one compiled program whose bounds are fitted to both."""
    return static._replace(**{k: 0 for k in BOUNDS})


def protocol(values: dict | None = None, *, resolution: float = 0.25, base: Protocol = Protocol()) -> Protocol:
    """A ``Protocol`` from ``SETTINGS`` keys over ``base``, checked; ``ValueError``
    naming the key otherwise. ``resolution``: the finest grid it runs on (sets the
    motion loops' static bounds)."""
    flat = base.to_dict()
    for key, value in (values or {}).items():
        if key not in SETTINGS:
            raise KeyError(key)
        flat[key] = value
    for key, value in flat.items():
        check_value(key, value)
    lo, hi = flat["record_dwell_min"], flat["record_dwell_max"]
    if lo is not None and hi is not None and hi < lo:
        raise ValueError(f"record_dwell_max: must be >= record_dwell_min, got {hi!r}")
    if hi is not None and hi < flat["dt"]:
        raise ValueError(f"record_dwell_max: must be >= dt (a dwell lasts at least one step), got {hi!r}")
    cross = [
        ("speed_max", flat["speed_max"] >= flat["speed_min"], "must be >= speed_min"),
        ("dwell_max", flat["dwell_max"] >= flat["dwell_min"], "must be >= dwell_min"),
        ("dwell_min", flat["dwell_min"] >= flat["dt"], "must be >= dt (a dwell lasts at least one step)"),
        ("max_objects", flat["max_objects"] >= flat["min_objects"], "must be >= min_objects"),
        ("max_time", flat["max_time"] > flat["time_margin"], "must be > time_margin"),
    ]
    for key, ok, msg in cross:
        if not ok:
            raise ValueError(f"{key}: {msg}, got {flat[key]!r}")
    spu = 1.0 / (flat["f_update"] * flat["dt"])
    if abs(spu - round(spu)) > 1e-6 or round(spu) < 1:
        raise ValueError(f"f_update: 1 / (f_update * dt) must be a whole number of steps, got {spu:g}")
    spu = int(round(spu))
    steps = int(round(flat["max_time"] / flat["dt"]))
    if steps > MAX_STEPS:
        raise ValueError(
            f"max_time: max_time / dt = {flat['max_time'] / flat['dt']:.3g} steps is more than {MAX_STEPS}"
        )
    if steps < 1:
        raise ValueError(f"max_time: must be at least one step of dt = {flat['dt']:g} s")
    n_up = int(math.ceil(steps / spu - 1e-9))

    def group(cls, name):
        return cls(**{k: flat[k] for k in declared.keys(name)})

    planner, fields, sim, sampling = group(Params, "planner"), group(FieldConfig, "fields"), group(SimParams, "sim"), group(Sampling, "sampling")
    static = SimStatic(
        dt=float(flat["dt"]),
        steps_per_update=spu,
        num_updates=n_up,
        n_max=int(flat["n_max"]),
        base_substeps=int(flat["base_substeps"]),
        base_brake_steps=int(flat["base_brake_steps"]),
    )
    static = fit_bounds(
        static,
        person_speed=sampling.speed_max,
        robot_speed=sim.robot_speed,
        follow_distance=sim.follow_distance,
        resolution=resolution,
    )
    return Protocol(planner, fields, sim, static, sampling)


#: ``ValueError`` naming the key for a value of the wrong type or out of range.
check_value = declared.check
#: A ``--set`` value: the key's type parsed from text (``ValueError`` otherwise).
parse_value = declared.parse

__all__ = [
    "BOUNDS",
    "MAX_STEPS",
    "OPTIONAL",
    "PERSON_EVENTS",
    "SETTINGS",
    "Protocol",
    "Sampling",
    "Setting",
    "SimParams",
    "SimStatic",
    "check_value",
    "fit_bounds",
    "loop_bounds",
    "parse_value",
    "protocol",
    "setting_value",
    "without_bounds",
]
