"""Write a ROS 2 bag of a person walking between the objects of an environment:
``examples/robot/walk`` (the bag docs/replay.md replays) and the benchmark's
one-hour bag (``experiments/bench_replay.py``).

The person walks from object to object of the built-in ``apartment`` (the
package's default environment, shipped with it, so ``--env apartment`` works from
any folder) along shortest 4-connected grid paths at ``speed``, stays ``dwell``
seconds at each object (standing, fidgeting at a few cm/s), and the tracker
reports them at ``rate`` Hz with position noise of a few centimetres (kept inside
the true cell). Topics, all in the ``map`` frame:

* ``/people``: ``people_msgs/msg/People``, one person named ``"1"`` with position
  and velocity;
* ``/jaxplace/events``: ``std_msgs/msg/String``, the object's name when the person
  reaches it;
* ``/amcl_pose``: ``geometry_msgs/msg/PoseWithCovarianceStamped``, the robot
  standing at the flat's entrance, at 1 Hz.

Usage: ``python experiments/make_example_bag.py [--out examples/robot/walk]
[--seconds 40] [--storage sqlite3|mcap] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections import deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxplace.base.frame import centre_of  # noqa: E402
from jaxplace.envs import load_builtin  # noqa: E402
from jaxplace.robot.bag import BAG_VERSION, typestore  # noqa: E402

T0 = 1_700_000_000  # s: the bag's first stamp


def standing_cell(env, k: int) -> tuple[int, int]:
    """The free cell nearest object ``k``'s cell (the object's own, if free)."""
    free = np.argwhere(env.free)
    d = np.hypot(*(free - np.asarray(env.obj_cell[k])).T)
    return tuple(int(v) for v in free[int(np.argmin(d))])


def grid_path(free: np.ndarray, a, b) -> list[tuple[int, int]]:
    """A shortest 4-connected path of free cells from ``a`` to ``b`` (breadth first)."""
    prev = {tuple(a): None}
    q = deque([tuple(a)])
    while q:
        c = q.popleft()
        if c == tuple(b):
            break
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (c[0] + dr, c[1] + dc)
            if 0 <= n[0] < free.shape[0] and 0 <= n[1] < free.shape[1] and free[n] and n not in prev:
                prev[n] = c
                q.append(n)
    out, c = [], tuple(b)
    while c is not None:
        out.append(c)
        c = prev.get(c)
    return out[::-1]


def walk(env, seconds: float, *, rate: float = 10.0, speed: float = 0.8, dwell: float = 3.0, seed: int = 0):
    """``(stamps, xy, v, events)``: samples at ``rate`` Hz for ``seconds`` s and the
    ``(stamp, object)`` of each arrival (module doc)."""
    rng = np.random.default_rng(seed)
    f = env.frame
    k = int(rng.integers(env.num_objects))
    pos = np.array(centre_of(f, *standing_cell(env, k)))
    t, dt = 0.0, 1.0 / rate
    stamps, xy, vel, events = [], [], [], []

    def emit(p, v):
        nonlocal t
        stamps.append(t)
        xy.append(p)
        vel.append(v)
        t = len(stamps) / rate  # counted, not summed: the stamps are exact multiples of 1 / rate

    while t < seconds:
        events.append((t, k))
        for _ in range(int(dwell * rate)):
            emit(pos, rng.normal(0.0, 0.03, 2) + 0.01)
        nxt = int(rng.choice([j for j in range(env.num_objects) if j != k]))
        cells = grid_path(env.free, standing_cell(env, k), standing_cell(env, nxt))
        pts = np.array([centre_of(f, r, c) for r, c in cells])
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(*seg.T)
        along = np.concatenate([[0.0], np.cumsum(lengths)])
        for s in np.arange(0.0, along[-1], speed * dt):
            i = min(int(np.searchsorted(along, s, side="right")) - 1, len(seg) - 1)
            p = pts[i] + seg[i] * (s - along[i]) / lengths[i]
            emit(p, seg[i] / lengths[i] * speed)
        k, pos = nxt, pts[-1]
    keep = np.asarray(stamps) < seconds
    xy = np.asarray(xy)[keep]
    # tracker noise, kept inside the true cell (so the cell of each sample is the walk's)
    row, col = np.floor(f.height - (xy[:, 1] - f.origin_y) / f.resolution), np.floor((xy[:, 0] - f.origin_x) / f.resolution)
    cx, cy = centre_of(f, row, col)
    xy = np.stack([cx, cy], axis=1) + rng.uniform(-0.24, 0.24, xy.shape) * f.resolution
    return np.asarray(stamps)[keep], xy, np.asarray(vel)[keep], [(s, j) for s, j in events if s < seconds]


def write_bag(path, env, seconds: float, *, storage: str = "sqlite3", seed: int = 0, rate: float = 10.0) -> dict:
    """The bag of ``walk`` at ``path`` (a new folder); returns its message counts."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Point, Quat, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
    People, Person = T["people_msgs/msg/People"], T["people_msgs/msg/Person"]
    String = T["std_msgs/msg/String"]
    PWC, PWCS = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/PoseWithCovarianceStamped"]
    stamps, xy, vel, events = walk(env, seconds, rate=rate, seed=seed)
    names = env.obj_name

    def header(s: float):
        ns = T0 * 1_000_000_000 + round(s * 1e9)
        return Header(Time(ns // 1_000_000_000, ns % 1_000_000_000), "map"), ns

    robot = np.array(centre_of(env.frame, *standing_cell(env, 0)))
    with Writer(Path(path), version=BAG_VERSION, storage_plugin=StoragePlugin[storage.upper()]) as w:
        c_people = w.add_connection("/people", "people_msgs/msg/People", typestore=store)
        c_events = w.add_connection("/jaxplace/events", "std_msgs/msg/String", typestore=store)
        c_robot = w.add_connection("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=store)
        ev = 0
        for i, s in enumerate(stamps):
            while ev < len(events) and events[ev][0] <= s:
                _, ns = header(events[ev][0])
                w.write(c_events, ns, bytes(store.serialize_cdr(String(names[events[ev][1]]), "std_msgs/msg/String")))
                ev += 1
            h, ns = header(s)
            if i % round(rate) == 0:
                pose = PWC(Pose(Point(float(robot[0]), float(robot[1]), 0.0), Quat(0.0, 0.0, 0.0, 1.0)), np.zeros(36))
                w.write(c_robot, ns, bytes(store.serialize_cdr(PWCS(h, pose), PWCS.__msgtype__)))
            p = Person("1", Point(float(xy[i, 0]), float(xy[i, 1]), 0.0), Point(float(vel[i, 0]), float(vel[i, 1]), 0.0), 1.0, [], [])
            w.write(c_people, ns, bytes(store.serialize_cdr(People(h, [p]), People.__msgtype__)))
    return {"people": len(stamps), "events": len(events), "robot": (len(stamps) + round(rate) - 1) // round(rate)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="examples/robot/walk")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    out = Path(a.out)
    if out.exists():
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    counts = write_bag(out, load_builtin("apartment"), a.seconds, storage=a.storage, seed=a.seed)
    size = sum(f.stat().st_size for f in out.iterdir())
    print(f"wrote {out}: {counts}, {size / 1024:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
