"""The ``mjx`` robot dynamics backend: a simulated mobile base (MuJoCo MJX) tracking
the planner's grid paths in the closed loop.

On the small worlds of ``tests/fixtures.py`` (a one-cell corridor; two rooms joined by a gap
at the end of a wall), with one compiled program per kind of check:

* the MJCF model is what it says, and MJX with the settings written in at trace time
  steps exactly as C MuJoCo does with the same values compiled in;
* driving to waypoints (both base types, target switches, standing still): it gets
  there within the time its limits allow and not sooner, never exceeds its speed,
  yaw-rate or acceleration limits, and its centre never comes within 0.1 cells of a
  blocked cell (the grid is its configuration space: a free cell is where its centre
  may be; tolerance: it strays at most 0.4 cells from the free cells' centres
  towards a blocked cell);
* with very high acceleration limits and stiff actuators, the closed loop's metrics
  equal the kinematic robot's within stated tolerances on the same trajectories, and
  with the default limits they do not (acceleration costs time);
* ``jax.grad`` through a few MJX steps is finite and equals finite differences;
* importing jaxplace (and listing the backends) does not import MuJoCo;
  ``jaxplace evaluate --dynamics mjx`` records the backend and its settings.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.sim.driver import simulate
from jaxplace.sim.dynamics import BACKENDS, KINEMATIC
from jaxplace.sim.metrics import METRICS
from jaxplace.sim.policies import APPROACHES
from jaxplace.sim.settings import SimParams
from tests.fixtures import PROTO, ROOT, envs_with_waypoints, random_trajectories, write_envs

R = 0.25
DT = PROTO.static.dt
STATIC = PROTO.static
DEFAULT = SimParams()
#: Very high acceleration limits and stiff actuators: the base's velocity follows a
#: command within one physics step, so it moves as the kinematic robot does.
STIFF = dict(
    base_accel=1e3,
    base_yaw_accel=1e4,
    base_yaw_rate=100.0,
    base_force=1e7,
    base_torque=1e6,
    base_kv=1e6,
    base_kv_yaw=1e5,
    base_heading_gain=100.0,
)
#: The centre's least distance (cells) to any blocked cell.
CLEARANCE = 0.1


@pytest.fixture(scope="module")
def envs():
    return envs_with_waypoints()


@pytest.fixture(scope="module")
def mjx_dyn():
    return BACKENDS["mjx"]


def clearance(free: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Distance (cells) from each position [T, 2] to the nearest blocked cell's square
    (numpy reference; cells outside the map count as blocked)."""
    h, w = free.shape
    pad = np.zeros((h + 2, w + 2), bool)
    pad[1:-1, 1:-1] = free
    rr, cc = np.nonzero(~pad)
    rr, cc = rr - 1, cc - 1
    dr = np.maximum(np.abs(pos[:, None, 0] - rr[None]) - 0.5, 0.0)
    dc = np.maximum(np.abs(pos[:, None, 1] - cc[None]) - 0.5, 0.0)
    return np.hypot(dr, dc).min(axis=1)


# --------------------------------------------------------------------------- the model


def test_the_mjcf_model_is_a_planar_base_on_velocity_actuators():
    import mujoco

    from jaxplace.sim.base_model import base_spec, base_xml

    m = base_spec().compile()
    assert (m.nq, m.nv, m.nu, m.ngeom) == (3, 3, 3, 2)
    assert list(m.jnt_type) == [mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE]
    np.testing.assert_array_equal(m.jnt_axis, np.eye(3))
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT and not m.geom_contype.any()
    assert m.body_mass[1] == DEFAULT.base_mass and m.body_inertia[1, 2] == DEFAULT.base_inertia
    np.testing.assert_array_equal(m.body_ipos[1], 0.0)
    # velocity actuators: force = kv * (ctrl - qvel), clamped
    np.testing.assert_array_equal(m.actuator_gainprm[:, 0], [DEFAULT.base_kv, DEFAULT.base_kv, DEFAULT.base_kv_yaw])
    np.testing.assert_array_equal(m.actuator_biasprm[:, 2], -m.actuator_gainprm[:, 0])
    np.testing.assert_array_equal(m.actuator_forcerange[:, 1], [DEFAULT.base_force] * 2 + [DEFAULT.base_torque])
    np.testing.assert_array_equal(m.dof_damping, [DEFAULT.base_damping] * 2 + [DEFAULT.base_damping_yaw])
    # the MJCF text compiles to the same model
    m2 = mujoco.MjModel.from_xml_string(base_xml())
    for f in ("body_mass", "body_inertia", "actuator_gainprm", "actuator_forcerange", "actuator_ctrlrange"):
        np.testing.assert_array_equal(getattr(m2, f), getattr(m, f))


def test_mjx_with_settings_written_in_steps_as_c_mujoco_with_them_compiled_in(mjx_dyn):
    """``mjx_model`` writes every dynamic setting into the compiled model: MJX with
    non-default values equals C MuJoCo compiled with those values, up to a control
    range. Where a force limit binds, MJX (3.17) keeps the actuator's ``kv`` in
    ``implicitfast``'s velocity derivative, which C MuJoCo drops: the saturated
    acceleration is ``F / (m + h (kv + c))`` instead of ``F / (m + h c)`` (the
    backend's defaults keep the force limits from binding)."""
    import mujoco

    from jaxplace.sim import mjx_dynamics
    from jaxplace.sim.base_model import base_model

    sim = DEFAULT._replace(base_mass=12.0, base_inertia=0.3, base_kv=150.0, base_kv_yaw=4.0, base_torque=50.0)
    sim = sim._replace(base_damping=2.0, base_damping_yaw=0.2, robot_speed=0.8, base_yaw_rate=1.5)
    h = 0.02
    ctrl = np.array([[0.7, -0.3, 1.0]] * 10 + [[-0.2, 0.5, -2.0]] * 10, np.float64)  # -2: beyond the control range
    z = jnp.zeros(3, jnp.float32)

    def roll(mx, c):
        def one(carry, u):
            q, v = mjx_dynamics.physics_step(mx, *carry, u)
            return (q, v), jnp.concatenate([q, v])

        return jax.lax.scan(one, (z, z), c)[1]

    roll = jax.jit(roll)  # one program: the model is an argument

    def run(sim):
        m = base_model(sim, timestep=h)
        d = mujoco.MjData(m)
        want = []
        for u in ctrl:
            d.ctrl[:] = u
            mujoco.mj_step(m, d)
            want.append(np.concatenate([d.qpos, d.qvel]))
        got = roll(mjx_dynamics.mjx_model(sim.as_arrays(), h), jnp.asarray(ctrl, jnp.float32))
        return np.asarray(got), np.array(want)

    got, want = run(sim)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    assert np.abs(want[:, 3:]).max() > 0.1  # it moved
    got, want = run(sim._replace(base_force=9.0))  # 150 * 0.7 N wanted: saturated
    m, kv, c = 12.0, 150.0, 2.0
    assert want[0, 3] == pytest.approx(h * 9.0 / (m + h * c), rel=1e-4)
    assert got[0, 3] == pytest.approx(h * 9.0 / (m + h * (kv + c)), rel=1e-4)


# --------------------------------------------------------------------------- driving to waypoints

T = 140  # steps of dt (14 s)
#: (name, env, start, [(from step, target)], speed or None, overrides)
SCENARIOS = [
    ("corridor", 0, (1, 1), [(0, (1, 21))], None, {}),
    ("corridor, a = 0.5", 0, (1, 1), [(0, (1, 21))], None, {"base_accel": 0.5}),
    ("corridor, v = 1.2", 0, (1, 1), [(0, (1, 21))], None, {"robot_speed": 1.2}),
    ("corridor back, diff drive", 0, (1, 21), [(0, (1, 1))], None, {"base_diff_drive": 1}),
    ("rooms", 1, (1, 1), [(0, (6, 8))], None, {}),
    ("rooms, diff drive", 1, (1, 1), [(0, (6, 8))], None, {"base_diff_drive": 1}),
    ("round the wall", 1, (6, 1), [(0, (1, 1))], None, {}),
    ("round the wall, diff drive, a = 0.5", 1, (6, 1), [(0, (1, 1))], None, {"base_accel": 0.5, "base_diff_drive": 1}),
    ("target switch", 1, (6, 1), [(0, (1, 8)), (60, (6, 8))], None, {}),
    ("target switch, diff drive", 1, (6, 1), [(0, (1, 8)), (60, (6, 8))], None, {"base_diff_drive": 1}),
    ("stand still", 0, (1, 1), [(0, (1, 21))], 30, {}),
]


def trapezoid_time(distance: float, v: float, a: float) -> float:
    """Least time from rest to rest over ``distance`` at speed <= v, |accel| <= a."""
    if distance >= v * v / a:
        return distance / v + v / a
    return 2.0 * math.sqrt(distance / a)


@pytest.fixture(scope="module")
def drives(world, mjx_dyn):
    """Every scenario, one compiled call: positions [S, T, 2] (cells), velocities
    [S, T, 3], and whether a motion bound was short."""
    dyn = mjx_dyn
    n = len(SCENARIOS)
    targets = np.zeros((n, T, 2), np.int32)
    speeds = np.zeros((n, T), np.float32)
    for s, (_, _, _, legs, stop, over) in enumerate(SCENARIOS):
        for t0, tgt in legs:
            targets[s, t0:] = tgt
        speeds[s] = DEFAULT._replace(**over).robot_speed
        if stop is not None:
            speeds[s, stop:] = 0.0
    sims = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[DEFAULT._replace(**o).as_arrays() for *_, o in SCENARIOS])
    worlds = jax.tree_util.tree_map(lambda x: x[jnp.asarray([s[1] for s in SCENARIOS])], world)
    starts = jnp.asarray([s[2] for s in SCENARIOS], jnp.int32)

    def drive(sim, w, start, tg, sp):
        def body(state, x):
            new, short = dyn.step(sim, state, x[0], w, x[1], STATIC)
            return new, (dyn.position(new, w), new.qvel, short)

        return jax.lax.scan(body, dyn.init(sim, start, w), (tg, sp))[1]

    pos, vel, short = jax.jit(jax.vmap(drive))(sims, worlds, starts, jnp.asarray(targets), jnp.asarray(speeds))
    return np.asarray(pos), np.asarray(vel), np.asarray(short)


def arrival_time(pos: np.ndarray, target, tol: float = 0.1) -> float:
    """End of the step after which the base stays within ``tol`` cells of ``target``."""
    far = np.flatnonzero(np.hypot(*(pos - np.asarray(target)).T) > tol)
    return (far[-1] + 2 if far.size else 1) * DT


def test_limits_hold_and_the_centre_stays_off_blocked_cells(drives, envs):
    pos, vel, short = drives
    assert not short.any()
    for s, (name, e, _, _, _, over) in enumerate(SCENARIOS):
        sim = DEFAULT._replace(**over)
        speed = np.hypot(vel[s, :, 0], vel[s, :, 1])
        assert speed.max() <= sim.robot_speed * (1 + 1e-5), name
        assert np.abs(vel[s, :, 2]).max() <= sim.base_yaw_rate * (1 + 1e-5), name
        dv = np.diff(np.concatenate([np.zeros((1, 2)), vel[s, :, :2]]), axis=0)
        if sim.base_diff_drive:  # the forward speed's limit (turning adds v * w sideways)
            assert np.abs(np.diff(speed, prepend=0.0)).max() <= sim.base_accel * DT * 1.02, name
        else:
            assert np.hypot(*dv.T).max() <= sim.base_accel * DT * 1.02, name
        clear = clearance(envs[e].free, pos[s])
        assert clear.min() >= CLEARANCE, (name, clear.min())


def test_it_gets_there_within_the_time_its_limits_allow(drives, world):
    """Arrival (within 0.1 cells, and staying) no sooner than the limits allow from
    rest to rest (a trapezoidal speed profile over the straight line: nothing is
    faster; a differential drive must first turn to within ``DRIVE_ERROR`` of the
    way), and soon after: in the straight corridor within 0.5 s of the trapezoid
    over the path, elsewhere within 1 s of it over the grid path (plus a turn on
    the spot for a differential drive)."""
    from jaxplace.sim.tracking import ARRIVED, DRIVE_ERROR
    from jaxplace.sim.world import host_tables

    pos, _, _ = drives
    tables = [host_tables(world, e) for e in range(2)]
    checked = 0
    for s, (name, e, start, legs, stop, over) in enumerate(SCENARIOS):
        if stop is not None or len(legs) > 1:
            continue
        sim = DEFAULT._replace(**over)
        diff = bool(sim.base_diff_drive)
        target = legs[0][1]
        tol = 0.1 + (ARRIVED / R if diff else 0.0)
        t = arrival_time(pos[s], target, tol)
        assert np.hypot(*(pos[s, -1] - target)) <= (1.5 * ARRIVED / R if diff else 1e-3), name
        path = float(tables[e].dist(np.asarray(start), np.asarray(target)))  # metres along the grid path
        line = math.hypot(target[0] - start[0], target[1] - start[1]) * R
        v, a = sim.robot_speed, sim.base_accel
        turn = abs(math.atan2(target[0] - start[0], target[1] - start[1]))  # heading 0 at the start
        t_turn = turn / sim.base_yaw_rate + sim.base_yaw_rate / sim.base_yaw_accel if diff else 0.0
        t_min = trapezoid_time(line, v, a) - math.sqrt(2 * tol * R / a) - DT  # less the last tol cells
        if diff and e == 0:  # it cannot drive before facing the way
            t_min += (turn - DRIVE_ERROR) / sim.base_yaw_rate
        t_max = trapezoid_time(path, v, a) + t_turn + (0.5 if e == 0 else 1.0)
        assert t_min <= t <= t_max, (name, t, t_min, t_max)
        checked += 1
    assert checked == 8
    # a lower acceleration limit costs v / (2 a) more at each end, in the corridor
    fast, slow = (arrival_time(pos[i], (1, 21)) for i in (0, 1))
    assert slow - fast == pytest.approx(0.6 / 0.5 - 0.6 / 1.0, abs=0.2)


def test_told_to_stand_still_it_brakes_at_its_limit_and_stays(drives):
    pos, vel, _ = drives
    s = [sc[0] for sc in SCENARIOS].index("stand still")
    stop = SCENARIOS[s][4]
    speed = np.hypot(vel[s, :, 0], vel[s, :, 1])
    v0, a = speed[stop - 1], DEFAULT.base_accel
    assert v0 > 0.5 * DEFAULT.robot_speed
    t_stop = np.flatnonzero(speed > 0.05 * v0)[-1] + 1  # the first step it ends (nearly) at rest
    assert v0 / a <= (t_stop - stop + 1) * DT <= v0 / a + 0.3  # braking at its limit (and no harder)
    assert speed[-1] < 1e-6
    travel = np.hypot(*(pos[s, -1] - pos[s, stop - 1])) * R
    assert v0 * v0 / (2 * a) <= travel <= v0 * v0 / (2 * a) + 0.3 * v0
    np.testing.assert_allclose(pos[s, t_stop + 5 :], np.broadcast_to(pos[s, -1], pos[s, t_stop + 5 :].shape), atol=1e-4)


# --------------------------------------------------------------------------- the closed loop


@pytest.fixture(scope="module")
def closed_loop(world, mjx_dyn):
    from jaxplace.sim.loop import simulate_worlds

    tr = random_trajectories()
    kin = simulate(PROTO, world, tr, APPROACHES, chunk=4, dynamics=KINEMATIC)
    stiff = simulate(PROTO._replace(sim=DEFAULT._replace(**STIFF)), world, tr, APPROACHES, chunk=4, dynamics=mjx_dyn)
    cache = simulate_worlds._cache_size()
    default = simulate(PROTO, world, tr, APPROACHES, chunk=4, dynamics=mjx_dyn)
    assert simulate_worlds._cache_size() == cache  # other settings, same program
    return kin, stiff, default


#: |MJX - kinematic| per metric with very high acceleration limits: a call's distance
#: may differ by up to 0.41 cells off the grid's edges (``tracking.distance_from``),
#: 0.17 s at 0.6 m/s; a corner cut by the tracked chord shortens the path. Reversals
#: are compared as counts (below): a tracked path may turn back up to twice more or
#: less, where the controller settles on a target the grid path reaches in a corner.
AGREE = {
    "time_to_assist_s": 0.15,
    "distance_to_person_m": 0.02,
    "distance_travelled_m": 0.15,
    "intimate_fraction": 0.02,
    "personal_fraction": 0.02,
    "min_distance_m": 0.05,
}


def test_with_very_high_limits_mjx_metrics_equal_the_kinematic_ones(closed_loop):
    kin, stiff, _ = closed_loop
    np.testing.assert_array_equal(stiff.metrics.calls, kin.metrics.calls)
    assert stiff.completed.all() and not stiff.short.any()
    for m in METRICS:
        a, b = np.asarray(getattr(kin.metrics, m)), np.asarray(getattr(stiff.metrics, m))
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        ok = ~np.isnan(a)
        if m == "reversals_per_min":
            minutes = np.asarray(kin.metrics.active_steps)[ok] * DT / 60.0
            counts = np.abs(a[ok] - b[ok]) * minutes
            np.testing.assert_allclose(counts, np.round(counts), atol=1e-3)  # whole reversals
            assert counts.max() <= 2.0 + 1e-3, counts
        else:
            assert np.abs(a[ok] - b[ok]).max() <= AGREE[m], (m, np.abs(a[ok] - b[ok]).max())
    travelled = np.asarray(kin.metrics.distance_travelled_m)
    assert travelled.max() > 5.0  # the robots did drive


def test_with_default_limits_acceleration_costs_time(closed_loop):
    kin, _, default = closed_loop
    a, b = np.asarray(kin.metrics.time_to_assist_s), np.asarray(default.metrics.time_to_assist_s)
    ok = ~np.isnan(a)
    assert np.abs(a[ok] - b[ok]).max() > 0.3  # the base lags behind the kinematic robot
    assert np.nanmean(b) > np.nanmean(a)


# --------------------------------------------------------------------------- gradients


def test_grad_through_mjx_steps_is_finite_and_equals_finite_differences(world, mjx_dyn):
    """The position after 5 steps from rest (accelerating) is smooth in the base's
    settings: its gradient is finite and matches central differences."""
    from jaxplace.sim.world import env_world

    w = env_world(world, 0)
    dyn = mjx_dyn
    fields = ("base_accel", "base_mass", "base_kv", "base_damping", "robot_speed", "base_yaw_accel")

    def x_after(values):
        sim = DEFAULT.as_arrays()._replace(**dict(zip(fields, values)))

        def body(state, _):
            return dyn.step(sim, state, jnp.array([1, 21], jnp.int32), w, sim.robot_speed, STATIC)[0], None

        state, _ = jax.lax.scan(body, dyn.init(sim, jnp.array([1, 2], jnp.int32), w), None, length=5)
        return dyn.position(state, w)[1] * w.resolution + 0.1 * state.qpos[2]

    x0 = jnp.asarray([getattr(DEFAULT, f) for f in fields], jnp.float32)
    f = jax.jit(jax.value_and_grad(x_after))  # one program for the values and the gradient
    x, g = f(x0)
    g = np.asarray(g)
    assert np.isfinite(g).all() and float(x) > 0.05
    assert g[0] > 0 and g[1] < 0 and g[2] > 0  # faster ramp: farther; heavier, softer: lags more
    for i, h in ((0, 0.05), (1, 1.0), (2, 30.0)):
        e = jnp.zeros(len(fields), jnp.float32).at[i].set(h)
        fd = (float(f(x0 + e)[0]) - float(f(x0 - e)[0])) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=0.05, abs=1e-5), fields[i]


# --------------------------------------------------------------------------- packaging and the CLI


def test_importing_jaxplace_does_not_import_mujoco():
    script = (
        "import sys, jaxplace, jaxplace.sim, jaxplace.evaluation.pipeline, jaxplace.cli.evaluate\n"
        "from jaxplace.sim.dynamics import BACKENDS\n"
        "assert 'mjx' in BACKENDS and list(BACKENDS) == ['kinematic', 'mjx'], list(BACKENDS)\n"
        "assert not any(m.startswith('mujoco') for m in sys.modules)\n"
        "d = BACKENDS['mjx']\n"
        "assert d is BACKENDS['mjx'] and d.name == 'mjx' and 'mujoco.mjx' in sys.modules\n"
    )
    env = {"PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""  # MJX's notice about warp is kept off stdout


def test_evaluate_with_mjx_records_the_backend_and_its_settings(tmp_path, closed_loop):
    from jaxplace.cli import main as cli_main

    d = write_envs(tmp_path / "envs")
    out = tmp_path / "out"
    args = ["--envs", str(d), "--trajectories", "4", "--out", str(out), "--set", "max_time=60", "--chunk", "4"]
    rc = cli_main(["evaluate", *args, "--quiet", "--dynamics", "mjx", "--set", "base_accel=0.8"])
    assert rc == 0
    record = json.loads((out / "table1.json").read_text())
    assert record["dynamics"] == "mjx"
    assert record["dynamics_settings"]["base_accel"] == 0.8
    assert record["dynamics_settings"]["base_substeps"] == STATIC.base_substeps
    assert set(record["dynamics_settings"]) == set(BACKENDS["mjx"].settings)


def test_evaluate_refuses_an_unknown_dynamics(tmp_path, capsys):
    from jaxplace.cli import main as cli_main

    out = tmp_path / "out"
    assert cli_main(["evaluate", "--dynamics", "rocket", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dynamics" in err[0] and "rocket" in err[0] and "kinematic, mjx" in err[0]
    assert not out.exists()
