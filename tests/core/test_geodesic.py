"""Geodesic fields (SPEC 2) against independent references: scipy's Dijkstra on the
explicit move graph, the MovingAI benchmark's optimal lengths, and the cell-by-cell
step rule and ``theta_opt`` of ``tests/reference.py``.

Compiling the distance transform costs seconds per grid shape, so most maps are
drawn inside one padded canvas (blocked padding is inert: it adds no move), and a
few tests use other shapes on purpose (non-square, one row, the MovingAI maps).
"""

from __future__ import annotations

import collections
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

import jaxplace
from jaxplace.core import geodesic
from jaxplace.envs import maze
from tests import reference as ref
from tests.fixtures import DATA

# two MovingAI benchmark maps and their problems, shipped with the tests (see SOURCE.md there)
MOVINGAI = DATA / "movingai"
CANVAS = (31, 31)
K = 6

TRACES: collections.Counter = collections.Counter()


def _geo(free, sources, resolution):
    TRACES[(free.shape, sources.shape)] += 1  # runs only while tracing
    return jaxplace.geodesic_distance(free, sources, resolution)


geo = jax.jit(_geo)
components_jit = jax.jit(jaxplace.components)


def assert_matches_dijkstra(free, sources, r, got):
    want = ref.dijkstra_fields(free, sources, r)
    got = np.asarray(got, np.float64)
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-6, atol=1e-6 * r)


def canvas_fields(sub: np.ndarray, sources, r: float):
    """Fields of a small map drawn at the canvas' top-left (the rest blocked), from
    its sources (repeated up to K), with one compiled function: (free, d)."""
    free = in_canvas(sub, 0, 0)
    sources = np.asarray(sources, np.int32).reshape(-1, 2)
    sources = np.concatenate([sources, np.repeat(sources[:1], K - len(sources), axis=0)])
    return free, np.asarray(geo(free, sources, np.float32(r)))


def random_map(rng, shape, blocked):
    return rng.random(shape) >= blocked


def in_canvas(sub: np.ndarray, top: int, left: int) -> np.ndarray:
    free = np.zeros(CANVAS, bool)
    h, w = sub.shape
    free[top : top + h, left : left + w] = sub
    return free


def pick_sources(rng, free, k=K, p_blocked=0.2):
    """Random source cells: mostly free ones, some blocked (when there are any)."""
    fc, bc = np.argwhere(free), np.argwhere(~free)
    out = []
    for _ in range(k):
        use_blocked = len(fc) == 0 or (len(bc) > 0 and rng.random() < p_blocked)
        pool = bc if use_blocked else fc
        out.append(pool[rng.integers(len(pool))])
    return np.array(out, np.int32)


def perfect_maze(rng, n_cells: int) -> np.ndarray:
    return maze.perfect_maze(n_cells, rng)


# --------------------------------------------------------------------------- distance fields


@settings(max_examples=25, deadline=None, database=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    h=st.integers(1, CANVAS[0]),
    w=st.integers(1, CANVAS[1]),
    blocked=st.floats(0.0, 0.6),
    r=st.sampled_from([1.0, 0.25, 0.5, 0.1]),
)
def test_random_maps_equal_dijkstra(seed, h, w, blocked, r):
    rng = np.random.default_rng(seed)
    top = int(rng.integers(0, CANVAS[0] - h + 1))
    left = int(rng.integers(0, CANVAS[1] - w + 1))
    free = in_canvas(random_map(rng, (h, w), blocked), top, left)
    sources = pick_sources(rng, free)
    assert_matches_dijkstra(free, sources, r, geo(free, sources, np.float32(r)))


@pytest.mark.parametrize("seed", range(8))
def test_fixed_seed_maps_equal_dijkstra(seed):
    rng = np.random.default_rng(1000 + seed)
    blocked = [0.0, 0.1, 0.25, 0.35, 0.45, 0.5, 0.3, 0.2][seed]
    free = random_map(rng, CANVAS, blocked)
    sources = pick_sources(rng, free, p_blocked=0.1)
    assert_matches_dijkstra(free, sources, 0.25, geo(free, sources, np.float32(0.25)))


def test_several_components_and_blocked_sources():
    rng = np.random.default_rng(7)
    free = random_map(rng, CANVAS, 0.15)
    free[10, :] = False  # three horizontal bands ...
    free[20, :] = False
    free[:, 15] = False  # ... each split in two: six components at least
    free[3, 3] = False
    sources = np.array([[0, 0], [25, 25], [15, 2], [3, 3], [10, 7], [5, 20]], np.int32)
    free[0, 0] = free[25, 25] = free[15, 2] = free[5, 20] = True
    d = np.asarray(geo(free, sources, np.float32(0.5)))
    assert_matches_dijkstra(free, sources, 0.5, d)
    # the source's band is finite (where reachable), the other bands are all inf
    assert np.isinf(d[0, 11:, :]).all() and np.isinf(d[0, :, 16:]).all()
    assert np.isfinite(d[0, 0, 0]) and d[0, 0, 0] == 0
    # sources on blocked cells ([3, 3] and the wall cell [10, 7]) give all-inf fields
    assert np.isinf(d[3]).all() and np.isinf(d[4]).all()
    # every blocked cell is inf in every field
    assert np.isinf(d[:, ~free]).all()


def test_source_outside_grid_gives_inf_field():
    free = np.ones(CANVAS, bool)
    sources = np.array([[-1, 0], [0, 31], [31, 0], [5, -3], [0, 0], [30, 30]], np.int32)
    d = np.asarray(geo(free, sources, np.float32(1.0)))
    assert np.isinf(d[:4]).all()
    # open grid: octile distance max(|dr|,|dc|) + (sqrt2 - 1) min(|dr|,|dc|)
    rr, cc = np.meshgrid(np.arange(31), np.arange(31), indexing="ij")
    octile = np.maximum(rr, cc) + (math.sqrt(2) - 1) * np.minimum(rr, cc)
    np.testing.assert_allclose(d[4], octile, rtol=1e-6)
    np.testing.assert_allclose(d[5], octile[::-1, ::-1], rtol=1e-6)


def test_perfect_maze_is_exact():
    rng = np.random.default_rng(3)
    free = perfect_maze(rng, 15)  # 31 x 31
    assert free.shape == CANVAS
    fc = np.argwhere(free)
    sources = np.array([[1, 1], [29, 29], [1, 29], [29, 1], *fc[rng.integers(len(fc), size=2)]], np.int32)
    d = np.asarray(geo(free, sources, np.float32(1.0)))
    want = ref.dijkstra_fields(free, sources, 1.0)
    # corridors one cell wide: no diagonal move is ever allowed, lengths are integers
    assert np.all(want[np.isfinite(want)] == np.round(want[np.isfinite(want)]))
    np.testing.assert_array_equal(d, want)  # exact, inf pattern included
    assert want[0][29, 29] >= 100 and np.nanmax(np.where(np.isfinite(want), want, np.nan)) > 150


def test_maze_with_loops_and_diagonals_is_exact():
    """A maze with a few loops and open cells: long paths with many turns (many
    rounds) and diagonal moves, so the integer lengths mix both step kinds."""
    rng = np.random.default_rng(4)
    free = perfect_maze(rng, 15)
    free[rng.random(CANVAS) < 0.05] = True
    fc = np.argwhere(free)
    sources = fc[rng.integers(len(fc), size=3)]
    init = np.full((3, *CANVAS), np.inf, np.float32)
    init[np.arange(3), sources[:, 0], sources[:, 1]] = 0.0
    d, rounds = jax.jit(geodesic.relax_distance)(free, init)
    assert int(rounds) > 3
    assert_matches_dijkstra(free, sources, 1.0, d)


@pytest.mark.parametrize(
    "band,column_pass,sweep", [(0, "native", "interleaved"), (2, "transpose", "interleaved"), (3, "native", "scan")]
)
def test_every_schedule_reaches_the_same_fixed_point(band, column_pass, sweep):
    """Band, column-pass layout and sweep form change only how fast the relaxation
    converges (the defaults run in every other test); each variant stops at the
    exact Dijkstra field."""
    how = geodesic.Relaxation(kernel="xla", band=band, column_pass=column_pass, sweep=sweep)
    rng = np.random.default_rng(40 + band)
    free = perfect_maze(rng, 15)
    free[rng.random(CANVAS) < 0.1] = True
    sources = pick_sources(rng, free, k=3)
    d = jax.jit(lambda f, s: geodesic.geodesic_distance(f, s, 0.5, how=how))(free, sources)
    assert_matches_dijkstra(free, sources, 0.5, d)


def test_step_units_are_sqrt2_convergents_that_fit_int32():
    for shape in [(1, 1), (31, 31), (64, 64), (209, 281), (512, 512), (1024, 1024)]:
        p, q = geodesic.step_units(shape)
        cells = shape[0] * shape[1]
        assert p * (cells + 1) < 2**30 - 1  # the longest simple path cannot reach "unreached"
        assert p * p - 2 * q * q in (1, -1)  # a convergent of sqrt(2) (Pell equation)
        assert abs(p / q - math.sqrt(2)) < (1e-7 if cells <= 512 * 512 else 1e-5)
    with pytest.raises(ValueError, match="too large"):
        geodesic.step_units((1 << 16, 1 << 16))


@pytest.mark.parametrize("shape", [(7, 29), (29, 7), (1, 13)])
def test_non_square_maps_equal_dijkstra(shape):
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    for blocked in (0.1, 0.35):
        free = random_map(rng, shape, blocked)
        sources = pick_sources(rng, free, k=3)
        assert_matches_dijkstra(free, sources, 0.25, geo(free, sources, np.float32(0.25)))


def _movingai_case(name: str, n_starts: int):
    free = ref.load_movingai_map(MOVINGAI / f"{name}.map")
    lines = ref.load_movingai_scen(MOVINGAI / f"{name}.map.scen")
    by_start = collections.defaultdict(list)
    for _, start, goal, length in lines:
        by_start[start].append((goal, length))
    starts = list(by_start)  # file order: buckets (path lengths) increase down the file
    chosen = [starts[i] for i in np.linspace(0, len(starts) - 1, n_starts).astype(int)]
    d = np.asarray(geo(free, np.array(chosen, np.int32), np.float32(1.0)))
    n_checked = 0
    for k, s in enumerate(chosen):
        for goal, length in by_start[s]:
            assert abs(float(d[k][goal]) - length) <= 1e-3, (name, s, goal, length, d[k][goal])
            n_checked += 1
    assert_matches_dijkstra(free, np.array(chosen), 1.0, d)  # the whole field, too
    return n_checked, max(length for s in chosen for _, length in by_start[s])


def test_movingai_arena2():
    free = ref.load_movingai_map(MOVINGAI / "arena2.map")
    assert free.shape == (209, 281)
    n, longest = _movingai_case("arena2", 5)
    assert n >= 5 and longest > 300


def test_movingai_random512():
    n, longest = _movingai_case("random512-10-0", 14)
    assert n >= 14 and longest > 600


# --------------------------------------------------------------------------- steps and headings


def test_step_field_equals_reference():
    rng = np.random.default_rng(11)
    for blocked, r in ((0.2, 0.25), (0.4, 1.0)):
        free = random_map(rng, CANVAS, blocked)
        sources = pick_sources(rng, free, p_blocked=0.0)
        d = geo(free, sources, np.float32(r))
        got = np.asarray(jaxplace.step_field(d, jnp.asarray(free), r))
        want = ref.step_field(ref.dijkstra_fields(free, sources, r), free, r)
        np.testing.assert_array_equal(got, want)


def test_step_tie_rule_hand_made():
    """3x5 map, source S at (2, 2), wall at (1, 2), X at (0, 2):

        . . X . .
        . . # . .
        . . S . .

    Going round the wall costs 3 from (0, 1) and from (0, 3) (down, down, sideways;
    the diagonals next to the wall cut its corner), so from X both E and W total
    1 + 3 = 4: an exact tie, and E comes first in SPEC's order."""
    sub = np.ones((3, 5), bool)
    sub[1, 2] = False
    free, d = canvas_fields(sub, [[2, 2]], 1.0)
    d = d[:1]
    assert d[0, 0, 1] == 3 and d[0, 0, 3] == 3 and d[0, 0, 2] == 4
    steps = np.asarray(jaxplace.step_field(jnp.asarray(d), jnp.asarray(free), 1.0))
    assert steps[0, 0, 2] == 0  # E
    assert steps[0, 0, 3] == 2  # from (0, 3): S to (1, 3) totals 1 + 2 = 3; SE (1, 4) totals sqrt2 + 1 + sqrt2
    assert steps[0, 2, 2] == -1  # at the source
    assert steps[0, 1, 2] == -1  # blocked
    # theta_opt from X for several lookaheads (r = 1): the walk is E, S, S, W.
    expect = {
        0.0: 0.0,  # one step, E
        1.0: 0.0,  # walked 1 >= 1 after E
        1.5: math.atan2(1, 1),  # E, S: at (1, 3)
        2.0: math.atan2(1, 1),
        3.0: math.atan2(2, 1),  # E, S, S: at (2, 3)
        10.0: math.atan2(2, 0),  # the source is reached first
    }
    for look, theta in expect.items():
        ms = geodesic.max_lookahead_steps(look, 1.0)
        got = jaxplace.heading_field(jnp.asarray(d), jnp.asarray(free), 1.0, look, max_steps=ms)
        assert float(got[0, 0, 2]) == pytest.approx(theta, abs=1e-6), look
        assert theta == pytest.approx(ref.theta_opt(d[0], free, 1.0, (0, 2), look), abs=1e-12)


@pytest.mark.parametrize("r", [1.0, 0.5])
def test_step_tolerance_is_1e4_times_r(r):
    """A synthetic field on an open 3x3 map, X the centre with d(X) = 5r: S (cost r)
    totals exactly 5r; E (cost r) totals 5r + delta. E comes first in SPEC order, so
    it wins iff delta <= 1e-4*r; all other neighbours are far."""
    free = np.ones((3, 3), bool)
    for delta, want in ((0.5e-4 * r, 0), (0.9e-4 * r, 0), (2e-4 * r, 2), (1e-3 * r, 2)):
        d = np.full((1, 3, 3), 100.0, np.float32)
        d[0, 1, 1] = 5 * r
        d[0, 2, 1] = 4 * r  # S
        d[0, 1, 2] = 4 * r + delta  # E
        got = int(jaxplace.step_field(jnp.asarray(d), jnp.asarray(free), r)[0, 1, 1])
        assert got == want, (r, delta)
        assert ref.step_index(d[0].astype(np.float64), free, r, (1, 1)) == want


@pytest.mark.parametrize("look,r", [(0.0, 0.25), (0.5, 0.25), (1.0, 0.25), (1.0, 0.5), (2.3, 0.5)])
def test_heading_field_equals_reference(look, r):
    rng = np.random.default_rng(int(look * 10 + r * 100))
    free = random_map(rng, CANVAS, 0.3)
    sources = pick_sources(rng, free, p_blocked=0.0)
    d = geo(free, sources, np.float32(r))
    ms = geodesic.max_lookahead_steps(look, r)
    got = np.asarray(jaxplace.heading_field(d, jnp.asarray(free), r, look, max_steps=ms))
    want = ref.heading_field(ref.dijkstra_fields(free, sources, r), free, r, look)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    np.testing.assert_allclose(got[ok], want[ok], atol=1e-6)
    if look == 0.0:  # one step: every heading is one of the 8 move directions
        assert np.all(np.isclose(np.mod(want[ok], np.pi / 4), 0) | np.isclose(np.mod(want[ok], np.pi / 4), np.pi / 4))


def test_shortest_path_reaches_source_with_field_length():
    rng = np.random.default_rng(5)
    free = perfect_maze(rng, 15)
    free |= rng.random(CANVAS) < 0.25  # open the maze up, so diagonals happen
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    fc = np.argwhere(free)
    sources = fc[rng.integers(len(fc), size=K)].astype(np.int32)
    r = 0.25
    d = np.asarray(geo(free, sources, np.float32(r)))
    max_len = 300
    path_fn = jax.jit(jaxplace.shortest_path, static_argnames=("max_len",))
    n_diag = 0
    for k in range(K):
        for start in fc[rng.integers(len(fc), size=4)]:
            cells, n = path_fn(d[k], free, r, start, max_len=max_len)
            cells, n = np.asarray(cells), int(n)
            assert cells.shape == (max_len + 1, 2)
            assert tuple(cells[0]) == tuple(start)
            assert tuple(cells[n]) == tuple(sources[k])  # ends at the source ...
            assert (cells[n:] == cells[n]).all()  # ... and is padded with it
            length = 0.0
            for a, b in zip(cells[:n], cells[1 : n + 1]):
                move = (int(b[0] - a[0]), int(b[1] - a[1]))
                assert ref.move_allowed(free, tuple(a), move)
                length += ref.move_cost(move, r)
                n_diag += move[0] != 0 and move[1] != 0
            assert length == pytest.approx(float(d[k][tuple(start)]), rel=1e-6, abs=1e-9)
            # and it is the reference's walk, tie rule included
            assert [tuple(c) for c in cells[: n + 1]] == ref.walk(d[k].astype(np.float64), free, r, start)
    assert n_diag > 0
    # a start that cannot reach the source: the path is just the start
    sub = np.ones((5, 5), bool)
    sub[:, 2] = False
    free2, d2 = canvas_fields(sub, [[0, 0]], 1.0)
    d2 = d2[0]
    cells, n = path_fn(d2, free2, 1.0, np.array([4, 4]), max_len=6)
    assert int(n) == 0 and (np.asarray(cells) == [4, 4]).all()


# --------------------------------------------------------------------------- components, batching, compiles


def test_components_match_scipy():
    rng = np.random.default_rng(21)
    for blocked in (0.3, 0.45, 0.55):
        free = random_map(rng, CANVAS, blocked)
        free[:, 10] = False
        got = np.asarray(components_jit(free))
        want = ref.component_partition(free)
        assert (got[~free] == -1).all()
        n, _ = connected_components(ref.grid_graph(free), directed=False)
        assert len(np.unique(want[free])) > 5
        for lab in np.unique(want[free]):
            cells = want == lab
            flat = np.flatnonzero(cells)
            # one jaxplace label per scipy component: the smallest row-major index in it
            assert (got[cells] == flat.min()).all()
        assert len(np.unique(got[free])) == len(np.unique(want[free]))


def test_vmap_over_maps_equals_one_by_one():
    rng = np.random.default_rng(31)
    maps = np.stack([random_map(rng, CANVAS, b) for b in (0.1, 0.3, 0.45)])
    srcs = np.stack([pick_sources(rng, m) for m in maps])
    res = np.array([0.25, 0.5, 1.0], np.float32)
    batched = np.asarray(jax.jit(jax.vmap(jaxplace.geodesic_distance))(maps, srcs, res))
    for b in range(3):
        one = np.asarray(geo(maps[b], srcs[b], res[b]))
        np.testing.assert_array_equal(np.isinf(batched[b]), np.isinf(one))
        np.testing.assert_allclose(batched[b], one, rtol=1e-7, atol=0)
        assert_matches_dijkstra(maps[b], srcs[b], float(res[b]), batched[b])


@pytest.mark.parametrize("backend_rule", ["cpu", "vectorised", "raster"])
def test_every_batching_rule_equals_one_by_one(backend_rule, monkeypatch):
    """The custom batching of the relaxation: one shared map with batched sources
    (they join the source axis), many maps (the CPU maps over them, accelerators
    vectorise or run the raster kernel, here interpreted; each rule forced here),
    and vmap inside vmap."""
    how = geodesic.Relaxation(kernel="raster" if backend_rule == "raster" else "xla")
    if backend_rule == "vectorised":
        monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    rng = np.random.default_rng(32)
    maps = np.stack([random_map(rng, CANVAS, b) for b in (0.1, 0.2, 0.3, 0.4)]).reshape(2, 2, *CANVAS)
    srcs = np.stack([pick_sources(rng, m, k=3) for m in maps.reshape(4, *CANVAS)]).reshape(2, 2, 3, 2)
    # fresh functions, so each rule is traced here
    nested = jax.jit(jax.vmap(jax.vmap(lambda f, s: geodesic.geodesic_distance(f, s, 1.0, how=how))))(maps, srcs)
    shared = jax.jit(jax.vmap(lambda s: geodesic.geodesic_distance(maps[0, 0], s, 1.0, how=how)))(srcs[0])
    nested, shared = np.asarray(nested), np.asarray(shared)
    for i in range(2):
        for j in range(2):
            assert_matches_dijkstra(maps[i, j], srcs[i, j], 1.0, nested[i, j])
        assert_matches_dijkstra(maps[0, 0], srcs[0, i], 1.0, shared[i])


def test_second_call_same_shapes_does_not_recompile():
    rng = np.random.default_rng(41)
    free_a, free_b = random_map(rng, CANVAS, 0.2), random_map(rng, CANVAS, 0.4)
    src_a, src_b = pick_sources(rng, free_a), pick_sources(rng, free_b)
    geo(free_a, src_a, np.float32(0.25)).block_until_ready()
    traces, cache = TRACES[(CANVAS, (K, 2))], geo._cache_size()
    d = geo(free_b, src_b, np.float32(0.5))  # new map, sources and resolution: same shapes
    assert TRACES[(CANVAS, (K, 2))] == traces and geo._cache_size() == cache
    assert_matches_dijkstra(free_b, src_b, 0.5, d)
