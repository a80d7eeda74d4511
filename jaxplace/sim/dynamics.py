"""Robot dynamics for the closed-loop simulator: one pluggable motion backend.

A backend is a ``Dynamics`` (a NamedTuple of pure functions: hashable, passed to the
simulator as a static argument):

* ``init(sim, cell, world) -> state``: a robot resting on a free cell;
* ``step(sim, state, target_cell, world, speed, static) -> (state, short)``: advance
  ``static.dt`` seconds towards ``target_cell`` at up to ``speed`` m/s (``speed = 0``:
  stand still); ``short``: a loop bound of ``static`` was too small;
* ``position(state, world) -> [2]``: continuous position in cells (row, col);
* ``cell(state, world) -> [2]``: the grid cell the robot is on (for the planner);
* ``odometer(state) -> []``: metres travelled so far;
* ``distance_to(state, cell, world) -> []``: geodesic metres to a cell.

``sim`` is the ``settings.SimParams`` pytree (dynamic: a backend reads its own
settings there) and ``static`` the ``settings.SimStatic`` (loop bounds).

``KINEMATIC`` (the default) moves along the SPEC 2 shortest grid path at exactly
``speed`` (``motion.advance``): it stops and turns instantly.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from jaxtyping import Array, Float, Int

from jaxplace.sim import motion
from jaxplace.sim.world import EnvWorld


class Dynamics(NamedTuple):
    """A robot dynamics backend (see the module doc)."""

    init: Callable
    step: Callable
    position: Callable
    cell: Callable
    odometer: Callable
    distance_to: Callable
    name: str = "dynamics"


def kinematic_step(
    sim, state: motion.EdgeState, target_cell: Int[Array, "2"], world: EnvWorld, speed: Float[Array, ""], static
):
    """Move ``speed * dt`` metres along the shortest grid path towards the target."""
    new, _, short = motion.advance(state, target_cell, world, speed * static.dt, static.robot_moves)
    return new, short


KINEMATIC = Dynamics(
    init=lambda sim, cell, world: motion.rest_at(cell),
    step=kinematic_step,
    position=lambda state, world: motion.edge_position(state),
    cell=lambda state, world: motion.nearest_cell(state),
    odometer=lambda state: state.odometer,
    distance_to=motion.distance_to,
    name="kinematic",
)

#: Backends by name (``--dynamics``).
BACKENDS: dict[str, Dynamics] = {"kinematic": KINEMATIC}

__all__ = ["BACKENDS", "KINEMATIC", "Dynamics", "kinematic_step"]
