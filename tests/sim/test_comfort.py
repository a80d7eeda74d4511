"""The comfort measures (``sim.metrics``): proxemic-zone fractions, the minimum
distance and direction reversals, on hand-made robot and person paths, and in the
closed loop (a Follower stays inside the personal zone more than Static)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.sim import metrics
from jaxplace.sim.driver import simulate
from tests.fixtures import PROTO, make_traj

DT = 0.1


def run(robot_xy, person_xy, active=None):
    """Accumulate hand-made paths (metres, one row per step end; row 0 is the start)."""
    robot_xy = np.asarray(robot_xy, np.float32)
    person_xy = np.asarray(person_xy, np.float32)
    n = len(robot_xy) - 1
    active = np.ones(n, bool) if active is None else np.asarray(active, bool)
    acc = metrics.init(10)
    for t in range(n):
        move = robot_xy[t + 1] - robot_xy[t]
        acc = metrics.update(
            acc,
            active=jnp.asarray(active[t]),
            call=jnp.asarray(False),
            time_to_assist=jnp.float32(0.0),
            distance_to_person=jnp.float32(np.linalg.norm(robot_xy[t + 1] - person_xy[t + 1])),
            travelled=jnp.float32(np.linalg.norm(move)),
            displacement=jnp.asarray(move),
        )
    return metrics.finalize(acc, DT)


def test_zones_and_minimum_distance_by_hand():
    person = np.zeros((6, 2))
    robot = np.array([[3.0, 0], [2.0, 0], [1.0, 0], [0.4, 0], [0.3, 0], [1.5, 0]])
    m = run(robot, person)
    # distances at the step ends: 2.0, 1.0, 0.4, 0.3, 1.5
    assert float(m.intimate_fraction) == pytest.approx(2 / 5)
    assert float(m.personal_fraction) == pytest.approx(3 / 5)
    assert float(m.min_distance_m) == pytest.approx(0.3)
    assert float(m.distance_to_person_m) == pytest.approx((2.0 + 1.0 + 0.4 + 0.3 + 1.5) / 5)
    # inactive steps do not count
    m = run(robot, person, active=[True, True, False, False, True])
    assert float(m.intimate_fraction) == 0.0 and float(m.min_distance_m) == pytest.approx(1.0)


def test_reversals_by_hand():
    """East for 3 steps, back west (one reversal, counted once), a pause longer than
    a second, east again (not a reversal: no move in the second before), a right
    angle (not more than 90 degrees), then back the other way within the second."""
    moves = [(0.1, 0)] * 3 + [(-0.1, 0)] * 3 + [(0, 0)] * 12 + [(0.1, 0)] * 2 + [(0, 0.1)] * 2 + [(0, -0.1)] * 2
    robot = np.cumsum(np.vstack([[0.0, 0.0], moves]), axis=0)
    person = np.full_like(robot, 10.0)
    m = run(robot, person)
    n = len(moves)
    assert float(m.reversals_per_min) == pytest.approx(2 / (n * DT / 60.0))
    assert float(m.distance_travelled_m) == pytest.approx(0.1 * (n - 12))


def test_standing_still_never_reverses():
    robot = np.zeros((30, 2))
    m = run(robot, np.ones((30, 2)))
    assert float(m.reversals_per_min) == 0.0 and float(m.distance_travelled_m) == 0.0


def test_follower_is_inside_the_personal_zone_more_than_static(world):
    rows = [
        (0, [0, 2, 1, 3], [2.0, 3.3, 1.7, 2.55], [0.0, 0.8, 1.3, 1.1], None, (1, 21)),
        (1, [0, 1, 2, 3], [3.0, 2.0, 2.0, 2.0], [0.0, 1.0, 1.0, 1.0], None, (6, 4)),
    ]
    res = simulate(PROTO, world, make_traj(rows), ("follower", "static"), chunk=4)
    personal = np.asarray(res.metrics.personal_fraction)
    assert np.all(personal[:, 0] > personal[:, 1])
    assert np.all((personal >= 0) & (personal <= 1))
    assert np.all(np.asarray(res.metrics.intimate_fraction) <= personal)
