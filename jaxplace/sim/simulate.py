"""Closed-loop simulation of a person and a robot (SPEC 10), batched in JAX.

One trajectory is a ``lax.scan`` over planner updates (every ``1 / f_update``
seconds) with an inner ``lax.scan`` over the ``dt = 0.1 s`` steps between them;
the person is simulated once per trajectory and the approaches (policies) are
``vmap``-ed inside, so every approach sees the very same person; trajectories are
``vmap``-ed outside. Every setting is an explicit argument: the planner's
``Params`` and the simulation's ``SimParams`` are dynamic pytrees (vmappable,
differentiable where the loop is), the step counts in ``SimStatic`` are static.

The protocol, fixed before any result was looked at:

* **Person.** Starts on its first object's cell, dwells there ``dwell[0]``, then
  walks leg ``l`` to object ``l`` at ``speed[l]`` along the SPEC 2 shortest path
  (through waypoint ``waypoint[l]`` first if it is a detour leg), dwells
  ``dwell[l]``, and so on; the trajectory ends when the last dwell ends. Motion is
  continuous along the grid graph's edges (``dynamics.advance``) and event times
  (arrival, departure) are exact within a step. Heading: along the current edge
  while walking, plus ``N(0, heading_noise)`` drawn at each observation; while
  dwelling, facing the object (``world.obj_facing``) without noise.
* **Observation** (each update): the person's nearest cell, heading, speed (the
  leg's speed while walking, 0 while dwelling), and the last object used (the one
  dwelt at, or being dwelt at: interactions are observed). The paper's planner
  runs once per update on it (robot cell not given: every candidate cell lies in
  the one component of the objects) and its output is shared by all approaches.
* **Calls.** Arriving at an object with ``h = 1`` (not the first object) is a call
  for help. Time until assistance = geodesic distance from the robot's position at
  the start of that step to the object's cell / ``robot_speed``, 0 if that distance
  is at most ``assist_radius``. The robot then drives there at top speed and stops
  at ``assist_radius`` (where it counts as "there"), and stays until the person
  leaves; then its policy drives it again.
* **Robot.** Drives towards its policy's last target at ``robot_speed`` along the
  SPEC 2 shortest path (``dynamics.KINEMATIC``, pluggable), or stands still if the
  policy says so.
* **Metrics** (``metrics``): while the trajectory is active, the Euclidean
  robot-person distance at the end of every step (averaged) and the robot's path
  length; per call the time until assistance (averaged over calls).

Within one step the person moves first (its events resolved exactly), then the
robot moves ``dt``. Randomness (heading noise only; the trajectories themselves are
sampled by ``jaxplace.sim.people``) comes from ``fold_in(PRNGKey(seed), i)`` for
trajectory ``i``, so results do not depend on batching or chunking.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, UInt32

from jaxplace.params import N_MAX, Params
from jaxplace.planner import Model, Observation, Plan, plan
from jaxplace.sim import metrics as metrics_mod
from jaxplace.sim import policies as policies_mod
from jaxplace.sim import qlearning
from jaxplace.sim.config import SimConfig
from jaxplace.sim.dynamics import (
    KINEMATIC,
    Dynamics,
    EdgeState,
    advance,
    edge_position,
    heading,
    nearest_cell,
    rest_at,
    unrolled_while,
)
from jaxplace.sim.metrics import Metrics, MetricsAcc
from jaxplace.sim.policies import Decision, PolicyInfo
from jaxplace.sim.world import EnvWorld, World, env_world, scene

_T_EPS = 1e-6  # s


class SimParams(NamedTuple):
    """Dynamic simulation settings (float32 scalars)."""

    robot_speed: float = 0.6  # m/s
    assist_radius: float = 0.5  # m
    follow_distance: float = 1.0  # m
    heading_noise: float = 0.2  # rad
    q_beta: float = qlearning.BETA  # 1/m, rationality of the Q-learning goal posterior

    def as_arrays(self) -> SimParams:
        return SimParams(*(jnp.asarray(x, jnp.float32) for x in self))


class SimStatic(NamedTuple):
    """Static sizes of the simulation loop."""

    dt: float = 0.1  # s
    steps_per_update: int = 5  # dt steps per planner update
    num_updates: int = 1200  # planner updates per trajectory (horizon / update period)
    n_max: int = N_MAX  # planner horizon

    @property
    def num_steps(self) -> int:
        return self.steps_per_update * self.num_updates


def settings(config: SimConfig, q_beta: float | None = None) -> tuple[SimParams, SimStatic]:
    """Split a ``SimConfig`` into its dynamic and static parts."""
    spu = 1.0 / (config.f_update * config.dt)
    if config.dt <= 0 or config.f_update <= 0 or abs(spu - round(spu)) > 1e-6 or round(spu) < 1:
        raise ValueError(f"1 / (f_update * dt) must be a whole number of steps, got {spu:g}")
    spu = int(round(spu))
    n_up = int(math.ceil(config.num_steps / spu - 1e-9))
    sp = SimParams(
        robot_speed=config.robot_speed,
        assist_radius=config.assist_radius,
        follow_distance=config.follow_distance,
        heading_noise=config.heading_noise,
        q_beta=SimParams().q_beta if q_beta is None else q_beta,
    )
    return sp, SimStatic(float(config.dt), spu, n_up)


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
    phase: Int[Array, ""]  # 0 dwell, 1 to the detour waypoint, 2 to the object, 3 done
    dwell_left: Float[Array, ""]  # s
    heading: Float[Array, ""]  # rad
    t_done: Float[Array, ""]  # s, when the trajectory ended; inf before


class PersonEvents(NamedTuple):
    arrived: Bool[Array, ""]  # arrived at object ``arrived_leg`` during the step
    arrived_leg: Int[Array, ""]
    left: Bool[Array, ""]  # left the object it dwelt at during the step


DWELL, TO_WAYPOINT, TO_OBJECT, DONE = 0, 1, 2, 3


class RobotSim(NamedTuple):
    state: object  # the dynamics backend's state
    assisting: Bool[Array, ""]
    assist_obj: Int[Array, ""]
    acc: MetricsAcc


class Result(NamedTuple):
    """Per trajectory (leading axes [N] or [N, A])."""

    metrics: Metrics  # each field [..., A]
    duration_s: Float[Array, "..."]  # when the last dwell ended (inf: not within the horizon)
    completed: Bool[Array, "..."]


class Trace(NamedTuple):
    """Per-step and per-update records of one trajectory (``trace=True``)."""

    time: Float[Array, " T"]  # s, end of each step
    person_pos: Float[Array, "T 2"]  # cells
    robot_pos: Float[Array, "T A 2"]  # cells
    active: Bool[Array, " T"]
    call: Bool[Array, "T A"]
    time_to_assist: Float[Array, "T A"]  # at calls, else 0
    assisting: Bool[Array, "T A"]
    observation: Observation  # per update [U, ...]
    target: Int[Array, "U A 2"]
    move: Bool[Array, "U A"]
    person_phase: Int[Array, " U"]


# --------------------------------------------------------------------------- person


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


def person_step(
    p: PersonState, traj: TrajectoryArrays, world: EnvWorld, t0: Float[Array, ""], dt: float
) -> tuple[PersonState, PersonEvents]:
    """Advance the person ``dt`` seconds from time ``t0``, resolving every event
    (end of a dwell, arrival at a waypoint or object) at its exact time."""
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
        e2, used = advance(p.edge, tgt, world, jnp.where(p.phase == DWELL, 0.0, v * tau))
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
        )
        return new, new_tau, ev

    def cond(c):
        p, tau, _ = c
        return (tau > _T_EPS) & (p.phase != DONE)

    ev0 = PersonEvents(jnp.array(False), jnp.zeros((), jnp.int32), jnp.array(False))
    p, _, ev = unrolled_while(cond, body, (p, jnp.asarray(dt, jnp.float32), ev0), 2)
    return p, ev


def observe(
    p: PersonState, traj: TrajectoryArrays, world: EnvWorld, noise: Float[Array, ""], key: UInt32[Array, "2"]
) -> Observation:
    """What the robot observes of the person (robot cell not filled in)."""
    length = traj.objects.shape[0]
    walking = (p.phase == TO_WAYPOINT) | (p.phase == TO_OBJECT)
    eps = jax.random.normal(key, (), jnp.float32)
    theta = p.heading + jnp.where(walking, noise * eps, 0.0)
    speed = jnp.where(walking, traj.speed[p.leg], 0.0)
    last = jnp.where(walking, traj.objects[_clip(p.leg - 1, length)], traj.objects[p.leg])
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
    walking = (p.phase == TO_WAYPOINT) | (p.phase == TO_OBJECT)
    start = jnp.where(walking, p.leg, p.leg + 1)
    idx = jnp.arange(length)
    ok = (idx >= start) & (traj.objects >= 0) & world.obj_help[_clip(traj.objects, k)]
    first = jnp.argmax(ok)
    return jnp.where(ok.any() & (p.phase != DONE), traj.objects[first], -1)


# --------------------------------------------------------------------------- robot


def _robot_step(
    dyn: Dynamics,
    sp: SimParams,
    world: EnvWorld,
    dt: float,
    robot: RobotSim,
    decision: Decision,
    person_pos: Float[Array, "2"],
    call_obj: Int[Array, ""],
    call: Bool[Array, ""],
    left: Bool[Array, ""],
    active: Bool[Array, ""],
):
    k = world.obj_cell.shape[0]
    assisting = robot.assisting & ~left  # a departure ends assistance before a new call
    d_call = dyn.distance_to(robot.state, world.obj_cell[_clip(call_obj, k)], world)
    tta = jnp.where(d_call <= sp.assist_radius, 0.0, d_call / sp.robot_speed)
    assisting = assisting | call
    assist_obj = jnp.where(call, call_obj, robot.assist_obj)
    a_cell = world.obj_cell[_clip(assist_obj, k)]
    d_a = dyn.distance_to(robot.state, a_cell, world)
    a_speed = jnp.clip((d_a - sp.assist_radius) / dt, 0.0, sp.robot_speed)
    target = jnp.where(assisting, a_cell, decision.target)
    speed = jnp.where(assisting, a_speed, jnp.where(decision.move, sp.robot_speed, 0.0))
    speed = jnp.where(active, speed, 0.0)
    new = dyn.step(robot.state, target, world, jnp.asarray(dt, jnp.float32), speed)
    travelled = dyn.odometer(new) - dyn.odometer(robot.state)
    pos = dyn.position(new, world)
    dp = jnp.sqrt(jnp.sum((pos - person_pos) ** 2)) * world.resolution
    acc = metrics_mod.update(
        robot.acc, active=active, call=call, time_to_assist=tta, distance_to_person=dp, travelled=travelled
    )
    out = (pos, call, jnp.where(call, tta, 0.0), assisting)
    return RobotSim(new, assisting, assist_obj, acc), out


# --------------------------------------------------------------------------- one trajectory


def simulate_one(
    params: Params,
    sp: SimParams,
    model: Model,
    world: EnvWorld,
    traj: TrajectoryArrays,
    ids: Int[Array, " A"] | None,
    *,
    static: SimStatic,
    policies: tuple,
    dynamics: Dynamics = KINEMATIC,
    trace: bool = False,
) -> tuple[Result, Trace | None]:
    """One trajectory, every approach: approach ``a`` runs ``policies[a]`` if ``ids``
    is None (each policy traced once: the fast path), else ``policies[ids[a]]``
    selected by ``lax.switch`` (``ids`` may then be traced, e.g. vmapped)."""
    dt = static.dt
    spu = static.steps_per_update
    k = world.obj_cell.shape[0]
    length = traj.objects.shape[0]
    n_app = len(policies) if ids is None else ids.shape[0]
    sc = scene(world)
    person = person_init(traj, world)
    robot0 = RobotSim(
        dynamics.init(traj.robot_start, world), jnp.array(False), jnp.zeros((), jnp.int32), metrics_mod.init()
    )
    robots = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_app,) + jnp.shape(x)), robot0)
    pstates = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_app,) + x.shape), policies_mod.init_state(world))
    if ids is None:  # approach a runs policies[a]: each policy evaluated once (fast)

        def decide(ids, pstates, cells, rpos, obs, info):
            outs = []
            for a, pol in enumerate(policies):
                st = jax.tree_util.tree_map(lambda x, a=a: x[a], pstates)
                o = obs._replace(robot_cell=cells[a])
                outs.append(pol(params, o, st, world, info._replace(robot_pos=rpos[a])))
            return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *outs)

    else:  # approach a runs policies[ids[a]]: lax.switch under vmap (ids may be traced)
        decide = jax.vmap(
            lambda i, st, rc, rp, obs, info: policies_mod.decide(
                policies, i, params, obs._replace(robot_cell=rc), st, world, info._replace(robot_pos=rp)
            ),
            in_axes=(0, 0, 0, 0, None, None),
        )
    robot_step = jax.vmap(
        lambda r, d, pp, co, c, lf, act: _robot_step(dynamics, sp, world, dt, r, d, pp, co, c, lf, act),
        in_axes=(0, 0, None, None, None, None, None),
    )

    def update(carry, u):
        person, robots, pstates = carry
        t = (u * spu).astype(jnp.float32) * jnp.float32(dt)
        key = jax.random.fold_in(traj.key, u)
        obs = observe(person, traj, world, sp.heading_noise, key)
        p: Plan = plan(params, sc, world.fields, model, obs, static.n_max)
        info = PolicyInfo(
            plan=p,
            person_pos=edge_position(person.edge),
            robot_pos=jnp.zeros((2,), jnp.float32),
            oracle_object=next_help_object(person, traj, world),
            robot_speed=sp.robot_speed,
            follow_distance=sp.follow_distance,
            q_beta=sp.q_beta,
            time=t,
        )
        cells = jax.vmap(lambda s: dynamics.cell(s, world))(robots.state)
        rpos = jax.vmap(lambda s: dynamics.position(s, world))(robots.state)
        decisions, pstates = decide(ids, pstates, cells, rpos, obs, info)

        def inner(c, i):
            person, robots = c
            t0 = (u * spu + i).astype(jnp.float32) * jnp.float32(dt)
            active = person.phase != DONE
            person, ev = person_step(person, traj, world, t0, dt)
            obj = traj.objects[_clip(ev.arrived_leg, length)]
            call = active & ev.arrived & (ev.arrived_leg >= 1) & world.obj_help[_clip(obj, k)]
            ppos = edge_position(person.edge)
            robots, (rpos, calls, tta, assisting) = robot_step(robots, decisions, ppos, obj, call, ev.left, active)
            rec = (t0 + jnp.float32(dt), ppos, rpos, active, calls, tta, assisting) if trace else None
            return (person, robots), rec

        (person, robots), rec = jax.lax.scan(inner, (person, robots), jnp.arange(spu))
        urec = (obs, decisions.target, decisions.move, person.phase) if trace else None
        return (person, robots, pstates), (rec, urec)

    (person, robots, _), (rec, urec) = jax.lax.scan(update, (person, robots, pstates), jnp.arange(static.num_updates))
    res = Result(metrics_mod.finalize(robots.acc), person.t_done, person.phase == DONE)
    if not trace:
        return res, None
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), rec)
    obs, target, move, phase = urec
    return res, Trace(*flat, obs, target, move, phase)


# --------------------------------------------------------------------------- batches


def _simulate_batch(params, sp, model, world, trajs, ids, *, static, policies, dynamics, trace):
    fn = lambda tr: simulate_one(  # noqa: E731
        params, sp, model, world, tr, ids, static=static, policies=policies, dynamics=dynamics, trace=trace
    )
    return jax.vmap(fn)(trajs)


#: Many trajectories in one environment: ``(params, sim_params, model, env_world,
#: trajectories [B, ...], ids [A])`` -> ``(Result [B, A], Trace | None)``.
simulate_batch = jax.jit(_simulate_batch, static_argnames=("static", "policies", "dynamics", "trace"))


def _simulate_worlds(params, sp, model, world, trajs, ids, *, static, policies, dynamics):
    fn = lambda w, tr: _simulate_batch(  # noqa: E731
        params, sp, model, w, tr, ids, static=static, policies=policies, dynamics=dynamics, trace=False
    )[0]
    return jax.vmap(fn)(world, trajs)


#: Many environments at once: ``world [E, ...]``, ``trajectories [E, B, ...]`` ->
#: ``Result [E, B, A]`` (one compiled loop steps every environment's batch).
simulate_worlds = jax.jit(_simulate_worlds, static_argnames=("static", "policies", "dynamics"))


def trajectory_keys(seed: int, n: int) -> np.ndarray:
    """Raw PRNG keys of trajectories ``0 .. n-1`` of ``seed`` ([n, 2] uint32)."""
    base = jax.random.PRNGKey(int(seed))
    return np.asarray(jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(n, dtype=jnp.uint32)))


def trajectory_arrays(trajectories, index: np.ndarray, keys: np.ndarray) -> TrajectoryArrays:
    """Device arrays for the trajectories ``index`` of a ``people.Trajectories``."""
    return TrajectoryArrays(
        jnp.asarray(np.asarray(trajectories.objects)[index], jnp.int32),
        jnp.asarray(np.asarray(trajectories.dwell)[index], jnp.float32),
        jnp.asarray(np.asarray(trajectories.speed)[index], jnp.float32),
        jnp.asarray(np.asarray(trajectories.waypoint)[index], jnp.int32),
        jnp.asarray(np.asarray(trajectories.robot_start)[index], jnp.int32),
        jnp.asarray(keys[index], jnp.uint32),
    )


def check_trajectories(trajectories, num_envs: int, dt: float) -> None:
    """Host-side sanity checks the simulator relies on (``ValueError``)."""
    obj = np.asarray(trajectories.objects)
    n_obj = (obj >= 0).sum(axis=1)
    if obj.ndim != 2 or obj.shape[0] == 0:
        raise ValueError("trajectories: objects must be [N, L] with N >= 1")
    if np.any(n_obj < 2):
        i = int(np.flatnonzero(n_obj < 2)[0])
        raise ValueError(f"trajectory {i} has {int(n_obj[i])} object(s); at least 2 are needed")
    gaps = np.flatnonzero(np.any(np.diff((obj >= 0).astype(np.int8), axis=1) > 0, axis=1))
    if gaps.size:
        raise ValueError(f"trajectory {int(gaps[0])}: objects must be -1 padded at the end only")
    env = np.asarray(trajectories.env)
    if np.any((env < 0) | (env >= num_envs)):
        raise ValueError("trajectories: env index out of range")
    valid = obj >= 0
    dwell = np.asarray(trajectories.dwell)
    if np.any(dwell[valid] < dt - 1e-6) or not np.all(np.isfinite(dwell[valid])):
        raise ValueError(f"trajectories: every dwell must be finite and at least dt = {dt} s")
    speed = np.asarray(trajectories.speed)
    legs = valid.copy()
    legs[:, 0] = False
    if np.any(speed[legs] <= 0) or not np.all(np.isfinite(speed[legs])):
        raise ValueError("trajectories: every leg speed must be finite and > 0")


def simulate(
    params: Params,
    config: SimConfig,
    world: World,
    trajectories,
    approaches: Sequence[str] = policies_mod.APPROACHES,
    model: Model | None = None,
    *,
    seed: int | None = None,
    sim_params: SimParams | None = None,
    dynamics: Dynamics = KINEMATIC,
    chunk: int = 128,
    progress: Callable[[int], None] | None = None,
) -> Result:
    """Every trajectory (a ``people.Trajectories``) with every approach.

    Trajectories are grouped by environment; each compiled call steps
    ``chunk // E`` trajectories of every environment at once (``simulate_worlds``;
    groups padded by repeating a trajectory, whose copies are dropped);
    ``progress(n)`` is called after each call with the number of trajectories done. Returns a ``Result`` of numpy arrays,
    metrics ``[N, A]`` in the order of ``approaches``. ``seed`` (default the
    trajectories' seed) seeds the heading noise.
    """
    from jaxplace.planner import default_model

    model = default_model() if model is None else model
    sp_default, static = settings(config)
    sp = (sp_default if sim_params is None else sim_params).as_arrays()
    pol = policies_mod.lookup(approaches)
    n_env = int(world.free.shape[0])  # a shape: no device-to-host copy
    check_trajectories(trajectories, n_env, static.dt)
    n = int(np.asarray(trajectories.env).shape[0])
    keys = trajectory_keys(trajectories.seed if seed is None else seed, n)
    env = np.asarray(trajectories.env)
    present = np.unique(env)
    groups = [np.flatnonzero(env == e) for e in present]
    sub = world if len(present) == n_env else jax.tree_util.tree_map(lambda x: x[jnp.asarray(present)], world)
    largest = max(len(g) for g in groups)
    n_calls = int(math.ceil(largest / max(1, int(chunk) // len(present))))
    per_env = int(math.ceil(largest / n_calls))  # balanced: as little padding as possible
    params = params.as_arrays() if hasattr(params, "as_arrays") else params
    out = None  # per leaf: [n, ...], filled chunk by chunk (vectorised scatter, no per-trajectory loop)
    for c in range(n_calls):
        parts = [g[c * per_env : (c + 1) * per_env] for g in groups]
        idx = np.stack([np.concatenate([p, np.full(per_env - len(p), g[0])]) for p, g in zip(parts, groups)])
        trajs = trajectory_arrays(trajectories, idx.reshape(-1), keys)
        trajs = jax.tree_util.tree_map(lambda x: x.reshape((len(present), per_env) + x.shape[1:]), trajs)
        res = simulate_worlds(params, sp, model, sub, trajs, None, static=static, policies=pol, dynamics=dynamics)
        res = jax.tree_util.tree_map(np.asarray, res)
        if out is None:
            out = jax.tree_util.tree_map(lambda x: np.empty((n,) + x.shape[2:], x.dtype), res)
        for e, p in enumerate(parts):
            if len(p):
                jax.tree_util.tree_map(lambda o, x, e=e, p=p: o.__setitem__(p, x[e, : len(p)]), out, res)
        if progress is not None:
            progress(sum(len(p) for p in parts))
    return out


def simulate_trace(
    params: Params,
    config: SimConfig,
    world: World,
    trajectories,
    index: int,
    approaches: Sequence[str] = policies_mod.APPROACHES,
    model: Model | None = None,
    *,
    seed: int | None = None,
    sim_params: SimParams | None = None,
    dynamics: Dynamics = KINEMATIC,
) -> tuple[Result, Trace]:
    """One trajectory with its full ``Trace`` (numpy), for figures and tests."""
    from jaxplace.planner import default_model

    model = default_model() if model is None else model
    sp_default, static = settings(config)
    sp = (sp_default if sim_params is None else sim_params).as_arrays()
    pol = policies_mod.lookup(approaches)
    ids = jnp.arange(len(pol), dtype=jnp.int32)
    n = int(np.asarray(trajectories.env).shape[0])
    keys = trajectory_keys(trajectories.seed if seed is None else seed, n)
    e = int(np.asarray(trajectories.env)[index])
    params = params.as_arrays() if hasattr(params, "as_arrays") else params
    res, tr = simulate_batch(
        params,
        sp,
        model,
        env_world(world, e),
        trajectory_arrays(trajectories, np.array([index]), keys),
        ids,
        static=static,
        policies=pol,
        dynamics=dynamics,
        trace=True,
    )
    squeeze = lambda x: np.asarray(x)[0]  # noqa: E731
    return jax.tree_util.tree_map(squeeze, res), jax.tree_util.tree_map(squeeze, tr)


def _person_observations(sp, world, traj, *, static):
    """The observations the planner gets at every update of one trajectory (the
    person only; no robot), and whether the trajectory is still active then."""
    spu = static.steps_per_update
    dt = static.dt

    def update(person, u):
        obs = observe(person, traj, world, sp.heading_noise, jax.random.fold_in(traj.key, u))
        active = person.phase != DONE

        def inner(p, i):
            t0 = (u * spu + i).astype(jnp.float32) * jnp.float32(dt)
            return person_step(p, traj, world, t0, dt)[0], None

        person, _ = jax.lax.scan(inner, person, jnp.arange(spu))
        return person, (obs, active)

    _, (obs, active) = jax.lax.scan(update, person_init(traj, world), jnp.arange(static.num_updates))
    return obs, active


#: ``(sim_params, env_world, trajectories [B, ...])`` -> observations ``[B, U, ...]``
#: and ``active [B, U]``: what the planner sees along each trajectory.
person_observations = jax.jit(
    lambda sp, world, trajs, *, static: jax.vmap(lambda tr: _person_observations(sp, world, tr, static=static))(trajs),
    static_argnames=("static",),
)
