"""The object-level next-object model (``core.next_object``): with a zero residual and
no context it is SPEC's ``T`` to float32 rounding, and the planner's plans are the
default path's; counted terms equal hand counts; the context terms act only where the
observation has the field."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.core import next_object as no
from jaxplace.core.belief import prior
from jaxplace.core.interaction import learn_interaction, object_transition, transition_operator
from jaxplace.core.params import Params
from jaxplace.core.planner import make_model, make_observation, plan_states, prepare
from jaxplace.envs import load_builtin
from jaxplace.formats.environment import to_scene

CLASSES = np.array([0, 3, 3, 4, 10, 15], np.int32)  # bed, two bottles, a cup, a chair, a washbasin
INTERACTION = learn_interaction([["bed", "bottle", "cup", "chair"], ["cup", "bottle", "washbasin", "bed"]], alpha=0.5)


def _args(reach):
    k = len(CLASSES)
    return jnp.asarray(INTERACTION, jnp.float32), jnp.asarray(CLASSES), jnp.ones(k, bool), jnp.asarray(reach)


@pytest.mark.parametrize("reach", [[1, 1, 1, 1, 1, 1], [1, 0, 1, 1, 0, 1]])
def test_zero_residual_and_no_context_is_specs_t(reach):
    i, cls, valid, r = _args(np.array(reach, bool))
    spec = np.asarray(object_transition(i, cls, valid, r))
    op, _ = no.transition_and_prior(no.zero_model(len(CLASSES)), i, cls, valid, r, jnp.asarray(2), jnp.asarray(-1), None, None, prior)
    np.testing.assert_allclose(np.asarray(no.transition_matrix(op)), spec, rtol=2e-6, atol=1e-7)
    for last, last_class in [(2, -1), (-1, 4), (-1, -1)]:
        want = prior(transition_operator(i, cls, valid, r), i, cls, valid, r, jnp.asarray(last), jnp.asarray(last_class))
        _, got = no.transition_and_prior(
            no.zero_model(len(CLASSES)), i, cls, valid, r, jnp.asarray(last), jnp.asarray(last_class), jnp.asarray(0), jnp.asarray(3600.0), prior
        )
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=2e-6, atol=1e-7)


def test_counted_terms_equal_hand_counts():
    seqs = [[0, 1, 1, 3, 0], [0, 1, 3], [2, 3, 0, 1]]  # repeats merged: 0 1 3 0 | 0 1 3 | 2 3 0 1
    s = 2.0
    m = no.count_model(seqs, INTERACTION, CLASSES, strength=s, second=True, clock_bins=2, clocks=[3600.0, 50000.0, 7200.0])
    i, cls, valid, r = _args(np.ones(len(CLASSES), bool))
    base, pairs = no.learned_base(m, i, cls, valid)
    t0 = np.asarray(object_transition(i, cls, valid, r), np.float64)
    # first order after object 0: left 3 times, each time to object 1
    n = np.zeros(len(CLASSES))
    n[1] = 3.0
    np.testing.assert_allclose(np.asarray(base[0]), (n + s * t0[0]) / (3 + s), rtol=1e-5)
    n3 = np.zeros(len(CLASSES))
    n3[0] = 2.0
    np.testing.assert_allclose(np.asarray(base[3]), (n3 + s * t0[3]) / (2 + s), rtol=1e-5)
    # second order after (1, 3): followed by 0 once (0 1 3 0), never seen after 0 1 3 | end
    p1 = np.asarray(base[3], np.float64)
    want2 = (np.eye(len(CLASSES))[0] + s * p1) / (1 + s)
    row = no.first_row(m, base, pairs, jnp.asarray(t0, jnp.float32), jnp.asarray(3), jnp.asarray(1), None)
    np.testing.assert_allclose(np.asarray(row), want2, rtol=1e-5)
    # the clock: transitions of the sequences starting before noon (bin 0 of 2): the
    # first and the third, each with 3 -> 0
    n0 = np.zeros(len(CLASSES))
    n0[0] = 2.0
    want_c = (n0 + s * p1) / (2 + s)
    row = no.first_row(m, base, pairs, jnp.asarray(t0, jnp.float32), jnp.asarray(3), None, jnp.asarray(7200.0))
    np.testing.assert_allclose(np.asarray(row), want_c, rtol=1e-5)
    row = no.first_row(m, base, pairs, jnp.asarray(t0, jnp.float32), jnp.asarray(3), jnp.asarray(-1), jnp.asarray(np.nan))
    np.testing.assert_allclose(np.asarray(row), p1, rtol=1e-5)  # neither context observed: first order


def test_the_planner_with_a_zero_model_plans_as_the_default_path():
    env = load_builtin("apartment")
    scene = to_scene(env)
    fields = prepare(scene)
    rng = np.random.default_rng(0)
    free = np.argwhere(env.free)
    n = 24
    obs = make_observation(
        free[rng.integers(0, len(free), n)],
        rng.uniform(-3, 3, n).astype(np.float32),
        rng.uniform(0, 1.5, n).astype(np.float32),
        rng.integers(-1, env.num_objects, n),
        np.full(n, -1),
        np.broadcast_to(free[0], (n, 2)),
    )
    spec = make_model(INTERACTION)
    learned = make_model(INTERACTION, next=no.zero_model(env.num_objects))
    a = plan_states(Params().as_arrays(), scene, fields, spec, obs)
    b = plan_states(Params().as_arrays(), scene, fields, learned, obs)
    np.testing.assert_array_equal(np.asarray(a.target), np.asarray(b.target))
    np.testing.assert_allclose(np.asarray(a.belief), np.asarray(b.belief), rtol=1e-5, atol=1e-6)


def test_gradients_of_the_residual_equal_central_differences_through_the_relaxed_planner():
    import jax

    from jaxplace.core.params import Temperatures
    from jaxplace.core.relaxed import soft_plan

    env = load_builtin("apartment")
    scene = to_scene(env)
    fields = prepare(scene)
    k = env.num_objects
    free = np.argwhere(env.free)
    obs = make_observation(free[40], 0.7, 0.9, 3, -1, free[0])
    temps = Temperatures().as_arrays()
    weights = jnp.asarray(np.random.default_rng(1).normal(size=(env.shape[0] * env.shape[1],)), jnp.float32)
    r0 = jnp.asarray(np.random.default_rng(2).normal(0, 0.3, (k, k)), jnp.float32)

    def f(r):
        model = make_model(INTERACTION, next=no.NextObject(r))
        sp = soft_plan(Params().as_arrays(), scene, fields, model, obs, temps)
        return jnp.sum(sp.prob.reshape(-1) * weights) + jnp.sum(sp.belief[1] * jnp.arange(k, dtype=jnp.float32))

    g = np.asarray(jax.jit(jax.grad(f))(r0))
    fj = jax.jit(f)
    h = 1e-2
    for j, i in [(3, 0), (3, 5), (3, 11), (7, 2)]:  # the last object's row (the prior) and another (later steps)
        e = jnp.zeros((k, k), jnp.float32).at[j, i].set(h)
        fd = (float(fj(r0 + e)) - float(fj(r0 - e))) / (2 * h)
        assert g[j, i] == pytest.approx(fd, rel=5e-2, abs=2e-4), (j, i)
    assert np.abs(g[3]).sum() > 0 and np.abs(g[7]).sum() > 0


def _ll_reference(m, t0, ev):
    """The mean log-likelihood in float64 numpy (the model's rows over ``i != j``)."""
    k = t0.shape[0]
    total = 0.0
    for last, nxt, prev, clock in zip(*(np.asarray(x) for x in ev[:4])):
        with np.errstate(divide="ignore"):  # T0[j, j] = 0: masked below
            logits = np.log(t0[last]) + m["residual"][last]
        if "second" in m and prev >= 0:
            logits = logits + m["second"][prev, last]
        if "clock" in m and np.isfinite(clock):
            bins = m["clock"].shape[0]
            logits = logits + m["clock"][int((clock % no.DAY) / no.DAY * bins), last]
        ok = np.arange(k) != last
        top = logits[ok].max()
        total += logits[nxt] - top - np.log(np.exp(logits[ok] - top).sum())
    return total / len(ev.last)


def test_log_likelihood_and_its_gradient_equal_a_float64_reference_and_central_differences():
    """The prediction objective of ``tune --next predicted``: its value is the float64
    reference's, and its gradient in every term (residual, second order, clock) is the
    reference's central differences."""
    import jax

    k = len(CLASSES)
    seqs = [[0, 1, 1, 3, 0, 5], [0, 1, 3, 2], [2, 3, 0, 1, 4], [5, 4, 2]]
    ev = no.transition_events(seqs, clocks=[3600.0, 50000.0, 7200.0, float("nan")])
    assert int(ev.last.shape[0]) == 4 + 3 + 4 + 2 and np.asarray(ev.prev)[0] == -1 and np.asarray(ev.prev)[1] == 0
    rng = np.random.default_rng(3)
    m = {"residual": rng.normal(0, 0.5, (k, k)), "second": rng.normal(0, 0.5, (k, k, k)), "clock": rng.normal(0, 0.5, (2, k, k))}
    i, cls, valid, r = _args(np.ones(k, bool))
    t0 = np.asarray(object_transition(i, cls, valid, r), np.float64)

    def ll(d):
        nxt = no.NextObject(*(jnp.asarray(d[f], jnp.float32) for f in ("residual", "second", "clock")))
        return no.log_likelihood(nxt, i, cls, valid, ev)

    value, g = jax.jit(jax.value_and_grad(ll))({f: jnp.asarray(x, jnp.float32) for f, x in m.items()})
    assert float(value) == pytest.approx(_ll_reference(m, t0, ev), rel=1e-5)
    padded = no.transition_events(seqs, clocks=[3600.0, 50000.0, 7200.0, float("nan")], size=20)
    nxt = no.NextObject(*(jnp.asarray(m[f], jnp.float32) for f in ("residual", "second", "clock")))
    assert float(jax.jit(no.log_likelihood)(nxt, i, cls, valid, padded)) == pytest.approx(float(value), rel=1e-6)
    h = 1e-5
    for field, idx in [("residual", (0, 1)), ("residual", (3, 2)), ("residual", (3, 3)), ("second", (0, 1, 3)),
                       ("second", (1, 3, 0)), ("clock", (0, 3, 0)), ("clock", (1, 1, 3))]:  # fmt: skip
        up, down = ({f: x.copy() for f, x in m.items()} for _ in range(2))
        up[field][idx] += h
        down[field][idx] -= h
        fd = (_ll_reference(up, t0, ev) - _ll_reference(down, t0, ev)) / (2 * h)
        assert float(g[field][idx]) == pytest.approx(fd, rel=1e-3, abs=1e-6), (field, idx)
    assert float(g["residual"][3, 3]) == 0.0 and abs(float(g["residual"][0, 1])) > 1e-3  # j -> j carries nothing
