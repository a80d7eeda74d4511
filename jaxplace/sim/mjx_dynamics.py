"""The ``mjx`` robot dynamics backend: every robot of the batch is a simulated
mobile base (``base_model``), stepped by MuJoCo MJX (``mjx.step``) inside the closed
loop's ``lax.scan`` and under its ``vmap`` over approaches and trajectories.

Each ``dt`` of the loop (``step``): the tracked point runs ahead along the SPEC 2
shortest path to the target and the controller computes a command (``tracking``);
then ``SimStatic.base_substeps`` MJX steps of ``h = dt / base_substeps`` seconds
each ramp the actuators' command towards it under the acceleration limits (a
differential drive's unicycle command is mapped to the joints with each step's
heading) and integrate the base (``implicitfast``). The odometer adds the length of
each step's chord.

**Settings.** The base's physical quantities and the controller's limits and gains
are ``SimParams.base_*`` (dynamic: ``--set`` reaches them, a sweep vmaps over them,
``jax.grad`` differentiates through them): the compiled MuJoCo model is built once
with the defaults, and ``mjx_model`` writes ``sim``'s values into its MJX copy at
every step (mass, inertia, actuator gains, force and control ranges, damping, the
timestep). The speed limit is ``SimParams.robot_speed``, the base type
``base_diff_drive`` (0 holonomic, 1 differential drive; dynamic, so one program
runs both). ``SimStatic.base_substeps`` is static.

**Interface** (``dynamics.Dynamics``): ``position`` is the base's centre in cells,
``cell`` its grid cell (``tracking.anchor_cell``: the nearest free cell connected to
the path), ``distance_to`` the geodesic metres from the centre
(``tracking.distance_from``), ``odometer`` the metres driven. ``speed = 0`` brakes
the base to a stop (at its acceleration limit) where it is and holds its heading.

**Gradients.** MJX steps are smooth functions of the state, the commands and every
physical setting (mass, inertia, gains, damping; a force limit only where it binds);
the controller is piecewise smooth (``min``/``clip`` kinks; the tracked point's edge
and the base's grid cell are piecewise constant). So positions, the odometer and
the distances the metrics use have finite pathwise derivatives with respect to the
base's settings and ``robot_speed`` (tested through a few steps); as for the
kinematic robot, decisions (targets, calls) are step functions of them.

Importing this module imports ``mujoco`` and ``mujoco.mjx``; it is loaded only when
the ``mjx`` backend is asked for (``dynamics.BACKENDS``).
"""

from __future__ import annotations

import contextlib
import functools
import io
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxplace.sim import base_model, motion, tracking
from jaxplace.sim.settings import SimParams, SimStatic
from jaxplace.sim.world import EnvWorld

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints to stdout when warp is not installed
    from mujoco import mjx


#: The ``settings.SETTINGS`` keys this backend reads.
SETTINGS: tuple[str, ...] = (
    "robot_speed",
    *(k for k in SimParams._fields if k.startswith("base_")),
    *(k for k in SimStatic._fields if k.startswith("base_")),
)


#: cos of the largest angle between the base's velocity and the path's straight run
#: past the tracked point at which that run counts towards its braking distance.
ALIGNED = 0.95


class BaseState(NamedTuple):
    """One simulated base."""

    qpos: Float[Array, "3"]  # m, m, rad: x = col * r, y = row * r, yaw (SPEC 1 heading)
    qvel: Float[Array, "3"]  # m/s, m/s, rad/s
    command: Float[Array, "3"]  # the ramped command: (vx, vy, w) holonomic, (v, 0, w) diff drive
    carrot: motion.EdgeState  # the tracked point on the grid path
    odometer: Float[Array, ""]  # m driven


@functools.cache
def compiled() -> tuple[mjx.Model, mjx.Data]:
    """The base's MJX model and a zero ``Data`` (built once per process, on the
    default device)."""
    with jax.ensure_compile_time_eval():  # concrete arrays even if first called while tracing
        mx = mjx.put_model(base_model.base_model(), impl="jax")
        return mx, mjx.make_data(mx)


def mjx_model(sim: SimParams, timestep: float) -> mjx.Model:
    """The MJX model with ``sim``'s values (module doc), ``timestep`` seconds a step."""
    mx, _ = compiled()
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    kv = jnp.stack([f32(sim.base_kv), f32(sim.base_kv), f32(sim.base_kv_yaw)])
    damping = jnp.stack([f32(sim.base_damping), f32(sim.base_damping), f32(sim.base_damping_yaw)])
    force = jnp.stack([f32(sim.base_force), f32(sim.base_force), f32(sim.base_torque)])
    vmax = jnp.stack([f32(sim.robot_speed), f32(sim.robot_speed), f32(sim.base_yaw_rate)]) * (1.0 + damping / kv)
    mass = f32(sim.base_mass)
    side = base_model.horizontal_inertia(mass, f32(sim.base_inertia))
    return mx.tree_replace(
        {
            "body_mass": mx.body_mass.at[1].set(mass),
            "body_inertia": mx.body_inertia.at[1].set(jnp.stack([side, side, f32(sim.base_inertia)])),
            "actuator_gainprm": mx.actuator_gainprm.at[:, 0].set(kv),
            "actuator_biasprm": mx.actuator_biasprm.at[:, 2].set(-kv),
            "actuator_forcerange": jnp.stack([-force, force], axis=1),
            "actuator_ctrlrange": jnp.stack([-vmax, vmax], axis=1),
            "dof_damping": damping,
            "opt.timestep": f32(timestep),
        }
    )


def physics_step(m: mjx.Model, qpos: Float[Array, "3"], qvel: Float[Array, "3"], ctrl: Float[Array, "3"]):
    """One ``mjx.step`` of the base from ``(qpos, qvel)`` under ``ctrl``; returns the
    new ``(qpos, qvel)``. (MJX's internals broadcast ranks implicitly, so this runs
    under the standard promotion rules whatever the caller's.)"""
    _, d0 = compiled()
    with jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard"):
        d = mjx.step(m, d0.replace(qpos=qpos, qvel=qvel, ctrl=ctrl))
    return d.qpos, d.qvel


def init(sim: SimParams, cell: Int[Array, "2"], world: EnvWorld) -> BaseState:
    """A base at rest on ``cell``, heading 0 (along the columns)."""
    cell = jnp.asarray(cell, jnp.int32)
    xy = tracking.cells_to_xy(cell.astype(jnp.float32), world.resolution)
    z3 = jnp.zeros((3,), jnp.float32)
    qpos = jnp.concatenate([xy, jnp.zeros((1,), jnp.float32)])
    return BaseState(qpos, z3, z3, motion.rest_at(cell), jnp.zeros((), jnp.float32))


def step(
    sim: SimParams,
    state: BaseState,
    target_cell: Int[Array, "2"],
    world: EnvWorld,
    speed: Float[Array, ""],
    static: SimStatic,
) -> tuple[BaseState, Bool[Array, ""]]:
    """Drive ``static.dt`` seconds towards ``target_cell`` at up to ``speed`` m/s
    (module doc); ``short``: the tracked point's motion bound was too small."""
    dt = static.dt
    n = static.base_substeps
    h = dt / n
    diff = jnp.asarray(sim.base_diff_drive, jnp.float32)
    speed = jnp.minimum(speed, sim.robot_speed)
    carrot, short = tracking.advance_carrot(
        state.carrot, state.qpos[:2], target_cell, world, speed, sim.base_lookahead, dt, static.robot_moves
    )
    tau = sim.base_mass / (sim.base_kv + sim.base_damping) + h  # the actuators' lag behind a command
    run, way = tracking.straight_run(carrot, target_cell, world, static.base_brake_steps)
    v = state.qvel[:2]
    aligned = jnp.sum(v * way) >= ALIGNED * tracking.safe_norm(v)
    wanted = tracking.command(
        tracking.lead_vector(carrot, state.qpos[:2], world),
        state.qpos[2],
        speed,
        sim.base_accel,
        sim.base_yaw_rate,
        sim.base_heading_gain,
        diff,
        jnp.where(aligned, run, 0.0),
        tracking.safe_norm(v) * tau,
        dt,
    )
    m = mjx_model(sim, h)
    feed = jnp.stack(
        [sim.base_damping / sim.base_kv, sim.base_damping / sim.base_kv, sim.base_damping_yaw / sim.base_kv_yaw]
    )
    max_dv = sim.base_accel * h
    max_dw = sim.base_yaw_accel * h

    def substep(carry, _):
        qpos, qvel, cmd, odo = carry
        cmd = tracking.ramp(cmd, wanted, max_dv, max_dw)
        ctrl = tracking.joint_targets(cmd, qpos[2], diff) * (1.0 + feed)
        new_pos, new_vel = physics_step(m, qpos, qvel, ctrl)
        odo = odo + tracking.safe_norm(new_pos[:2] - qpos[:2])
        return (new_pos, new_vel, cmd, odo), None

    (qpos, qvel, cmd, odo), _ = jax.lax.scan(
        substep, (state.qpos, state.qvel, state.command, state.odometer), None, length=n
    )
    return BaseState(qpos, qvel, cmd, carrot, odo), short


def position(state: BaseState, world: EnvWorld) -> Float[Array, "2"]:
    """The base's centre in cells ``(row, col)``."""
    return tracking.xy_to_cells(state.qpos[:2], world.resolution)


def cell(state: BaseState, world: EnvWorld) -> Int[Array, "2"]:
    """The base's grid cell (for the planner and the policies)."""
    return tracking.anchor_cell(position(state, world), state.carrot.cell, world)


def odometer(state: BaseState) -> Float[Array, ""]:
    return state.odometer


def distance_to(state: BaseState, target: Int[Array, "2"], world: EnvWorld) -> Float[Array, ""]:
    """Geodesic metres from the base's centre to ``target``."""
    pos = position(state, world)
    return tracking.distance_from(pos, tracking.anchor_cell(pos, state.carrot.cell, world), target, world)


def speed_of(state: BaseState) -> Float[Array, ""]:
    """The base's planar speed (m/s)."""
    return tracking.safe_norm(state.qvel[:2])


__all__ = [
    "SETTINGS",
    "BaseState",
    "cell",
    "compiled",
    "distance_to",
    "init",
    "mjx_model",
    "odometer",
    "physics_step",
    "position",
    "speed_of",
    "step",
]
