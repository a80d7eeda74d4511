"""The planner core (SPEC 3-9) against the float64 reference of ``tests/reference.py``
on random scenarios, and hand-made cases whose expected numbers are derived in the
comments from SPEC's text alone.

Every scenario is drawn into one padded canvas (blocked cells, invalid objects), so
one compilation serves them all; padding is inert, which the reference (run on the
unpadded map) checks as a side effect.
"""

from __future__ import annotations

import collections
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplace as jp
from jaxplace.core.params import FieldConfig, Params
from jaxplace.formats.environment import Environment, stack_scenes, to_scene
from tests import reference as ref

H, W, KP = 12, 12, 6  # the canvas: grid and object slots
STATIC = jp.static_sizes(FieldConfig(lookahead=1.0, snap_radius=1.0), 0.25)
N_MAX = 4
SQ2 = math.sqrt(2.0)
UNIFORM = np.full((17, 17), 1.0 / 17.0)
BED, SOFA, CUP, CHAIR, BATHTUB = (ref.CLASSES.index(c) for c in ("bed", "sofa", "cup", "chair", "bathtub"))

TRACES: collections.Counter = collections.Counter()


def _prepare(scene, config, *, max_steps, snap_cells):
    TRACES["prepare"] += 1  # runs only while tracing
    return jp.prepare(scene, config, max_steps=max_steps, snap_cells=snap_cells)


def _plan(params, scene, fields, model, obs, n_max):
    TRACES["plan"] += 1
    return jp.plan_with_utility(params, scene, fields, model, obs, n_max)


prepare_jit = jax.jit(_prepare, static_argnames=("max_steps", "snap_cells"))
plan_jit = jax.jit(_plan, static_argnames=("n_max",))
plan_pruned_jit = jax.jit(jp.plan, static_argnames=("n_max",))
plan_states_jit = jax.jit(jp.plan_states, static_argnums=(5,))
plan_batch_jit = jax.jit(jp.plan_batch, static_argnums=(5,))
prepare_batch_jit = jax.jit(jax.vmap(functools.partial(jp.prepare, **STATIC)))


def test_static_sizes_cover_the_canvas_settings():
    # lookahead 1 m at 0.25 m per cell: at most 4 steps; snap radius 1 m: 4 cells
    assert STATIC == {"max_steps": 4, "snap_cells": 4}


def test_classes_and_help_follow_spec():
    assert jp.CLASSES == ref.CLASSES
    np.testing.assert_array_equal(jp.default_help(), ref.DEFAULT_HELP)


# --------------------------------------------------------------------------- harness


def jax_inputs(sc: ref.Scenario, explicit_eps_d: bool):
    """The jaxplace pytrees of a reference scenario, padded to the canvas."""
    h, w = sc.free.shape
    k = len(sc.obj_class)
    free = np.zeros((H, W), bool)
    free[:h, :w] = sc.free
    cell = np.zeros((KP, 2), np.int32)
    cls = np.zeros(KP, np.int32)
    valid = np.zeros(KP, bool)
    cell[:k], cls[:k], valid[:k] = sc.obj_cell, sc.obj_class, True
    scene = jp.make_scene(free, np.float32(sc.resolution), cell, cls, valid)
    eps_d = sc.eps_d
    if explicit_eps_d:
        eps_d = sc.resolution if eps_d is None else eps_d
    config = FieldConfig(
        np.float32(sc.lookahead), np.float32(sc.snap_radius), None if eps_d is None else np.float32(eps_d)
    )
    model = jp.make_model(np.asarray(sc.interaction, np.float32), np.asarray(sc.help, bool))
    obs = jp.make_observation(
        sc.person, np.float32(sc.theta), np.float32(sc.speed), sc.last_object, sc.last_class, sc.robot
    )
    params = Params(
        eps_a=sc.eps_a, eps_t=sc.eps_t, alpha_a=sc.alpha_a, alpha_t=sc.alpha_t, away_angle=sc.away_angle,
        f_update=sc.f_update, min_speed=sc.min_speed,
    ).as_arrays()
    return params, scene, config, model, obs


def run(sc: ref.Scenario, explicit_eps_d: bool = False):
    params, scene, config, model, obs = jax_inputs(sc, explicit_eps_d)
    fields = prepare_jit(scene, config, **STATIC)
    plan, u = plan_jit(params, scene, fields, model, obs, n_max=sc.n_max)
    return jax.tree.map(np.asarray, plan), np.asarray(u)


def scenario(rows, r, objects, person, theta=0.0, speed=1.0, **kw) -> ref.Scenario:
    """A hand-made scenario: map rows ('.' free, '#' blocked), objects [(class, cell)]."""
    free = np.array([[c == "." for c in row] for row in rows], bool)
    kw.setdefault("interaction", UNIFORM)
    return ref.Scenario(
        free=free,
        resolution=r,
        obj_cell=np.array([c for _, c in objects], np.int64).reshape(-1, 2),
        obj_class=np.array([k for k, _ in objects], np.int64),
        person=person,
        theta=theta,
        speed=speed,
        **kw,
    )


def assert_invalid(p):
    assert not bool(p.valid)
    assert (p.belief == 0).all() and (p.w == 0).all() and float(p.utility_max) == 0.0


def check_target(sc, p, u_ref, candidates, robot):
    """Target rule (SPEC 9) against the reference utility: the first maximiser in
    row-major order; where the top two reference values are within float32 noise,
    any of them (its reference value must be within 1e-5 of the maximum)."""
    target = tuple(int(x) for x in p.target)
    best = float(u_ref[candidates].max()) if candidates.any() else 0.0
    if best <= 0:
        assert target == tuple(robot)
        assert float(p.utility_max) == 0.0
        return "stay"
    assert candidates[target]
    assert u_ref[target] >= best * (1 - 1e-5)
    assert float(p.utility_max) == pytest.approx(best, rel=1e-5)
    flat = np.where(candidates, u_ref, -np.inf).ravel()
    first = int(np.argmax(flat))
    near = np.flatnonzero(flat >= best * (1 - 1e-5))
    if len(near) == 1:
        assert target == tuple(int(x) for x in np.unravel_index(first, u_ref.shape))
        return "exact"
    return "near-tie"


def compare(sc: ref.Scenario, p, u=None, pruned=None) -> dict:
    """Assert a jaxplace plan equals the reference plan; return what was exercised."""
    res = ref.plan(sc)
    assert bool(p.valid) == res.valid, res.reason
    if not res.valid:
        assert_invalid(p)
        if pruned is not None:
            assert_invalid(pruned)
        return {"invalid": res.reason}
    k = len(sc.obj_class)
    np.testing.assert_allclose(p.belief[:, :k], res.belief, rtol=1e-5, atol=1e-6)
    assert (p.belief[:, k:] == 0).all()
    w = np.asarray(p.w, np.float64)
    # Equal, structural ties at the significance threshold included (with two
    # reachable objects the larger belief is exactly mu + sigma: w_options then
    # lists what either side of the threshold would give).
    tie = any(len(o) > 1 for o in res.w_options)
    np.testing.assert_allclose(w, res.w, atol=1e-6, err_msg=f"options {res.w_options}")
    # the reference utility map (with the w just checked), on the canvas
    u_ref = np.zeros((H, W))
    u_ref[: sc.free.shape[0], : sc.free.shape[1]] = np.where(
        res.candidates, ref.utility_map(sc, res.dist, res.belief, w), 0.0
    )
    cand = np.zeros((H, W), bool)
    cand[: sc.free.shape[0], : sc.free.shape[1]] = res.candidates
    if u is not None:
        np.testing.assert_allclose(u, u_ref, rtol=1e-5, atol=1e-6 * max(1.0, u_ref.max()))
    how = check_target(sc, p, u_ref, cand, res.robot)
    if pruned is not None:
        np.testing.assert_allclose(pruned.belief, p.belief, rtol=1e-6, atol=1e-7)
        check_target(sc, pruned, u_ref, cand, res.robot)
    return {
        "target": how,
        "threshold_tie": tie,
        "unreachable": bool((~res.reach).any()),
        "snapped": res.person != tuple(sc.person),
        "robot": sc.robot is not None,
        "away": bool(np.any(res.da > sc.away_angle)),
        "floored": sc.speed < sc.min_speed,
        "on_object": bool(np.any(res.dist[:, res.person[0], res.person[1]] == 0)),
        "mode": "index" if sc.last_object >= 0 else ("class" if sc.last_class >= 0 else "unknown"),
    }


# --------------------------------------------------------------------------- random scenarios


def f32(x) -> float:
    return float(np.float32(x))


def random_scenario(rng, h=None, w=None, k=None) -> ref.Scenario:
    h = int(rng.integers(3, H + 1)) if h is None else h
    w = int(rng.integers(3, W + 1)) if w is None else w
    free = rng.random((h, w)) >= rng.uniform(0.1, 0.45)
    deep = None
    if h >= 7 and w >= 7 and rng.random() < 0.4:  # a solid block: its centre may be too far to snap
        i, j = rng.integers(0, h - 4), rng.integers(0, w - 4)
        free[i : i + 5, j : j + 5] = False
        deep = np.array([i + 2, j + 2])
    if free.sum() < 2:
        free[0, :2] = True
    fc, bc = np.argwhere(free), np.argwhere(~free)
    k = int(rng.integers(1, KP + 1)) if k is None else k
    cells = fc[rng.integers(0, len(fc), k)]
    palette = rng.choice(17, size=4, replace=False)  # few classes: m(c) > 1 happens
    cls = palette[rng.integers(0, 4, k)]
    interaction = np.zeros((17, 17))
    for a in range(17):  # sparse rows: some object rows of T get no mass
        support = rng.random(17) < 0.5
        support[rng.integers(17)] = True
        interaction[a, support] = rng.dirichlet(np.ones(support.sum()))
    interaction = interaction.astype(np.float32).astype(np.float64)
    u = rng.random()
    if deep is not None and u < 0.1:
        person = deep
    elif u < 0.2 and len(bc):
        person = bc[rng.integers(len(bc))]
    elif u < 0.25:
        person = cells[rng.integers(k)]  # standing on an object
    else:
        person = fc[rng.integers(len(fc))]
    u = rng.random()
    robot = None
    if deep is not None and u < 0.2:
        robot = deep
    elif u < 0.5:
        robot = fc[rng.integers(len(fc))]
    elif u < 0.7 and len(bc):
        robot = bc[rng.integers(len(bc))]
    mode = int(rng.integers(3))
    r = float(rng.choice([0.25, 0.5]))
    return ref.Scenario(
        free=free,
        resolution=r,
        obj_cell=cells,
        obj_class=cls,
        interaction=interaction,
        person=(int(person[0]), int(person[1])),
        theta=f32(rng.uniform(-math.pi, math.pi)),
        speed=f32(0.0 if rng.random() < 0.2 else rng.uniform(0.0, 1.5)),
        last_object=int(rng.integers(k)) if mode == 0 else -1,
        last_class=int(rng.integers(17)) if mode == 1 else -1,
        robot=None if robot is None else (int(robot[0]), int(robot[1])),
        help=rng.random(17) < 0.5,
        eps_a=f32(rng.uniform(0.05, 0.3)),
        eps_t=f32(rng.uniform(0.05, 0.3)),
        alpha_a=f32(rng.uniform(0.5, 2.0)),
        alpha_t=f32(rng.uniform(0.5, 2.0)),
        away_angle=f32(rng.uniform(1.2, 2.0)),
        f_update=f32(rng.uniform(1.0, 4.0)),
        min_speed=f32(rng.uniform(0.1, 0.4)),
        lookahead=float(rng.choice([0.0, 0.5, 1.0])),
        snap_radius=float(rng.choice([0.5, 1.0])),
        eps_d=float(r * rng.choice([0.5, 1.0, 2.0])),
    )


def test_random_scenarios_equal_reference():
    rng = np.random.default_rng(2024)
    seen = collections.Counter()
    for _ in range(200):
        sc = random_scenario(rng)
        p, u = run(sc, explicit_eps_d=True)
        params, scene, config, model, obs = jax_inputs(sc, True)
        fields = prepare_jit(scene, config, **STATIC)
        cand = jp.prune(scene, fields, model, size=H * W)
        pruned = jax.tree.map(np.asarray, plan_pruned_jit(params, scene, fields, model, obs, N_MAX, cand))
        info = compare(sc, p, u, pruned)
        for key, val in info.items():
            seen[(key, val)] += 1
    # the draw exercised every branch it is meant to
    assert seen[("target", "exact")] >= 50 and seen[("target", "stay")] >= 5
    assert seen[("invalid", "person cannot be snapped")] >= 1
    assert seen[("invalid", "robot cannot be snapped")] >= 1
    assert seen[("invalid", "no object reachable")] >= 1
    for key in ("unreachable", "snapped", "robot", "away", "floored", "on_object"):
        assert seen[(key, True)] >= 5, key
    for mode in ("index", "class", "unknown"):
        assert seen[("mode", mode)] >= 20
    assert seen[("threshold_tie", True)] >= 5  # the structural ties occur, and w matched


# --------------------------------------------------------------------------- hand-made: SPEC 6 and 7

CORRIDOR = ["......."]  # 1 x 7; bed at the west end, chair at the east end


def corridor(**kw):
    kw.setdefault("person", (0, 3))
    return scenario(CORRIDOR, 0.5, [(BED, (0, 0)), (CHAIR, (0, 6))], **kw)


def two_object_belief(lik0, lik1, prior=(0.5, 0.5)):
    """bel^1..bel^4 when T = [[0, 1], [1, 0]] (two objects: each row's only other
    object gets all its mass): bel^1 ∝ lik * prior, then the two entries swap."""
    b = np.array([lik0 * prior[0], lik1 * prior[1]])
    b = b / b.sum()
    return np.array([b, b[::-1], b, b[::-1]])


def test_corridor_likelihood_belief_w_utility():
    """Person mid-corridor at (0, 3), facing east (theta 0), 1 m/s; r = 0.5 m.
    d = 1.5 m to both. theta_opt (lookahead 1 m = 2 cells): pi to the bed (west),
    0 to the chair. da_bed = |wrap(0 - pi)| = pi > pi/2: moving away, so
    dt_bed = 1.5 / 1 + 1 / f_update = 2.0; da_chair = 0, dt_chair = 1.5.
    P = (da + 0.1)^-1 (dt + 0.1)^-1. Unknown last object: column mean of
    T = [[0, 1], [1, 0]] is (1/2, 1/2)."""
    lik_bed = 1 / (math.pi + 0.1) / 2.1
    lik_chair = 1 / 0.1 / 1.6
    bel = two_object_belief(lik_bed, lik_chair)
    p, u = run(corridor())
    assert bool(p.valid)
    np.testing.assert_allclose(p.belief[:, :2], bel, rtol=1e-5)
    # Two reachable objects: the larger belief is exactly mu + sigma, so none is
    # significant; all count and w = 1/2 (the bed helps, the chair does not).
    np.testing.assert_allclose(p.w, [0.5] * 4)
    # c = (1/2, 1/4, 1/8, 1/16); a_bed = c1 bel1 + c2 bel2 + ... on the bed's column
    a_bed = 0.5 * bel[0, 0] + 0.25 * bel[1, 0] + 0.125 * bel[2, 0] + 0.0625 * bel[3, 0]
    # U(0, c) = a_bed / (d_bed + eps_d), eps_d = r = 0.5 by default; max at the bed
    np.testing.assert_allclose(u[0, :7], a_bed / (0.5 * np.arange(7) + 0.5), rtol=1e-5)
    assert tuple(p.target) == (0, 0)
    assert float(p.utility_max) == pytest.approx(a_bed / 0.5, rel=1e-5)
    compare(corridor(), p, u)  # and the reference agrees


def test_two_object_significance_tie_never_flips():
    """Many states of the two-object corridor: w(n) must be 1/2 in every one (the
    tie at mu + sigma is structural; float32 rounding must not decide it)."""
    sc = corridor()
    params, scene, config, model, _ = jax_inputs(sc, False)
    fields = prepare_jit(scene, config, **STATIC)
    rng = np.random.default_rng(0)
    n = 512
    obs = jp.Observation(
        jnp.asarray(np.stack([np.zeros(n), rng.integers(0, 7, n)], -1), jnp.int32),
        jnp.asarray(rng.uniform(-math.pi, math.pi, n), jnp.float32),
        jnp.asarray(rng.uniform(0.0, 2.0, n), jnp.float32),
        jnp.asarray(rng.integers(-1, 2, n), jnp.int32),
        jnp.full(n, -1, jnp.int32),
        jnp.full((n, 2), -1, jnp.int32),
    )
    plans = plan_states_jit(params, scene, fields, model, obs, N_MAX, None)
    assert bool(np.all(plans.valid))
    np.testing.assert_array_equal(np.asarray(plans.w), 0.5)


def test_zero_speed_is_floored():
    """speed 0 -> v = min_speed = 0.2 m/s: dt_bed = 1.5 / 0.2 + 0.5 = 8.0 (away),
    dt_chair = 1.5 / 0.2 = 7.5. Any speed below the floor gives the same plan."""
    bel = two_object_belief(1 / (math.pi + 0.1) / 8.1, 1 / 0.1 / 7.6)
    for speed in (0.0, 0.1, 0.2):
        p, _ = run(corridor(speed=speed))
        np.testing.assert_allclose(p.belief[:, :2], bel, rtol=1e-5)
    # above the floor it is used as is: 0.5 m/s -> dt = 3.5 and 3.0
    p, _ = run(corridor(speed=0.5))
    np.testing.assert_allclose(p.belief[:, :2], two_object_belief(1 / (math.pi + 0.1) / 3.6, 1 / 0.1 / 3.1), rtol=1e-5)


def test_moving_away_adds_one_over_f_update():
    """f_update = 4 Hz: the bed (behind the person) gets dt = 1.5 + 1/4 = 1.75.
    away_angle = 3.2 > pi: nothing is ever "away", dt_bed = 1.5."""
    p, _ = run(corridor(f_update=4.0))
    np.testing.assert_allclose(p.belief[:, :2], two_object_belief(1 / (math.pi + 0.1) / 1.85, 1 / 0.1 / 1.6), rtol=1e-5)
    p, _ = run(corridor(away_angle=3.2))
    np.testing.assert_allclose(p.belief[:, :2], two_object_belief(1 / (math.pi + 0.1) / 1.6, 1 / 0.1 / 1.6), rtol=1e-5)
    # facing theta = pi/2 + 0.3 (south, a little west): da_chair = pi/2 + 0.3 > pi/2
    # (away: dt = 1.5 + 0.5), da_bed = |wrap(pi/2 + 0.3 - pi)| = pi/2 - 0.3 (not away)
    th = f32(math.pi / 2 + 0.3)
    da_bed, da_chair = abs(th - math.pi), th
    p, _ = run(corridor(theta=th))
    want = two_object_belief(1 / (da_bed + 0.1) / 1.6, 1 / (da_chair + 0.1) / 2.1)
    np.testing.assert_allclose(p.belief[:, :2], want, rtol=1e-5)


def test_person_standing_on_an_object():
    """Person on the bed's cell (0, 0), theta 1.0: da_bed = 0 and dt_bed = 0, so
    P_bed = 0.1^-1 * 0.1^-1 = 100. The chair: d = 3 m, theta_opt = 0, da = 1.0,
    dt = 3.0: P_chair = 1/1.1 * 1/3.1."""
    p, _ = run(corridor(person=(0, 0), theta=1.0))
    np.testing.assert_allclose(p.belief[:, :2], two_object_belief(100.0, 1 / 1.1 / 3.1), rtol=1e-5)
    # last object known as the bed itself: prior T[bed] = (0, 1): bel^1 = (0, 1)
    p, _ = run(corridor(person=(0, 0), theta=1.0, last_object=0))
    np.testing.assert_allclose(p.belief[:, :2], [[0, 1], [1, 0], [0, 1], [1, 0]], atol=1e-7)


# 5 x 5 room; bed (0,0), two cups (0,4) and (4,4), chair (4,0); person in the middle.
ROOM = ["....."] * 5
ROOM_OBJECTS = [(BED, (0, 0)), (CUP, (0, 4)), (CUP, (4, 4)), (CHAIR, (4, 0))]


def room_interaction():
    """I restricted to the three classes present (rows sum to 1):
    I[bed] = (bed .1, cup .6, chair .3); I[cup] = (.5, .2, .3); I[chair] = (.2, .2, .6)."""
    i = UNIFORM.copy()
    for a, row in ((BED, (0.1, 0.6, 0.3)), (CUP, (0.5, 0.2, 0.3)), (CHAIR, (0.2, 0.2, 0.6))):
        i[a] = 0.0
        i[a, BED], i[a, CUP], i[a, CHAIR] = row
    return i


def room(rows=ROOM, objects=ROOM_OBJECTS, **kw):
    # alpha_a = alpha_t = 0 make P(S | o) = 1 for every reachable object, so
    # bel^1 is exactly the normalised prior over the reachable objects.
    kw.setdefault("alpha_a", 0.0)
    kw.setdefault("alpha_t", 0.0)
    kw.setdefault("interaction", room_interaction())
    return scenario(rows, 1.0, objects, (2, 2), **kw)


# T[j, i] = I[c_j, c_i] / m(c_i), m(cup) = 2, rows renormalised:
#   bed:   cup .6/2, cup .6/2, chair .3   (sum .9)  -> (0, 1/3, 1/3, 1/3)
#   cup 1: bed .5, cup .2/2, chair .3     (sum .9)  -> (5/9, 0, 1/9, 3/9)
#   cup 2: bed .5, cup .1, chair .3                 -> (5/9, 1/9, 0, 3/9)
#   chair: bed .2, cup .1, cup .1         (sum .4)  -> (1/2, 1/4, 1/4, 0)
T_ROOM = np.array([[0, 1 / 3, 1 / 3, 1 / 3], [5 / 9, 0, 1 / 9, 3 / 9], [5 / 9, 1 / 9, 0, 3 / 9], [0.5, 0.25, 0.25, 0]])


def test_transition_and_prior_rules():
    # last object known by index (cup 1): prior T[1]
    p, _ = run(room(last_object=1))
    np.testing.assert_allclose(p.belief[0, :4], [5 / 9, 0, 1 / 9, 1 / 3], rtol=1e-5)
    # bel^2 = bel^1 T: (37/162, 91/324, 87/324, 72/324) worked by hand
    np.testing.assert_allclose(p.belief[1, :4], [74 / 324, 91 / 324, 87 / 324, 72 / 324], rtol=1e-5)
    np.testing.assert_allclose(
        p.belief[2:, :4], [p.belief[1, :4] @ T_ROOM, p.belief[1, :4] @ T_ROOM @ T_ROOM], rtol=1e-5
    )
    # unknown: column means of T: (29/72, 25/144, 25/144, 1/4)
    p, _ = run(room())
    np.testing.assert_allclose(p.belief[0, :4], [29 / 72, 25 / 144, 25 / 144, 1 / 4], rtol=1e-5)
    # known only by class (chair): I[chair, c_i] / m(c_i) = (.2, .2/2, .2/2, .6)
    p, _ = run(room(last_class=CHAIR))
    np.testing.assert_allclose(p.belief[0, :4], [0.2, 0.1, 0.1, 0.6], rtol=1e-5)


def test_w_and_horizon_coefficients():
    """Last class chair: bel^1 = (.2, .1, .1, .6): mu = .25, sigma = sqrt(.0425) =
    .206, threshold .456: only the chair (no help) is significant, w(1) = 0.
    bel^2 = bel^1 T = (37/90, 41/180, 41/180, 2/15): mu = .25, sigma = .1007,
    threshold .3507: only the bed (help), w(2) = 1. So c = (0, 1, 0, 0) and
    U(X) = sum_j bel^2_j h_j / (d_j(X) + 1), r = 1, open room: octile distances."""
    p, u = run(room(last_class=CHAIR))
    bel2 = np.array([37 / 90, 41 / 180, 41 / 180, 2 / 15])
    np.testing.assert_allclose(p.belief[1, :4], bel2, rtol=1e-5)
    assert p.w[0] == 0 and p.w[1] == 1
    rr, cc = np.meshgrid(np.arange(5), np.arange(5), indexing="ij")
    helps = [1, 1, 1, 0]
    want = np.zeros((5, 5))
    for (_, (i, j)), b, hj in zip(ROOM_OBJECTS, bel2, helps):
        dr, dc = np.abs(rr - i), np.abs(cc - j)
        octile = np.maximum(dr, dc) + (SQ2 - 1) * np.minimum(dr, dc)
        want += hj * b / (octile + 1.0)
    np.testing.assert_allclose(u[:5, :5], want, rtol=1e-5)
    # U(0,0) = 37/90 + (41/180)/5 + (41/180)/(4 sqrt2 + 1) = .4909 beats U(0,4) = .3556
    assert tuple(p.target) == (0, 0)
    assert float(p.utility_max) == pytest.approx(37 / 90 + 41 / 900 + 41 / 180 / (4 * SQ2 + 1), rel=1e-5)


# Blocking (3,4) and (4,3) cuts the cup at (4,4) off: the diagonal from (3,3) would
# cut both corners. Removed from T (columns zeroed, rows renormalised):
#   bed (0, 1/2, 0, 1/2); cup 1 (5/8, 0, 0, 3/8); cup 2 (5/9, 1/9, 0, 3/9); chair (2/3, 1/3, 0, 0)
WALLED = [".....", ".....", ".....", "....#", "...#."]


def test_unreachable_objects_are_removed():
    # unknown: column means over all four rows: (133, 68, 0, 87) / 288
    p, _ = run(room(WALLED))
    np.testing.assert_allclose(p.belief[0, :4], np.array([133, 68, 0, 87]) / 288, rtol=1e-5)
    assert (p.belief[:, 2] == 0).all()  # zero belief at every n
    # by class (chair): (.2, .1, 0, .6) renormalised
    p, _ = run(room(WALLED, last_class=CHAIR))
    np.testing.assert_allclose(p.belief[0, :4], np.array([2, 1, 0, 6]) / 9, rtol=1e-5)
    # by index (cup 1): its row after the removal; bel^2 = (5/8, 0, 0, 3/8) T
    p, _ = run(room(WALLED, last_object=1))
    np.testing.assert_allclose(p.belief[0, :4], [5 / 8, 0, 0, 3 / 8], rtol=1e-5)
    t = np.array([[0, 0.5, 0, 0.5], [5 / 8, 0, 0, 3 / 8], [5 / 9, 1 / 9, 0, 3 / 9], [2 / 3, 1 / 3, 0, 0]])
    np.testing.assert_allclose(p.belief[1, :4], np.array([5 / 8, 0, 0, 3 / 8]) @ t, rtol=1e-5)
    assert (p.belief[:, 2] == 0).all()


def test_rows_without_mass_become_uniform():
    objs = [(BED, (0, 0)), (CUP, (0, 4)), (CHAIR, (4, 0))]
    # I[bed] puts all its mass on the bathtub (not in the map): the bed's row of T
    # has no mass and becomes uniform over the other valid objects: (0, 1/2, 1/2)
    i = UNIFORM.copy()
    i[BED] = 0.0
    i[BED, BATHTUB] = 1.0
    p, _ = run(room(objects=objs, interaction=i, last_object=0))
    np.testing.assert_allclose(p.belief[0, :3], [0, 0.5, 0.5], rtol=1e-6)
    # I[bed] only on the chair, and the chair walled off ((3,0), (4,1) blocked):
    # after the removal the row has no mass left: uniform over the other reachable (the cup)
    i = UNIFORM.copy()
    i[BED] = 0.0
    i[BED, CHAIR] = 1.0
    rows = [".....", ".....", ".....", "#....", ".#..."]
    # bel^1 = T[bed] = (0, 1, 0); the cup's row (uniform I: bed and chair) loses the
    # chair: (1, 0, 0). So bel^n alternates and the chair never gets belief.
    p, _ = run(room(rows, objs, interaction=i, last_object=0))
    np.testing.assert_allclose(p.belief[:, :3], [[0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]], atol=1e-7)


def test_first_belief_fallbacks():
    objs = [(BED, (0, 0)), (CUP, (0, 4)), (CHAIR, (4, 0))]
    # last class sofa with I[sofa] all on the bathtub: prior 0 everywhere -> bel^1
    # uniform over the reachable objects, whatever the likelihood (default alphas)
    i = UNIFORM.copy()
    i[SOFA] = 0.0
    i[SOFA, BATHTUB] = 1.0
    p, _ = run(room(objects=objs, interaction=i, last_class=SOFA, alpha_a=1.0, alpha_t=1.0, theta=0.7))
    np.testing.assert_allclose(p.belief[0, :3], [1 / 3, 1 / 3, 1 / 3], rtol=1e-6)
    # a single object that was also the last one: T = [[0]], prior 0 -> bel^1 = (1),
    # and bel^n = bel^1 T^(n-1) = 0 for n > 1 (no other object to go to). sigma = 0:
    # nothing significant, all (the one bed) count: w = 1 at every n, c = (1, 0, 0, 0);
    # U = 1 / (d + r): the target is the bed's cell with U = 1 / r = 1
    p, u = run(room(objects=[(BED, (0, 4))], last_object=0, alpha_a=1.0, alpha_t=1.0))
    np.testing.assert_allclose(p.belief[:, :1], [[1.0], [0.0], [0.0], [0.0]])
    np.testing.assert_allclose(p.w, 1.0)
    assert tuple(p.target) == (0, 4) and float(p.utility_max) == pytest.approx(1.0, rel=1e-6)


# --------------------------------------------------------------------------- hand-made: SPEC 5 and 9


def test_no_helpable_object_robot_stays():
    no_help = np.zeros(17, bool)
    p, u = run(room(help=no_help, robot=(4, 2)))
    assert bool(p.valid)
    np.testing.assert_array_equal(p.w, 0.0)  # no significant object needs help
    assert tuple(p.target) == (4, 2) and float(p.utility_max) == 0.0
    assert (u == 0).all()
    # without a robot cell, "the robot's own cell" is the person's
    p, _ = run(room(help=no_help))
    assert tuple(p.target) == (2, 2)


def test_target_tie_is_row_major():
    """Two beds at (0,4) and (4,0), person at (2,2): both 2*sqrt2 m away. alpha_a = 0
    and away_angle 4 make P depend on dt only: equal. bel = (1/2, 1/2) at every n;
    sigma = 0, w = 1, U(X) = .5/(d_0 + 1) + .5/(d_1 + 1): (0,4) and (4,0) tie with
    U = .5 + .5/(4 sqrt2 + 1); row-major picks (0,4) (index 4 before 20), whatever
    the object order."""
    for objs in ([(BED, (0, 4)), (BED, (4, 0))], [(BED, (4, 0)), (BED, (0, 4))]):
        sc = room(objects=objs, alpha_t=1.0, away_angle=4.0, interaction=UNIFORM)
        p, u = run(sc)
        np.testing.assert_allclose(p.belief[:, :2], 0.5)
        assert u[0, 4] == u[4, 0]
        assert tuple(p.target) == (0, 4)
        assert float(p.utility_max) == pytest.approx(0.5 + 0.5 / (4 * SQ2 + 1), rel=1e-6)
        params, scene, config, model, obs = jax_inputs(sc, False)
        fields = prepare_jit(scene, config, **STATIC)
        pruned = plan_pruned_jit(params, scene, fields, model, obs, N_MAX, jp.prune(scene, fields, model, size=H * W))
        assert tuple(np.asarray(pruned.target)) == (0, 4)


def test_person_on_blocked_cell_is_snapped():
    no_help = np.zeros(17, bool)  # target = the robot's cell = the snapped person
    # (2,2) blocked: (1,2), (2,1), (2,3), (3,2) all 1 cell away: row-major -> (1,2)
    rows = [".....", ".....", "..#..", ".....", "....."]
    p, _ = run(room(rows, help=no_help))
    assert bool(p.valid) and tuple(p.target) == (1, 2)
    # a plus of blocked cells: the nearest free cells are the 4 diagonals, sqrt2 away;
    # r = 1, snap radius 1 m: none within -> invalid; r = 0.5: 0.71 m -> (1, 1)
    rows = [".....", "..#..", ".###.", "..#..", "....."]
    sc = room(rows, help=no_help)
    assert_invalid(run(sc)[0])
    sc.resolution = 0.5
    p, _ = run(sc)
    assert bool(p.valid) and tuple(p.target) == (1, 1)
    # the radius is inclusive: 2 cells at r = 0.5 is exactly 1 m; at r = 0.6 it is not
    rows = [".....", "#####", "#####"]
    sc = scenario(rows, 0.5, [(BED, (0, 3))], (2, 0), help=no_help)
    p, _ = run(sc)
    assert bool(p.valid) and tuple(p.target) == (0, 0)
    sc.resolution = 0.6
    assert_invalid(run(sc)[0])
    # a robot cell is snapped the same way; unsnappable -> the scenario is invalid
    sc = scenario(rows, 0.5, [(BED, (0, 3))], (0, 1), robot=(2, 4), help=no_help)
    p, _ = run(sc)
    assert bool(p.valid) and tuple(p.target) == (0, 4)
    sc.resolution = 0.6
    assert_invalid(run(sc)[0])


def test_snap_field_equals_reference():
    rng = np.random.default_rng(8)
    for r, radius in ((0.25, 1.0), (0.5, 1.0), (0.5, 0.5)):
        free = rng.random((H, W)) >= 0.55
        sc = ref.Scenario(free, r, np.zeros((0, 2)), np.zeros(0, np.int64), UNIFORM, (0, 0), 0.0, 1.0)
        sc.snap_radius = radius
        _, scene, config, _, _ = jax_inputs(sc, True)
        snap = np.asarray(prepare_jit(scene, config, **STATIC).snap)
        for i in range(H):
            for j in range(W):
                s = ref.snap(free, r, (i, j), radius)
                assert snap[i, j] == (-1 if s is None else s[0] * W + s[1]), (r, radius, i, j)


def test_robot_in_another_component():
    """Room (cols 0-4) | wall (col 5) | corridor (col 6) with a sofa in it. The sofa
    is unreachable for the person: zero belief. A robot in the corridor can only
    pick corridor cells, where every object term is 0 (or has zero belief): it stays."""
    rows = [".....#."] * 5
    objs = [(BED, (0, 0)), (CUP, (0, 4)), (SOFA, (4, 6))]
    p, u = run(room(rows, objs, robot=(2, 6)))
    assert bool(p.valid)
    assert (p.belief[:, 2] == 0).all()
    assert tuple(p.target) == (2, 6) and float(p.utility_max) == 0.0
    assert (u == 0).all()  # U is reported over the robot's candidates only
    # the same robot inside the room goes somewhere with expected help
    p, u = run(room(rows, objs, robot=(2, 3)))
    assert float(p.utility_max) > 0 and tuple(p.target) in {(0, 0), (0, 4)}
    assert (u[:, 6] == 0).all() and (u[:5, :5] > 0).all()


def test_no_reachable_object_is_invalid():
    rows = [".....", "#####", "....."]
    assert_invalid(run(scenario(rows, 1.0, [(BED, (0, 0)), (CUP, (0, 4))], (2, 2)))[0])


def test_eps_d_default_is_one_cell_and_explicit():
    # corridor: utility_max = a_bed / eps_d; default eps_d = r = 0.5, explicit 0.25
    p_default, _ = run(corridor())
    p_explicit, _ = run(corridor(eps_d=0.25))
    assert float(p_explicit.utility_max) == pytest.approx(2 * float(p_default.utility_max), rel=1e-6)


# --------------------------------------------------------------------------- batching and compiles


def env_of(sc: ref.Scenario) -> Environment:
    return Environment(sc.free, sc.resolution, np.asarray(sc.obj_cell, np.int32), np.asarray(sc.obj_class, np.int32))


def row(tree, b: int):
    return jax.tree.map(lambda x: x[b], tree)


def stack(trees):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


def test_plan_batch_over_padded_scenes_equals_one_by_one():
    rng = np.random.default_rng(77)
    shapes = [(12, 12, 6), (3, 9, 1), (9, 4, 3), (7, 7, 2), (12, 5, 5), (5, 12, 4)]
    scs = [random_scenario(rng, h, w, k) for h, w, k in shapes]
    scenes = stack_scenes([env_of(s) for s in scs])
    assert scenes.free.shape == (len(scs), H, W) and scenes.obj_class.shape == (len(scs), KP)
    parts = [jax_inputs(s, True) for s in scs]
    params, _, configs, models, obs = (stack([p[i] for p in parts]) for i in range(5))
    scenes = jp.Scene(*(jnp.asarray(x) for x in scenes))
    fields = prepare_batch_jit(scenes, configs)
    plans = jax.tree.map(np.asarray, plan_batch_jit(params, scenes, fields, models, obs, N_MAX, None))
    for b, sc in enumerate(scs):
        one, u = run(sc, explicit_eps_d=True)
        # the environment module's padding equals the harness' padding
        scene_b = to_scene(env_of(sc), (H, W), KP)
        for x, y in zip(scene_b, jax_inputs(sc, True)[1]):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        got = row(plans, b)
        assert bool(got.valid) == bool(one.valid)
        np.testing.assert_allclose(got.belief, one.belief, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(got.w, one.w)
        np.testing.assert_array_equal(got.target, one.target)
        assert float(got.utility_max) == pytest.approx(float(one.utility_max), rel=1e-6)
        compare(sc, got)


def test_plan_states_equals_one_by_one():
    rng = np.random.default_rng(99)
    base = random_scenario(rng, H, W, KP)
    scs = []
    for _ in range(48):
        s = random_scenario(rng, H, W, KP)  # its observation and robot, the base's scene and model
        s.free, s.obj_cell, s.obj_class, s.interaction, s.help = (
            base.free,
            base.obj_cell,
            base.obj_class,
            base.interaction,
            base.help,
        )
        for name in ("resolution", "eps_a", "eps_t", "alpha_a", "alpha_t", "away_angle", "f_update", "min_speed"):
            setattr(s, name, getattr(base, name))
        s.lookahead, s.snap_radius, s.eps_d = base.lookahead, base.snap_radius, base.eps_d
        if not base.free[s.person] and rng.random() < 0.5:
            s.person = tuple(int(x) for x in np.argwhere(base.free)[0])
        scs.append(s)
    params, scene, config, model, _ = jax_inputs(base, True)
    obs = stack([jax_inputs(s, True)[4] for s in scs])
    fields = prepare_jit(scene, config, **STATIC)
    plans = jax.tree.map(np.asarray, plan_states_jit(params, scene, fields, model, obs, N_MAX, None))
    cand = jp.prune(scene, fields, model, size=H * W)
    fast = jax.tree.map(np.asarray, plan_states_jit(params, scene, fields, model, obs, N_MAX, cand))
    n_valid = 0
    for b, sc in enumerate(scs):
        one, _ = run(sc, explicit_eps_d=True)
        got = row(plans, b)
        assert bool(got.valid) == bool(one.valid)
        np.testing.assert_allclose(got.belief, one.belief, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(got.w, one.w)
        np.testing.assert_array_equal(got.target, one.target)
        compare(sc, got, pruned=row(fast, b))
        n_valid += bool(one.valid)
    assert n_valid >= 20


def test_second_call_same_shapes_does_not_recompile():
    rng = np.random.default_rng(5)
    a, b = random_scenario(rng), random_scenario(rng)
    run(a, explicit_eps_d=True)
    before = dict(TRACES), prepare_jit._cache_size(), plan_jit._cache_size()
    p, u = run(b, explicit_eps_d=True)  # other map, objects, model, params, observation
    assert (dict(TRACES), prepare_jit._cache_size(), plan_jit._cache_size()) == before
    compare(b, p, u)


def test_large_exponents_do_not_underflow_to_the_prior():
    """alpha_t = 70 at the 0.2 m/s speed floor: every P(S|o) here is below 1e-45,
    out of float32's range. The posterior is still the float64 reference's
    (log-space normalisation), not the uniform prior that a float32 product would
    fall back to."""
    sc = room(alpha_a=1.0, alpha_t=70.0, speed=0.2, theta=0.7)
    p, u = run(sc)
    res = ref.plan(sc)
    assert res.valid
    k = len(sc.obj_class)
    np.testing.assert_allclose(p.belief[0, :k], res.belief[0], rtol=1e-4, atol=1e-6)
    assert np.ptp(res.belief[0]) > 0.5  # far from the uniform prior
    compare(sc, p, u)


def test_transition_operator_equals_matrix_and_reference():
    """``apply_transition`` (shared stage-1 matrix + per-observation vectors) equals
    ``bel @ object_transition`` and the float64 reference's T, fallback rows included:
    sparse interaction rows (rows without mass), unreachable and invalid objects,
    a single reachable object."""
    rng = np.random.default_rng(7)
    apply = jax.jit(jp.apply_transition)
    for trial in range(40):
        k = (1, 2, 9, 14)[trial % 4]  # few shapes: few compilations
        inter = rng.random((17, 17)) * (rng.random((17, 17)) < 0.3)
        inter[inter.sum(1) == 0, rng.integers(17)] = 1.0
        inter /= inter.sum(1, keepdims=True)
        cls = rng.integers(0, 17, k)
        valid = rng.random(k) < 0.9
        reach = valid & (rng.random(k) < (0.2 if trial % 5 == 0 else 0.8))
        args = (jnp.asarray(inter, jnp.float32), jnp.asarray(cls), jnp.asarray(valid), jnp.asarray(reach))
        t = np.asarray(jp.object_transition(*args), np.float64)
        op = jp.transition_operator(*args)
        eye = np.eye(k, dtype=np.float32)
        np.testing.assert_allclose(np.asarray(apply(op, eye)), t, atol=2e-6)  # every row
        bel = rng.random((5, k)).astype(np.float32) * reach
        np.testing.assert_allclose(np.asarray(apply(op, bel)), bel @ t, rtol=1e-5, atol=1e-6)
        if valid.all():
            np.testing.assert_allclose(t, ref.transition(inter, cls, reach), atol=2e-6)
