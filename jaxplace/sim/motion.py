"""Motion along the grid graph: a body on an edge of the 8-connected grid, moved a
given distance along shortest paths (SPEC 2 step rule, through the world's tables).

The state is the edge the body is on and how far along it it is, so the length
travelled is accounted exactly (edges of ``r`` or ``r*sqrt(2)``) and a target change
mid-edge turns the body around only if that is shorter. The simulated person and the
kinematic robot (``dynamics.KINEMATIC``) both move this way.

``advance`` is a bounded loop (``bounded.bounded_while``, at most ``max_moves``
iterations, static), so it is reverse-differentiable: the position along an edge is
a smooth function of the distance moved, and which edge the body is on is piecewise
constant.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base.grid import NEIGHBOURS, STEP_CELLS
from jaxplace.sim.bounded import bounded_while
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


def advance(
    state: EdgeState,
    target: Int[Array, "2"],
    world: EnvWorld,
    distance: Float[Array, ""],
    max_moves: int,
) -> tuple[EdgeState, Float[Array, ""], Bool[Array, ""]]:
    """Move up to ``distance`` metres along the shortest path towards ``target``.

    Returns the new state, the metres actually moved (less than ``distance`` only if
    the target was reached or cannot be reached) and whether ``max_moves`` (static;
    ``settings.loop_bounds``) was too few. On an edge, the body goes on to its end
    unless turning back is strictly shorter to the target. Each iteration either
    starts an edge or moves along one.
    """
    target = jnp.asarray(target, jnp.int32)
    nb = jnp.asarray(NEIGHBOURS)
    step_len = jnp.asarray(STEP_CELLS) * world.resolution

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
            s.progress,  # 0 in value; it may carry a derivative (see below)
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
    (out, remaining, done), short = bounded_while(cond, body, (state, d0, jnp.array(False)), max_moves)
    # a body that ends the call resting on a cell on its way (a step that ends exactly
    # on a cell) has moved ``remaining`` (0 up to rounding) past it, and how far still
    # depends on the settings: keep that dependence in a progress that is 0 in value,
    # from which the next edge starts, so that derivatives along the path stay right
    leftover = remaining - jax.lax.stop_gradient(remaining)
    out = out._replace(progress=out.progress + jnp.where((out.length <= 0) & ~done, leftover, 0.0))
    return out, d0 - remaining, short


__all__ = [
    "EdgeState",
    "advance",
    "distance_to",
    "edge_position",
    "heading",
    "nearest_cell",
    "rest_at",
]
