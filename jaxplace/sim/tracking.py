"""Path tracking for a simulated base: follow the planner's shortest grid path to a
target under acceleration, speed and yaw-rate limits (pure JAX, no MuJoCo).

**The tracked point.** A point (a ``motion.EdgeState``) runs ahead of the base along
the SPEC 2 shortest path to the current target, moved by ``motion.advance`` exactly
as the kinematic robot moves (so a new target turns it around on its edge only if
that is shorter): each ``dt`` it advances until it leads the base by
``lookahead`` cells (straight line), by at most ``speed * dt``, and waits while it
leads by more. The base steers straight at it (pure pursuit of a carrot on the
path): around a corner it cuts a chord of at most ``lookahead`` cells. A chord of
``L`` cells round a right-angle corner passes at most ``L / 2`` cells from the
corner cell's centre, and a blocked cell there starts 0.71 cells away; round the
end of a one-cell wall (a U-turn) a chord of 1.2 cells passes 0.15 cells outside
the wall's end. Hence the default ``base_lookahead = 1.2``.

**The command** (each ``dt``; ``command``): a planar velocity towards the tracked
point of magnitude ``min(speed, lead / dt, v_stop(lead + beyond - lag))``, where
``v_stop(d) = a (sqrt(dt^2 / 4 + 2 d / a) - dt / 2)`` is the largest speed from
which the base still stops within ``d`` decelerating at ``a = base_accel``
(commands held for ``dt``), ``beyond`` is how far the path runs on straight past
the point when the base is moving along it (``straight_run``: the base may brake
into it; 0 otherwise) and ``lag`` the distance its actuators lag behind a command.
So it never overshoots the point where the path turns or ends (it stops at the
target when the point waits there), and it takes corners at the speed from which
it could stop at the point; and a yaw rate
``clip(base_heading_gain * heading_error, +-base_yaw_rate)`` that turns the base
towards the point. A holonomic base (``base_diff_drive = 0``) takes the planar
velocity as it is; a differential drive takes only a forward speed, the less the
farther the point is off its heading and none beyond ``DRIVE_ERROR`` (it turns on
the spot first), as a unicycle command ``(v, w)``.

**The ramp** (each physics step; ``ramp``): the command sent to the actuators moves
towards the controller's by at most ``base_accel * h`` (planar, as a vector) and
``base_yaw_accel * h`` per step of ``h`` seconds: the acceleration limits. A
differential drive's unicycle command becomes joint velocities with the heading of
each step (``joint_targets``).

**Why the speed limit holds.** Every command is a convex combination of the last
one and the controller's, both within the speed limit, and a velocity actuator
with the damping fed forward (``ctrl = u (1 + c / kv)``) under ``implicitfast``
integration moves the base's velocity to a convex combination of its last velocity
and ``u`` (``(m v + h (kv + c) u) / (m + h (kv + c))``), as long as its force limit
does not bind; the defaults keep the force limits well above what the acceleration
limits need (``settings``).

**Smoothness.** Positions and commands are piecewise smooth in the base's settings
and the state: ``min``/``clip`` have kinks, the tracked point's edge, the straight
run and the base's nearest cell are piecewise constant; norms and angles are
written so that their derivatives stay finite at rest (``safe_norm``).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base.grid import NEIGHBOURS, STEP_CELLS
from jaxplace.sim import motion
from jaxplace.sim.bounded import bounded_while
from jaxplace.sim.world import EnvWorld, index_of, step_towards, table_dist

_EPS = 1e-9  # m^2, below which a squared length counts as 0
#: m, how close a differential drive comes to its tracked point before it stops.
ARRIVED = 0.02
#: rad, the largest heading error at which a differential drive drives forwards
#: (at ``(cos e - cos DRIVE_ERROR) / (1 - cos DRIVE_ERROR)`` of its speed).
DRIVE_ERROR = math.pi / 6


def safe_norm(v: Float[Array, " n"]) -> Float[Array, ""]:
    """Euclidean norm with a zero (not NaN) derivative at 0."""
    s = jnp.sum(v * v)
    ok = s > _EPS
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, s, 1.0)), 0.0)


def cells_to_xy(cells: Float[Array, "2"], resolution: Float[Array, ""]) -> Float[Array, "2"]:
    """Cells ``(row, col)`` to the base's planar metres ``(x, y) = (col, row) * r``."""
    return jnp.stack([cells[1], cells[0]]) * resolution


def xy_to_cells(xy: Float[Array, "2"], resolution: Float[Array, ""]) -> Float[Array, "2"]:
    """The base's planar metres ``(x, y)`` to cells ``(row, col)``."""
    return jnp.stack([xy[1], xy[0]]) / resolution


def wrap(angle: Float[Array, ""]) -> Float[Array, ""]:
    """Angle to ``(-pi, pi]``."""
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


def lead_vector(carrot: motion.EdgeState, xy: Float[Array, "2"], world: EnvWorld) -> Float[Array, "2"]:
    """Metres from the base at ``xy`` to the tracked point."""
    return cells_to_xy(motion.edge_position(carrot), world.resolution) - xy


def advance_carrot(
    carrot: motion.EdgeState,
    xy: Float[Array, "2"],
    target: Int[Array, "2"],
    world: EnvWorld,
    speed: Float[Array, ""],
    lookahead: Float[Array, ""],
    dt: float,
    max_moves: int,
) -> tuple[motion.EdgeState, Bool[Array, ""]]:
    """Move the tracked point along the shortest path to ``target`` until it leads
    the base at ``xy`` by ``lookahead`` cells, by at most ``speed * dt`` metres.
    Returns it and whether ``max_moves`` (static) was too few."""
    lead = safe_norm(lead_vector(carrot, xy, world))
    step = jnp.clip(lookahead * world.resolution - lead, 0.0, speed * dt)
    new, _, short = motion.advance(carrot, target, world, step, max_moves)
    return new, short


def straight_run(
    carrot: motion.EdgeState, target: Int[Array, "2"], world: EnvWorld, max_steps: int
) -> tuple[Float[Array, ""], Float[Array, "2"]]:
    """How far (metres) the shortest path to ``target`` runs straight on from the
    tracked point, along its edge (at rest: along its next step), counting at most
    ``max_steps`` (static) grid steps past the end of that edge; and that direction
    as a planar unit vector (0 at the target)."""
    nb = jnp.asarray(NEIGHBOURS)
    step_len = jnp.asarray(STEP_CELLS) * world.resolution
    on_edge = carrot.length > 0
    k0 = step_towards(world, carrot.cell, target)
    way = jnp.where(on_edge, carrot.next - carrot.cell, jnp.where(k0 >= 0, nb[jnp.maximum(k0, 0)], 0))
    start = jnp.where(on_edge, carrot.next, carrot.cell)
    run0 = jnp.where(on_edge, carrot.length - carrot.progress, 0.0)

    def body(c):
        cell, run, _ = c
        k = step_towards(world, cell, target)
        kk = jnp.maximum(k, 0)
        same = (k >= 0) & jnp.all(nb[kk] == way)
        return jnp.where(same, cell + way, cell), run + jnp.where(same, step_len[kk], 0.0), same

    (_, run, _), _ = bounded_while(lambda c: c[2], body, (start, run0, jnp.array(True)), max_steps)
    w = way.astype(jnp.float32)
    unit = jnp.stack([w[1], w[0]]) / jnp.maximum(jnp.sqrt(jnp.sum(w * w)), 1.0)
    return run, unit


def stopping_speed(distance: Float[Array, ""], accel: Float[Array, ""], dt: float) -> Float[Array, ""]:
    """The largest speed that still stops within ``distance`` metres decelerating at
    ``accel``, commands held for ``dt`` (smooth in both, finite at 0)."""
    return accel * (jnp.sqrt(0.25 * dt * dt + 2.0 * distance / accel) - 0.5 * dt)


def command(
    lead: Float[Array, "2"],
    yaw: Float[Array, ""],
    speed: Float[Array, ""],
    accel: Float[Array, ""],
    yaw_rate: Float[Array, ""],
    heading_gain: Float[Array, ""],
    diff_drive: Float[Array, ""],
    beyond: Float[Array, ""],
    lag: Float[Array, ""],
    dt: float,
) -> Float[Array, "3"]:
    """The controller's command for a base whose tracked point is ``lead`` metres
    away (module doc): ``(vx, vy, w)`` in the plane for a holonomic base, ``(v, 0, w)``
    (forward speed, yaw rate) for a differential drive (``diff_drive >= 0.5``).
    ``beyond``: metres the path is known clear past the point in the base's
    direction of travel (``straight_run``, or 0), added to the braking distance;
    ``lag``: metres the base still drives before its actuators follow a command
    (its speed times their time constant), taken off it. A differential drive
    drives only while the point is within ``DRIVE_ERROR`` of its heading (it turns
    on the spot first), and stops within ``ARRIVED`` metres of the point (it
    cannot close a sideways gap without circling round it)."""
    dist = safe_norm(lead)
    diff = diff_drive >= 0.5
    moving = (dist > jnp.where(diff, ARRIVED, 1e-6)) & (speed > 0)
    v_stop = stopping_speed(jnp.maximum(dist + beyond - lag, 0.0), accel, dt)
    v = jnp.minimum(jnp.minimum(speed, dist / dt), v_stop)
    v = jnp.where(moving, v, 0.0)
    gain = jnp.where(moving, v / jnp.where(moving, dist, 1.0), 0.0)
    planar = lead * gain
    safe_lead = jnp.where(moving, lead, jnp.array([1.0, 0.0], jnp.float32))
    err = wrap(jnp.arctan2(safe_lead[1], safe_lead[0]) - yaw)
    w = jnp.where(moving, jnp.clip(heading_gain * err, -yaw_rate, yaw_rate), 0.0)
    c0 = math.cos(DRIVE_ERROR)
    forward = v * jnp.clip((jnp.cos(err) - c0) / (1.0 - c0), 0.0, 1.0)
    holonomic = jnp.stack([planar[0], planar[1], w])
    unicycle = jnp.stack([forward, jnp.zeros_like(forward), w])
    return jnp.where(diff, unicycle, holonomic)


def ramp(
    current: Float[Array, "3"], wanted: Float[Array, "3"], max_dv: Float[Array, ""], max_dw: Float[Array, ""]
) -> Float[Array, "3"]:
    """``current`` moved towards ``wanted`` by at most ``max_dv`` (planar part, as a
    vector) and ``max_dw`` (yaw rate): one physics step of the acceleration limits."""
    dv = wanted[:2] - current[:2]
    n = safe_norm(dv)
    planar = current[:2] + dv * (max_dv / jnp.maximum(n, max_dv))
    w = current[2] + jnp.clip(wanted[2] - current[2], -max_dw, max_dw)
    return jnp.concatenate([planar, w[None]])


def joint_targets(cmd: Float[Array, "3"], yaw: Float[Array, ""], diff_drive: Float[Array, ""]) -> Float[Array, "3"]:
    """Joint velocities ``(x', y', yaw')`` of a command: as it is for a holonomic
    base; the unicycle mapping ``(v cos yaw, v sin yaw, w)`` for a differential drive."""
    unicycle = jnp.stack([cmd[0] * jnp.cos(yaw), cmd[0] * jnp.sin(yaw), cmd[2]])
    return jnp.where(diff_drive >= 0.5, unicycle, cmd)


def anchor_cell(pos: Float[Array, "2"], fallback: Int[Array, "2"], world: EnvWorld) -> Int[Array, "2"]:
    """The grid cell of a base at ``pos`` (cells): the nearest cell if it is free and
    connected to ``fallback`` (a cell of the path), else ``fallback``."""
    near = jnp.round(pos).astype(jnp.int32)
    ok = jnp.isfinite(table_dist(world, index_of(world, near), index_of(world, fallback)))
    return jnp.where(ok, near, fallback)


def distance_from(pos: Float[Array, "2"], anchor: Int[Array, "2"], cell: Int[Array, "2"], world: EnvWorld):
    """Geodesic metres from a base at ``pos`` (cells) whose grid cell is ``anchor`` to
    ``cell``: the least of ``|pos - c| r + d(c, cell)`` over ``anchor`` and the cells
    one allowed move from it. On an edge of the grid path this is the kinematic
    robot's ``min(back, ahead)`` (both ends are candidates), and it never falls below
    ``d(anchor, cell) - |pos - anchor| r`` (the moves are allowed ones)."""
    i = index_of(world, anchor)
    f = world.pair_dist.shape[0]
    rows = jnp.concatenate([i[None], world.neighbours[jnp.clip(i, 0, f - 1)]])  # [9]
    cells = world.free_cells[jnp.clip(rows, 0, f - 1)].astype(jnp.float32)  # [9, 2]
    gap = cells - pos[None, :]
    s = jnp.sum(gap * gap, axis=1)
    ok = s > _EPS
    near = jnp.where(ok, jnp.sqrt(jnp.where(ok, s, 1.0)), 0.0) * world.resolution
    t = index_of(world, cell)
    d = near + table_dist(world, rows, jnp.broadcast_to(t, rows.shape))
    return jnp.min(jnp.where(rows >= 0, d, jnp.inf))


__all__ = [
    "ARRIVED",
    "DRIVE_ERROR",
    "advance_carrot",
    "anchor_cell",
    "cells_to_xy",
    "command",
    "distance_from",
    "joint_targets",
    "lead_vector",
    "ramp",
    "safe_norm",
    "stopping_speed",
    "straight_run",
    "wrap",
    "xy_to_cells",
]
