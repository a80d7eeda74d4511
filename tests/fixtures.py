"""What several test files share: the two small environments of the closed-loop tests,
their protocol, trajectories written by hand, and the world built from them once per
test process.

The corridor and the flat are padded together into one world with one static
configuration (``PROTO``), so that the simulator compiles once for every file that
uses them. ``conftest.py`` registers this module as a plugin: its fixtures are
available everywhere; test files import the rest by name (``from tests.fixtures import
...``).
"""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from jaxplace.core.interaction import CLASS_INDEX
from jaxplace.formats.environment import Environment
from jaxplace.sim.settings import protocol
from jaxplace.sim.world import build_world

#: The repository (its tests, notebooks and examples are read from here) and the test data.
ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"

R = 0.25
PROTO = protocol({"max_time": 60.0})  # 600 steps, 120 planner updates (shared by every closed-loop test)
#: ``jaxplace evaluate`` flags with the static settings of ``PROTO`` (the same programs).
FAST = ["--set", "max_time=60", "--chunk", "4", "--quiet"]


def corridor_env() -> Environment:
    """Row 1, columns 1..22 free; objects along it."""
    free = np.zeros((3, 24), bool)
    free[1, 1:23] = True
    objs = [("bed", 1), ("sofa", 13), ("chair", 7), ("cup", 19), ("toilet", 22)]
    return Environment(
        free,
        R,
        np.array([[1, c] for _, c in objs], np.int32),
        np.array([CLASS_INDEX[n] for n, _ in objs], np.int32),
        name="corridor",
    )


def flat_env() -> Environment:
    """Two rooms (rows 1-3 and 5-6) joined by a gap in the wall at columns 6-8."""
    free = np.zeros((8, 10), bool)
    free[1:7, 1:9] = True
    free[4, 1:6] = False
    objs = [("bed", (1, 1)), ("table", (6, 1)), ("refrigerator", (6, 8)), ("cup", (1, 8))]
    return Environment(
        free,
        R,
        np.array([c for _, c in objs], np.int32),
        np.array([CLASS_INDEX[n] for n, _ in objs], np.int32),
        name="flat",
    )


WAYPOINTS = [np.array([[1, 10], [1, 4]], np.int32), np.array([[3, 4], [5, 7]], np.int32)]
#: The corridor's object columns (row 1), in object order.
CORRIDOR_COLS = [1, 13, 7, 19, 22]


def envs_with_waypoints() -> list[Environment]:
    """The corridor and the flat, each with its waypoints."""
    return [replace(e, waypoints=wp) for e, wp in zip([corridor_env(), flat_env()], WAYPOINTS)]


class Traj(NamedTuple):
    env: np.ndarray
    objects: np.ndarray
    dwell: np.ndarray
    speed: np.ndarray
    waypoint: np.ndarray
    robot_start: np.ndarray
    seed: int


def make_traj(rows, seed=0) -> Traj:
    """rows: (env, objects, dwell, speed, waypoint, robot_start); padded to
    L = max_objects (as ``people.make_trajectories`` does)."""
    L = PROTO.sampling.max_objects
    n = len(rows)
    out = Traj(
        np.zeros(n, np.int32),
        np.full((n, L), -1, np.int32),
        np.zeros((n, L), np.float32),
        np.zeros((n, L), np.float32),
        np.full((n, L), -1, np.int32),
        np.zeros((n, 2), np.int32),
        seed,
    )
    for i, (e, objs, dwell, speed, wp, start) in enumerate(rows):
        k = len(objs)
        out.env[i] = e
        out.objects[i, :k] = objs
        out.dwell[i, :k] = dwell
        out.speed[i, :k] = speed
        out.waypoint[i, :k] = wp if wp is not None else [-1] * k
        out.robot_start[i] = start
    return out


def random_trajectories(seed=0, n_per_env=3) -> Traj:
    """``n_per_env`` random trajectories in each environment (detours included)."""
    rng = np.random.default_rng(seed)
    rows = []
    for e, k, starts in ((0, 5, [(1, 3), (1, 20)]), (1, 4, [(2, 2), (6, 5)])):
        for _ in range(n_per_env):
            n = int(rng.integers(2, 6))
            objs = [int(rng.integers(k))]
            while len(objs) < n:
                o = int(rng.integers(k))
                if o != objs[-1]:
                    objs.append(o)
            wp = np.where(rng.random(n) < 0.4, rng.integers(2, size=n), -1)
            wp[0] = -1
            start = starts[int(rng.integers(2))]
            rows.append((e, objs, rng.uniform(0.5, 4.0, n), rng.uniform(0.5, 1.5, n), wp.tolist(), start))
    return make_traj(rows, seed=7)


def write_env(path: Path, env, waypoints=None) -> Path:
    obj = env.to_json()
    if waypoints is not None:
        obj["waypoints"] = np.asarray(waypoints).tolist()
    path.write_text(json.dumps(obj))
    return path


def write_envs(folder: Path) -> Path:
    """The corridor and the flat, with their waypoints, as ``a_corridor.json`` and
    ``b_flat.json`` in ``folder`` (made if missing)."""
    folder.mkdir(parents=True, exist_ok=True)
    write_env(folder / "a_corridor.json", corridor_env(), WAYPOINTS[0])
    write_env(folder / "b_flat.json", flat_env(), WAYPOINTS[1])
    return folder


def disk_full_at(monkeypatch, k: int, *, torn: bool = False) -> list:
    """Make the ``k``-th output write from now on (``formats.files._write_all``, every
    output's one write) fail as a full disk does; with ``torn``, after half of its data
    went in (what a full disk does to a write that does not fit). Returns the numbers
    of the writes attempted."""
    import errno
    import os

    from jaxplace.formats import files

    real, calls = files._write_all, []

    def write_all(f, data):
        calls.append(len(calls) + 1)
        if len(calls) == k:
            if torn:
                f.write(data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(f, data)

    monkeypatch.setattr(files, "_write_all", write_all)
    return calls


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="session")
def world():
    """The corridor and the flat (with waypoints) in one world: built once per test
    process, read by every test that takes it (JAX arrays: nothing can change it)."""
    return build_world(envs_with_waypoints())[0]


def one_line_error(capsys, *words) -> str:
    """The one line a refused command printed to stderr (``jaxplace: error: ...``, no
    traceback), holding each of ``words``."""
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxplace: error: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]
