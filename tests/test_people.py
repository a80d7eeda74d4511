"""People: the ground-truth routine, training sequences and test trajectories (issue 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from jaxplace.environment import Environment, parse_rows
from jaxplace.errors import Where
from jaxplace.interaction import CLASS_INDEX, CLASSES, learn_interaction
from jaxplace.sim import people
from jaxplace.sim.config import SimConfig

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
    return people.make_trajectories(envs, n=200, seed=5)


# --------------------------------------------------------------------------- routine


def test_routine_is_a_valid_markov_chain():
    model = people.default_routine()
    people.check_routine(model)
    m = people.class_transition(model)
    assert m.shape == (17, 17)
    assert np.allclose(m.sum(axis=1), 1.0)
    assert np.all(np.diag(m) == 0) and np.all(m >= 0)
    # inside an activity: stay probability times the within choice
    a, b = CLASS_INDEX["cup"], CLASS_INDEX["coffee machine"]
    assert math.isclose(m[a, b], people.ACTIVITY_TRANSITION[1, 1] * people.WITHIN["cup"]["coffee machine"])
    # across: switch probability times the entry of the new activity
    a, b = CLASS_INDEX["toilet"], CLASS_INDEX["bed"]
    assert math.isclose(m[a, b], people.ACTIVITY_TRANSITION[3, 0] * people.ENTRY["bed"])
    pi = people.stationary(model)
    assert np.allclose(pi @ m, pi) and math.isclose(pi.sum(), 1.0)


def test_check_routine_rejects_bad_models():
    model = people.default_routine()
    bad = model._replace(entry=model.entry * 2)
    with pytest.raises(ValueError, match="entry"):
        people.check_routine(bad)
    w = model.within.copy()
    w[0, CLASS_INDEX["cup"]] = 0.1
    with pytest.raises(ValueError, match="within"):
        people.check_routine(model._replace(within=w))


def test_training_sequences():
    seqs = people.training_sequences(0)
    assert len(seqs) == 128
    assert all(8 <= len(s) <= 16 for s in seqs)
    assert all(c in CLASSES for s in seqs for c in s)
    assert all(a != b for s in seqs for a, b in zip(s, s[1:]))
    assert seqs == people.training_sequences(0)
    assert seqs != people.training_sequences(1)


def row_tolerance(m: np.ndarray, n_rows: np.ndarray, alpha: float) -> np.ndarray:
    """5 standard errors of a multinomial row estimate plus the largest shift the
    pseudo-count ``alpha`` can cause, per entry."""
    n = np.maximum(n_rows, 1.0)[:, None]
    return 5.0 * np.sqrt(m * (1 - m) / n) + 17 * alpha / (n + 17 * alpha) + 1e-9


def test_learned_interaction_approaches_the_routine():
    model = people.default_routine()
    m = people.class_transition(model)
    errors = []
    for n in (128, 4096):
        seqs = people.training_sequences(seed=2, n=n)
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
    cfg = SimConfig()
    rng = np.random.default_rng(0)
    n = 20000
    v = people.sample_speed(rng, cfg, n)
    d = people.sample_dwell(rng, cfg, n)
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
    cfg = SimConfig()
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
    cfg = SimConfig()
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
    tr = people.make_trajectories([full], n=600, seed=1)
    m = people.class_transition(people.default_routine())
    counts = np.zeros((17, 17))
    for seq in people.trajectory_classes(tr, [full]):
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
    cfg = SimConfig(max_time=100.0, detour_prob=0.0, dwell_min=20.0, dwell_max=30.0)
    tr = people.make_trajectories([env], n=50, seed=0, config=cfg)
    cut = 0
    for i in range(50):
        k = tr.num_objects[i]
        cells = env.obj_cell[tr.objects[i, :k]]
        legs = np.abs(np.diff(cells[:, 1])) * 0.25  # straight corridor: metres
        total = tr.dwell[i, :k].sum() + (legs / tr.speed[i, 1:k]).sum()
        assert k >= 2
        assert k == 2 or total <= cfg.max_time - cfg.time_margin + 1e-3
        cut += k < cfg.min_objects
    assert cut > 0  # the horizon did bind


def test_same_seed_same_trajectories_other_seed_differs(envs, traj):
    again = people.make_trajectories(envs, n=200, seed=5)
    for a, b in zip(traj[:-1], again[:-1]):
        assert np.array_equal(a, b)
    other = people.make_trajectories(envs, n=200, seed=6)
    assert not np.array_equal(traj.objects, other.objects)
    # the first m of n trajectories are the m trajectories of the same seed
    head = people.make_trajectories(envs, n=20, seed=5)
    assert np.array_equal(head.objects, traj.objects[:20]) and np.array_equal(head.dwell, traj.dwell[:20])


def test_training_and_test_streams_are_independent(envs, traj):
    a = people.rng_for(5, "training").random(8)
    b = people.rng_for(5, "test").random(8)
    assert not np.allclose(a, b)
    # no hidden global state: drawing training data does not change the test data
    people.training_sequences(5)
    np.random.seed(0)
    np.random.random(10)
    again = people.make_trajectories(envs, n=200, seed=5)
    assert np.array_equal(again.objects, traj.objects) and np.array_equal(again.dwell, traj.dwell)


def test_robot_start_spread(traj):
    starts = {tuple(x) for x in traj.robot_start.tolist()}
    assert len(starts) > 50


def test_bad_environments():
    lone = small_env("lone", [("bed", (1, 1))])
    with pytest.raises(ValueError, match="at least 2 objects"):
        people.make_trajectories([lone], n=3)
    rows = ["#######", "#..#..#", "#######"]
    split = small_env("split", [("bed", (1, 1)), ("cup", (1, 5))], rows)
    with pytest.raises(ValueError, match="cannot be reached"):
        people.make_trajectories([split], n=3)
    with pytest.raises(ValueError, match="min_objects"):
        people.make_trajectories([small_env()], n=3, config=SimConfig(min_objects=1))


def test_waypoints_deterministic_free_spread():
    env = small_env()
    wp = people.environment_waypoints(env, 6)
    assert wp.shape == (6, 2) and np.array_equal(wp, people.environment_waypoints(env, 6))
    assert all(env.free[r, c] for r, c in wp)
    assert len({tuple(x) for x in wp.tolist()}) == 6
    # more waypoints than candidate cells: they repeat, still free
    many = people.environment_waypoints(env, 200)
    assert many.shape == (200, 2) and all(env.free[r, c] for r, c in many)


def test_load_waypoints():
    env = small_env()
    assert np.array_equal(people.load_waypoints({}, env, 4), people.environment_waypoints(env, 4))
    assert np.array_equal(people.load_waypoints({"waypoints": [[3, 3], [1, 2]]}, env), [[3, 3], [1, 2]])
    with pytest.raises(ValueError, match="free cell"):
        people.load_waypoints({"waypoints": [[0, 0]]}, env)
    with pytest.raises(ValueError, match="list of"):
        people.load_waypoints({"waypoints": [1, 2]}, env)


def test_training_paths_walk_between_objects():
    env = small_env()
    seqs = people.training_sequences(0, n=20)
    paths = people.training_paths(env, seqs, seed=0)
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
