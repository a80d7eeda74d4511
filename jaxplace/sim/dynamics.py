"""Robot dynamics for the closed-loop simulator: one pluggable step.

A backend is a ``Dynamics`` (a NamedTuple of pure functions, hashable, passed to
the simulator as a static argument):

* ``init(cell, world) -> state``: a robot resting on a free cell;
* ``step(state, target_cell, world, dt, speed) -> state``: advance ``dt`` seconds
  towards ``target_cell`` at up to ``speed`` m/s (``speed = 0``: stand still);
* ``position(state, world) -> [2]``: continuous position in cells (row, col);
* ``cell(state, world) -> [2]``: the grid cell the robot is on (for the planner);
* ``odometer(state) -> []``: metres travelled so far;
* ``distance_to(state, cell, world) -> []``: geodesic metres to a cell.

``KINEMATIC`` (the default) moves along the SPEC 2 shortest grid path at exactly
``speed``: the state is the edge of the grid graph the robot is on and how far
along it it is, so the length travelled is accounted exactly (straight edges of
``r`` or ``r*sqrt(2)``) and a target change mid-edge turns the robot around only if
that is shorter. An MJX backend (many robot bases stepped in parallel) plugs in
behind the same interface. The same kinematic motion (``advance``) moves the
simulated person.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxplace import geodesic
from jaxplace.sim.world import EnvWorld, cell_dist, step_towards

_EPS = 1e-6  # metres


class EdgeState(NamedTuple):
    """A body moving on the grid graph."""

    cell: Int[Array, "2"]  # the cell it left last (or stands on)
    next: Int[Array, "2"]  # the cell the current edge leads to (== cell at rest)
    progress: Float[Array, ""]  # metres along the edge from ``cell``
    length: Float[Array, ""]  # metres, length of the current edge; 0 at rest on ``cell``
    odometer: Float[Array, ""]  # metres travelled so far


def rest_at(cell: Int[Array, "2"]) -> EdgeState:
    cell = jnp.asarray(cell, jnp.int32)
    z = jnp.zeros((), jnp.float32)
    return EdgeState(cell, cell, z, z, z)


def edge_position(state: EdgeState) -> Float[Array, "2"]:
    """Continuous position in cells."""
    frac = jnp.where(state.length > 0, state.progress / jnp.where(state.length > 0, state.length, 1.0), 0.0)
    a = state.cell.astype(jnp.float32)
    b = state.next.astype(jnp.float32)
    return a + (b - a) * frac


def nearest_cell(state: EdgeState) -> Int[Array, "2"]:
    """The end of the current edge that is nearer (``cell`` at the middle)."""
    return jnp.where(state.progress > 0.5 * state.length, state.next, state.cell)


def distance_to(state: EdgeState, target: Int[Array, "2"], world: EnvWorld) -> Float[Array, ""]:
    """Geodesic metres from the continuous position to ``target``."""
    back = state.progress + cell_dist(world, state.cell, target)
    ahead = (state.length - state.progress) + cell_dist(world, state.next, target)
    return jnp.where(state.length > 0, jnp.minimum(back, ahead), cell_dist(world, state.cell, target))


def heading(state: EdgeState) -> Float[Array, ""]:
    """Heading of the current edge (SPEC 1 frame); 0 at rest."""
    d = (state.next - state.cell).astype(jnp.float32)
    return jnp.arctan2(d[0], d[1])


def unrolled_while(cond: Callable, body: Callable, carry, unroll: int):
    """``lax.while_loop(cond, body, carry)`` whose first ``unroll`` iterations are
    unrolled (each applied only where ``cond`` holds). Same result; much faster when
    the loop almost always ends within ``unroll`` iterations (fewer loop launches,
    fused kernels, no host round trip per iteration on a GPU)."""
    for _ in range(unroll):
        live = cond(carry)
        new = body(carry)
        carry = jax.tree_util.tree_map(lambda x, y, live=live: jnp.where(live, x, y), new, carry)
    return jax.lax.while_loop(cond, body, carry)


def advance(
    state: EdgeState,
    target: Int[Array, "2"],
    world: EnvWorld,
    distance: Float[Array, ""],
    unroll: int = 3,
) -> tuple[EdgeState, Float[Array, ""]]:
    """Move up to ``distance`` metres along the shortest path towards ``target``.

    Returns the new state and the metres actually moved (less than ``distance`` only
    if the target was reached or cannot be reached). On an edge, the body goes on
    to its end unless turning back is strictly shorter to the target.

    Each iteration either starts an edge or moves along one, so ``distance`` takes
    at most ``2 * (floor(distance / r) + 1) + 1`` iterations; the first ``unroll``
    are unrolled (fast), a ``while_loop`` does any rest (exact for any distance).
    """
    target = jnp.asarray(target, jnp.int32)
    nb = jnp.asarray(geodesic.NEIGHBOURS)
    step_len = jnp.asarray(geodesic.STEP_CELLS) * world.resolution

    def body(carry):
        s, remaining, done = carry
        on_edge = s.length > 0
        # on an edge: maybe turn around, then move along it
        ahead = (s.length - s.progress) + cell_dist(world, s.next, target)
        back = s.progress + cell_dist(world, s.cell, target)
        turn = on_edge & (back < ahead - _EPS)
        a = jnp.where(turn, s.next, s.cell)
        b = jnp.where(turn, s.cell, s.next)
        prog = jnp.where(turn, s.length - s.progress, s.progress)
        move = jnp.minimum(remaining, s.length - prog)
        prog = prog + move
        reached = prog >= s.length - _EPS
        edge_state = EdgeState(
            jnp.where(reached, b, a),
            b,
            jnp.where(reached, 0.0, prog),
            jnp.where(reached, 0.0, s.length),
            s.odometer + move,
        )
        # at rest on a cell: start the next edge (or stop at the target)
        k = step_towards(world, s.cell, target)
        kk = jnp.maximum(k, 0)
        start = EdgeState(
            s.cell,
            jnp.where(k >= 0, s.cell + nb[kk], s.cell),
            jnp.zeros((), jnp.float32),
            jnp.where(k >= 0, step_len[kk], 0.0),
            s.odometer,
        )
        new = jax.tree_util.tree_map(lambda x, y: jnp.where(on_edge, x, y), edge_state, start)
        used = jnp.where(on_edge, move, 0.0)
        return new, remaining - used, ~on_edge & (k < 0)

    def cond(carry):
        _, remaining, done = carry
        return (remaining > _EPS) & ~done

    d0 = jnp.maximum(jnp.asarray(distance, jnp.float32), 0.0)
    out, remaining, _ = unrolled_while(cond, body, (state, d0, jnp.array(False)), unroll)
    return out, d0 - remaining


# --------------------------------------------------------------------------- backends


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
    state: EdgeState, target_cell: Int[Array, "2"], world: EnvWorld, dt: Float[Array, ""], speed: Float[Array, ""]
) -> EdgeState:
    """Move ``speed * dt`` metres along the shortest grid path towards the target."""
    return advance(state, target_cell, world, speed * dt)[0]


KINEMATIC = Dynamics(
    init=lambda cell, world: rest_at(cell),
    step=kinematic_step,
    position=lambda state, world: edge_position(state),
    cell=lambda state, world: nearest_cell(state),
    odometer=lambda state: state.odometer,
    distance_to=distance_to,
    name="kinematic",
)
