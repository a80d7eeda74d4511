"""The relaxed planner of SPEC 12 (``jaxplace.core.relaxed``) and its relaxations.

* Each relaxation tends to its exact rule as its temperature goes to 0: the
  significance test of ``w(n)`` (structural ties and "none significant" included),
  the moving-away switch, the speed floor, the argmax over cells and over pruned
  candidates, and the whole relaxed plan (belief, ``w(n)`` and all the target
  probability on the exact target).
* Gradients of a scalar of the relaxed plan with respect to every ``Params`` leaf
  and ``eps_d`` are finite for random parameters and for degenerate scenarios
  (zero speed, person on an object, unreachable objects, one reachable object), and
  equal central finite differences (the relaxed model is smooth everywhere).

One map and one padded shape for every case, so each function compiles once.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplace as jp
from jaxplace.core.belief import help_weights, log_likelihood, moving_away, soft_significant, speed_floor
from jaxplace.core.candidates import Pruning, select_candidate, soft_select_candidate
from jaxplace.core.params import FieldConfig, Params, Temperatures
from jaxplace.core.relaxed import soft_plan
from jaxplace.core.utility import select_target, soft_argmax, soft_select_target

ROWS = [
    "..........#...",
    "...##.....#...",
    "...##.....#...",
    "..........#...",
    "..........#...",
    "###.#######...",
    "......#.......",
]
CLS = {c: i for i, c in enumerate(jp.CLASSES)}
OBJECTS = [
    ("bed", (0, 0)),
    ("cup", (0, 8)),
    ("chair", (4, 0)),
    ("sofa", (4, 8)),
    ("table", (2, 6)),
    ("cup", (6, 5)),
    ("refrigerator", (0, 13)),  # behind the wall: unreachable from the left part
]
RES = 0.5
STATIC = jp.static_sizes(FieldConfig(), RES)
COLD = Temperatures(tau_w=1e-7, tau_u=1e-4, tau_away=1e-6, tau_v=1e-7).as_arrays()


def _scene(objects=OBJECTS):
    free = np.array([[c == "." for c in row] for row in ROWS])
    return jp.make_scene(free, RES, [c for _, c in objects], [CLS[n] for n, _ in objects])


@pytest.fixture(scope="module")
def world():
    scene = _scene()
    rng = np.random.default_rng(0)
    model = jp.make_model(rng.dirichlet(np.ones(17), size=17))
    fields = jax.jit(jp.prepare, static_argnames=("max_steps", "snap_cells"))(scene, FieldConfig(), **STATIC)
    cand = jp.prune(scene, fields, model, settings=Pruning(hull=False))
    return scene, fields, model, cand


exact_plan = jax.jit(jp.plan)
relaxed = jax.jit(soft_plan)
relaxed_cand = jax.jit(lambda p, s, f, m, o, t, c, e: soft_plan(p, s, f, m, o, t, c, e))


def obs(cell, theta=0.3, speed=0.8, last=-1):
    return jp.make_observation(cell, np.float32(theta), np.float32(speed), last)


# --------------------------------------------------------------------------- relaxations -> exact


def test_soft_significance_tends_to_the_exact_rule():
    reach = jnp.array([True, True, True, True, True, False])
    help_ = jnp.array([True, False, True, False, True, True])
    beliefs = [
        [0.6, 0.1, 0.1, 0.1, 0.1, 0.0],  # one significant
        [0.2, 0.2, 0.2, 0.2, 0.2, 0.0],  # none significant: all reachable count
        [0.35, 0.35, 0.1, 0.1, 0.1, 0.0],  # two-valued, counts 2 and 3
        [0.5, 0.5, 0.0, 0.0, 0.0, 0.0],
    ]
    two = jnp.array([True, True, False, False, False, False])  # two reachable: a structural tie at mu + sigma
    for b in beliefs:
        bel = jnp.asarray([b, b[::-1][1:] + b[-1:]], jnp.float32)
        for r in (reach, two):
            for k in (1.0, 0.5):
                exact = np.asarray(help_weights(bel, r, help_, k))
                errs = [
                    np.abs(np.asarray(help_weights(bel, r, help_, k, jnp.float32(t))) - exact).max()
                    for t in (1e-2, 1e-4, 1e-8)
                ]
                assert errs[-1] < 1e-5, (b, errs)
                assert errs[0] >= errs[-1]
    # the soft mask itself: exact indicator (none significant -> every reachable object)
    bel = jnp.asarray([beliefs[1]], jnp.float32)
    np.testing.assert_allclose(
        np.asarray(soft_significant(bel, reach, jnp.float32(1e-8)))[0], np.asarray(reach), atol=1e-6
    )


def test_soft_moving_away_and_speed_floor_tend_to_the_exact_rules():
    da = jnp.linspace(0.0, math.pi, 41)
    da = da[jnp.abs(da - 1.5) > 1e-3]
    exact = np.asarray(moving_away(da, jnp.float32(1.5)))
    for t, tol in ((1e-1, 0.5), (1e-3, 0.05), (1e-6, 1e-6)):
        assert np.abs(np.asarray(moving_away(da, jnp.float32(1.5), jnp.float32(t))) - exact).max() <= tol
    v = jnp.linspace(0.0, 1.0, 11)
    for t in (1e-1, 1e-3, 1e-6):
        err = np.abs(np.asarray(speed_floor(v, jnp.float32(0.35), jnp.float32(t))) - np.maximum(np.asarray(v), 0.35))
        assert err.max() <= t * math.log(2) + 1e-6


def test_soft_likelihood_tends_to_the_exact_one():
    p = Params().as_arrays()
    dist = jnp.array([0.0, 1.0, 2.5, 4.0, 3.0], jnp.float32)
    theta_opt = jnp.array([jnp.nan, 0.2, 2.0, -2.9, 1.0], jnp.float32)
    reach = jnp.array([True, True, True, True, False])
    for speed in (0.0, 0.9):
        exact = np.asarray(log_likelihood(p, dist, theta_opt, jnp.float32(0.1), jnp.float32(speed), reach))
        soft = np.asarray(log_likelihood(p, dist, theta_opt, jnp.float32(0.1), jnp.float32(speed), reach, COLD))
        np.testing.assert_allclose(soft[:4], exact[:4], rtol=1e-5)
        assert soft[4] == exact[4] == -np.inf


def test_soft_argmax_tends_to_the_exact_target(world):
    scene, fields, _, _ = world
    rng = np.random.default_rng(3)
    k = scene.obj_class.shape[0]
    lab = fields.label
    for _ in range(4):
        a = jnp.asarray(rng.dirichlet(np.ones(k)) * (rng.random(k) < 0.7), jnp.float32)
        u = jp.utility_map(a, fields.inv_dist)
        robot = jnp.array([3, 2], jnp.int32)
        cands = scene.free & (lab == lab[3, 2])
        target, umax = select_target(u, cands, robot)
        for t, tol in ((1e-2, 0.5), (1e-5, 1e-6)):
            p = np.asarray(soft_select_target(u, cands, robot, jnp.float32(t)))
            assert abs(p.sum() - 1) < 1e-5
            assert p[int(target[0]), int(target[1])] >= 1 - tol
    # nothing to help with anywhere: all the probability stays on the robot's cell
    zero = jnp.zeros_like(fields.inv_dist[0])
    p = np.asarray(soft_select_target(zero, scene.free, jnp.array([3, 2], jnp.int32), jnp.float32(0.1)))
    assert p[3, 2] == 1.0 and p.sum() == 1.0
    assert float(soft_argmax(jnp.zeros(5), jnp.ones(5, bool), jnp.float32(0.1)).sum()) == 0.0


def test_soft_candidate_selection_tends_to_the_exact_one(world):
    scene, fields, _, cand = world
    rng = np.random.default_rng(4)
    k = scene.obj_class.shape[0]
    w = scene.free.shape[1]
    for _ in range(4):
        a = jnp.asarray(rng.dirichlet(np.ones(k)), jnp.float32)
        robot = jnp.array([6, 1], jnp.int32)
        target, _ = select_candidate(a, cand, fields.label, robot)
        p, go = soft_select_candidate(a, cand, fields.label, robot, jnp.float32(1e-5))
        i = int(np.flatnonzero(np.asarray(cand.index) == int(target[0]) * w + int(target[1]))[0])
        assert bool(go) and float(p[i]) > 1 - 1e-6


@pytest.mark.parametrize(
    "cell,theta,speed,last",
    [((3, 2), 0.3, 0.8, 0), ((6, 1), -2.0, 0.0, 2), ((3, 7), 1.2, 1.1, -1), ((0, 8), 0.1, 0.0, 4)],
)
def test_relaxed_plan_tends_to_the_exact_plan(world, cell, theta, speed, last):
    scene, fields, model, cand = world
    o = obs(cell, theta, speed, last)
    params = Params(alpha_a=1.3, alpha_t=0.7, sig_k=0.8).as_arrays()
    ex = exact_plan(params, scene, fields, model, o)
    for full in (True, False):
        sp = (
            relaxed(params, scene, fields, model, o, COLD)
            if full
            else relaxed_cand(params, scene, fields, model, o, COLD, cand, None)
        )
        np.testing.assert_allclose(np.asarray(sp.belief), np.asarray(ex.belief), rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(np.asarray(sp.w), np.asarray(ex.w), atol=1e-5)
        tr, tc = (int(x) for x in ex.target)
        if full:
            assert float(sp.prob[tr, tc]) > 1 - 1e-4
        else:
            i = np.flatnonzero(np.asarray(cand.index) == tr * scene.free.shape[1] + tc)
            assert i.size == 1 and float(sp.prob[i[0]]) > 1 - 1e-4


def test_relaxed_plan_with_eps_d_matches_prepared_fields(world):
    """``eps_d`` given to the relaxed planner = fields prepared with that ``eps_d``."""
    scene, fields, model, cand = world
    o = obs((3, 2))
    p = Params().as_arrays()
    f2 = jax.jit(jp.prepare, static_argnames=("max_steps", "snap_cells"))(scene, FieldConfig(eps_d=2.0), **STATIC)
    a = relaxed(p, scene, f2, model, o, Temperatures().as_arrays())
    b = jax.jit(soft_plan)(p, scene, fields, model, o, Temperatures().as_arrays(), None, jnp.float32(2.0))
    np.testing.assert_allclose(np.asarray(a.prob), np.asarray(b.prob), rtol=1e-5, atol=1e-8)


# --------------------------------------------------------------------------- gradients


@pytest.fixture(scope="module")
def loss_fns(world):
    """A scalar of the relaxed plan as a function of the parameters ``x`` (``_x``), an
    observation, the true next object and an object: log bel^1 of the true next
    object, a read-out of every bel^n and w(n), and the expected distance from the
    soft target (over the pruned candidates) to the object. Compiled once."""
    scene, fields, model, cand = world
    k = fields.dist.shape[0]
    idx = jnp.maximum(cand.index, 0)
    g = jnp.asarray(np.random.default_rng(7).normal(size=(4, k)), jnp.float32)
    temps = Temperatures().as_arrays()

    def loss(x, o, true_next, target_obj):
        d_to = jnp.where(cand.index >= 0, fields.dist.reshape(k, -1)[target_obj][idx], 0.0)
        d_to = jnp.where(jnp.isfinite(d_to), d_to, 0.0)
        params = Params(
            eps_a=x[0],
            eps_t=x[1],
            alpha_a=x[2],
            alpha_t=x[3],
            away_angle=x[4],
            f_update=jnp.float32(2.0),
            min_speed=x[5],
            sig_k=x[6],
        )
        sp = soft_plan(params, scene, fields, model, o, temps, cand, x[7])
        lb = jnp.log(jnp.maximum(sp.belief[0, true_next], 1e-30))
        return lb + (g * sp.belief).sum() + sp.w.sum() + (sp.prob * d_to).sum()

    return jax.jit(jax.value_and_grad(loss)), jax.jit(loss)


def _x(rng=None):
    """eps_a, eps_t, alpha_a, alpha_t, away_angle, min_speed, sig_k, eps_d: SPEC's or random."""
    if rng is None:
        return np.array([0.1, 0.1, 1.0, 1.0, math.pi / 2, 0.2, 1.0, 0.5], np.float32)
    return np.array(
        [
            rng.uniform(0.02, 1.0),
            rng.uniform(0.02, 1.0),
            rng.uniform(0.0, 3.0),
            rng.uniform(0.0, 3.0),
            rng.uniform(0.3, 3.0),
            rng.uniform(0.05, 1.0),
            rng.uniform(0.0, 2.5),
            rng.uniform(0.1, 5.0),
        ],
        np.float32,
    )


DEGENERATE = {  # (cell, theta, speed, last object, true next object)
    "zero speed": ((3, 2), 0.5, 0.0, 1, 1),
    "person on an object": ((4, 0), 0.0, 0.7, 0, 1),
    "standing on an object": ((0, 8), 1.0, 0.0, -1, 3),
    "an unreachable object": ((6, 1), 3.0, 0.9, -1, 2),  # the refrigerator behind the wall
    "one reachable object": ((6, 9), 2.0, 0.5, -1, 6),  # only the refrigerator
}


@pytest.mark.parametrize("case", list(DEGENERATE))
def test_relaxed_gradients_are_finite(world, loss_fns, case):
    cell, theta, speed, last, true_next = DEGENERATE[case]
    vg, _ = loss_fns
    o = obs(cell, theta, speed, last)
    rng = np.random.default_rng(11)
    for x in [_x()] + [_x(rng) for _ in range(4)]:
        value, grad = vg(jnp.asarray(x), o, true_next, 3)
        assert np.isfinite(float(value)), case
        assert np.all(np.isfinite(np.asarray(grad))), (case, x, grad)
    if case == "one reachable object":  # all belief on it: the belief does not depend on the parameters
        scene, fields, model, cand = world
        sp = relaxed_cand(Params().as_arrays(), scene, fields, model, o, Temperatures().as_arrays(), cand, None)
        assert float(sp.belief[0, 6]) == 1.0


def test_relaxed_gradients_equal_finite_differences(loss_fns):
    vg, loss = loss_fns
    o = obs((3, 7), 1.2, 0.6, 1)

    def f(x):
        return loss(x, o, 3, 3)

    rng = np.random.default_rng(5)
    checked = 0
    for x in [_x(), _x(rng), _x(rng)]:
        _, grad = vg(jnp.asarray(x), o, 3, 3)
        grad = np.asarray(grad)
        for i in range(len(x)):
            h = 2e-3 * max(abs(float(x[i])), 0.1)
            up, down = x.copy(), x.copy()
            up[i] += h
            down[i] -= h
            fd = (float(f(jnp.asarray(up))) - float(f(jnp.asarray(down)))) / (2 * h)
            assert grad[i] == pytest.approx(fd, rel=0.05, abs=2e-3), (i, x, grad[i], fd)
            checked += abs(fd) > 1e-2
    assert checked >= 8  # the check is not vacuous: many leaves have a real effect
