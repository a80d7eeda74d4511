"""The Q-learning baseline: learned goal values and the goal posterior (SPEC 11)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from jaxplace.base.errors import Where
from jaxplace.core.geodesic import geodesic_distance, shortest_path
from jaxplace.core.interaction import CLASS_INDEX
from jaxplace.formats.environment import Environment, parse_rows
from jaxplace.sim import qlearning as ql
from jaxplace.sim import routines, sampling
from jaxplace.sim.world import build_world, env_world, host_tables

R = 0.25
ROWS = [
    "################",
    "#..............#",
    "#..............#",
    "#....####......#",
    "#....####......#",
    "#..............#",
    "#..............#",
    "################",
]
FREE = parse_rows(ROWS, Where())
GOALS = np.array([[1, 1], [1, 14], [6, 14], [6, 1]], np.int32)


def dijkstra_togo(free: np.ndarray, cost: np.ndarray, goal) -> np.ndarray:
    """Reference: cost-to-go on the SPEC 2 graph with edge cost len * (c(s) + c(s')) / 2."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, data = [], [], []
    for r in range(h):
        for c in range(w):
            if not free[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w) or not free[rr, cc]:
                        continue
                    if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                        continue
                    length = R * (math.sqrt(2) if dr and dc else 1.0)
                    rows.append(idx[r, c])
                    cols.append(idx[rr, cc])
                    data.append(length * (cost[r, c] + cost[rr, cc]) / 2)
    g = coo_matrix((data, (rows, cols)), shape=(h * w, h * w)).tocsr()
    d = dijkstra(g, indices=idx[goal], directed=True).reshape(h, w)  # symmetric graph
    return np.where(free, d, np.inf)


def test_uniform_cost_values_are_minus_geodesic_distance():
    vals = ql.goal_values(FREE, np.ones(FREE.shape, np.float32), GOALS, R)
    ref = geodesic_distance(FREE, GOALS, R)
    fin = np.isfinite(np.asarray(ref))
    assert np.array_equal(np.isfinite(np.asarray(vals)), fin)
    assert np.allclose(np.asarray(vals)[fin], -np.asarray(ref)[fin], atol=1e-4)


def test_learned_cost_values_match_dijkstra():
    rng = np.random.default_rng(0)
    cost = np.where(FREE, rng.uniform(1.0, 2.0, FREE.shape), 1.0).astype(np.float32)
    vals = np.asarray(ql.goal_values(FREE, cost, GOALS, R))
    for k, g in enumerate(GOALS):
        ref = dijkstra_togo(FREE, cost, tuple(g))
        fin = np.isfinite(ref)
        assert np.array_equal(np.isfinite(vals[k]), fin)
        assert np.allclose(-vals[k][fin], ref[fin], rtol=1e-5, atol=1e-4)


def test_bad_goals_and_unreachable_cells_are_minus_inf():
    rows = ["#######", "#..#..#", "#######"]
    free = parse_rows(rows, Where())
    goals = np.array([[1, 1], [0, 0], [-1, 3]], np.int32)
    vals = np.asarray(ql.goal_values(free, np.ones(free.shape, np.float32), goals, R))
    assert vals[0, 1, 2] == -0.25 and np.isneginf(vals[0, 1, 4])
    assert np.all(np.isneginf(vals[1])) and np.all(np.isneginf(vals[2]))


def test_q_values_are_bellman_consistent():
    rng = np.random.default_rng(1)
    cost = np.where(FREE, rng.uniform(1.0, 2.0, FREE.shape), 1.0).astype(np.float32)
    vals = ql.goal_values(FREE, cost, GOALS, R)
    q = np.asarray(ql.q_values(vals, cost, FREE, R))  # [8, K, H, W]
    v = np.asarray(vals)
    not_goal = np.ones_like(v, bool)
    not_goal[np.arange(len(GOALS)), GOALS[:, 0], GOALS[:, 1]] = False
    mask = np.isfinite(v) & not_goal
    assert np.allclose(q.max(axis=0)[mask], v[mask], atol=1e-4)


def test_learned_cost_prefers_walked_cells():
    visits = np.zeros(FREE.shape)
    visits[1, 1:15] = 10.0  # a well-used lane along the top
    cost = ql.learned_cost(FREE, visits, kappa=1.0, smooth=0.0)
    assert np.all(cost[FREE] >= 1.0) and np.all(cost[FREE] <= 2.0)
    assert np.allclose(cost[1, 1:15], 1.0) and np.allclose(cost[6, 1:15], 2.0)
    # so the learned best way between the top corners follows the lane
    vals = np.asarray(ql.goal_values(FREE, cost, GOALS[:1], R))
    assert math.isclose(-vals[0, 1, 14], 13 * R, rel_tol=1e-5)


def walk(goal_index: int, start) -> np.ndarray:
    d = geodesic_distance(FREE, GOALS[goal_index : goal_index + 1], R)[0]
    cells, n = shortest_path(d, jnp.asarray(FREE), R, np.array(start, np.int32), 40)
    return np.asarray(cells)[: int(n) + 1]


@pytest.mark.parametrize("goal, start", [(0, (6, 12)), (1, (6, 3)), (2, (1, 3))])
def test_posterior_concentrates_on_the_goal_walked_to(goal, start):
    """A person walks straight (shortest path, about 3 m) across the map to a goal."""
    vals = ql.goal_values(FREE, np.ones(FREE.shape, np.float32), GOALS, R)
    prior = jnp.log(jnp.full(4, 0.25, jnp.float32))
    path = walk(goal, start)
    step = jax.jit(ql.update_posterior)
    log_post = ql.initial_log_posterior(prior)
    probs = []
    for prev, cell in zip(path[:-1], path[1:]):
        log_post = step(log_post, vals, jnp.asarray(prev), jnp.asarray(cell), 2.0)
        probs.append(float(jnp.exp(log_post[goal])))
    assert probs[-1] > 0.9
    assert probs[-1] > probs[len(probs) // 2] > 0.25  # and it grew on the way
    assert int(jnp.argmax(log_post)) == goal
    assert np.array_equal(np.asarray(ql.most_likely_goal(log_post, GOALS)), GOALS[goal])
    # the batch posterior from the whole prefix says the same (the floor never bound here)
    batch = ql.goal_posterior(vals, jnp.asarray(path), len(path), prior, 2.0)
    assert np.allclose(np.exp(np.asarray(batch)), np.exp(np.asarray(log_post)), atol=1e-3)


def test_standing_still_changes_nothing_and_the_floor_allows_recovery():
    vals = ql.goal_values(FREE, np.ones(FREE.shape, np.float32), GOALS, R)
    log_post = jnp.log(jnp.array([0.7, 0.1, 0.1, 0.1], jnp.float32))
    cell = jnp.array([5, 7], jnp.int32)
    same = ql.update_posterior(log_post, vals, cell, cell, 2.0)
    assert np.allclose(np.asarray(same), np.asarray(log_post), atol=1e-6)
    # a long walk to goal 1 drives the others down to the floor, not to zero
    path = walk(1, start=(1, 2))
    lp = ql.initial_log_posterior(jnp.zeros(4, jnp.float32))
    for prev, c in zip(path[:-1], path[1:]):
        lp = ql.update_posterior(lp, vals, jnp.asarray(prev), jnp.asarray(c), 20.0, floor=-5.0)
    lp = np.asarray(lp)
    assert np.all(lp >= -5.0 - np.log(1.0 + 3 * np.exp(-5.0)) - 1e-5) and lp.argmax() == 1


def test_restart_from_the_prior_at_a_goal():
    vals = ql.goal_values(FREE, np.ones(FREE.shape, np.float32), GOALS, R)
    prior = jnp.log(jnp.array([0.1, 0.2, 0.3, 0.4], jnp.float32))
    sharp = jnp.log(jnp.array([0.97, 0.01, 0.01, 0.01], jnp.float32))
    at = jnp.asarray(GOALS[3])
    out = ql.update_posterior(sharp, vals, at, at, 2.0, goal_cells=jnp.asarray(GOALS), log_prior=prior)
    p = np.exp(np.asarray(out))
    assert p[3] < 1e-6
    assert np.allclose(p[:3], np.array([0.1, 0.2, 0.3]) / 0.6, atol=1e-5)
    # away from every goal the prior is not used
    cell = jnp.array([5, 7], jnp.int32)
    out = ql.update_posterior(sharp, vals, cell, cell, 2.0, goal_cells=jnp.asarray(GOALS), log_prior=prior)
    assert np.allclose(np.asarray(out), np.asarray(sharp), atol=1e-6)


def test_invalid_goals_stay_impossible_and_vmap_works():
    vals = ql.goal_values(FREE, np.ones(FREE.shape, np.float32), np.concatenate([GOALS, [[-1, -1]]]), R)
    prior = jnp.array([0.0, 0.0, 0.0, 0.0, -jnp.inf], jnp.float32)
    lp0 = ql.initial_log_posterior(prior)
    assert np.isneginf(float(lp0[4])) and math.isclose(float(jnp.exp(lp0).sum()), 1.0, rel_tol=1e-6)
    prev = jnp.array([[6, 6], [2, 6]], jnp.int32)
    cell = jnp.array([[6, 7], [1, 6]], jnp.int32)
    out = jax.vmap(ql.update_posterior, in_axes=(None, None, 0, 0, None))(lp0, vals, prev, cell, 2.0)
    assert out.shape == (2, 5) and np.all(np.isneginf(np.asarray(out[:, 4])))
    one = ql.update_posterior(lp0, vals, prev[1], cell[1], 2.0)
    assert np.allclose(np.asarray(out[1])[:4], np.asarray(one)[:4])


def test_learn_on_a_map():
    objects = [("bed", (1, 1)), ("refrigerator", (1, 14)), ("cup", (6, 14)), ("toilet", (6, 1))]
    env = Environment(
        free=FREE,
        resolution=R,
        obj_cell=np.array([c for _, c in objects], np.int32),
        obj_class=np.array([CLASS_INDEX[k] for k, _ in objects], np.int32),
        name="q",
    )
    seqs = routines.training_sequences(0)
    world, _ = build_world([env])
    model = ql.learn(env, env_world(world, 0), host_tables(world, 0), seqs, seed=0)
    assert model.values.shape == (4, *FREE.shape) and model.cost.shape == FREE.shape
    assert math.isclose(float(np.exp(model.log_prior).sum()), 1.0, rel_tol=1e-5)
    walked = sampling.training_paths(env, env_world(world, 0), host_tables(world, 0), seqs, seed=0)
    visits = ql.visit_counts(FREE.shape, [p.cells for p in walked])
    # cells people walked cost less than cells nobody walked
    assert model.cost[FREE & (visits > 0)].mean() < model.cost[FREE & (visits == 0)].mean()
    # a goal's own cell has value 0, every other reachable cell less
    for k, (r, c) in enumerate(env.obj_cell):
        assert model.values[k, r, c] == 0.0
        assert np.all(model.values[k][FREE & ~((np.arange(8)[:, None] == r) & (np.arange(16)[None, :] == c))] < 0)
    world2, _ = build_world([env, env])
    padded = ql.learn_all([env, env], world2, seqs)
    stacked, prior = ql.stack_values(padded, (9, 17), 6)
    assert stacked.shape == (2, 6, 9, 17) and np.all(np.isneginf(stacked[:, 4:]))
    assert np.allclose(stacked[0, :4, :8, :16], model.values) and np.all(np.isneginf(prior[:, 4:]))
