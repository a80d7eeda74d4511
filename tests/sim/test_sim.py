"""Closed-loop simulator (SPEC 10/11): person motion, calls, the approaches, metrics.

All tests share one small world (a straight corridor and a two-room flat, padded
together) and one static configuration, so the simulator compiles once.
Expected values come from the protocol's rules computed independently (piecewise
linear motion in a corridor), not from the simulator's own output.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.sim.driver import simulate, simulate_trace
from jaxplace.sim.policies import APPROACHES
from jaxplace.sim.settings import SimParams
from tests.fixtures import CORRIDOR_COLS, PROTO, R, corridor_env, flat_env, make_traj, random_trajectories

STEP = PROTO.static.dt


def corridor_motion(cols, dwell, speed):
    """Analytic position (column) of a person walking a corridor: list of
    (t_start, t_end, col_start, col_end) pieces, and the arrival times."""
    pieces, arrivals = [], [0.0]
    t = 0.0
    for i in range(len(cols)):
        if i > 0:
            dur = abs(cols[i] - cols[i - 1]) * R / speed[i]
            pieces.append((t, t + dur, cols[i - 1], cols[i]))
            t += dur
            arrivals.append(t)
        pieces.append((t, t + dwell[i], cols[i], cols[i]))
        t += dwell[i]
    return pieces, arrivals, t


def col_at(pieces, t):
    for t0, t1, c0, c1 in pieces:
        if t <= t1 + 1e-9:
            return c0 + (c1 - c0) * (t - t0) / (t1 - t0) if t1 > t0 else c0
    return pieces[-1][3]


# --------------------------------------------------------------------------- person


def test_person_reaches_each_object_when_speed_and_dwell_predict(world):
    objs = [0, 2, 1, 3]
    dwell = [2.0, 3.3, 1.7, 2.55]
    speed = [0.0, 0.8, 1.3, 1.1]
    tr = make_traj([(0, objs, dwell, speed, None, (1, 21))])
    res, trace = simulate_trace(PROTO, world, tr, 0, APPROACHES)
    cols = [CORRIDOR_COLS[o] for o in objs]
    pieces, arrivals, t_end = corridor_motion(cols, dwell, speed)
    for k in range(len(trace.time)):
        t = float(trace.time[k])
        if t > t_end:
            break
        assert trace.person_pos[k, 0] == pytest.approx(1.0, abs=1e-5)
        assert trace.person_pos[k, 1] == pytest.approx(col_at(pieces, t), abs=2e-3), t
    # calls at the h = 1 objects (sofa, cup; not the first object) in the step of arrival
    steps_with_call = np.flatnonzero(trace.call[:, 0])
    expected = [int(np.ceil(arrivals[i] / STEP - 1e-6)) - 1 for i in (2, 3)]
    assert steps_with_call.tolist() == expected
    assert res.duration_s == pytest.approx(t_end, abs=1e-3)
    assert bool(res.completed)
    active = trace.active.sum()
    assert active == int(np.ceil(t_end / STEP - 1e-6))
    assert (res.metrics.calls == 2).all()


def test_detour_goes_through_the_waypoint(world):
    # leg 1 from the bed (col 1) to the chair (col 7) through waypoint 0 (col 10)
    # (passes the waypoint at 1.05 + 2.25 = 3.3 s, the end of a step)
    tr = make_traj([(0, [0, 2], [1.05, 1.0], [0.0, 1.0], [-1, 0], (1, 21))])
    res, trace = simulate_trace(PROTO, world, tr, 0, APPROACHES)
    walked_cols = trace.person_pos[trace.active, 1]
    assert walked_cols.max() == pytest.approx(10.0, abs=1e-4)
    walk = (9 + 3) * R / 1.0
    assert res.duration_s == pytest.approx(1.05 + walk + 1.0, abs=1e-3)


# --------------------------------------------------------------------------- hand-made case


def test_two_object_case_metrics_equal_hand_computation(world):
    """Bed at column 1, sofa (h = 1) at column 13, robot at column 21, robot 0.5 m/s.
    Person: dwells 1.05 s, walks 3 m at 1 m/s (arrives 4.05 s: a call), dwells 2 s
    (ends 6.05 s). Steps end at t_k = 0.1 (k + 1), k = 0..60 are active."""
    sp = SimParams(robot_speed=0.5)
    tr = make_traj([(0, [0, 1], [1.05, 2.0], [0.0, 1.0], None, (1, 21))])
    res, _ = simulate_trace(PROTO._replace(sim=sp), world, tr, 0, APPROACHES)
    m = res.metrics
    t = 0.1 * (np.arange(61) + 1)
    person = np.where(t <= 1.05, 0.25, np.where(t <= 4.05, 0.25 + (t - 1.05), 3.25))
    # Static: still until the call (made in the step starting at 4.0), then drives
    # towards the sofa (1.5 m to go to 0.5 m from it) until the trajectory ends.
    static_x = np.where(t <= 4.0, 5.25, 5.25 - 0.5 * (t - 4.0))
    s = APPROACHES.index("static")
    assert m.time_to_assist_s[s] == pytest.approx(2.0 / 0.5, abs=1e-5)
    assert m.distance_travelled_m[s] == pytest.approx(21 * 0.05, abs=1e-4)
    assert m.distance_to_person_m[s] == pytest.approx(np.mean(static_x - person), abs=1e-4)
    # Oracle: drives to the sofa from t = 0 (2 m, 4 s), is there before the call.
    oracle_x = np.maximum(5.25 - 0.5 * t, 3.25)
    o = APPROACHES.index("oracle")
    assert m.time_to_assist_s[o] == 0.0
    assert m.distance_travelled_m[o] == pytest.approx(2.0, abs=1e-4)
    assert m.distance_to_person_m[o] == pytest.approx(np.mean(np.abs(oracle_x - person)), abs=1e-4)
    assert (m.calls == 1).all() and (m.active_steps == 61).all()


# --------------------------------------------------------------------------- approaches


def test_oracle_is_there_for_every_call_it_could_reach_in_time(world):
    """Toilet (h=0) -> cup (h=1, too far to reach in time) -> sofa (h=1) -> chair
    (h=0) -> bed (h=1); the robot starts at the bed. "Could reach": from where it
    was at the first update after the previous call ended, the remaining distance
    beyond assist_radius takes at most the time left before the arrival (one step
    of margin either way)."""
    objs = [4, 3, 1, 2, 0]
    dwell = [4.0, 3.0, 8.0, 2.0, 1.0]
    speed = [0.0, 1.0, 0.75, 1.0, 1.2]
    tr = make_traj([(0, objs, dwell, speed, None, (1, 1))])
    sp = SimParams(robot_speed=0.6, assist_radius=0.5)
    res, trace = simulate_trace(PROTO._replace(sim=sp), world, tr, 0, APPROACHES)
    o = APPROACHES.index("oracle")
    cols = [CORRIDOR_COLS[i] for i in objs]
    _, arrivals, _ = corridor_motion(cols, dwell, speed)
    helpful = [i for i in range(1, len(objs)) if objs[i] in (0, 1, 3)]  # bed, sofa, cup
    call_steps = np.flatnonzero(trace.call[:, o])
    assert len(call_steps) == len(helpful)
    reachable = unreachable = 0
    prev_leave = 0.0
    for c, i in zip(call_steps, helpful):
        u = np.ceil(prev_leave / 0.5 - 1e-9) * 0.5  # update at which the Oracle learns the target
        k = int(round(u / STEP)) - 1
        pos = trace.robot_pos[k, o, 1] if k >= 0 else 1.0
        need = max(0.0, abs(pos - cols[i]) * R - sp.assist_radius) / sp.robot_speed
        have = arrivals[i] - u
        tta = trace.time_to_assist[c, o]
        if need <= have - STEP:
            assert tta == 0.0, (i, need, have)
            reachable += 1
        elif need > have + STEP:
            assert tta > 0.0
            unreachable += 1
        prev_leave = arrivals[i] + dwell[i]
    assert reachable == 2 and unreachable == 1
    assert res.metrics.calls[o] == 3


def test_static_moves_only_to_answer_calls(world):
    tr = make_traj([(1, [0, 2, 1, 3, 0], [3.0, 4.0, 2.0, 5.0, 1.0], [0.0, 0.9, 1.1, 0.8, 1.0], None, (3, 8))])
    s = APPROACHES.index("static")
    res, trace = simulate_trace(PROTO, world, tr, 0, APPROACHES)
    pos = np.concatenate([np.array([[3.0, 8.0]]), trace.robot_pos[:, s]])
    moved = np.linalg.norm(np.diff(pos, axis=0), axis=1) > 1e-6
    assert moved.any()
    assert not (moved & ~trace.assisting[:, s]).any()
    assert res.metrics.distance_travelled_m[s] > 0


def test_follower_stays_within_following_distance_plus_one_update(world):
    objs = [0, 2, 1, 3, 4]
    dwell = [2.0, 1.0, 1.5, 1.0, 1.0]
    speed = [0.0, 1.0, 0.8, 1.0, 0.9]
    tr = make_traj([(0, objs, dwell, speed, None, (1, 2))])
    sp = SimParams(robot_speed=1.5, follow_distance=1.0)
    f = APPROACHES.index("follower")
    res, trace = simulate_trace(PROTO._replace(sim=sp), world, tr, 0, APPROACHES)
    gap = np.abs(trace.robot_pos[:, f, 1] - trace.person_pos[:, 1]) * R
    bound = sp.follow_distance + max(speed) / PROTO.planner.f_update + R  # + one cell: positions observed as cells
    assert gap[trace.active].max() <= bound
    assert gap[trace.active].max() > sp.follow_distance  # it does fall behind between updates
    # it only ever moves forwards and ends 1 m (4 cells) behind the last object (col 22)
    assert res.metrics.distance_travelled_m[f] == pytest.approx((22 - 4 - 2) * R, abs=1e-3)


def test_every_approach_runs_and_metrics_are_sane(world):
    rng = np.random.default_rng(1)
    rows = []
    for e, k in ((0, 5), (1, 4)):
        for _ in range(2):
            objs = rng.permutation(k)[:4].tolist()
            rows.append((e, objs, rng.uniform(1, 4, 4), rng.uniform(0.6, 1.2, 4), None, (1, 3)))
    tr = make_traj(rows)
    res = simulate(PROTO, world, tr, APPROACHES, chunk=4)
    m = res.metrics
    assert np.isfinite(m.distance_to_person_m).all() and (m.distance_travelled_m >= 0).all()
    calls = m.calls > 0
    assert (m.calls == m.calls[:, :1]).all()  # the same person calls every approach
    assert (np.isfinite(m.time_to_assist_s) == calls).all()
    assert (m.time_to_assist_s[calls] >= 0).all() and (m.distance_to_person_m >= 0).all()
    assert res.completed.all()


# --------------------------------------------------------------------------- determinism, batching


def test_same_seed_gives_identical_results(world):
    tr = random_trajectories()
    a = simulate(PROTO, world, tr, APPROACHES, chunk=4)
    b = simulate(PROTO, world, tr, APPROACHES, chunk=4)
    for x, y in zip(a.metrics, b.metrics):
        np.testing.assert_array_equal(x, y)
    _, t1 = simulate_trace(PROTO, world, tr, 0, APPROACHES, seed=1)
    _, t2 = simulate_trace(PROTO, world, tr, 0, APPROACHES, seed=2)
    walking = t1.observation.speed > 0
    assert walking.any()
    assert not np.allclose(t1.observation.theta[walking], t2.observation.theta[walking])


def test_batched_equals_one_by_one(world):
    tr = random_trajectories()
    batched = simulate(PROTO, world, tr, APPROACHES, chunk=4)
    for i in range(len(tr.env)):
        one, _ = simulate_trace(PROTO, world, tr, i, APPROACHES)
        for x, y in zip(batched.metrics, one.metrics):
            np.testing.assert_allclose(x[i], y, rtol=1e-5, atol=1e-5)
        assert batched.duration_s[i] == pytest.approx(float(one.duration_s), abs=1e-5)


# --------------------------------------------------------------------------- figures


def test_figures_from_one_trajectory(world, tmp_path):
    from jaxplace.core.belief import significance_stats
    from jaxplace.core.params import Params
    from jaxplace.core.planner import default_model, plan_states
    from jaxplace.evaluation.spread import belief_std_curve
    from jaxplace.plots import simulation as figures
    from jaxplace.sim.world import env_world, scene

    tr = random_trajectories()
    i = 4  # a trajectory in the flat
    model = default_model()
    _, trace = simulate_trace(PROTO, world, tr, i, APPROACHES, model)
    # Fig. 2 by hand from the observations the closed loop recorded at its updates
    we = env_world(world, int(tr.env[i]))
    obs = trace.observation
    p = plan_states(Params().as_arrays(), scene(we), we.fields, model, obs, 8)
    dist = np.asarray(we.fields.dist)[:, obs.cell[:, 0], obs.cell[:, 1]].T  # [U, K]
    reach = np.isfinite(dist) & np.asarray(we.obj_valid)[None, :]
    stds = np.array(
        [np.asarray(significance_stats(p.belief[u], jnp.asarray(reach[u]))[1]) for u in range(len(obs.cell))]
    )
    ok = trace.active[::5] & np.asarray(p.valid)
    got = belief_std_curve(PROTO, world, tr, model, n_max=8, index=[i])
    np.testing.assert_allclose(got, stds[ok].mean(axis=0), rtol=1e-5, atol=1e-7)
    assert got[0] > 0
    env = (corridor_env(), flat_env())[int(tr.env[i])]
    assert figures.plot_belief_std(got, tmp_path / "fig2.png").stat().st_size > 0
    assert figures.plot_trajectory(env, trace, APPROACHES, tmp_path / "fig4.png").stat().st_size > 0
    assert figures.animate_trajectory(env, trace, APPROACHES, tmp_path / "a.gif", max_frames=4).stat().st_size > 0
