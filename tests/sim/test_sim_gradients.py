"""The closed loop is reverse-differentiable and vmappable over its dynamic settings.

Every loop of the person and robot stepping is a ``bounded.bounded_while``, which
differentiates as a bounded scan (``tests/sim/test_bounded.py``), so ``jax.grad`` and
``jax.vmap`` work over ``SimParams`` and the planner's ``Params`` through a batch of
trajectories (``loop.simulate_batch``). Checked on the corridor of ``tests/fixtures.py``:

* vmap over robot speeds equals running each speed alone;
* the mean robot-person distance is smooth in the robot's speed and in the assist
  radius (positions along edges move continuously), and its gradient equals central
  finite differences;
* the follow distance acts only through discrete decisions (the Follower's target
  cell, whether it is far enough to move): the pathwise gradient and the finite
  differences are both 0;
* gradients with respect to the planner's parameters are finite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.core.planner import default_model
from jaxplace.sim import policies
from jaxplace.sim.driver import fitted_static, trajectory_arrays, trajectory_keys
from jaxplace.sim.dynamics import KINEMATIC
from jaxplace.sim.loop import simulate_batch
from jaxplace.sim.settings import SimParams
from jaxplace.sim.world import env_world
from tests.fixtures import PROTO, make_traj

APPROACHES = ("jaxplace", "oracle", "follower")


@pytest.fixture(scope="module")
def setup(world):
    rows = [
        (0, [0, 2, 1, 3], [2.0, 3.3, 1.7, 2.55], [0.0, 0.8, 1.3, 1.1], None, (1, 21)),
        (0, [4, 1, 0], [1.5, 2.0, 2.0], [0.0, 1.0, 0.9], None, (1, 3)),
    ]
    tr = make_traj(rows)
    trajs = trajectory_arrays(tr, np.arange(len(rows)), trajectory_keys(0, len(rows)))
    # bounds for speeds up to 1.6 m/s and follow distances up to 2 m: every perturbation fits
    static = fitted_static(PROTO._replace(sim=SimParams(robot_speed=1.6, follow_distance=2.0)), world, tr)
    return env_world(world, 0), trajs, static


def metric(setup, sim: SimParams, params=None, name="distance_to_person_m", check=True):
    we, trajs, static = setup
    params = PROTO.planner.as_arrays() if params is None else params
    res, _ = simulate_batch(
        params,
        sim,
        default_model(),
        we,
        trajs,
        None,
        static=static,
        policies=policies.lookup(APPROACHES),
        dynamics=KINEMATIC,
        trace=False,
    )
    if check:
        assert not bool(jnp.any(res.short))
    return getattr(res.metrics, name)  # [B, A]


def sim_with(**kw) -> SimParams:
    return SimParams(**kw).as_arrays()


def test_vmap_over_robot_speed_equals_one_by_one(setup):
    speeds = jnp.array([0.4, 0.6, 1.2], jnp.float32)
    batched = jax.vmap(lambda v: metric(setup, sim_with()._replace(robot_speed=v), check=False))(speeds)
    for i, v in enumerate(speeds):
        one = metric(setup, sim_with(robot_speed=float(v)))
        np.testing.assert_allclose(np.asarray(batched[i]), np.asarray(one), rtol=1e-6)
    assert not np.allclose(np.asarray(batched[0]), np.asarray(batched[2]))


def central_difference(f, x: float, h: float) -> float:
    return (float(f(x + h)) - float(f(x - h))) / (2 * h)


@pytest.mark.parametrize("field,x0,h", [("robot_speed", 0.57, 1e-2), ("assist_radius", 0.45, 1e-2)])
def test_gradient_of_mean_distance_equals_finite_differences(setup, field, x0, h):
    def mean_distance(x):
        return metric(setup, sim_with()._replace(**{field: jnp.asarray(x, jnp.float32)}))[:, :2].mean()

    g = float(jax.grad(mean_distance)(jnp.float32(x0)))
    fd = central_difference(mean_distance, x0, h)
    assert np.isfinite(g) and abs(g) > 1e-3
    assert g == pytest.approx(fd, rel=0.05, abs=1e-3)


def test_follow_distance_acts_through_decisions_only(setup):
    def follower_distance(x):
        return metric(setup, sim_with()._replace(follow_distance=jnp.asarray(x, jnp.float32)))[:, 2].mean()

    g = float(jax.grad(follower_distance)(jnp.float32(1.13)))
    fd = central_difference(follower_distance, 1.13, 1e-3)
    assert np.isfinite(g) and g == 0.0 and fd == pytest.approx(0.0, abs=1e-6)
    # but it matters: a larger distance keeps the Follower farther from the person
    assert float(follower_distance(2.0)) > float(follower_distance(0.5))


def test_gradients_over_planner_parameters_are_finite(setup):
    def time_to_assist(p):
        return jnp.nanmean(metric(setup, sim_with(), params=p, name="time_to_assist_s"))

    grads = jax.grad(time_to_assist)(PROTO.planner.as_arrays())
    assert all(np.isfinite(float(x)) for x in grads)
