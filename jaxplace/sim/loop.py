"""The closed loop of person, planner and robots (SPEC 10), as one JAX program.

One trajectory is a ``lax.scan`` over planner updates (every ``1 / f_update``
seconds). Each update first runs the person through its ``dt`` steps
(``person.person_update``: the observation, then the steps and their events; the
person does not react to the robot), then the robots through the same steps (an inner
``lax.scan`` over the person's step records). The person is simulated once per
trajectory and the approaches (``policies``) are ``vmap``-ed inside, so every approach
sees the very same person; trajectories are ``vmap``-ed outside (``simulate_batch``,
``simulate_worlds``). The host driver that chunks many trajectories is ``driver``.

* **Observation** (each update): the person's nearest cell, heading, speed (the
  leg's speed while walking, 0 while dwelling), and the last object used (the one
  dwelt at, or being dwelt at: interactions are observed). The paper's planner runs
  once per update on it (robot cell not given: every candidate cell lies in the one
  component of the objects) and its output is shared by all approaches.
* **Calls.** Arriving at an object with ``h = 1`` (not the first object) is a call
  for help. Time until assistance = geodesic distance from the robot's position at
  the start of that step to the object's cell / ``robot_speed``, 0 if that distance
  is at most ``assist_radius``. The robot then drives there at top speed and stops
  at ``assist_radius`` (where it counts as "there"), and stays until the person
  leaves; then its policy drives it again.
* **Robot.** Drives towards its policy's last target at ``robot_speed`` through the
  dynamics backend (``dynamics.KINEMATIC`` by default), or stands still if the
  policy says so.
* **Metrics** (``metrics``): accumulated step by step while the trajectory is active.

Within one step the person moves first (its events resolved exactly), then the
robot moves ``dt``. Randomness (heading noise only; trajectories are sampled on the
host by ``sampling``) comes from ``fold_in(PRNGKey(seed), i)`` for trajectory ``i``,
so results do not depend on batching or chunking.

**Settings.** ``params`` (the planner's ``Params``) and ``sim`` (``SimParams``) are
dynamic pytrees: ``jax.vmap`` and ``jax.grad`` over them work through a batch of
trajectories (every inner loop is a ``bounded.bounded_while``, which differentiates
as a bounded scan, or is unrolled);
``static`` (``SimStatic``), the policies and the dynamics backend are static.

**Gradients.** The metrics are piecewise smooth in the dynamic settings: positions
along edges move continuously with the robot's speed, while decisions (which cell is
the target, which edge is taken, when a call comes) are step functions. So the mean
robot-person distance and the time until assistance have pathwise derivatives with
respect to ``robot_speed`` (through the motion) and ``assist_radius``, while
``follow_distance`` and the planner's likelihood parameters act only through
discrete decisions (targets, the Follower's walk back): their pathwise gradient is
0 almost everywhere, and the time until assistance as a function of them is a step
function. Tuning those (``jaxplace tune``) goes through the relaxed planner of
SPEC 12 and a smooth surrogate instead.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxplace.core.params import Params
from jaxplace.core.planner import Model, Observation, Plan, plan
from jaxplace.sim import metrics as metrics_mod
from jaxplace.sim import policies as policies_mod
from jaxplace.sim.dynamics import KINEMATIC, Dynamics
from jaxplace.sim.metrics import Metrics, MetricsAcc
from jaxplace.sim.person import DONE, StepRecord, TrajectoryArrays, person_init, person_trace, person_update
from jaxplace.sim.policies import Decision, PolicyInfo
from jaxplace.sim.settings import SimParams, SimStatic
from jaxplace.sim.world import EnvWorld, scene


class RobotSim(NamedTuple):
    state: object  # the dynamics backend's state
    assisting: Bool[Array, ""]
    assist_obj: Int[Array, ""]
    acc: MetricsAcc


class Result(NamedTuple):
    """Per trajectory (leading axes [N] or [N, A])."""

    metrics: Metrics  # each field [..., A]
    totals: metrics_mod.Totals  # what the metrics are computed from ([..., A]; ``metrics_mod.finalize``)
    duration_s: Float[Array, "..."]  # when the last dwell ended (inf: not within the horizon)
    completed: Bool[Array, "..."]
    short: Bool[Array, "..."]  # a motion loop's static bound was too small (must be False)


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


def _clip(i: Array, n: int) -> Array:
    return jnp.clip(i, 0, n - 1)


# --------------------------------------------------------------------------- robot


def _robot_step(
    dyn: Dynamics,
    sim: SimParams,
    static: SimStatic,
    world: EnvWorld,
    robot: RobotSim,
    decision: Decision,
    person_pos: Float[Array, "2"],
    call_obj: Int[Array, ""],
    call: Bool[Array, ""],
    left: Bool[Array, ""],
    active: Bool[Array, ""],
):
    dt = static.dt
    k = world.obj_cell.shape[0]
    assisting = robot.assisting & ~left  # a departure ends assistance before a new call
    d_call = dyn.distance_to(robot.state, world.obj_cell[_clip(call_obj, k)], world)
    tta = jnp.where(d_call <= sim.assist_radius, 0.0, d_call / sim.robot_speed)
    assisting = assisting | call
    assist_obj = jnp.where(call, call_obj, robot.assist_obj)
    a_cell = world.obj_cell[_clip(assist_obj, k)]
    d_a = dyn.distance_to(robot.state, a_cell, world)
    a_speed = jnp.clip((d_a - sim.assist_radius) / dt, 0.0, sim.robot_speed)
    target = jnp.where(assisting, a_cell, decision.target)
    speed = jnp.where(assisting, a_speed, jnp.where(decision.move, sim.robot_speed, 0.0))
    speed = jnp.where(active, speed, 0.0)
    new, short = dyn.step(sim, robot.state, target, world, speed, static)
    travelled = dyn.odometer(new) - dyn.odometer(robot.state)
    pos = dyn.position(new, world)
    dp = jnp.sqrt(jnp.sum((pos - person_pos) ** 2)) * world.resolution
    acc = metrics_mod.update(
        robot.acc,
        active=active,
        call=call,
        time_to_assist=tta,
        distance_to_person=dp,
        travelled=travelled,
        displacement=(pos - dyn.position(robot.state, world)) * world.resolution,
    )
    out = (pos, call, jnp.where(call, tta, 0.0), assisting, short)
    return RobotSim(new, assisting, assist_obj, acc), out


# --------------------------------------------------------------------------- one trajectory


def simulate_one(
    params: Params,
    sim: SimParams,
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
    n_app = len(policies) if ids is None else ids.shape[0]
    sc = scene(world)
    person = person_init(traj, world)
    robot0 = RobotSim(
        dynamics.init(sim, traj.robot_start, world),
        jnp.array(False),
        jnp.zeros((), jnp.int32),
        metrics_mod.init(max(1, round(1.0 / dt))),
    )
    robots = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_app,) + jnp.shape(x)), robot0)
    pstates = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_app,) + x.shape), policies_mod.init_state(world))
    if ids is None:  # approach a runs policies[a]: each policy evaluated once (fast)

        def decide(ids, pstates, cells, rpos, obs, info):
            outs = []
            for a, pol in enumerate(policies):
                st = jax.tree_util.tree_map(lambda x, a=a: x[a], pstates)
                o = obs._replace(robot_cell=cells[a])
                outs.append(pol(params, o, st, world, info._replace(robot_pos=rpos[a]), static))
            return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *outs)

    else:  # approach a runs policies[ids[a]]: lax.switch under vmap (ids may be traced)
        decide = jax.vmap(
            lambda i, st, rc, rp, obs, info: policies_mod.decide(
                policies, i, params, obs._replace(robot_cell=rc), st, world, info._replace(robot_pos=rp), static
            ),
            in_axes=(0, 0, 0, 0, None, None),
        )
    robot_step = jax.vmap(
        lambda r, d, pp, co, c, lf, act: _robot_step(dynamics, sim, static, world, r, d, pp, co, c, lf, act),
        in_axes=(0, 0, None, None, None, None, None),
    )

    def update(carry, u):
        person, robots, pstates, short = carry
        t = (u * spu).astype(jnp.float32) * jnp.float32(dt)
        person, rec = person_update(person, traj, world, u, sim, static)  # the person first: it ignores the robot
        obs = rec.obs
        p: Plan = plan(params, sc, world.fields, model, obs, static.n_max)
        info = PolicyInfo(
            plan=p,
            person_pos=rec.position,
            robot_pos=jnp.zeros((2,), jnp.float32),
            oracle_object=rec.next_help,
            sim=sim,
            time=t,
        )
        cells = jax.vmap(lambda s: dynamics.cell(s, world))(robots.state)
        rpos = jax.vmap(lambda s: dynamics.position(s, world))(robots.state)
        decisions, pstates = decide(ids, pstates, cells, rpos, obs, info)

        def inner(c, st: StepRecord):  # the robots step by step along the person's steps
            robots, short = c
            robots, (rpos, calls, tta, assisting, r_short) = robot_step(
                robots, decisions, st.position, st.call_object, st.call, st.left, st.active
            )
            short = short | st.short | jnp.any(r_short)
            out = (st.time + jnp.float32(dt), st.position, rpos, st.active, calls, tta, assisting) if trace else None
            return (robots, short), out

        (robots, short), out = jax.lax.scan(inner, (robots, short), rec.steps)
        urec = (obs, decisions.target, decisions.move, person.phase) if trace else None
        return (person, robots, pstates, short), (out, urec)

    carry = (person, robots, pstates, jnp.array(False))
    (person, robots, _, short), (rec, urec) = jax.lax.scan(update, carry, jnp.arange(static.num_updates))
    res = Result(
        metrics_mod.finalize(robots.acc, dt), metrics_mod.totals(robots.acc), person.t_done, person.phase == DONE, short
    )
    if not trace:
        return res, None
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), rec)
    obs, target, move, phase = urec
    return res, Trace(*flat, obs, target, move, phase)


# --------------------------------------------------------------------------- batches


def _simulate_batch(params, sim, model, world, trajs, ids, *, static, policies, dynamics, trace):
    fn = lambda tr: simulate_one(  # noqa: E731
        params, sim, model, world, tr, ids, static=static, policies=policies, dynamics=dynamics, trace=trace
    )
    return jax.vmap(fn)(trajs)


#: Many trajectories in one environment: ``(params, sim, model, env_world,
#: trajectories [B, ...], ids [A])`` -> ``(Result [B, A], Trace | None)``.
simulate_batch = jax.jit(_simulate_batch, static_argnames=("static", "policies", "dynamics", "trace"))


def _simulate_worlds(params, sim, model, world, trajs, ids, *, static, policies, dynamics):
    fn = lambda w, tr: _simulate_batch(  # noqa: E731
        params, sim, model, w, tr, ids, static=static, policies=policies, dynamics=dynamics, trace=False
    )[0]
    return jax.vmap(fn)(world, trajs)


#: Many environments at once: ``world [E, ...]``, ``trajectories [E, B, ...]`` ->
#: ``Result [E, B, A]`` (one compiled loop steps every environment's batch).
simulate_worlds = jax.jit(_simulate_worlds, static_argnames=("static", "policies", "dynamics"))


def _person_observations(sim, world, traj, *, static):
    """The observations the planner gets at every update of one trajectory (the
    person only, ``person.person_trace``), and whether the trajectory is still active
    then."""
    _, rec = person_trace(traj, world, sim, static)
    return rec.obs, rec.active


#: ``(sim, env_world, trajectories [B, ...])`` -> observations ``[B, U, ...]`` and
#: ``active [B, U]``: what the planner sees along each trajectory.
person_observations = jax.jit(
    lambda sim, world, trajs, *, static: jax.vmap(lambda tr: _person_observations(sim, world, tr, static=static))(
        trajs
    ),
    static_argnames=("static",),
)

__all__ = ["Result", "RobotSim", "Trace", "person_observations", "simulate_batch", "simulate_one", "simulate_worlds"]
