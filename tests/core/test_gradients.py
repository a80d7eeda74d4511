"""Gradients of the exact planner with respect to every ``Params`` leaf.

``jax.grad`` of a smooth scalar of the plan (log bel^1 of the true next object, a
fixed linear read-out of bel^1..bel^4 and the utility at the target) is checked
against central finite differences twice: of jaxplace itself in float32 (step 1%
of the value), and of the float64 reference in ``tests/reference.py`` (step 1e-6
relative). The states are chosen away from the model's switches (significance
test, moving-away test, speed floor, argmax), and the test checks that the
finite-difference steps cross none of them.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplace as jp
from jaxplace.core.params import FieldConfig, Params
from tests import reference as ref

LEAVES = ("eps_a", "eps_t", "alpha_a", "alpha_t", "f_update", "min_speed")
BED, SOFA, CUP, CHAIR, TABLE = (ref.CLASSES.index(c) for c in ("bed", "sofa", "cup", "chair", "table"))
ROWS = [
    "........",
    "...##...",
    "...##...",
    "........",
    "........",
    "###.####",
    "......#.",
]
OBJECTS = [(BED, (0, 0)), (CUP, (0, 7)), (CHAIR, (4, 0)), (SOFA, (4, 7)), (TABLE, (2, 6)), (CUP, (6, 7))]
STATIC = jp.static_sizes(FieldConfig(), 0.5)
prepare_jit = jax.jit(jp.prepare, static_argnames=("max_steps", "snap_cells"))


def interaction(seed=0):
    rng = np.random.default_rng(seed)
    return rng.dirichlet(np.ones(17), size=17).astype(np.float32).astype(np.float64)


def scenario(**kw) -> ref.Scenario:
    base = dict(
        free=np.array([[c == "." for c in row] for row in ROWS]),
        resolution=0.5,
        obj_cell=np.array([c for _, c in OBJECTS]),
        obj_class=np.array([k for k, _ in OBJECTS]),
        interaction=interaction(),
        person=(3, 3),
        theta=float(np.float32(-0.4)),  # facing north-east-ish: the west objects are behind
        speed=0.1,  # below the floor: v = min_speed
        eps_a=0.15,
        eps_t=0.2,
        alpha_a=1.3,
        alpha_t=0.8,
        away_angle=1.8,
        f_update=2.5,
        min_speed=0.3,
    )
    base.update(kw)
    return ref.Scenario(**base)


def with_params(sc: ref.Scenario, values: dict) -> ref.Scenario:
    return dataclasses.replace(sc, **values)


def params_of(sc: ref.Scenario) -> Params:
    return Params(*(np.float32(getattr(sc, n)) for n in Params._fields))


G = np.random.default_rng(1).normal(size=(4, len(OBJECTS)))


def readout(belief, utility_max, true_next):
    """The scalar: log bel^1 of the true next object + a fixed linear read-out of
    bel^1..bel^4 + 0.1 * U at the target."""
    return math.log(belief[0, true_next]) + float((G * belief).sum()) + 0.1 * utility_max


def make_loss(sc: ref.Scenario, true_next: int):
    scene = jp.make_scene(sc.free, np.float32(sc.resolution), sc.obj_cell, sc.obj_class)
    model = jp.make_model(np.asarray(sc.interaction, np.float32), sc.help)
    obs = jp.make_observation(sc.person, np.float32(sc.theta), np.float32(sc.speed), sc.last_object, sc.last_class)
    fields = prepare_jit(scene, FieldConfig(), **STATIC)
    g = jnp.asarray(G, jnp.float32)

    def loss(params: Params):
        p = jp.plan(params, scene, fields, model, obs)
        return jnp.log(p.belief[0, true_next]) + (g * p.belief).sum() + 0.1 * p.utility_max

    return jax.jit(jax.value_and_grad(loss))


def reference_loss(sc: ref.Scenario, true_next: int) -> float:
    r = ref.plan(sc)
    assert r.valid
    return readout(r.belief, r.utility_max, true_next)


def switches(sc: ref.Scenario):
    """Everything the exact model decides discretely at this state."""
    r = ref.plan(sc)
    return (tuple(r.w), r.target, tuple(np.nan_to_num(r.da, nan=-1) > sc.away_angle), sc.speed < sc.min_speed)


def check_gradients(sc: ref.Scenario, true_next: int, active: tuple[str, ...]):
    vg = make_loss(sc, true_next)
    p0 = params_of(sc).as_arrays()
    value, grad = vg(p0)
    assert np.isfinite(float(value))
    for name in Params._fields:
        assert np.isfinite(float(getattr(grad, name))), name
    assert float(value) == pytest.approx(reference_loss(sc, true_next), rel=1e-5)
    state = switches(sc)
    for name in LEAVES:
        x = float(getattr(sc, name))
        g = float(getattr(grad, name))
        # float32 central difference of jaxplace itself, 1% steps
        h = 1e-2 * x
        hi = with_params(sc, {name: x + h})
        lo = with_params(sc, {name: x - h})
        assert switches(hi) == state and switches(lo) == state, name  # no switch crossed
        up = float(vg(params_of(hi).as_arrays())[0])
        down = float(vg(params_of(lo).as_arrays())[0])
        fd32 = (up - down) / (float(np.float32(x + h)) - float(np.float32(x - h)))
        # float64 central difference of the reference
        h64 = 1e-6 * x
        fd64 = (
            reference_loss(with_params(sc, {name: x + h64}), true_next)
            - reference_loss(with_params(sc, {name: x - h64}), true_next)
        ) / (2 * h64)
        scale = max(abs(fd64), 1e-3)
        assert abs(g - fd64) <= 2e-3 * scale + 1e-5, (name, g, fd64)
        assert abs(g - fd32) <= 1e-2 * scale + 1e-4, (name, g, fd32)
        if name in active:
            assert abs(fd64) > 1e-5, name  # the parameter matters here: a zero gradient would fail
        else:
            assert g == 0.0 and abs(fd64) < 1e-9, name
    assert float(grad.away_angle) == 0.0  # a switch threshold: no gradient away from it


def test_gradients_match_finite_differences():
    sc = scenario()
    r = ref.plan(sc)
    # the state is the one meant: every object reachable but the walled-off cup,
    # some objects behind the person (moving away), the speed floor active
    assert r.valid and r.reach.sum() == 5 and not r.reach[5]
    assert np.nansum(r.da > sc.away_angle) >= 1 and sc.speed < sc.min_speed
    check_gradients(sc, true_next=0, active=LEAVES)


def test_gradients_on_an_object_above_the_speed_floor():
    """Person on the sofa's cell (da = dt = 0 there), speed above the floor (so
    min_speed has no effect), facing the sofa's neighbours."""
    sc = scenario(person=(4, 7), theta=float(np.float32(2.5)), speed=0.8, last_object=4)
    r = ref.plan(sc)
    assert r.valid and r.dist[3][4, 7] == 0 and np.nansum(r.da > sc.away_angle) >= 1
    check_gradients(sc, true_next=3, active=("eps_a", "eps_t", "alpha_a", "alpha_t", "f_update"))
