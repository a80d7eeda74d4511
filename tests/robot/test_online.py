"""The online planner (``robot.online.Planner``): with smoothing and hysteresis off it
gives the batched planner's targets on the same observations; the goal policy bounds
the rate and the margin; the smoothing, the lost track and the choice among tracks
behave as documented; one state and one observation give one answer; 1,000 calls
compile once."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxplace.base.entry import traces
from jaxplace.base.frame import centre_of, theta_of_yaw
from jaxplace.core.candidates import prune
from jaxplace.core.params import Params
from jaxplace.core.planner import default_model, make_observation, plan_states, prepare
from jaxplace.envs import load_builtin
from jaxplace.formats.environment import to_scene
from jaxplace.robot.online import MAX_TRACK_SAMPLES, OnlineSettings, Planner, online_step
from jaxplace.robot.track import Interaction, TrackSample

#: Smoothing and hysteresis off: the newest sample as it is, every target a goal.
RAW = {"track_window": 1e-3, "heading_min_speed": 0.0, "goal_margin": 0.0, "goal_interval": 0.0}


@pytest.fixture(scope="module")
def env():
    e = load_builtin("apartment")
    return type(e)(**{**e.__dict__, "origin": (-3.0, 12.5)})  # a non-zero origin: poses are in the map frame


@pytest.fixture(scope="module")
def planner(env):
    return Planner(env)


@pytest.fixture
def fresh(planner):
    planner.reset()
    planner.settings = None
    planner.person_id = None
    return planner


def walk(env, n: int, seed: int = 0, dt: float = 0.1):
    """Samples of a person at random free cells, with random velocities and yaws."""
    rng = np.random.default_rng(seed)
    free = np.argwhere(env.free)
    cells = free[rng.integers(0, len(free), n)]
    out = []
    for i, (r, c) in enumerate(cells):
        x, y = centre_of(env.frame, r, c)
        v = rng.normal(0, 0.8, 2)
        out.append(TrackSample(1000.0 + i * dt, x, y, v[0], v[1], rng.uniform(-3, 3), 0.05, 3))
    return out


def test_without_smoothing_and_hysteresis_the_goals_are_the_batched_planners_targets(env, fresh):
    fresh.settings = RAW
    samples = walk(env, 40)
    robot = centre_of(env.frame, *env.obj_cell[0])
    events = {5: 3, 17: 8, 30: 1}
    got, cells, thetas, speeds, last = [], [], [], [], []
    obj = -1
    for i, s in enumerate(samples):
        ev = [Interaction(s.stamp, events[i], s.track_id)] if i in events else []
        obj = events.get(i, obj)
        u = fresh.update(s, robot_pose=robot, events=ev)
        got.append(u.goal)
        r, c = np.floor(np.array([env.shape[0] - (s.y - env.origin[1]) / env.resolution, (s.x - env.origin[0]) / env.resolution]))
        cells.append((int(r), int(c)))
        thetas.append(theta_of_yaw(math.atan2(s.vy, s.vx)))
        speeds.append(math.hypot(s.vx, s.vy))
        last.append(obj)
        assert u.status == "ok" and u.last_object == obj
    scene = to_scene(env)
    fields = prepare(scene)
    model = default_model()
    robot_cell = tuple(int(x) for x in env.obj_cell[0])
    obs = make_observation(np.array(cells), np.array(thetas, np.float32), np.array(speeds, np.float32), np.array(last), -1, robot_cell)
    obs = obs._replace(robot_cell=np.broadcast_to(np.array(robot_cell, np.int32), (len(cells), 2)), last_class=np.full(len(cells), -1, np.int32))
    ref = plan_states(Params().as_arrays(), scene, fields, model, obs, candidates=prune(scene, fields, model))
    assert [tuple(int(v) for v in t) for t in np.asarray(ref.target)] == got


def test_the_goal_changes_at_most_once_per_goal_interval_and_only_by_the_margin(env, fresh):
    fresh.settings = {"goal_interval": 1.0, "goal_margin": 0.5, "track_window": 1e-3}
    sent, held_back, goal, since = [], 0, None, -math.inf
    for s in walk(env, 120, seed=1):
        u = fresh.update(s, robot_pose=centre_of(env.frame, *env.obj_cell[0]), with_utility=True)
        held = 0.0 if goal is None else float(u.utility_map[goal])  # U at the held goal, this call's belief
        if u.new_goal:
            assert goal is None or u.utility >= 1.5 * held * (1 - 1e-6)
            assert u.goal == u.target and u.stamp - since >= 1.0 - 1e-4
            sent.append(u.stamp)
            goal, since = u.goal, u.stamp
        else:
            assert u.goal == goal
            if u.target != goal and u.stamp - since >= 1.0 + 1e-3:  # float32 stamps on the device
                assert u.utility < 1.5 * held * (1 + 1e-6)  # the margin held it back
                held_back += 1
    assert len(sent) >= 3 and held_back > 0


def test_smoothing_fits_the_track_and_takes_the_heading_as_documented(env, fresh):
    fresh.settings = {"track_window": 1.0, "heading_min_speed": 0.3}
    x0, y0 = centre_of(env.frame, *env.obj_cell[2])
    vx, vy = 0.3, -0.4  # 0.5 m/s, no velocity given: the fit's slope
    for i in range(15):
        t = 50.0 + 0.1 * i
        u = fresh.update(TrackSample(t, x0 + vx * 0.1 * i, y0 + vy * 0.1 * i))
    x, y, yaw, speed = u.person
    assert x == pytest.approx(x0 + vx * 1.4, abs=1e-3) and y == pytest.approx(y0 + vy * 1.4, abs=1e-3)
    assert speed == pytest.approx(0.5, rel=1e-3) and yaw == pytest.approx(math.atan2(vy, vx), abs=1e-3)
    # standing still: the orientation whose variance is finite, then the last heading
    t += 2.0
    u = fresh.update(TrackSample(t, x, y, 0.0, 0.0, 1.0, 0.01))
    assert u.person[3] == pytest.approx(0.0, abs=1e-6) and u.person[2] == pytest.approx(1.0, abs=1e-5)
    u = fresh.update(TrackSample(t + 0.1, x, y, 0.0, 0.0, -2.0, math.inf))  # variance unknown: not used
    assert u.person[2] == pytest.approx(1.0, abs=1e-5)


def test_a_lost_track_holds_the_goal_and_a_new_sample_starts_afresh(env, fresh):
    fresh.settings = {"track_lost_after": 2.0}
    samples = walk(env, 5, seed=2)
    for s in samples:
        u = fresh.update(s)
    assert u.goal is not None and u.status == "ok"
    u = fresh.update(None, stamp=samples[-1].stamp + 1.5)
    assert u.status == "ok"  # not lost yet: planned from the last smoothed state (the goal may move)
    goal = u.goal
    u = fresh.update(None, stamp=samples[-1].stamp + 2.5)
    assert u.status == "lost" and u.goal == goal and not u.new_goal
    back = walk(env, 1, seed=3)[0]._replace(stamp=samples[-1].stamp + 10.0, vx=math.nan, vy=math.nan)
    u = fresh.update(back)
    assert u.status == "ok" and u.person[:2] == pytest.approx((back.x, back.y)) and u.person[3] == 0.0  # old samples dropped


def test_before_any_sample_there_is_no_goal(fresh):
    u = fresh.update(None, stamp=5.0)
    assert u.status == "no_track" and u.goal is None and u.person is None and len(u.path) == 0


def test_one_person_is_followed_among_several_tracks(env, fresh):
    a, b = walk(env, 2, seed=4)
    a, b = a._replace(track_id=5), b._replace(track_id=2, stamp=a.stamp)
    assert fresh.update([a, b]).track_id == 2  # the lowest id first
    assert fresh.update([a._replace(stamp=a.stamp + 0.1), b._replace(stamp=a.stamp + 0.1)]).track_id == 2  # the last one continues
    c = b._replace(track_id=9, stamp=a.stamp + 0.2, x=b.x + 0.1)
    assert fresh.update([a._replace(stamp=a.stamp + 0.2), c]).track_id == 9  # b gone: the nearest to its last position
    fresh.reset()
    fresh.person_id = 5
    u = fresh.update([b, a])
    assert u.track_id == 5 and u.person[:2] == pytest.approx((a.x, a.y))
    assert fresh.update([b._replace(stamp=a.stamp + 1)]).status == "ok"  # the person unseen: no sample of theirs
    assert fresh.update([b._replace(stamp=a.stamp + 9)]).status == "lost"


def test_interactions_by_name_and_only_of_the_followed_person(env, fresh):
    s = walk(env, 2, seed=5)
    name = env.obj_name[4]
    assert name
    u = fresh.update(s[0], events=[Interaction(s[0].stamp, name, s[0].track_id)])
    assert u.last_object == 4
    u = fresh.update(s[1], events=[Interaction(s[1].stamp, 6, s[1].track_id + 1)])
    assert u.last_object == 4
    with pytest.raises(Exception, match="no object named"):
        fresh.update(s[1]._replace(stamp=s[1].stamp + 1), events=[Interaction(s[1].stamp, "no such thing", s[1].track_id)])


def test_one_state_and_one_observation_give_one_answer(env, fresh):
    for s in walk(env, 8, seed=6):
        fresh.update(s, robot_pose=(1.0, 14.0))
    snap = fresh.snapshot()
    nxt = walk(env, 9, seed=6)[-1]._replace(stamp=snap[2] + fresh.epoch + 0.1)
    first = fresh.update(nxt, robot_pose=(1.0, 14.0), with_utility=True)
    fresh.restore(snap)
    second = fresh.update(nxt, robot_pose=(1.0, 14.0), with_utility=True)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(np.asarray(a, dtype=object), np.asarray(b, dtype=object))
    assert first.utility_map.shape == env.shape and first.utility_map.max() == pytest.approx(first.utility, rel=1e-5)


def test_a_thousand_calls_compile_once(env, fresh):
    fresh.update(walk(env, 1, seed=7)[0])  # compiled here (or earlier in this module)
    before = traces(online_step)
    for i, s in enumerate(walk(env, 1000, seed=8)):
        fresh.settings = {"goal_margin": 0.1 + 0.001 * i} if i % 100 == 0 else fresh.settings
        fresh.update(s, robot_pose=None if i % 2 else (1.0, 14.0), events=[Interaction(s.stamp, i % env.num_objects, s.track_id)] if i % 7 == 0 else ())
    assert traces(online_step) == before


def test_the_path_leads_from_the_robot_to_the_goal(env, fresh):
    u = fresh.update(walk(env, 1, seed=9)[0], robot_pose=centre_of(env.frame, *env.obj_cell[3]))
    assert u.path_complete and tuple(u.path[0]) == tuple(env.obj_cell[3]) and tuple(u.path[-1]) == u.goal
    steps = np.abs(np.diff(u.path, axis=0))
    assert (steps.max(axis=1) == 1).all() and env.free[u.path[:, 0], u.path[:, 1]].all()
    assert u.goal_pose[:2] == pytest.approx(centre_of(env.frame, *u.goal))


def test_bad_input_is_refused(env, fresh):
    s = walk(env, 2, seed=10)
    fresh.update(s[1])
    with pytest.raises(ValueError, match="older"):
        fresh.update(s[0])
    with pytest.raises(ValueError, match="sample.x must be finite"):
        fresh.update(s[1]._replace(x=math.nan, stamp=s[1].stamp + 1))
    with pytest.raises(ValueError, match="give a stamp"):
        fresh.update(None)
    with pytest.raises(ValueError, match="unknown online setting"):
        fresh.settings = {"goal_marg": 1.0}
    with pytest.raises(ValueError, match="goal_margin: must be >= 0"):
        fresh.settings = {"goal_margin": -1.0}
    assert MAX_TRACK_SAMPLES >= 16 and OnlineSettings()._fields


def test_the_planner_example_of_the_robot_page_runs():
    import re

    from tests.fixtures import ROOT

    text = (ROOT / "docs" / "robot.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "jp.Planner" in b]
    assert len(blocks) == 1
    names: dict = {}
    exec(compile(blocks[0], "docs/robot.md", "exec"), names)
    u = names["u"]
    assert u.status == "ok" and u.new_goal and u.goal is not None and u.last_object >= 0 and len(u.path) > 1


def test_a_robot_where_no_object_is_reachable_is_cut_off_and_stays(env, fresh):
    """A free cell walled in on its own (same shapes as the apartment: the compiled
    programs are shared): the robot there keeps to its part of the free space, where
    no cell helps; the update says so (``robot_cut_off``) instead of a silent ``ok``."""
    from dataclasses import replace

    from jaxplace.base import grid

    blocked = ~np.pad(env.free, 1)
    walled = blocked[1:-1, 1:-1] & blocked[:-2, 1:-1] & blocked[2:, 1:-1] & blocked[1:-1, :-2] & blocked[1:-1, 2:]
    r, c = (int(v) for v in np.argwhere(walled)[0])
    free = env.free.copy()
    free[r, c] = True
    assert grid.component_of(free, (r, c)).sum() == 1
    cut = Planner(replace(env, free=free))
    person = walk(env, 1)[0]
    u = cut.update(person, (*centre_of(env.frame, r, c), 0.0))
    assert u.status == "robot_cut_off" and u.utility == 0.0 and u.goal == (r, c)
    free_cell = np.argwhere(env.free)[0]
    assert fresh.update(person, (*centre_of(env.frame, *free_cell), 0.0)).status == "ok"
