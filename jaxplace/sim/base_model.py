"""The MJCF model of the simulated mobile base, built in code (``mujoco.MjSpec``).

One body on three joints, as menagerie's ``stanford_tidybot`` base: ``x`` and ``y``
slide along the floor's axes and ``yaw`` turns about the vertical; each is driven by
a velocity actuator (force ``kv * (ctrl - qvel)``, clamped to a force limit) with
joint damping; ``implicitfast`` integration, no gravity and no contacts (the paths
the base follows are collision-free by construction: the planner's grid is its
configuration space). The body's centre of mass is on the yaw axis, so the mass
matrix is ``diag(mass, mass, inertia)`` and nothing couples the three joints but
the actuators' commands.

The same model serves both base types of ``sim.mjx_dynamics``: a holonomic base
commands the three joint velocities directly; a differential-drive base commands a
forward speed ``v`` and a yaw rate ``w``, mapped each step to the joints as a
unicycle (``x' = v cos(yaw)``, ``y' = v sin(yaw)``, ``yaw' = w``), so it cannot move
sideways.

Frame: ``x = col * r`` and ``y = row * r`` metres for a cell ``(row, col)`` of a grid
of resolution ``r``, so a yaw ``theta`` points along ``(d_row, d_col) = (sin theta,
cos theta)``: the SPEC 1 heading.

``base_spec`` takes every physical quantity (defaults: ``settings.SimParams``), and
``base_model`` compiles it. The MJX backend compiles the model once and sets the
dynamic quantities (mass, inertia, gains, force limits, damping, speed limits,
timestep) from ``SimParams`` and ``SimStatic`` at every step (``mjx_model``), so that
vmap and grad over them work without recompiling. Importing this module imports
``mujoco``; nothing in ``import jaxplace`` does.
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco

from jaxplace.sim.settings import SimParams

#: Joint (and actuator) names, in qpos/qvel/ctrl order.
JOINTS: tuple[str, str, str] = ("x", "y", "yaw")
#: Radius (m) and height (m) of the base's cylinder geom (visual only: no contacts;
#: its mass is not used, the body's inertia is explicit).
RADIUS = 0.1
HEIGHT = 0.3

_D = SimParams()  # defaults of the keyword arguments


def base_spec(
    *,
    mass: float = _D.base_mass,
    inertia: float = _D.base_inertia,
    kv: float = _D.base_kv,
    kv_yaw: float = _D.base_kv_yaw,
    force: float = _D.base_force,
    torque: float = _D.base_torque,
    damping: float = _D.base_damping,
    damping_yaw: float = _D.base_damping_yaw,
    speed: float = _D.robot_speed,
    yaw_rate: float = _D.base_yaw_rate,
    timestep: float = 0.025,
    radius: float = RADIUS,
    height: float = HEIGHT,
) -> mujoco.MjSpec:
    """The base as an ``MjSpec``: body ``base`` with joints ``x``, ``y`` (slide) and
    ``yaw`` (hinge), velocity actuators of the same names.

    ``mass`` kg; ``inertia`` kg m^2 about the yaw axis (the horizontal axes, which
    never move, get a solid cylinder's of ``radius`` and ``height``, at least half of
    ``inertia``);
    ``kv`` / ``kv_yaw`` the actuators' velocity gains; ``force`` / ``torque`` their
    force limits; ``damping`` / ``damping_yaw`` joint damping; ``speed`` (m/s) and
    ``yaw_rate`` (rad/s) the control ranges, which hold the commands a controller
    with feed-forward of the damping sends (``speed * (1 + damping / kv)``)."""
    spec = mujoco.MjSpec()
    spec.modelname = "jaxplace_base"
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = float(timestep)
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    body = spec.worldbody.add_body(name="base", pos=[0.0, 0.0, 0.5 * height])
    body.explicitinertial = True
    body.ipos = [0.0, 0.0, 0.0]  # centre of mass on the yaw axis
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.mass = float(mass)
    side = float(horizontal_inertia(float(mass), float(inertia), radius, height))
    body.inertia = [side, side, float(inertia)]
    body.add_joint(name="x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1.0, 0.0, 0.0], damping=float(damping))
    body.add_joint(name="y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 1.0, 0.0], damping=float(damping))
    body.add_joint(name="yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0], damping=float(damping_yaw))
    body.add_geom(
        name="footprint",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[float(radius), 0.5 * float(height), 0.0],
        contype=0,
        conaffinity=0,
        mass=0.0,
        rgba=[0.3, 0.5, 0.8, 1.0],
    )
    body.add_geom(  # a nose, so the heading shows in a viewer
        name="heading",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.8 * float(radius), 0.0, 0.5 * float(height)],
        size=[0.2 * float(radius), 0.1 * float(radius), 0.02],
        contype=0,
        conaffinity=0,
        mass=0.0,
        rgba=[0.9, 0.3, 0.2, 1.0],
    )
    limits = (
        (float(kv), float(force), float(speed) * (1.0 + float(damping) / float(kv))),
        (float(kv), float(force), float(speed) * (1.0 + float(damping) / float(kv))),
        (float(kv_yaw), float(torque), float(yaw_rate) * (1.0 + float(damping_yaw) / float(kv_yaw))),
    )
    for name, (gain, limit, vmax) in zip(JOINTS, limits):
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=gain)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-vmax, vmax]
    return spec


def horizontal_inertia(mass, inertia, radius: float = RADIUS, height: float = HEIGHT):
    """Inertia (kg m^2) about the horizontal axes, which never move: a solid
    cylinder's, raised to half the yaw inertia (MuJoCo wants ``A + B >= C``). Floats
    or JAX arrays."""
    return jnp.maximum(mass * ((3.0 * radius**2 + height**2) / 12.0), 0.5 * inertia)


def base_model(sim: SimParams = SimParams(), timestep: float = 0.025) -> mujoco.MjModel:
    """The compiled base with ``sim``'s values (floats, not arrays)."""
    return base_spec(**spec_arguments(sim), timestep=timestep).compile()


def spec_arguments(sim: SimParams) -> dict:
    """``base_spec``'s keyword arguments from ``SimParams`` (host floats)."""
    return {
        "mass": float(sim.base_mass),
        "inertia": float(sim.base_inertia),
        "kv": float(sim.base_kv),
        "kv_yaw": float(sim.base_kv_yaw),
        "force": float(sim.base_force),
        "torque": float(sim.base_torque),
        "damping": float(sim.base_damping),
        "damping_yaw": float(sim.base_damping_yaw),
        "speed": float(sim.robot_speed),
        "yaw_rate": float(sim.base_yaw_rate),
    }


def base_xml(sim: SimParams = SimParams(), timestep: float = 0.025) -> str:
    """The base's MJCF text with ``sim``'s values (for records and viewers)."""
    return base_spec(**spec_arguments(sim), timestep=timestep).to_xml()


__all__ = ["HEIGHT", "JOINTS", "RADIUS", "base_model", "base_spec", "base_xml", "horizontal_inertia", "spec_arguments"]
