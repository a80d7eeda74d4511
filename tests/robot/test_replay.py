"""Replaying ROS 2 bags without ROS (``robot.bag``, ``robot.replay``, ``jaxplace
replay``) and the ROS 2 node (``jaxplace.ros``): with smoothing and hysteresis off a
replay gives the batched planner's targets at every update, from sqlite3 and MCAP
bags; the goal bag holds a ``PoseStamped`` in ``map`` at every new goal; hysteresis
bounds the goal rate; spencer and PoseArray tracks read as documented; a message in
another frame is refused unless a transform is given; bad bags are one line; the
node without rclpy is one line, and with a stand-in for rclpy it turns messages into
goals.

The bags are written here with ``rosbags``; the environment is the built-in
apartment (15 objects, the package's default) moved to a non-zero origin, so that
every conversion between the map frame and the grid is exercised.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import types
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from jaxplace.base.frame import centre_of, theta_of_yaw
from jaxplace.cli import main
from jaxplace.core.candidates import prune
from jaxplace.core.params import Params
from jaxplace.core.planner import default_model, make_observation, plan_states, prepare
from jaxplace.envs import load_builtin
from jaxplace.formats.environment import to_scene
from jaxplace.robot import bag as bags
from jaxplace.robot import ros_messages as rm
from jaxplace.robot.perception import PerceptionSettings, track_events
from jaxplace.robot.track import TrackSample

ROOT = Path(__file__).resolve().parents[2]
#: Smoothing and hysteresis off (tests/robot/test_online.py's RAW), as --set items.
RAW = ["--set", "track_window=0.001", "--set", "heading_min_speed=0", "--set", "goal_margin=0", "--set", "goal_interval=0"]
T0 = 1_700_000_000 * 10**9  # ns
DT = 100_000_000  # ns: 10 Hz


@pytest.fixture(scope="module")
def env():
    e = load_builtin("apartment")
    return type(e)(**{**e.__dict__, "origin": (-3.0, 12.5)})


@pytest.fixture(scope="module")
def env_file(env, tmp_path_factory):
    path = tmp_path_factory.mktemp("env") / "apartment.json"
    path.write_text(json.dumps(env.to_json()))
    return str(path)


@pytest.fixture(scope="module")
def store():
    return bags.typestore()


# --------------------------------------------------------------------------- messages and bags


def header(store, ns: int, frame: str = "map"):
    T = store.types
    return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](ns // 10**9, ns % 10**9), frame)


def point(store, x, y):
    return store.types["geometry_msgs/msg/Point"](float(x), float(y), 0.0)


def pose(store, x, y, yaw=0.0):
    T = store.types
    q = rm.quaternion_of_yaw(yaw)
    return T["geometry_msgs/msg/Pose"](point(store, x, y), T["geometry_msgs/msg/Quaternion"](*q))


def people(store, ns, persons, frame="map"):
    """persons: (name, x, y, vx, vy)."""
    T = store.types
    ps = [T["people_msgs/msg/Person"](n, point(store, x, y), point(store, vx, vy), 1.0, [], []) for n, x, y, vx, vy in persons]
    return T["people_msgs/msg/People"](header(store, ns, frame), ps)


def spencer(store, ns, tracks, frame="map"):
    """tracks: (id, x, y, yaw, yaw_var, vx, vy)."""
    T = store.types
    out = []
    for tid, x, y, yaw, var, vx, vy in tracks:
        cov = np.zeros(36)
        cov[35] = var
        pwc = T["geometry_msgs/msg/PoseWithCovariance"](pose(store, x, y, yaw), cov)
        lin = T["geometry_msgs/msg/Vector3"](float(vx), float(vy), 0.0)
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            T["geometry_msgs/msg/Twist"](lin, T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0)), np.zeros(36)
        )
        age = T["builtin_interfaces/msg/Duration"](1, 0)
        out.append(T["spencer_tracking_msgs/msg/TrackedPerson"](tid, False, True, tid, age, pwc, twist))
    return T["spencer_tracking_msgs/msg/TrackedPersons"](header(store, ns, frame), out)


def write_bag(path: Path, store, messages, storage: str = "sqlite3") -> Path:
    """messages: (topic, msgtype, record ns, message) in the order written."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(path, version=9, storage_plugin=StoragePlugin[storage.upper()]) as w:
        conns = {}
        for topic, msgtype, ns, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], ns, bytes(store.serialize_cdr(msg, msgtype)))
    return path


def grid_path(free, a, b):
    prev, q = {a: None}, deque([a])
    while q:
        c = q.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (c[0] + dr, c[1] + dc)
            if 0 <= n[0] < free.shape[0] and 0 <= n[1] < free.shape[1] and free[n] and n not in prev:
                prev[n] = c
                q.append(n)
    out, c = [], b
    while c is not None:
        out.append(c)
        c = prev[c]
    return out[::-1]


def standing(env, k):
    free = np.argwhere(env.free)
    return tuple(int(v) for v in free[int(np.argmin(np.hypot(*(free - env.obj_cell[k]).T)))])


def walk(env, visits, seed=0):
    """(cells, xy, v, arrivals): a person walking cell by cell between the objects
    ``visits`` (0.1 s a cell, 0.8 s standing at each, fidgeting), each sample off its
    cell's centre by at most 0.06 m (never near a border), a non-zero velocity."""
    rng = np.random.default_rng(seed)
    cells, arrivals = [], []
    for a, b in zip(visits, visits[1:]):
        arrivals.append((len(cells), a))
        cells += [standing(env, a)] * 8
        cells += grid_path(env.free, standing(env, a), standing(env, b))[1:]
    arrivals.append((len(cells), visits[-1]))
    cells += [standing(env, visits[-1])] * 8
    centres = np.array([centre_of(env.frame, r, c) for r, c in cells])
    xy = centres + rng.uniform(-0.06, 0.06, centres.shape)
    v = np.diff(centres, axis=0, append=centres[-1:]) / 0.1
    v = np.where(np.hypot(*v.T)[:, None] > 0, v, rng.normal(0, 0.05, v.shape) + 0.02)
    return cells, xy, v, arrivals


@pytest.fixture(scope="module")
def walk_bag(env, store, tmp_path_factory):
    """Bags (sqlite3, MCAP) of a walk: person "3" walking, person "1" standing by,
    events on a String topic, the robot's pose at 2 Hz on PoseStamped; two track
    messages recorded out of stamp order. Returns the paths and what the reference
    needs."""
    cells, xy, v, arrivals = walk(env, [0, 5, 9, 12])
    n = len(cells)
    by = centre_of(env.frame, *standing(env, 13))
    robot_cells = [standing(env, k) for k in (3, 6, 10)]
    msgs, robot_at, last = [], [], []
    events = dict(arrivals)
    obj, rc = -1, None
    for i in range(n):
        ns = T0 + i * DT
        if i % 5 == 0:
            rc = robot_cells[(i // 5) % 3]
            msgs.append(("/robot_pose", "geometry_msgs/msg/PoseStamped", ns - 1,
                         store.types["geometry_msgs/msg/PoseStamped"](header(store, ns - 1), pose(store, *centre_of(env.frame, *rc)))))  # fmt: skip
        if i in events:
            obj = events[i]
            msgs.append(("/events", "std_msgs/msg/String", ns, store.types["std_msgs/msg/String"](env.obj_name[obj])))
        msgs.append(("/people", "people_msgs/msg/People", ns,
                     people(store, ns, [("3", *xy[i], *v[i]), ("1", by[0], by[1], 0.01, 0.0)])))  # fmt: skip
        robot_at.append(rc)
        last.append(obj)
    # two track messages recorded out of their stamps' order (the replay goes by header stamps)
    tracks = [k for k, m in enumerate(msgs) if m[0] == "/people"]
    a, b = tracks[20], tracks[21]
    msgs[a], msgs[b] = (*msgs[a][:2], msgs[b][2] + 1, msgs[a][3]), (*msgs[b][:2], msgs[a][2], msgs[b][3])
    root = tmp_path_factory.mktemp("walk")
    paths = {s: write_bag(root / s, store, msgs, s) for s in ("sqlite3", "mcap")}
    return {"paths": paths, "cells": cells, "v": v, "robot": robot_at, "last": last, "n": n}


def reference_targets(env, ref):
    scene = to_scene(env)
    fields = prepare(scene)
    model = default_model()
    v = ref["v"]
    thetas = np.array([theta_of_yaw(math.atan2(vy, vx)) for vx, vy in v], np.float32)
    speeds = np.hypot(v[:, 0], v[:, 1]).astype(np.float32)
    obs = make_observation(np.array(ref["cells"]), thetas, speeds, np.array(ref["last"]), -1, ref["robot"][0])
    obs = obs._replace(robot_cell=np.array(ref["robot"], np.int32), last_class=np.full(ref["n"], -1, np.int32))
    out = plan_states(Params().as_arrays(), scene, fields, model, obs, candidates=prune(scene, fields, model))
    return [tuple(int(x) for x in t) for t in np.asarray(out.target)]


def rows(out: Path):
    import csv

    with open(out / "updates.csv", newline="") as f:
        return list(csv.DictReader(f))


def replay(capsys, *argv):
    rc = main(["replay", *map(str, argv), "--quiet"])
    return rc, capsys.readouterr()


# --------------------------------------------------------------------------- the replay


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_without_smoothing_and_hysteresis_a_replay_gives_the_batched_planners_targets(storage, env, env_file, walk_bag, tmp_path, capsys):
    out = tmp_path / "out"
    rc, printed = replay(capsys, walk_bag["paths"][storage], "--env", env_file, "--out", out, "--person-id", "3", *RAW, "--no-animation")
    assert rc == 0, printed.err
    got = rows(out)
    assert len(got) == walk_bag["n"]  # one row per update, one update per track message
    stamps = [float(r["stamp"]) for r in got]
    assert stamps == sorted(stamps) and stamps[0] == pytest.approx(T0 * 1e-9)
    assert {r["track_id"] for r in got} == {"3"} and {r["status"] for r in got} == {"ok"}
    want = reference_targets(env, walk_bag)
    assert [(int(r["target_row"]), int(r["target_col"])) for r in got] == want
    assert [(int(r["goal_row"]), int(r["goal_col"])) for r in got] == want  # no hysteresis: every target is the goal
    names = [env.obj_name[k] if k >= 0 else "" for k in walk_bag["last"]]
    assert [r["last_object"] for r in got] == names
    # the goal bag: the input's storage, a PoseStamped in map at every new goal's stamp
    assert (out / f"goals.{bags.STORAGES[storage]}").is_file()
    sent = bags.read_goals(out)
    new = [i for i, r in enumerate(got) if r["new_goal"] == "1"]
    assert len(new) > 3
    assert [g[1] for g in sent] == [T0 + i * DT for i in new] and [g[0] for g in sent] == [g[1] for g in sent]
    assert {g[2] for g in sent} == {"map"}
    for g, i in zip(sent, new):
        assert g[3:5] == pytest.approx(centre_of(env.frame, *want[i]))
    report = json.loads((out / "report.json").read_text())
    assert report["command"] == "replay" and report["counts"]["goals"] == len(sent) == len(new)
    assert report["topics"]["tracks"]["topic"] == "/people" and report["topics"]["events"]["topic"] == "/events"
    assert report["topics"]["robot"]["type"] == "geometry_msgs/msg/PoseStamped"
    assert report["settings"]["online"]["goal_interval"] == 0.0 and report["person_id"] == 3


def test_hysteresis_bounds_the_goal_rate_and_the_animation_has_its_frames(env_file, walk_bag, tmp_path, capsys):
    raw, slow = tmp_path / "raw", tmp_path / "slow"
    assert replay(capsys, walk_bag["paths"]["sqlite3"], "--env", env_file, "--out", raw, "--person-id", "3", *RAW, "--no-animation")[0] == 0
    rc, printed = replay(capsys, walk_bag["paths"]["sqlite3"], "--env", env_file, "--out", slow, "--person-id", "3", "--set", "goal_interval=2.5",
                         "--storage", "mcap", "--max-frames", "7")  # fmt: skip
    assert rc == 0, printed.err
    sent = [g[1] * 1e-9 for g in bags.read_goals(slow)]
    assert 2 <= len(sent) < len(bags.read_goals(raw))
    assert min(np.diff(sent)) >= 2.5 - 1e-3
    assert (slow / "goals.mcap").is_file() and not (slow / "goals.db3").is_file()
    from PIL import Image

    with Image.open(slow / "replay.gif") as gif:
        assert gif.n_frames == 7


def test_spencer_and_pose_array_tracks_read_as_documented(store, tmp_path):
    ns = T0 + 5 * DT
    msg = spencer(store, ns, [(7, 1.0, 2.0, 0.7, 0.04, 0.3, -0.2), (9, 3.0, 4.0, 1.2, 99999.0, 0.0, 0.0)])
    arr = store.types["geometry_msgs/msg/PoseArray"](header(store, 0), [pose(store, 1.5, 2.5), pose(store, 5.0, 6.0, 1.0)])
    odom = store.types["nav_msgs/msg/Odometry"](
        header(store, ns), "base_link",
        store.types["geometry_msgs/msg/PoseWithCovariance"](pose(store, 0.5, 0.25, -0.3), np.zeros(36)),
        store.types["geometry_msgs/msg/TwistWithCovariance"](store.types["geometry_msgs/msg/Twist"](
            store.types["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0), store.types["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0)), np.zeros(36)),
    )  # fmt: skip
    a = write_bag(tmp_path / "spencer", store, [("/tracks", "spencer_tracking_msgs/msg/TrackedPersons", ns, msg),
                                                ("/odom", "nav_msgs/msg/Odometry", ns, odom)], "mcap")  # fmt: skip
    b = write_bag(tmp_path / "legs", store, [("/leg_tracker", "geometry_msgs/msg/PoseArray", ns, arr)])
    rec = bags.read_bag(a)
    assert rec.storage == "mcap" and set(rec.topics) == {"tracks", "robot"}  # found by type
    (m,) = rec.recording.tracks
    s7, s9 = m.samples
    assert m.stamp_ns == ns and m.stamp == pytest.approx(ns * 1e-9)
    assert (s7.track_id, s7.x, s7.y) == (7, 1.0, 2.0) and (s7.vx, s7.vy) == pytest.approx((0.3, -0.2))
    assert s7.yaw == pytest.approx(0.7) and s7.yaw_var == pytest.approx(0.04)
    assert s9.track_id == 9 and math.isnan(s9.yaw) and s9.yaw_var == math.inf  # 99999: unknown orientation
    (p,) = rec.recording.poses
    assert (p.x, p.y, p.yaw) == pytest.approx((0.5, 0.25, -0.3))
    (m,) = bags.read_bag(b).recording.tracks
    assert m.stamp_ns == ns  # unstamped (0): the time it was recorded
    assert [(s.track_id, s.x, s.y) for s in m.samples] == [(0, 1.5, 2.5), (1, 5.0, 6.0)]
    assert all(math.isnan(s.vx) and math.isnan(s.vy) and math.isnan(s.yaw) and s.yaw_var == math.inf for s in m.samples)


def test_a_message_in_another_frame_is_refused_unless_a_transform_is_given(env, env_file, store, tmp_path, capsys):
    tf = rm.Transform2D(1.0, -2.0, 0.5)
    inverse = rm.Transform2D(*rm.Transform2D(0.0, 0.0, -tf.yaw).point(-tf.x, -tf.y), -tf.yaw)
    want = [centre_of(env.frame, *standing(env, k)) for k in (2, 7, 11)]  # map-frame points on the map
    msgs = []
    for i, (x, y) in enumerate(want):
        ox, oy = inverse.point(x, y)
        ns = T0 + i * DT
        msgs.append(("/tracks", "spencer_tracking_msgs/msg/TrackedPersons", ns,
                     spencer(store, ns, [(4, ox, oy, 0.2, 0.01, 0.5, 0.1)], frame="odom")))  # fmt: skip
    path = write_bag(tmp_path / "odom", store, msgs)
    out = tmp_path / "out"
    rc, printed = replay(capsys, path, "--env", env_file, "--out", out, "--no-animation")
    assert rc == 2 and printed.out == "" and len(printed.err.strip().splitlines()) == 1
    assert "'/tracks'" in printed.err and "'odom'" in printed.err and "--transform" in printed.err
    assert not out.exists()
    rc, printed = replay(capsys, path, "--env", env_file, "--out", out, "--no-animation", *RAW, "--transform", *tf)
    assert rc == 0, printed.err
    got = rows(out)
    for r, (x, y) in zip(got, want):
        assert (float(r["person_x"]), float(r["person_y"])) == pytest.approx((x, y), abs=1e-4)
        assert float(r["person_yaw"]) == pytest.approx(math.atan2(0.1, 0.5) + 0.5, abs=1e-4)  # the velocity, rotated
    report = json.loads((out / "report.json").read_text())
    assert report["transform"] == {"x": 1.0, "y": -2.0, "yaw": 0.5, "frame": "odom", "to": "map"}
    assert report["topics"]["events"]["source"] == "dwell" and report["topics"]["robot"] is None


def test_track_events_one_per_stay_at_the_stamp_the_dwell_is_reached():
    objects = np.array([[0.0, 0.0], [5.0, 0.0]])
    samples = [TrackSample(10.0 + 0.5 * i, 0.2, 0.1) for i in range(6)]  # 2.5 s at object 0
    samples += [TrackSample(13.0 + 0.5 * i, 2.5, 0.0) for i in range(4)]  # away
    samples += [TrackSample(15.0 + 0.5 * i, 5.3, 0.0) for i in range(3)]  # 1 s at object 1: too short
    samples += [TrackSample(10.0 + 0.5 * i, 5.1, 0.0, track_id=2) for i in range(5)]  # another person at object 1
    got = track_events(samples, objects, PerceptionSettings(event_radius=0.5, event_dwell=2.0))
    assert [(e.stamp, e.object, e.track_id) for e in got] == [(12.0, 0, 0), (12.0, 1, 2)]


@pytest.mark.parametrize("case", ["missing", "not_a_bag", "unknown_storage", "missing_topic", "wrong_type", "unknown_object"])
def test_bad_bags_are_one_line_exit_2_and_nothing_written(case, env_file, walk_bag, store, tmp_path, capsys):
    bag = tmp_path / "bag"
    extra = []
    if case == "not_a_bag":
        bag.mkdir()
        (bag / "notes.txt").write_text("hello")
    elif case == "unknown_storage":
        src = walk_bag["paths"]["sqlite3"]
        bag.mkdir()
        for f in src.iterdir():
            (bag / f.name).write_bytes(f.read_bytes())
        meta = (bag / "metadata.yaml").read_text()
        (bag / "metadata.yaml").write_text(meta.replace("storage_identifier: sqlite3", "storage_identifier: rocksdb"))
    elif case in ("missing_topic", "wrong_type"):
        bag = walk_bag["paths"]["mcap"]
        extra = ["--tracks", "/nope" if case == "missing_topic" else "/events"]
    elif case == "unknown_object":
        ns = T0
        write_bag(bag, store, [("/people", "people_msgs/msg/People", ns, people(store, ns, [("1", 1.0, 14.0, 0.1, 0.0)])),
                               ("/events", "std_msgs/msg/String", ns, store.types["std_msgs/msg/String"]("piano"))])  # fmt: skip
    out = tmp_path / "out"
    rc, printed = replay(capsys, bag, "--env", env_file, "--out", out, "--no-animation", *extra)
    assert rc == 2 and printed.out == ""
    lines = printed.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxplace: error: "), printed.err
    expect = {"missing": "no such bag", "not_a_bag": "no metadata.yaml", "unknown_storage": "rocksdb",
              "missing_topic": "no topic '/nope'", "wrong_type": "std_msgs/msg/String", "unknown_object": "piano"}  # fmt: skip
    assert expect[case] in lines[0]
    assert not out.exists() and not Path(f"{out}.lock").exists()


# --------------------------------------------------------------------------- the ROS 2 node


def test_without_rclpy_the_node_is_the_one_documented_line(monkeypatch, capsys):
    import jaxplace.ros as ros

    monkeypatch.setitem(sys.modules, "rclpy", None)  # import rclpy raises ImportError
    assert ros.main([]) == 2
    printed = capsys.readouterr()
    assert printed.err == ros.ROS_MISSING + "\n" and printed.out == ""
    with pytest.raises(ros.RosUnavailable) as e:
        ros.PlacementNode()
    assert str(e.value) == ros.ROS_MISSING
    assert ros.ROS_MISSING in (ROOT / "docs" / "replay.md").read_text()
    code = "import sys, runpy; sys.modules['rclpy'] = None; runpy.run_module('jaxplace.ros', run_name='__main__')"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr == ros.ROS_MISSING + "\n" and done.stdout == ""


class _Msg(types.SimpleNamespace):
    """A stand-in for a ROS message class: nested fields made on first use."""

    def __getattr__(self, name):
        value = _Msg()
        setattr(self, name, value)
        return value


def test_the_node_turns_track_messages_into_goals(env, env_file, monkeypatch):
    """A stand-in for rclpy and the message packages: the node subscribes to its
    topics and publishes the planner's goals as PoseStamped in map."""
    import jaxplace.ros as ros

    published, subs = [], {}

    class Node:
        def declare_parameter(self, name, value):
            return types.SimpleNamespace(value=value)

        def create_subscription(self, cls, topic, callback, depth):
            subs[topic] = (cls, callback)

        def create_publisher(self, cls, topic, depth):
            return types.SimpleNamespace(publish=lambda m: published.append((topic, m)))

        def get_logger(self):
            return types.SimpleNamespace(info=lambda *a: None, warning=lambda *a: None)

        def get_clock(self):
            return types.SimpleNamespace(now=lambda: types.SimpleNamespace(nanoseconds=T0))

    fake = {"rclpy": types.SimpleNamespace(create_node=lambda name: Node())}
    for module, names in {"people_msgs.msg": ["People"], "std_msgs.msg": ["String"], "geometry_msgs.msg": ["PoseStamped"]}.items():
        fake[module.split(".")[0]] = types.SimpleNamespace()
        fake[module] = types.SimpleNamespace(**{n: _Msg for n in names})
    for name, module in fake.items():
        monkeypatch.setitem(sys.modules, name, module)
    node = ros.PlacementNode(parameter_overrides={"env": env_file, "robot_topic": "", **{"track_window": 1e-3, "heading_min_speed": 0.0}})
    assert set(subs) == {"/people", "/jaxplace/events"}
    subs["/jaxplace/events"][1](types.SimpleNamespace(data=env.obj_name[4]))
    x, y = centre_of(env.frame, *standing(env, 9))
    msg = types.SimpleNamespace(
        header=types.SimpleNamespace(stamp=types.SimpleNamespace(sec=1_700_000_000, nanosec=5), frame_id="map"),
        people=[types.SimpleNamespace(name="2", position=types.SimpleNamespace(x=x, y=y), velocity=types.SimpleNamespace(x=0.4, y=0.0))],
    )
    subs["/people"][1](msg)
    u = node.last_update
    assert u.status == "ok" and u.last_object == 4 and u.track_id == 2 and u.new_goal
    ((topic, goal),) = published
    assert topic == "/jaxplace/goal" and goal.header.frame_id == "map"
    assert (goal.header.stamp.sec, goal.header.stamp.nanosec) == (1_700_000_000, 5)
    assert (goal.pose.position.x, goal.pose.position.y) == pytest.approx(u.goal_pose[:2])
    assert 2 * math.atan2(goal.pose.orientation.z, goal.pose.orientation.w) == pytest.approx(u.goal_pose[2])
    msg.header.frame_id = "odom"  # another frame: dropped, no update
    msg.header.stamp.sec += 1
    assert node.on_tracks(msg) is None and len(published) == 1
