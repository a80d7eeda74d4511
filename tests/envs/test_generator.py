"""The apartment generator and the 8 built-in homes it made (issue 3, deliverable 1).

Checks are computed from the maps themselves (own flood fill, own erosion), not
with the generator's helpers, so that a bug there cannot hide."""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from jaxplace.core.interaction import ACTIVITIES, ACTIVITY_OF, CLASSES
from jaxplace.envs import generator as gen
from jaxplace.formats.environment import default_waypoints, load_environment

DATA = Path(gen.__file__).parent / "data"
R = 0.25


@pytest.fixture(scope="module")
def homes():
    return gen.generate_home_details(0)


@pytest.fixture(scope="module")
def shipped():
    return [load_environment(DATA / f"home_{i}.json") for i in range(8)]


def flood(free: np.ndarray, start) -> np.ndarray:
    """Cells reachable from ``start`` by 8-moves without corner cutting (BFS)."""
    h, w = free.shape
    seen = np.zeros_like(free)
    seen[start] = True
    q = deque([tuple(start)])
    while q:
        r, c = q.popleft()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w) or seen[rr, cc] or not free[rr, cc]:
                    continue
                if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                    continue
                seen[rr, cc] = True
                q.append((rr, cc))
    return seen


def erode3(free: np.ndarray) -> np.ndarray:
    """Cells whose whole 3 x 3 neighbourhood is free."""
    h, w = free.shape
    out = np.zeros_like(free)
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            out[r, c] = free[r - 1 : r + 2, c - 1 : c + 2].all()
    return out


def test_same_seed_same_homes_and_other_seed_differs(homes):
    again = gen.generate_home_details(0)
    for a, b in zip(homes, again):
        assert np.array_equal(a.env.free, b.env.free)
        assert np.array_equal(a.env.obj_cell, b.env.obj_cell)
        assert np.array_equal(a.env.obj_class, b.env.obj_class)
        assert np.array_equal(a.waypoints, b.waypoints)
    other = gen.generate_home_details(1)
    assert any(a.env.shape != b.env.shape or not np.array_equal(a.env.free, b.env.free) for a, b in zip(homes, other))


def test_shipped_files_are_the_generator_output(homes, shipped):
    for i, (home, env) in enumerate(zip(homes, shipped)):
        assert np.array_equal(home.env.free, env.free)
        assert np.array_equal(home.env.obj_cell, env.obj_cell)
        assert np.array_equal(home.env.obj_class, env.obj_class)
        assert env.resolution == R
        stored = json.loads((DATA / f"home_{i}.json").read_text())
        assert stored == json.loads(gen._dumps(gen.home_json(home, 0)))


def test_areas_and_outer_walls(shipped):
    for env in shipped:
        h, w = env.shape
        assert not env.free[0].any() and not env.free[-1].any()
        assert not env.free[:, 0].any() and not env.free[:, -1].any()
        area = (h - 2) * (w - 2) * R * R
        assert 100.0 <= area <= 150.0, (env.name, area)
        # walls and furniture take a part, but most of the floor is free
        assert env.free.sum() * R * R > 0.7 * area
        assert 35 <= min(h, w) and max(h, w) <= 65


def test_objects_classes_and_activities(shipped):
    assert sum(e.num_objects for e in shipped) == 110
    assert {int(c) for e in shipped for c in e.obj_class} == set(range(17))
    for env in shipped:
        acts = {ACTIVITY_OF[CLASSES[int(c)]] for c in env.obj_class}
        assert acts == set(ACTIVITIES), env.name


def test_objects_on_free_mutually_reachable_cells(shipped):
    for env in shipped:
        cells = [tuple(int(x) for x in c) for c in env.obj_cell]
        assert len(set(cells)) == len(cells)
        for c in cells:
            assert env.free[c]
        reach = flood(env.free, cells[0])
        assert all(reach[c] for c in cells), env.name
        # and all free space is one component
        assert reach.sum() == env.free.sum(), env.name
        # each object cell is next to an obstacle (in front of its furniture / a wall)
        for r, c in cells:
            assert not env.free[r - 1 : r + 2, c - 1 : c + 2].all(), (env.name, r, c)


def test_objects_in_sensible_rooms(homes):
    for home in homes:
        for (r, c), k in zip(home.env.obj_cell, home.env.obj_class):
            rooms = [rm for rm in home.rooms if rm.r0 <= r < rm.r1 and rm.c0 <= c < rm.c1]
            assert len(rooms) == 1
            assert rooms[0].kind in gen.FURNITURE[CLASSES[int(k)]].rooms, (home.env.name, CLASSES[int(k)])


def test_doorways_at_least_three_cells_wide(homes):
    for home in homes:
        free = home.env.free
        assert len(home.doors) == len(home.rooms) - 1
        for d in home.doors:
            assert d.width >= 3
            cells = d.cells()
            for r, c in cells:
                assert free[r, c]
                # a doorway through a wall: floor on both sides of it
                if d.axis == 0:
                    assert free[r - 1, c] and free[r + 1, c]
                else:
                    assert free[r, c - 1] and free[r, c + 1]
            # and wall at both ends along the wall line
            (r0, c0), (r1, c1) = cells[0], cells[-1]
            if d.axis == 0:
                assert not free[r0, c0 - 1] and not free[r1, c1 + 1]
            else:
                assert not free[r0 - 1, c0] and not free[r1 + 1, c1]


def test_wide_passages_reach_every_object(shipped):
    """Where a 0.75 m (3-cell) body fits is one connected region that touches every
    object cell: every doorway and passage is at least 3 cells wide."""
    for env in shipped:
        wide = erode3(env.free)
        seed = tuple(np.argwhere(wide)[0])
        reach = flood(wide, seed)
        assert reach.sum() == wide.sum(), env.name
        for r, c in env.obj_cell:
            assert reach[r - 1 : r + 2, c - 1 : c + 2].any(), (env.name, r, c)


def test_waypoints(homes):
    for i, home in enumerate(homes):
        wp = home.waypoints
        assert wp.shape == (16, 2) and wp.dtype == np.int32
        assert len({tuple(x) for x in wp.tolist()}) == 16
        reach = flood(home.env.free, tuple(home.env.obj_cell[0]))
        assert all(reach[r, c] for r, c in wp)
        assert np.array_equal(wp, default_waypoints(home.env))
        assert np.array_equal(load_environment(DATA / f"home_{i}.json").waypoints, wp)


def test_write_homes_writes_loadable_files(tmp_path):
    written = gen.write_homes(tmp_path, seed=3)
    files = sorted(tmp_path.glob("home_*.json"))
    assert sorted(written) == files
    assert [f.name for f in files] == [f"home_{i}.json" for i in range(8)]
    envs = [load_environment(f) for f in files]
    assert sum(e.num_objects for e in envs) == 110


def test_class_budget_rules():
    rng = np.random.default_rng(0)
    per_home = gen.home_classes(rng)
    assert sum(len(h) for h in per_home) == 110
    assert set().union(*per_home) == set(CLASSES)
    with pytest.raises(ValueError, match="cannot cover"):
        gen.home_classes(rng, 8, 99)
