"""Every setting of the closed-loop evaluation (SPEC 10), by the configuration rule.

**The rule.** A setting is exactly one of

* *dynamic*: an array leaf of a pytree passed as an ordinary argument, so it can be
  vmapped over (a sweep) and differentiated (tuning): every physical or model
  quantity. ``SimParams`` (robot speed, assist radius, follow distance, heading
  noise, the Q-learning baseline's rationality, the simulated base's limits, mass,
  actuators and controller gains) and the planner's ``Params``;
* *static*: a hashable field passed as a static argument, because it sets a shape
  or a loop bound of the compiled program: ``SimStatic`` (time step, steps per
  planner update, updates per trajectory, the planner's horizon, the motion loops'
  bounds, the simulated base's physics steps per ``dt``). Changing one compiles a
  new program;
* *host*: a setting of the numpy code that samples trajectories before anything is
  compiled: ``Sampling`` (walking speeds, dwell times, detours, trajectory lengths).

Nothing is read from a module global while tracing. ``Protocol`` holds one of each
plus the planner's ``Params`` and ``FieldConfig``; ``SETTINGS`` lists every key
``--set`` and sweeps accept with its kind and valid range, and ``protocol(...)`` builds
a checked ``Protocol`` from such keys. The planner's update rate ``f_update`` is one
setting: ``Params.f_update`` (the likelihood's ``1 / f_update``), and the loop's
static ``steps_per_update`` is derived from it.

Defaults and why (fixed before any result was looked at):

- ``dt = 0.1 s`` and ``f_update = 2 Hz``: SPEC 10.
- ``robot_speed = 0.6 m/s``: a home service robot base indoors (Pepper's top speed
  is about 0.55 m/s, the robot of the paper's VR study; TIAGo and similar bases are
  limited to 0.5-1.0 m/s near people). Slower than the person on purpose: a robot
  that cannot outrun its user is the reason placement matters.
- ``assist_radius = 0.5 m``: SPEC 10 ("0 if already within 0.5 m").
- ``follow_distance = 1.0 m``: SPEC 11 (Follower).
- ``q_beta = 2 / m``: the rationality of the Q-learning baseline's person model.
- Walking speed per leg: normal ``N(speed_mean, speed_std)`` = ``N(1.0, 0.2)`` m/s,
  clipped to ``[0.5, 1.5]``; indoor walking speeds of adults are around 1 m/s,
  slower than the ~1.3 m/s measured outdoors.
- Dwell at each object: lognormal with mean ``dwell_mean = 25 s`` and standard
  deviation ``dwell_std = 15 s`` (of the unclipped lognormal), clipped to
  ``[5, 60] s``: a short interaction (take a cup, open the fridge, sit down) of tens
  of seconds, right-skewed.
- ``detour_prob = 0.2``: a leg goes through one random waypoint of the environment
  (the person does not always walk the shortest way).
- ``heading_noise = 0.2 rad``: standard deviation of the torso-heading noise
  (about 11 degrees) while walking.
- Trajectory length: ``min_objects = 4`` to ``max_objects = 12`` objects, uniform;
  ``max_objects`` is also the padded length ``L`` of the trajectory arrays.
- ``max_time = 600 s``: the horizon of one trajectory (6000 steps). Trailing
  objects of a trajectory whose planned duration (every dwell plus every leg walked
  at its speed, detours included) would exceed ``max_time - time_margin`` are
  dropped, so every trajectory fits; at least 2 objects are kept, which fit by a
  wide margin (2 x 60 s dwell plus one leg).
- ``time_margin = 5 s``: slack for time discretisation (at most one ``dt`` per leg
  and per dwell).
- Recorded dwells (a user's trajectory file, a converted log) are replayed as
  recorded: ``record_dwell_min`` / ``record_dwell_max`` are ``None`` (no clip) unless
  the user asks for a clip; ``dwell_min`` / ``dwell_max`` bound only sampled dwells.
  A recorded dwell shorter than one step ``dt`` is raised to ``dt`` (the simulated
  person dwells at least one step) and counted in the evaluation's JSON
  (``sim.sampling.recorded_dwells``).
- The mobile base of the ``mjx`` dynamics backend (``base_*``; the kinematic backend
  ignores them): a small indoor base of ``base_mass = 30 kg`` (Pepper weighs 28 kg)
  and ``base_inertia = 1 kg m^2`` (a 0.25 m disc of that mass), accelerating at up to
  ``base_accel = 1 m/s^2`` (indoor bases are limited to 0.5-1.5 m/s^2 near people)
  and turning at up to ``base_yaw_rate = 2 rad/s`` and ``base_yaw_accel = 4 rad/s^2``;
  velocity actuators with a 50 ms time constant (``base_kv = 600 N s/m`` for 30 kg,
  ``base_kv_yaw = 20 N m s`` for 1 kg m^2) and force limits well above what these
  accelerations need (``base_force = 200 N``, ``base_torque = 20 N m``), so that the
  acceleration limits and not the motors bind; light rolling resistance
  (``base_damping = 5 N s/m``, ``base_damping_yaw = 0.5 N m s``); the tracked point
  1.2 cells ahead on the path (``base_lookahead = 1.2``: a chord of that length
  around a corner or the end of a wall stays out of the blocked cell there, see
  ``sim.tracking``); ``base_heading_gain = 4 /s``;
  holonomic (``base_diff_drive = 0``). ``base_substeps = 4``: MuJoCo steps of 25 ms
  per ``dt``, well inside the 50 ms actuator time constant. ``base_brake_steps = 8``:
  the base may brake into up to 8 grid steps (2 m on 0.25 m cells) of straight path
  past the point it tracks, enough to stop from 1.5 m/s at 0.6 m/s^2.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from jaxplace.core.params import MAX_N_MAX, N_MAX, RANGES, FieldConfig, Params

#: Largest number of simulation steps of one trajectory.
MAX_STEPS = 10**6
#: Largest magnitude a float32 holds (every dynamic setting becomes a float32).
FLOAT32_MAX = 3.4028234663852886e38


class SimParams(NamedTuple):
    """Dynamic settings of the closed loop (float32 leaves; vmap and grad over them)."""

    robot_speed: float = 0.6  # m/s, robot top speed
    assist_radius: float = 0.5  # m, "already there"
    follow_distance: float = 1.0  # m, Follower
    heading_noise: float = 0.2  # rad, std of torso-heading noise while walking
    q_beta: float = 2.0  # 1/m, rationality of the Q-learning goal posterior
    # --- the simulated mobile base of the ``mjx`` dynamics backend (``sim.mjx_dynamics``,
    # model ``sim.base_model``); the kinematic backend ignores them. Speed limit: robot_speed.
    base_accel: float = 1.0  # m/s^2, linear acceleration limit (the controller's velocity ramp)
    base_yaw_rate: float = 2.0  # rad/s, yaw-rate limit
    base_yaw_accel: float = 4.0  # rad/s^2, yaw acceleration limit
    base_mass: float = 30.0  # kg
    base_inertia: float = 1.0  # kg m^2, about the yaw axis
    base_force: float = 200.0  # N, force limit of the x and y velocity actuators
    base_torque: float = 20.0  # N m, torque limit of the yaw velocity actuator
    base_kv: float = 600.0  # N s/m, gain of the x and y velocity actuators
    base_kv_yaw: float = 20.0  # N m s, gain of the yaw velocity actuator
    base_damping: float = 5.0  # N s/m, damping of the x and y joints
    base_damping_yaw: float = 0.5  # N m s, damping of the yaw joint
    base_lookahead: float = 1.2  # cells, how far ahead on the path the tracked point runs
    base_heading_gain: float = 4.0  # 1/s, yaw-rate command per rad of heading error
    base_diff_drive: int = 0  # 0: holonomic base; 1: differential drive (unicycle commands)

    def as_arrays(self) -> SimParams:
        return SimParams(*(jnp.asarray(x, jnp.float32) for x in self))


class SimStatic(NamedTuple):
    """Static settings: shapes and loop bounds of the compiled loop (hashable)."""

    dt: float = 0.1  # s, simulation step
    steps_per_update: int = 5  # dt steps per planner update (1 / (f_update * dt))
    num_updates: int = 1200  # planner updates per trajectory (horizon / update period)
    n_max: int = N_MAX  # planner horizon
    person_moves: int = 4  # iterations of motion.advance per person event (see loop_bounds)
    robot_moves: int = 4  # iterations of motion.advance per robot step
    follow_steps: int = 6  # iterations of the Follower's walk back along the path
    # --- the ``mjx`` dynamics backend (``sim.mjx_dynamics``); the kinematic backend ignores it
    base_substeps: int = 4  # MuJoCo steps per dt (timestep dt / base_substeps)
    base_brake_steps: int = 8  # grid steps of straight path past the tracked point it may brake into

    @property
    def num_steps(self) -> int:
        return self.steps_per_update * self.num_updates

    @property
    def horizon_s(self) -> float:
        return self.num_steps * self.dt


class Sampling(NamedTuple):
    """Host-side settings of trajectory sampling (numpy, before anything is compiled)."""

    speed_mean: float = 1.0  # m/s, person walking speed ~ N(mean, std), per leg
    speed_std: float = 0.2
    speed_min: float = 0.5
    speed_max: float = 1.5
    dwell_mean: float = 25.0  # s, dwell ~ lognormal with this mean and std, clipped
    dwell_std: float = 15.0
    dwell_min: float = 5.0
    dwell_max: float = 60.0
    detour_prob: float = 0.2  # chance a leg goes through a random waypoint
    min_objects: int = 4  # fewest objects a sampled trajectory starts with (>= 2)
    max_objects: int = 12  # L, padded length of a trajectory
    time_margin: float = 5.0  # s, slack kept below the horizon for discretisation
    record_dwell_min: float | None = None  # s, clip recorded dwells from below; None: as recorded
    record_dwell_max: float | None = None  # s, clip recorded dwells from above; None: as recorded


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


class Setting(NamedTuple):
    """One key of ``SETTINGS``: where it lives and what values it takes."""

    group: str  # "planner", "fields", "sim", "static" or "sampling" (the Protocol field)
    kind: type  # float or int
    low: float | None  # lower bound
    low_open: bool  # lower bound excluded
    high: float | None  # upper bound (inclusive)
    doc: str


def _s(group, kind, low, low_open, high, doc):
    return Setting(group, kind, low, low_open, high, doc)


def _p(group, key, doc, high=None):
    """A planner or field setting: its range from ``params.RANGES`` (tightened to ``high``)."""
    low, low_open, top = RANGES[key]
    return Setting(group, float, low, low_open, top if high is None else min(top, high), doc)


#: Every setting a user can change, by key (``--set KEY=VALUE``, sweep grids).
SETTINGS: dict[str, Setting] = {
    # planner (dynamic)
    "eps_a": _p("planner", "eps_a", "rad, angle regulariser of the likelihood"),
    "eps_t": _p("planner", "eps_t", "s, time regulariser of the likelihood"),
    "alpha_a": _p("planner", "alpha_a", "exponent of the angle term"),
    "alpha_t": _p("planner", "alpha_t", "exponent of the time term"),
    "away_angle": _p("planner", "away_angle", "rad, 'moving away' threshold"),
    "min_speed": _p("planner", "min_speed", "m/s, speed floor of the observation"),
    "sig_k": _p("planner", "sig_k", "significance threshold of w(n): bel > mean + sig_k * std"),
    "f_update": _p("planner", "f_update", "Hz, planner update rate (also sets the loop's steps per update)", 100.0),
    # fields (dynamic, baked into the world; also at most the smallest map's diagonal)
    "lookahead": _p("fields", "lookahead", "m, theta_opt lookahead", 100.0),
    "snap_radius": _p("fields", "snap_radius", "m, how far a position off the free space is snapped", 100.0),
    "eps_d": _p("fields", "eps_d", "m, utility regulariser (default: one cell)"),
    # sim (dynamic)
    "robot_speed": _s("sim", float, 0.0, True, 100.0, "m/s, robot top speed"),
    "assist_radius": _s("sim", float, 0.0, False, 100.0, "m, distance at which the robot counts as there"),
    "follow_distance": _s("sim", float, 0.0, False, 100.0, "m, Follower's distance behind the person"),
    "heading_noise": _s("sim", float, 0.0, False, 10.0, "rad, std of the observed heading's noise"),
    "q_beta": _s("sim", float, 0.0, False, 1e3, "1/m, rationality of the Q-learning baseline"),
    # --- the mobile base of the mjx dynamics backend (SimParams.base_*, SimStatic.base_substeps)
    "base_accel": _s("sim", float, 0.0, True, None, "m/s^2, linear acceleration limit of the mjx base"),
    "base_yaw_rate": _s("sim", float, 0.0, True, None, "rad/s, yaw-rate limit of the mjx base"),
    "base_yaw_accel": _s("sim", float, 0.0, True, None, "rad/s^2, yaw acceleration limit of the mjx base"),
    "base_mass": _s("sim", float, 0.0, True, None, "kg, mass of the mjx base"),
    "base_inertia": _s("sim", float, 0.0, True, None, "kg m^2, yaw inertia of the mjx base"),
    "base_force": _s("sim", float, 0.0, True, None, "N, force limit of the mjx base's x/y actuators"),
    "base_torque": _s("sim", float, 0.0, True, None, "N m, torque limit of the mjx base's yaw actuator"),
    "base_kv": _s("sim", float, 0.0, True, None, "N s/m, gain of the mjx base's x/y velocity actuators"),
    "base_kv_yaw": _s("sim", float, 0.0, True, None, "N m s, gain of the mjx base's yaw velocity actuator"),
    "base_damping": _s("sim", float, 0.0, False, None, "N s/m, damping of the mjx base's x/y joints"),
    "base_damping_yaw": _s("sim", float, 0.0, False, None, "N m s, damping of the mjx base's yaw joint"),
    "base_lookahead": _s("sim", float, 0.0, True, 4.0, "cells, lead of the point the mjx base tracks on its path"),
    "base_heading_gain": _s("sim", float, 0.0, True, None, "1/s, yaw-rate command per rad of heading error"),
    "base_diff_drive": _s("sim", int, 0, False, 1, "mjx base type: 0 holonomic, 1 differential drive"),
    "base_substeps": _s("static", int, 1, False, 100, "MuJoCo steps per dt of the mjx base"),
    "base_brake_steps": _s(
        "static", int, 0, False, 1000, "grid steps of straight path past its tracked point the mjx base may brake into"
    ),
    # static
    "dt": _s("static", float, 1e-3, False, 10.0, "s, simulation step"),
    "max_time": _s("static", float, 0.0, True, None, "s, horizon of one trajectory"),
    "n_max": _s("static", int, 1, False, MAX_N_MAX, "planner horizon"),
    # sampling (host)
    "speed_mean": _s("sampling", float, 0.0, True, 100.0, "m/s, mean walking speed"),
    "speed_std": _s("sampling", float, 0.0, False, 100.0, "m/s, std of the walking speed"),
    "speed_min": _s("sampling", float, 0.0, True, 100.0, "m/s, slowest walking speed"),
    "speed_max": _s("sampling", float, 0.0, True, 100.0, "m/s, fastest walking speed"),
    "dwell_mean": _s("sampling", float, 0.0, True, 1e5, "s, mean dwell at an object"),
    "dwell_std": _s("sampling", float, 0.0, False, 1e5, "s, std of the dwell"),
    "dwell_min": _s("sampling", float, 0.0, True, 1e5, "s, shortest dwell"),
    "dwell_max": _s("sampling", float, 0.0, True, 1e5, "s, longest dwell"),
    "detour_prob": _s("sampling", float, 0.0, False, 1.0, "chance a leg goes through a waypoint"),
    "min_objects": _s("sampling", int, 2, False, 1000, "fewest objects of a sampled trajectory"),
    "max_objects": _s("sampling", int, 2, False, 1000, "most objects of a trajectory"),
    "time_margin": _s("sampling", float, 0.0, False, 1e5, "s, slack below the horizon"),
    "record_dwell_min": _s(
        "sampling", float, 0.0, False, None, "s, recorded dwells shorter than this are raised to it (default none)"
    ),
    "record_dwell_max": _s(
        "sampling", float, 0.0, True, None, "s, recorded dwells longer than this are cut to it (default none)"
    ),
}

#: Settings whose value may be ``None`` (``--set KEY=none``): what ``None`` means is in their doc.
OPTIONAL = ("eps_d", "record_dwell_min", "record_dwell_max")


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
        return cls(**{k: flat[k] for k in cls._fields if k in flat and SETTINGS[k].group == name})

    planner = base.planner._replace(**{k: flat[k] for k in Params._fields if k in flat})
    fields = base.fields._replace(**{k: flat[k] for k in FieldConfig._fields if k in flat})
    sim = group(SimParams, "sim")
    sampling = group(Sampling, "sampling")
    bounds = loop_bounds(flat["dt"], sampling.speed_max, sim.robot_speed, sim.follow_distance, resolution)
    static = SimStatic(
        float(flat["dt"]),
        spu,
        n_up,
        int(flat["n_max"]),
        **bounds,
        base_substeps=int(flat["base_substeps"]),
        base_brake_steps=int(flat["base_brake_steps"]),
    )
    return Protocol(planner, fields, sim, static, sampling)


def check_value(key: str, value) -> None:
    """``ValueError`` naming ``key`` if ``value`` is of the wrong kind or out of range."""
    s = SETTINGS[key]
    if value is None and key in OPTIONAL:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{key}: must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{key}: must be finite, got {value!r}")
    if abs(v) > FLOAT32_MAX:
        raise ValueError(f"{key}: must be within float32's range (|x| <= {FLOAT32_MAX:.3g}), got {v:g}")
    if s.kind is int and v != math.floor(v):
        raise ValueError(f"{key}: must be a whole number, got {value!r}")
    if s.low is not None and (v < s.low or (s.low_open and v == s.low)):
        raise ValueError(f"{key}: must be {'>' if s.low_open else '>='} {s.low:g}, got {value!r}")
    if s.high is not None and v > s.high:
        raise ValueError(f"{key}: must be <= {s.high:g}, got {value!r}")


def parse_value(key: str, text: str):
    """A ``--set`` value: the key's kind parsed from text (``ValueError`` otherwise)."""
    s = SETTINGS[key]
    if key in OPTIONAL and text.strip().lower() in ("none", "null"):
        return None
    try:
        v = int(text) if s.kind is int else float(text)
    except ValueError:
        raise ValueError(f"{key}: must be {'a whole number' if s.kind is int else 'a number'}, got {text!r}") from None
    check_value(key, v)
    return v


__all__ = [
    "MAX_STEPS",
    "OPTIONAL",
    "Protocol",
    "SETTINGS",
    "Sampling",
    "Setting",
    "SimParams",
    "SimStatic",
    "check_value",
    "loop_bounds",
    "parse_value",
    "protocol",
    "setting_value",
]
