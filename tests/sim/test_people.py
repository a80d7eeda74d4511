"""The ground-truth routine, training sequences, test trajectories and training paths
(``sim.routines``, ``sim.sampling``)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate, stats

from jaxplace.base.errors import InputError, Where
from jaxplace.core.interaction import CLASS_INDEX, CLASSES, learn_interaction
from jaxplace.formats.environment import (
    Environment,
    default_waypoints,
    main_component,
    parse_environment,
    parse_rows,
    waypoints_of,
)
from jaxplace.sim import draws, routines, sampling
from jaxplace.sim.settings import Sampling
from jaxplace.sim.world import build_world, distance_tables, env_world, host_tables
from tests import reference

ROWS = [
    "##############",
    "#.....#......#",
    "#.....#......#",
    "#............#",
    "#.....#......#",
    "#.....#......#",
    "##############",
]
OBJECTS = [
    ("bed", (1, 1)),
    ("sofa", (5, 1)),
    ("refrigerator", (1, 12)),
    ("cup", (5, 12)),
    ("cup", (1, 8)),
    ("laptop", (5, 8)),
    ("toilet", (3, 5)),
]


def small_env(name="small", objects=OBJECTS, rows=ROWS) -> Environment:
    free = parse_rows(rows, Where())
    return Environment(
        free=free,
        resolution=0.25,
        obj_cell=np.array([c for _, c in objects], np.int32).reshape(-1, 2),
        obj_class=np.array([CLASS_INDEX[k] for k, _ in objects], np.int32),
        name=name,
    )


@pytest.fixture(scope="module")
def envs():
    other = small_env("other", [("bed", (1, 10)), ("microwave", (5, 3)), ("washbasin", (3, 8)), ("chair", (1, 2))])
    return [small_env(), other]


@pytest.fixture(scope="module")
def traj(envs):
    return sampling.make_trajectories(envs, n=200, seed=5)


# --------------------------------------------------------------------------- routine


def test_routine_is_a_valid_markov_chain():
    model = routines.default_routine()
    routines.check_routine(model)
    m = routines.class_transition(model)
    assert m.shape == (17, 17)
    assert np.allclose(m.sum(axis=1), 1.0)
    assert np.all(np.diag(m) == 0) and np.all(m >= 0)
    # inside an activity: stay probability times the within choice
    a, b = CLASS_INDEX["cup"], CLASS_INDEX["coffee machine"]
    assert math.isclose(m[a, b], routines.ACTIVITY_TRANSITION[1, 1] * routines.WITHIN["cup"]["coffee machine"])
    # across: switch probability times the entry of the new activity
    a, b = CLASS_INDEX["toilet"], CLASS_INDEX["bed"]
    assert math.isclose(m[a, b], routines.ACTIVITY_TRANSITION[3, 0] * routines.ENTRY["bed"])
    pi = routines.stationary(model)
    assert np.allclose(pi @ m, pi) and math.isclose(pi.sum(), 1.0)


def test_check_routine_rejects_bad_models():
    model = routines.default_routine()
    bad = model._replace(entry=model.entry * 2)
    with pytest.raises(ValueError, match="entry"):
        routines.check_routine(bad)
    w = model.within.copy()
    w[0, CLASS_INDEX["cup"]] = 0.1
    with pytest.raises(ValueError, match="within"):
        routines.check_routine(model._replace(within=w))


def test_training_sequences():
    seqs = routines.training_sequences(0)
    assert len(seqs) == 128
    assert all(8 <= len(s) <= 16 for s in seqs)
    assert all(c in CLASSES for s in seqs for c in s)
    assert all(a != b for s in seqs for a, b in zip(s, s[1:]))
    assert seqs == routines.training_sequences(0)
    assert seqs != routines.training_sequences(1)


def row_tolerance(m: np.ndarray, n_rows: np.ndarray, alpha: float) -> np.ndarray:
    """5 standard errors of a multinomial row estimate plus the largest shift the
    pseudo-count ``alpha`` can cause, per entry."""
    n = np.maximum(n_rows, 1.0)[:, None]
    return 5.0 * np.sqrt(m * (1 - m) / n) + 17 * alpha / (n + 17 * alpha) + 1e-9


def test_learned_interaction_approaches_the_routine():
    model = routines.default_routine()
    m = routines.class_transition(model)
    errors = []
    for n in (128, 4096):
        seqs = routines.training_sequences(seed=2, n=n)
        learned = learn_interaction(seqs, alpha=1.0)
        n_rows = np.zeros(17)
        for s in seqs:
            for a in s[:-1]:
                n_rows[CLASS_INDEX[a]] += 1
        assert np.all(np.abs(learned - m) <= row_tolerance(m, n_rows, 1.0))
        errors.append(np.abs(learned - m).mean())
    assert errors[1] < 0.5 * errors[0]
    # with 4096 sequences every entry is within a few hundredths
    assert np.abs(learned - m).max() < 0.05


# --------------------------------------------------------------------------- sampling


def clipped_mean(pdf, lo, hi):
    """E[clip(X, lo, hi)] for a continuous X with density ``pdf`` and its cdf."""
    inner, _ = integrate.quad(lambda x: x * pdf.pdf(x), lo, hi)
    return lo * pdf.cdf(lo) + inner + hi * pdf.sf(hi)


def test_speed_and_dwell_distributions():
    cfg = Sampling()
    rng = np.random.default_rng(0)
    n = 20000
    v = sampling.sample_speed(rng, cfg, n)
    d = sampling.sample_dwell(rng, cfg, n)
    assert v.min() >= cfg.speed_min and v.max() <= cfg.speed_max
    assert d.min() >= cfg.dwell_min and d.max() <= cfg.dwell_max
    ev = clipped_mean(stats.norm(cfg.speed_mean, cfg.speed_std), cfg.speed_min, cfg.speed_max)
    assert abs(v.mean() - ev) < 5 * cfg.speed_std / math.sqrt(n)
    s2 = math.log1p((cfg.dwell_std / cfg.dwell_mean) ** 2)
    logn = stats.lognorm(s=math.sqrt(s2), scale=cfg.dwell_mean * math.exp(-s2 / 2))
    assert math.isclose(logn.mean(), cfg.dwell_mean) and math.isclose(logn.std(), cfg.dwell_std)
    ed = clipped_mean(logn, cfg.dwell_min, cfg.dwell_max)
    assert abs(d.mean() - ed) < 5 * cfg.dwell_std / math.sqrt(n)


def test_trajectory_arrays(envs, traj):
    cfg = Sampling()
    n, big_l = traj.objects.shape
    assert (n, big_l) == (200, cfg.max_objects)
    assert traj.objects.dtype == np.int32 and traj.waypoint.dtype == np.int32
    assert traj.dwell.dtype == np.float32 and traj.speed.dtype == np.float32
    assert np.array_equal(traj.env, np.arange(n) % 2)
    k = traj.num_objects
    assert k.min() >= 2 and k.max() <= cfg.max_objects
    for i in range(n):
        env = envs[traj.env[i]]
        valid = traj.objects[i] >= 0
        assert valid[: k[i]].all() and not valid[k[i] :].any()  # -1 padding at the end only
        objs = traj.objects[i, : k[i]]
        assert objs.max() < env.num_objects
        assert np.all(objs[1:] != objs[:-1])
        assert np.all((traj.dwell[i, : k[i]] >= cfg.dwell_min) & (traj.dwell[i, : k[i]] <= cfg.dwell_max))
        assert np.all(traj.dwell[i, k[i] :] == 0)
        sp = traj.speed[i, 1 : k[i]]
        assert np.all((sp >= cfg.speed_min) & (sp <= cfg.speed_max))
        assert traj.speed[i, 0] == 0 and np.all(traj.speed[i, k[i] :] == 0)
        wp = traj.waypoint[i]
        assert wp[0] == -1 and np.all(wp[k[i] :] == -1)
        assert np.all((wp >= -1) & (wp < 16))
        assert env.free[tuple(traj.robot_start[i])]


def test_trajectory_lengths_and_detours(traj):
    cfg = Sampling()
    k = traj.num_objects
    # nothing was cut on these small maps: lengths are uniform on min..max objects
    assert k.min() == cfg.min_objects and k.max() == cfg.max_objects
    legs = int((k - 1).sum())
    detours = int(sum((traj.waypoint[i, 1 : k[i]] >= 0).sum() for i in range(len(k))))
    p = cfg.detour_prob
    assert abs(detours / legs - p) < 5 * math.sqrt(p * (1 - p) / legs)


def test_trajectory_classes_follow_the_routine(envs):
    """In an environment with every class, the class sequence of a trajectory is the
    routine's chain: its transition counts fit M."""
    objects = [(c, (1 + 4 * (i // 9), 1 + i % 9)) for i, c in enumerate(CLASSES)]
    rows = ["##############", *["#............#"] * 5, "##############"]
    full = small_env("full", objects, rows)
    tr = sampling.make_trajectories([full], n=600, seed=1)
    m = routines.class_transition(routines.default_routine())
    counts = np.zeros((17, 17))
    for seq in sampling.trajectory_classes(tr, [full]):
        for a, b in zip(seq, seq[1:]):
            counts[CLASS_INDEX[a], CLASS_INDEX[b]] += 1
    n_rows = counts.sum(axis=1)
    freq = counts / np.maximum(n_rows, 1)[:, None]
    assert np.all(np.abs(freq - m) <= row_tolerance(m, n_rows, 0.0))


def test_duration_fits_the_horizon():
    """On a long corridor with long dwells, trailing objects are dropped so that the
    planned duration fits ``max_time - time_margin``; computed here by hand."""
    rows = ["#" * 62, "#" + "." * 60 + "#", "#" * 62]
    objects = [("bed", (1, 1)), ("cup", (1, 60)), ("sofa", (1, 30)), ("toilet", (1, 45))]
    env = small_env("corridor", objects, rows)
    cfg = Sampling(detour_prob=0.0, dwell_min=20.0, dwell_max=30.0)
    horizon = 100.0
    tr = sampling.make_trajectories([env], n=50, seed=0, sampling=cfg, horizon_s=horizon)
    cut = 0
    for i in range(50):
        k = tr.num_objects[i]
        cells = env.obj_cell[tr.objects[i, :k]]
        legs = np.abs(np.diff(cells[:, 1])) * 0.25  # straight corridor: metres
        total = tr.dwell[i, :k].sum() + (legs / tr.speed[i, 1:k]).sum()
        assert k >= 2
        assert k == 2 or total <= horizon - cfg.time_margin + 1e-3
        cut += k < cfg.min_objects
    assert cut > 0  # the horizon did bind


def _one_at_a_time(envs, tables, n, seed, cfg, horizon):
    """``tests.reference.sequential_trajectories``: the draws one generator call at a time."""
    model = routines.default_routine()
    cum0 = np.cumsum(routines.stationary(model))
    homes = [
        {
            "obj_class": e.obj_class,
            "d": sampling.source_distances(e, t),
            "n_waypoints": len(waypoints_of(e)),
            "start_cells": np.argwhere(main_component(e)),
        }
        for e, t in zip(envs, tables)
    ]
    rng = routines.rng_for(seed, "test")
    cum_rows = np.cumsum(routines.class_transition(model), axis=1).tolist()
    return reference.sequential_trajectories(
        rng, homes, n, (cum0 / cum0[-1]).tolist(), cum_rows, cfg, horizon - cfg.time_margin
    )


@pytest.fixture(scope="module")
def draw_homes(envs):
    """Homes with 0, 1, 3 (32-bit draws that can be rejected) and the default waypoints."""
    homes = [
        envs[0],
        replace(envs[1], waypoints=np.zeros((0, 2), np.int32)),
        replace(small_env("three"), waypoints=np.array([[3, 3], [1, 10], [5, 10]], np.int32)),
        replace(envs[1], name="one", waypoints=np.array([[3, 3]], np.int32)),
    ]
    return homes, distance_tables(homes)


CASES = [  # homes, n, seed, settings, horizon
    (slice(None), 400, 0, Sampling(), 600.0),
    (slice(None), 61, 3, Sampling(min_objects=3, max_objects=3, detour_prob=0.9), 600.0),
    (slice(1, 3), 1, 1, Sampling(), 600.0),
    (slice(0, 2), 150, 2, Sampling(dwell_min=20.0, dwell_max=30.0, speed_std=1.0), 60.0),
]


@pytest.mark.parametrize("case", range(len(CASES)))
def test_sampling_draws_as_one_trajectory_at_a_time(draw_homes, case):
    """``make_trajectories`` (the generator's words walked once, the values computed
    at once) equals the per-trajectory loop draw for draw: every array exactly, on
    homes with 0, 1, 3 and 16 waypoints, one length of trajectory, short horizons
    (case 0 has about 80 trajectories with a normal off the ziggurat's fast path)."""
    homes, tables = draw_homes
    which, n, seed, cfg, horizon = CASES[case]
    got = sampling.make_trajectories(homes[which], n, seed, cfg, horizon, tables=tables[which])
    want = _one_at_a_time(homes[which], tables[which], n, seed, cfg, horizon)
    for name, w in zip(("env", "objects", "dwell", "speed", "waypoint", "robot_start"), want):
        np.testing.assert_array_equal(getattr(got, name), w, err_msg=name)
        assert getattr(got, name).dtype == w.dtype, name


@pytest.mark.parametrize("rejected", [(3,), None])
def test_sampling_draws_through_positioned_generators(draw_homes, monkeypatch, rejected):
    """With every 32-bit draw of these ranges taken for a rejection (``None``: all
    ranges), the trajectories drawing one come from a generator positioned at their
    words, the ones after them continue where it stopped: still draw for draw."""
    homes, tables = draw_homes
    threshold = draws.rejection_threshold
    monkeypatch.setattr(
        draws, "rejection_threshold", lambda k: 2**32 if k > 1 and (rejected is None or k in rejected) else threshold(k)
    )
    got = sampling.make_trajectories(homes, 90, 4, Sampling(), 600.0, tables=tables)
    want = _one_at_a_time(homes, tables, 90, 4, Sampling(), 600.0)
    for name, w in zip(("env", "objects", "dwell", "speed", "waypoint", "robot_start"), want):
        np.testing.assert_array_equal(getattr(got, name), w, err_msg=name)


def test_same_seed_same_trajectories_other_seed_differs(envs, traj):
    again = sampling.make_trajectories(envs, n=200, seed=5)
    for a, b in zip(traj[:-1], again[:-1]):
        assert np.array_equal(a, b)
    other = sampling.make_trajectories(envs, n=200, seed=6)
    assert not np.array_equal(traj.objects, other.objects)
    # the first m of n trajectories are the m trajectories of the same seed
    head = sampling.make_trajectories(envs, n=20, seed=5)
    assert np.array_equal(head.objects, traj.objects[:20]) and np.array_equal(head.dwell, traj.dwell[:20])


def test_training_and_test_streams_are_independent(envs, traj):
    a = routines.rng_for(5, "training").random(8)
    b = routines.rng_for(5, "test").random(8)
    assert not np.allclose(a, b)
    # no hidden global state: drawing training data does not change the test data
    routines.training_sequences(5)
    np.random.seed(0)
    np.random.random(10)
    again = sampling.make_trajectories(envs, n=200, seed=5)
    assert np.array_equal(again.objects, traj.objects) and np.array_equal(again.dwell, traj.dwell)


def test_robot_start_spread(traj):
    starts = {tuple(x) for x in traj.robot_start.tolist()}
    assert len(starts) > 50


def test_bad_environments():
    lone = small_env("lone", [("bed", (1, 1))])
    with pytest.raises(ValueError, match="at least 2 objects"):
        sampling.make_trajectories([lone], n=3)
    rows = ["#######", "#..#..#", "#######"]
    split = small_env("split", [("bed", (1, 1)), ("cup", (1, 5))], rows)
    with pytest.raises(ValueError, match="cannot be reached"):
        sampling.make_trajectories([split], n=3)
    with pytest.raises(ValueError, match="min_objects"):
        sampling.make_trajectories([small_env()], n=3, sampling=Sampling(min_objects=1))


def test_waypoints_deterministic_free_spread():
    env = small_env()
    wp = default_waypoints(env, 6)
    assert wp.shape == (6, 2) and np.array_equal(wp, default_waypoints(env, 6))
    assert all(env.free[r, c] for r, c in wp)
    assert len({tuple(x) for x in wp.tolist()}) == 6
    # more waypoints than candidate cells: they repeat, still free
    many = default_waypoints(env, 200)
    assert many.shape == (200, 2) and all(env.free[r, c] for r, c in many)


def test_waypoints_in_environment_files():
    env = small_env()
    obj = env.to_json()
    parsed = parse_environment(obj, Where())
    assert parsed.waypoints is None
    assert np.array_equal(
        parse_environment({**obj, "waypoints": [[3, 3], [1, 2]]}, Where()).waypoints, [[3, 3], [1, 2]]
    )
    with pytest.raises(InputError, match=r"waypoints\[0\].*blocked"):
        parse_environment({**obj, "waypoints": [[0, 0]]}, Where())
    with pytest.raises(InputError, match=r"waypoints\[0\].*\[row, col\]"):
        parse_environment({**obj, "waypoints": [1, 2]}, Where())


def test_training_paths_walk_between_objects():
    env = small_env()
    seqs = routines.training_sequences(0, n=20)
    world, _ = build_world([env])
    paths = sampling.training_paths(env, env_world(world, 0), host_tables(world, 0), seqs, seed=0)
    assert paths
    for p in paths:
        assert len(p.objects) >= 2
        assert np.array_equal(p.cells[0], env.obj_cell[p.objects[0]])
        assert np.array_equal(p.cells[-1], env.obj_cell[p.objects[-1]])
        steps = np.abs(np.diff(p.cells, axis=0))
        assert steps.max() <= 1 and np.all(steps.sum(axis=1) >= 1)  # 8-neighbour moves
        assert all(env.free[r, c] for r, c in p.cells)
        for o in p.objects:
            assert (p.cells == env.obj_cell[o]).all(axis=1).any()
