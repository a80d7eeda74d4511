"""The simulated person (SPEC 10): walking a trajectory of objects, dwelling at each,
and what the robot observes of them.

The person starts on its first object's cell, dwells there ``dwell[0]``, then walks
leg ``l`` to object ``l`` at ``speed[l]`` along the SPEC 2 shortest path (through
waypoint ``waypoint[l]`` first if it is a detour leg), dwells ``dwell[l]``, and so
on; the trajectory ends when the last dwell ends. Motion is continuous along the grid
graph's edges (``motion.advance``) and event times (arrival, departure) are exact
within a step. Heading: along the current edge while walking, plus
``N(0, heading_noise)`` drawn at each observation; while dwelling, facing the object
(``world.obj_facing``) without noise.

The person does not react to the robot, so one function says what the person does
during a planner update and what the planner observes (``person_update``: the
observation, then the update's steps with their events); the closed loop
(``loop.simulate_one``) runs the robots over its step records, and the whole
trajectory (``person_trace``) gives the observation streams (``loop.person_observations``)
and the tuning surrogate's records.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, UInt32

from jaxplace.core.planner import Observation
from jaxplace.sim.bounded import bounded_while
from jaxplace.sim.motion import EdgeState, advance, edge_position, heading, nearest_cell, rest_at
from jaxplace.sim.settings import SimParams, SimStatic
from jaxplace.sim.world import EnvWorld

_T_EPS = 1e-6  # s

DWELL, TO_WAYPOINT, TO_OBJECT, DONE = 0, 1, 2, 3


class TrajectoryArrays(NamedTuple):
    """One trajectory's arrays (a leading batch axis when batched)."""

    objects: Int[Array, " L"]  # object indices, -1 padded
    dwell: Float[Array, " L"]  # s
    speed: Float[Array, " L"]  # m/s on the leg ending at object l
    waypoint: Int[Array, " L"]  # detour waypoint of leg l, -1 none
    robot_start: Int[Array, "2"]
    key: UInt32[Array, "2"]  # PRNG key (raw uint32 pair)


class PersonState(NamedTuple):
    edge: EdgeState
    leg: Int[Array, ""]  # index of the object dwelt at or walked to
    phase: Int[Array, ""]  # DWELL, TO_WAYPOINT, TO_OBJECT or DONE
    dwell_left: Float[Array, ""]  # s
    heading: Float[Array, ""]  # rad
    t_done: Float[Array, ""]  # s, when the trajectory ended; inf before


class PersonEvents(NamedTuple):
    arrived: Bool[Array, ""]  # arrived at object ``arrived_leg`` during the step
    arrived_leg: Int[Array, ""]
    left: Bool[Array, ""]  # left the object it dwelt at during the step
    short: Bool[Array, ""]  # a loop bound was too small (a bug or a bad SimStatic)


def _clip(i: Array, n: int) -> Array:
    return jnp.clip(i, 0, n - 1)


def person_init(traj: TrajectoryArrays, world: EnvWorld) -> PersonState:
    k = world.obj_cell.shape[0]
    o0 = _clip(traj.objects[0], k)
    return PersonState(
        rest_at(world.obj_cell[o0]),
        jnp.zeros((), jnp.int32),
        jnp.asarray(DWELL, jnp.int32),
        traj.dwell[0],
        world.obj_facing[o0],
        jnp.asarray(jnp.inf, jnp.float32),
    )


def walking(p: PersonState) -> Bool[Array, ""]:
    return (p.phase == TO_WAYPOINT) | (p.phase == TO_OBJECT)


def person_step(
    p: PersonState, traj: TrajectoryArrays, world: EnvWorld, t0: Float[Array, ""], static: SimStatic
) -> tuple[PersonState, PersonEvents]:
    """Advance the person one step ``static.dt`` from time ``t0``, resolving every
    event (end of a dwell, arrival at a waypoint or object) at its exact time, at
    most ``static.person_events`` of them with ``static.person_moves`` iterations of
    ``motion.advance`` each."""
    dt, max_moves = static.dt, static.person_moves
    length = traj.objects.shape[0]
    k = world.obj_cell.shape[0]
    n_wp = world.wp_cell.shape[0]
    n_obj = (traj.objects >= 0).sum()

    def body(c):
        p, tau, ev = c
        obj = _clip(traj.objects[p.leg], k)
        # ---- dwelling
        use = jnp.minimum(tau, p.dwell_left)
        dl = p.dwell_left - use
        fin = dl <= _T_EPS
        nl = p.leg + 1
        more = nl < n_obj
        wp_next = traj.waypoint[_clip(nl, length)]
        detour = more & (wp_next >= 0) & world.wp_valid[_clip(wp_next, n_wp)]
        d_phase = jnp.where(fin, jnp.where(more, jnp.where(detour, TO_WAYPOINT, TO_OBJECT), DONE), DWELL)
        d_state = PersonState(
            p.edge,
            jnp.where(fin & more, nl, p.leg),
            d_phase.astype(jnp.int32),
            jnp.where(fin, 0.0, dl),
            p.heading,
            jnp.where(fin & ~more, t0 + (dt - (tau - use)), p.t_done),
        )
        d_tau = tau - use
        # ---- walking
        to_wp = p.phase == TO_WAYPOINT
        wp = _clip(traj.waypoint[p.leg], n_wp)
        tgt = jnp.where(to_wp, world.wp_cell[wp], world.obj_cell[obj])
        v = jnp.maximum(traj.speed[p.leg], 1e-3)
        e2, used, short = advance(p.edge, tgt, world, jnp.where(p.phase == DWELL, 0.0, v * tau), max_moves)
        at = (e2.length <= 0) & jnp.all(e2.cell == tgt)
        arrive = at & ~to_wp
        hd = jnp.where(e2.length > 0, heading(e2), p.heading)
        hd = jnp.where(arrive, world.obj_facing[obj], hd)
        w_state = PersonState(
            e2,
            p.leg,
            jnp.where(at, jnp.where(to_wp, TO_OBJECT, DWELL), p.phase).astype(jnp.int32),
            jnp.where(arrive, traj.dwell[p.leg], 0.0),
            hd,
            p.t_done,
        )
        w_tau = jnp.where(at, tau - used / v, 0.0)
        # ---- select
        dwelling = p.phase == DWELL
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(dwelling, a, b), d_state, w_state)
        new_tau = jnp.where(dwelling, d_tau, w_tau)
        ev = PersonEvents(
            ev.arrived | (~dwelling & arrive),
            jnp.where(~dwelling & arrive, p.leg, ev.arrived_leg),
            ev.left | (dwelling & fin & more),
            ev.short | (~dwelling & short),
        )
        return new, new_tau, ev

    def cond(c):
        p, tau, _ = c
        return (tau > _T_EPS) & (p.phase != DONE)

    ev0 = PersonEvents(jnp.array(False), jnp.zeros((), jnp.int32), jnp.array(False), jnp.array(False))
    (p, _, ev), short = bounded_while(cond, body, (p, jnp.asarray(dt, jnp.float32), ev0), static.person_events)
    return p, ev._replace(short=ev.short | short)


def observe(
    p: PersonState, traj: TrajectoryArrays, world: EnvWorld, noise: Float[Array, ""], key: UInt32[Array, "2"]
) -> Observation:
    """What the robot observes of the person (robot cell not filled in)."""
    length = traj.objects.shape[0]
    moving = walking(p)
    eps = jax.random.normal(key, (), jnp.float32)
    theta = p.heading + jnp.where(moving, noise * eps, 0.0)
    speed = jnp.where(moving, traj.speed[p.leg], 0.0)
    last = jnp.where(moving, traj.objects[_clip(p.leg - 1, length)], traj.objects[p.leg])
    return Observation(
        nearest_cell(p.edge),
        theta.astype(jnp.float32),
        speed.astype(jnp.float32),
        last.astype(jnp.int32),
        jnp.full((), -1, jnp.int32),
        jnp.full((2,), -1, jnp.int32),
    )


def next_help_object(p: PersonState, traj: TrajectoryArrays, world: EnvWorld) -> Int[Array, ""]:
    """Ground truth: the person's next object with h = 1 (the one walked to counts); -1 none."""
    length = traj.objects.shape[0]
    k = world.obj_cell.shape[0]
    start = jnp.where(walking(p), p.leg, p.leg + 1)
    idx = jnp.arange(length)
    ok = (idx >= start) & (traj.objects >= 0) & world.obj_help[_clip(traj.objects, k)]
    first = jnp.argmax(ok)
    return jnp.where(ok.any() & (p.phase != DONE), traj.objects[first], -1)


# --------------------------------------------------------------------------- the person's trace


class StepRecord(NamedTuple):
    """One ``dt`` step of the person (``[S]`` within an update, ``S = steps_per_update``):
    what a robot stepping alongside needs."""

    time: Float[Array, ""]  # s, the start of the step
    active: Bool[Array, ""]  # the trajectory had not ended when the step began
    position: Float[Array, "2"]  # cells, at the end of the step
    call: Bool[Array, ""]  # arrived during the step at an object with h = 1 (not the first object)
    call_object: Int[Array, ""]  # the object arrived at (valid where ``call``)
    left: Bool[Array, ""]  # left the object it dwelt at during the step
    short: Bool[Array, ""]  # a loop bound was too small


class UpdateRecord(NamedTuple):
    """One planner update of the person (``[U]`` along a trajectory): what the planner
    observes at its start, where the person is in its trajectory then, and its steps
    until the next update."""

    obs: Observation  # what the planner observes (robot cell not filled in)
    active: Bool[Array, ""]  # the trajectory had not ended at the update
    leg: Int[Array, ""]  # index of the object dwelt at or walked to
    phase: Int[Array, ""]  # DWELL, TO_WAYPOINT, TO_OBJECT or DONE
    position: Float[Array, "2"]  # cells
    next_help: Int[Array, ""]  # ground truth: the next object with h = 1 (``next_help_object``)
    steps: StepRecord  # [S]


def person_update(
    p: PersonState,
    traj: TrajectoryArrays,
    world: EnvWorld,
    u: Int[Array, ""],
    sim: SimParams,
    static: SimStatic,
) -> tuple[PersonState, UpdateRecord]:
    """Planner update ``u`` of the person: the observation at its start (heading noise
    ``sim.heading_noise`` drawn from ``fold_in(traj.key, u)``), then its
    ``static.steps_per_update`` steps of ``dt`` (``person_step``) with their events.
    The person does not react to the robot, so this is all of the person the closed
    loop, the observation streams and the tuning surrogate see."""
    spu, dt = static.steps_per_update, static.dt
    length = traj.objects.shape[0]
    k = world.obj_cell.shape[0]
    obs = observe(p, traj, world, sim.heading_noise, jax.random.fold_in(traj.key, u))
    head = (obs, p.phase != DONE, p.leg, p.phase, edge_position(p.edge), next_help_object(p, traj, world))

    def step(p, i):
        t0 = (u * spu + i).astype(jnp.float32) * jnp.float32(dt)
        active = p.phase != DONE
        p, ev = person_step(p, traj, world, t0, static)
        obj = traj.objects[_clip(ev.arrived_leg, length)]
        call = active & ev.arrived & (ev.arrived_leg >= 1) & world.obj_help[_clip(obj, k)]
        return p, StepRecord(t0, active, edge_position(p.edge), call, obj, ev.left, ev.short)

    p, steps = jax.lax.scan(step, p, jnp.arange(spu))
    return p, UpdateRecord(*head, steps)


def person_trace(
    traj: TrajectoryArrays, world: EnvWorld, sim: SimParams, static: SimStatic
) -> tuple[PersonState, UpdateRecord]:
    """The whole trajectory: ``person_update`` at every planner update from
    ``person_init``; returns the final state and the records ``[U, ...]``."""
    return jax.lax.scan(
        lambda p, u: person_update(p, traj, world, u, sim, static), person_init(traj, world), jnp.arange(static.num_updates)
    )


__all__ = [
    "DONE",
    "DWELL",
    "TO_OBJECT",
    "TO_WAYPOINT",
    "PersonEvents",
    "PersonState",
    "StepRecord",
    "TrajectoryArrays",
    "UpdateRecord",
    "next_help_object",
    "observe",
    "person_init",
    "person_step",
    "person_trace",
    "person_update",
    "walking",
]
