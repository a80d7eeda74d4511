"""Per-trajectory metrics of the closed-loop evaluation (SPEC 10, Table I).

* ``time_to_assist_s``: mean over the trajectory's calls for help of the robot's
  geodesic distance to the called object at the moment of the call divided by its
  top speed (0 if it is within ``assist_radius``); NaN for a trajectory without a
  call.
* ``distance_to_person_m``: Euclidean robot-person distance, averaged over the
  time steps while the trajectory is active (the steps that begin before the last
  dwell ends; measured at the end of each step).
* ``distance_travelled_m``: the robot's path length over those steps.

Accumulated step by step in a ``MetricsAcc`` (a pytree of scalars: vmaps over
trajectories and approaches), finalised by ``finalize``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

#: The three metrics of Table I, in table order.
METRICS: tuple[str, ...] = ("time_to_assist_s", "distance_to_person_m", "distance_travelled_m")
#: Which way is better for each metric (for the reading of the table).
BETTER: dict[str, str] = {
    "time_to_assist_s": "lower",
    "distance_to_person_m": "higher",
    "distance_travelled_m": "lower",
}
#: Column labels of each metric in tables and figures.
LABELS: dict[str, str] = {
    "time_to_assist_s": "Time until assistance [s]",
    "distance_to_person_m": "Distance to person [m]",
    "distance_travelled_m": "Distance travelled [m]",
}


class MetricsAcc(NamedTuple):
    calls: Int[Array, ""]
    assist_sum: Float[Array, ""]  # s
    dist_sum: Float[Array, ""]  # m, summed over active steps
    steps: Int[Array, ""]  # active steps
    travelled: Float[Array, ""]  # m


class Metrics(NamedTuple):
    time_to_assist_s: Float[Array, "..."]
    distance_to_person_m: Float[Array, "..."]
    distance_travelled_m: Float[Array, "..."]
    calls: Int[Array, "..."]
    active_steps: Int[Array, "..."]


def init() -> MetricsAcc:
    z = jnp.zeros((), jnp.float32)
    i = jnp.zeros((), jnp.int32)
    return MetricsAcc(i, z, z, i, z)


def update(
    acc: MetricsAcc,
    *,
    active: Bool[Array, ""],
    call: Bool[Array, ""],
    time_to_assist: Float[Array, ""],
    distance_to_person: Float[Array, ""],
    travelled: Float[Array, ""],
) -> MetricsAcc:
    """One time step: a call (if any) and, while active, distance and path length."""
    return MetricsAcc(
        acc.calls + call.astype(jnp.int32),
        acc.assist_sum + jnp.where(call, time_to_assist, 0.0),
        acc.dist_sum + jnp.where(active, distance_to_person, 0.0),
        acc.steps + active.astype(jnp.int32),
        acc.travelled + jnp.where(active, travelled, 0.0),
    )


def finalize(acc: MetricsAcc) -> Metrics:
    calls = acc.calls
    tta = jnp.where(calls > 0, acc.assist_sum / jnp.maximum(calls, 1).astype(jnp.float32), jnp.nan)
    dist = jnp.where(acc.steps > 0, acc.dist_sum / jnp.maximum(acc.steps, 1).astype(jnp.float32), jnp.nan)
    return Metrics(tta, dist, acc.travelled, calls, acc.steps)
