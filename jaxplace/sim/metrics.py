"""Per-trajectory metrics of the closed-loop evaluation (SPEC 10, Table I), and the
comfort of the person.

Table I's metrics:

* ``time_to_assist_s``: mean over the trajectory's calls for help of the robot's
  geodesic distance to the called object at the moment of the call divided by its
  top speed (0 if it is within ``assist_radius``); NaN for a trajectory without a
  call.
* ``distance_to_person_m``: Euclidean robot-person distance, averaged over the
  time steps while the trajectory is active (the steps that begin before the last
  dwell ends; measured at the end of each step).
* ``distance_travelled_m``: the robot's path length over those steps.

Comfort (the paper's user study asked how comfortable people were; they disliked a
robot that stays close and one that moves towards them and then away). Proxemic
zones as in Hall's proxemics, the convention of HuNavSim and of social-navigation
benchmarks (intimate zone up to 0.45 m, personal zone up to 1.2 m), over the same
active steps:

* ``intimate_fraction``: fraction of the steps with the robot within 0.45 m of the
  person (Euclidean, at the end of the step);
* ``personal_fraction``: fraction of the steps within 1.2 m (the intimate zone
  included);
* ``min_distance_m``: the smallest robot-person distance;
* ``reversals_per_min``: direction reversals of the robot per minute: the number of
  steps at which the robot moves (more than ``MOVING_M`` in the step), its direction
  of travel makes more than 90 degrees with its direction in a step of the second
  before in which it also moved, and that was not so at the step before (each
  reversal counts once), divided by the active minutes.

Accumulated step by step in a ``MetricsAcc`` (a pytree of arrays: vmaps over
trajectories and approaches), finalised by ``finalize``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

#: The three metrics of Table I, in table order.
TABLE1_METRICS: tuple[str, ...] = ("time_to_assist_s", "distance_to_person_m", "distance_travelled_m")
#: The comfort measures (module doc).
COMFORT_METRICS: tuple[str, ...] = ("intimate_fraction", "personal_fraction", "min_distance_m", "reversals_per_min")
#: Every metric, in table order.
METRICS: tuple[str, ...] = TABLE1_METRICS + COMFORT_METRICS
#: Which way is better for each metric (for the reading of the table).
BETTER: dict[str, str] = {
    "time_to_assist_s": "lower",
    "distance_to_person_m": "higher",
    "distance_travelled_m": "lower",
    "intimate_fraction": "lower",
    "personal_fraction": "lower",
    "min_distance_m": "higher",
    "reversals_per_min": "lower",
}
#: Column labels of each metric in tables and figures.
LABELS: dict[str, str] = {
    "time_to_assist_s": "Time until assistance [s]",
    "distance_to_person_m": "Distance to person [m]",
    "distance_travelled_m": "Distance travelled [m]",
    "intimate_fraction": "Time within 0.45 m [fraction]",
    "personal_fraction": "Time within 1.2 m [fraction]",
    "min_distance_m": "Minimum distance [m]",
    "reversals_per_min": "Direction reversals [1/min]",
}
#: Proxemic zone radii (m): intimate and personal.
INTIMATE_M, PERSONAL_M = 0.45, 1.2
#: Steps in which the robot moved less than this (m) do not count as moving.
MOVING_M = 1e-3


class MetricsAcc(NamedTuple):
    calls: Int[Array, ""]
    assist_sum: Float[Array, ""]  # s
    dist_sum: Float[Array, ""]  # m, summed over active steps
    steps: Int[Array, ""]  # active steps
    travelled: Float[Array, ""]  # m
    intimate_steps: Int[Array, ""]
    personal_steps: Int[Array, ""]
    min_dist: Float[Array, ""]  # m; inf before the first active step
    reversals: Int[Array, ""]
    reversing: Bool[Array, ""]  # the reversal condition held at the last active step
    recent_dir: Float[Array, "S 2"]  # unit direction of travel in each of the last S steps (the last second)
    recent_moving: Bool[Array, " S"]  # whether the robot moved in each of those steps


class Metrics(NamedTuple):
    time_to_assist_s: Float[Array, "..."]
    distance_to_person_m: Float[Array, "..."]
    distance_travelled_m: Float[Array, "..."]
    intimate_fraction: Float[Array, "..."]
    personal_fraction: Float[Array, "..."]
    min_distance_m: Float[Array, "..."]
    reversals_per_min: Float[Array, "..."]
    calls: Int[Array, "..."]
    active_steps: Int[Array, "..."]


def init(window: int) -> MetricsAcc:
    """An empty accumulator; ``window`` (static): steps in one second."""
    z = jnp.zeros((), jnp.float32)
    i = jnp.zeros((), jnp.int32)
    f = jnp.array(False)
    return MetricsAcc(
        i,
        z,
        z,
        i,
        z,
        i,
        i,
        jnp.full((), jnp.inf, jnp.float32),
        i,
        f,
        jnp.zeros((window, 2), jnp.float32),
        jnp.zeros(window, bool),
    )


def update(
    acc: MetricsAcc,
    *,
    active: Bool[Array, ""],
    call: Bool[Array, ""],
    time_to_assist: Float[Array, ""],
    distance_to_person: Float[Array, ""],
    travelled: Float[Array, ""],
    displacement: Float[Array, "2"],
) -> MetricsAcc:
    """One time step: a call (if any) and, while active, distance to the person, path
    length and comfort (``displacement``: the robot's move in the step, metres)."""
    norm = jnp.sqrt(jnp.sum(displacement**2))
    moving = active & (norm > MOVING_M)
    direction = displacement / jnp.where(norm > 0, norm, 1.0)
    opposed = jnp.any(acc.recent_moving & (acc.recent_dir @ direction < 0.0))
    rev = moving & opposed
    return MetricsAcc(
        acc.calls + call.astype(jnp.int32),
        acc.assist_sum + jnp.where(call, time_to_assist, 0.0),
        acc.dist_sum + jnp.where(active, distance_to_person, 0.0),
        acc.steps + active.astype(jnp.int32),
        acc.travelled + jnp.where(active, travelled, 0.0),
        acc.intimate_steps + (active & (distance_to_person <= INTIMATE_M)).astype(jnp.int32),
        acc.personal_steps + (active & (distance_to_person <= PERSONAL_M)).astype(jnp.int32),
        jnp.where(active, jnp.minimum(acc.min_dist, distance_to_person), acc.min_dist),
        acc.reversals + (rev & ~acc.reversing).astype(jnp.int32),
        jnp.where(active, rev, acc.reversing),
        jnp.concatenate([acc.recent_dir[1:], direction[None]]),
        jnp.concatenate([acc.recent_moving[1:], moving[None]]),
    )


class Totals(NamedTuple):
    """What ``finalize`` reads of an accumulator: the sums and counts (no buffers)."""

    calls: Int[Array, "..."]
    assist_sum: Float[Array, "..."]
    dist_sum: Float[Array, "..."]
    steps: Int[Array, "..."]
    travelled: Float[Array, "..."]
    intimate_steps: Int[Array, "..."]
    personal_steps: Int[Array, "..."]
    min_dist: Float[Array, "..."]
    reversals: Int[Array, "..."]


def totals(acc: MetricsAcc) -> Totals:
    return Totals(*(getattr(acc, f) for f in Totals._fields))


def finalize(acc: MetricsAcc | Totals, dt: float, xp=jnp) -> Metrics:
    """The metrics of an accumulator (``dt``: the step, s). ``xp``: ``jax.numpy`` (in a
    traced program: differentiable) or ``numpy`` (on the host: float32 IEEE divisions,
    the same whatever batch the totals were computed in)."""
    f32 = xp.float32
    calls = acc.calls
    steps = xp.maximum(acc.steps, 1).astype(f32)
    some = acc.steps > 0
    tta = xp.where(calls > 0, acc.assist_sum / xp.maximum(calls, 1).astype(f32), f32(xp.nan))
    dist = xp.where(some, acc.dist_sum / steps, f32(xp.nan))
    minutes = steps * f32(dt) / f32(60.0)
    return Metrics(
        tta,
        dist,
        acc.travelled,
        xp.where(some, acc.intimate_steps.astype(f32) / steps, f32(xp.nan)),
        xp.where(some, acc.personal_steps.astype(f32) / steps, f32(xp.nan)),
        xp.where(some, acc.min_dist, f32(xp.nan)),
        xp.where(some, acc.reversals.astype(f32) / minutes, f32(xp.nan)),
        calls,
        acc.steps,
    )
