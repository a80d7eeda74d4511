"""Public entry points called plainly (``entry.entry_point``): the second plain call
compiles nothing, plain results equal the jitted ones, and the same functions still
trace under a user's own ``jit``, ``vmap`` and ``grad``.

One small map shape (12 x 12, 4 objects) for every test, so the compiled programs
are shared."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplace as jp
from jaxplace.base.entry import any_tracer, entry_point, traces

H = W = 12


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(3)
    free = rng.random((H, W)) > 0.25
    cells = np.argwhere(free)
    src = cells[rng.choice(len(cells), 4, replace=False)].astype(np.int32)
    scene = jp.make_scene(free, 0.25, src, [0, 4, 11, 14])
    fields = jp.prepare(scene)  # plain, static sizes derived from the scene
    model, params = jp.default_model(), jp.Params().as_arrays()
    person = cells[rng.choice(len(cells), 8, replace=False)].astype(np.int32)
    obs = jax.vmap(lambda c: jp.make_observation(c, 0.4, 0.6))(jnp.asarray(person))
    return free, src, scene, fields, model, params, obs


def one(obs, i):
    return jax.tree.map(lambda x: x[i], obs)


def assert_trees_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def assert_plans_close(a, b):
    """Two batches of plans from separately compiled programs: the same decisions,
    floats equal up to float32 rounding (XLA may fuse the two programs differently)."""
    for name in ("valid", "target", "status"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))
    for name in ("belief", "w", "utility_max"):
        np.testing.assert_allclose(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), rtol=1e-5, atol=1e-7)


def test_geodesic_distance_plain(world):
    free, src = world[0], world[1]
    d1 = jp.geodesic_distance(free, src, 0.25)  # numpy in, as a notebook user would
    n = traces(jp.geodesic_distance)
    d2 = jp.geodesic_distance(free, src[::-1].copy(), 0.5)  # other data, same shapes
    d3 = jp.geodesic_distance(free.tolist(), src.tolist(), 0.25)  # nested lists become arrays
    assert traces(jp.geodesic_distance) == n >= 1
    jitted = jax.jit(lambda f, s, r: jp.geodesic_distance(f, s, r))(jnp.asarray(free), jnp.asarray(src), 0.25)
    assert_trees_equal(d1, jitted)
    assert_trees_equal(d1, d3)
    np.testing.assert_allclose(np.asarray(d2)[::-1], 2 * np.asarray(d1), rtol=1e-6)


def test_geodesic_distance_under_vmap_and_grad(world):
    free, src = jnp.asarray(world[0]), jnp.asarray(world[1])
    d = np.asarray(jp.geodesic_distance(free, src, 1.0))
    rs = jnp.array([0.25, 0.5])
    batched = jax.jit(jax.vmap(lambda r: jp.geodesic_distance(free, src, r)))(rs)
    np.testing.assert_allclose(np.asarray(batched), np.asarray(rs)[:, None, None, None] * d, rtol=1e-6)
    k, i, j = np.argwhere(np.isfinite(d) & (d > 0))[-1]  # a reachable cell: d(r) = r * cells there
    g = jax.jit(jax.grad(lambda r: jp.geodesic_distance(free, src, r)[k, i, j]))(0.25)
    np.testing.assert_allclose(float(g), d[k, i, j], rtol=1e-6)


def test_prepare_derives_its_sizes(world):
    free, _, scene, fields = world[:4]
    sizes = jp.static_sizes(jp.FieldConfig(), 0.25, (H, W))
    assert sizes == {"max_steps": 4, "snap_cells": 4}
    explicit = jax.jit(jp.prepare, static_argnames=("max_steps", "snap_cells"))(scene, jp.FieldConfig(), **sizes)
    assert_trees_equal(fields, explicit)
    n = traces(jp.prepare)
    other = jp.make_scene(np.roll(free, 1, axis=1), 0.25, scene.obj_cell, scene.obj_class)
    jp.prepare(other, jp.FieldConfig(lookahead=0.9, snap_radius=1.1))  # other data, the same sizes
    assert traces(jp.prepare) == n
    with pytest.raises(ValueError, match="max_steps and snap_cells"):
        jax.jit(lambda s: jp.prepare(s))(scene)


def test_plan_plain_equals_jitted_and_compiles_once(world):
    _, _, scene, fields, model, params, obs = world
    p0 = jp.plan(params, scene, fields, model, one(obs, 0))
    n = traces(jp.plan)
    plans = [jp.plan(params, scene, fields, model, one(obs, i)) for i in range(1, 4)]
    assert traces(jp.plan) == n
    jitted = jax.jit(jp.plan.plain, static_argnums=5)
    for i, p in enumerate([p0, *plans]):
        assert_trees_equal(p, jitted(params, scene, fields, model, one(obs, i), 4))
    u = jp.plan_with_utility(params, scene, fields, model, one(obs, 0))
    k = traces(jp.plan_with_utility)
    jp.plan_with_utility(params, scene, fields, model, one(obs, 1))
    assert traces(jp.plan_with_utility) == k
    assert_trees_equal(u[0], p0)


def test_plan_states_and_batch_plain(world):
    _, _, scene, fields, model, params, obs = world
    states = jp.plan_states(params, scene, fields, model, obs)
    n = traces(jp.plan_states)
    again = jp.plan_states(params, scene, fields, model, obs._replace(theta=obs.theta + 1.0))
    assert traces(jp.plan_states) == n
    assert not np.array_equal(np.asarray(states.belief), np.asarray(again.belief))
    by_vmap = jax.jit(jax.vmap(lambda o: jp.plan(params, scene, fields, model, o)))(obs)  # under a user's vmap
    assert_plans_close(states, by_vmap)

    b = 2
    stack = lambda x: jax.tree.map(lambda y: jnp.stack([y] * b), x)  # noqa: E731
    batch = jp.plan_batch(stack(params), stack(scene), stack(fields), stack(model), one(obs, slice(0, b)))
    m = traces(jp.plan_batch)
    jp.plan_batch(stack(params), stack(scene), stack(fields), stack(model), one(obs, slice(2, 2 + b)))
    assert traces(jp.plan_batch) == m
    assert_plans_close(batch, one(states, slice(0, b)))


def test_plan_under_user_jit_and_grad(world):
    _, _, scene, fields, model, params, obs = world
    o = one(obs, 0)
    n = traces(jp.plan)
    inside = jax.jit(lambda p: jp.plan(p, scene, fields, model, o))(params)
    assert traces(jp.plan) == n  # traced as part of the user's program, not through the cache
    assert_plans_close(inside, jp.plan(params, scene, fields, model, o))

    def mass(eps_a):
        p = params._replace(eps_a=eps_a)
        return jp.plan(p, scene, fields, model, o).belief[0, 0]

    g = float(jax.jit(jax.grad(mass))(jnp.float32(0.1)))
    values = jax.jit(jax.vmap(mass))(jnp.array([0.1 + 1e-3, 0.1 - 1e-3], jnp.float32))
    fd = float(values[0] - values[1]) / 2e-3
    assert np.isfinite(g) and g == pytest.approx(fd, rel=0.05, abs=1e-4)


def test_prune_is_a_host_call(world):
    _, _, scene, fields, model, params, obs = world
    c1 = jp.prune(scene, fields, model)
    c2 = jp.prune(scene, fields, model)
    assert_trees_equal(c1, c2)
    with pytest.raises(TypeError, match="host function"):
        jax.jit(lambda f: jp.prune(scene, f, model))(fields)


def test_entry_point_routes_tracers_to_the_plain_function():
    calls = []

    @entry_point(static_argnames=("k",))
    def f(x, k=2):
        calls.append(any_tracer(x))
        return x * k

    assert float(f(3.0)) == 6.0 and float(f(4.0)) == 8.0  # traced once (a tracer), cached
    assert calls == [True]
    assert float(jax.jit(lambda x: f(x, k=3))(1.0)) == 3.0
    assert float(jax.grad(lambda x: f(x))(1.0)) == 2.0
    assert np.asarray(jax.vmap(f)(jnp.arange(3.0))).tolist() == [0.0, 2.0, 4.0]
    assert f.__name__ == "f" and f.plain(5.0) == 10.0
