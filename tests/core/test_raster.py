"""The raster-sweep kernel (``jaxplace/core/raster.py``, the GPU path of the distance
transform), run here in Pallas's interpreter: the same kernel program the GPU
compiles, so these tests pin its sweeps, its stop rule and its move codes against
scipy's Dijkstra and the XLA line sweeps. ``experiments/check_kernels.py`` checks
the compiled kernel on a GPU bit for bit against the XLA path.

The interpreter is slow (seconds per shape), so the maps are small.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.base import grid
from jaxplace.core import geodesic, raster
from jaxplace.envs import maze
from tests import reference as ref


def decode(state: np.ndarray, q: int) -> np.ndarray:
    """Integer lengths to cells (``inf`` where unreached), in float64."""
    state = np.asarray(state).astype(np.int64)
    return np.where(state >= geodesic.UNREACHED, np.inf, state // q + (state % q) / q)


def fields(free: np.ndarray, sources: np.ndarray, **kw):
    """Distance fields in cells through ``relax_fields`` (field axis last), decoded."""
    h, w = free.shape
    p, q = geodesic.step_units((h, w))
    init = np.full((h, w, len(sources)), geodesic.UNREACHED, np.int32)
    for k, (r, c) in enumerate(sources):
        init[r, c, k] = 0 if free[r, c] else geodesic.UNREACHED
    code = jnp.broadcast_to(raster.move_codes(jnp.asarray(free))[..., None], init.shape)
    state, rounds = raster.relax_fields(
        code, jnp.asarray(init), p, q, kw.pop("max_rounds", h * w), geodesic.UNREACHED, **kw
    )
    return decode(np.asarray(state).transpose(2, 0, 1), q), np.asarray(rounds)


def assert_dijkstra(free, sources, d):
    want = ref.dijkstra_fields(free, [tuple(s) for s in sources], 1.0)
    np.testing.assert_array_equal(np.isinf(d), np.isinf(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(d[fin], want[fin], rtol=1e-9, atol=1e-9)


def test_move_codes_equal_reference_moves():
    rng = np.random.default_rng(0)
    free = rng.random((9, 12)) > 0.35
    code = np.asarray(raster.move_codes(jnp.asarray(free)))
    for (i, j), c in np.ndenumerate(code):
        for k, (dr, dc) in enumerate(grid.NEIGHBOURS.tolist()):
            # bit k: the move from neighbour (i+dr, j+dc) into (i, j)
            assert bool(c >> k & 1) == ref.move_allowed(free, (i + dr, j + dc), (-dr, -dc)), (i, j, k)


@pytest.mark.parametrize("schedule", sorted(raster.SCHEDULES))
@pytest.mark.parametrize("seed,shape,blocked", [(1, (9, 13), 0.3), (2, (14, 7), 0.4), (3, (12, 12), 0.1)])
def test_random_maps_equal_dijkstra(schedule, seed, shape, blocked):
    rng = np.random.default_rng(seed)
    free = rng.random(shape) >= blocked
    cells = np.argwhere(free)
    sources = cells[rng.choice(len(cells), 5, replace=False)]
    sources[0] = np.argwhere(~free)[0]  # a blocked source: an all-inf field
    d, rounds = fields(
        free, sources, config=raster.RasterConfig(schedule, block=8)
    )  # 5 fields in one program of 8 lanes
    assert_dijkstra(free, sources, d)
    assert np.all(np.isinf(d[0]))
    assert np.all(rounds >= 1)


def test_maze_is_exact_and_needs_many_rounds():
    """A perfect maze: every path turns often, so the kernel runs many rounds, and
    must stop at the exact field (corridor lengths are integers: compared exactly)."""
    rng = np.random.default_rng(4)
    free = maze.perfect_maze(7, rng)  # 15 x 15
    sources = np.array([[1, 1], [13, 13], [1, 13]])
    d, rounds = fields(free, sources)
    want = ref.dijkstra_fields(free, [tuple(s) for s in sources], 1.0)
    np.testing.assert_array_equal(d, want)
    assert rounds.max() > 3


def test_rounds_cap_gives_upper_bounds():
    rng = np.random.default_rng(5)
    free = maze.perfect_maze(7, rng)
    sources = np.array([[1, 1]])
    capped, rounds = fields(free, sources, max_rounds=1)
    exact, _ = fields(free, sources)
    assert rounds.max() == 1
    assert np.all(capped >= exact) and np.any(capped > exact)


def test_programs_stop_independently():
    """Fields of different programs (block 8) converge in different round counts,
    each program exact: an easy open map next to a maze."""
    rng = np.random.default_rng(6)
    open_map = np.ones((15, 15), bool)
    hard = maze.perfect_maze(7, rng)
    h, w = hard.shape
    p, q = geodesic.step_units((h, w))
    code = jnp.concatenate(
        [jnp.broadcast_to(raster.move_codes(jnp.asarray(f))[..., None], (h, w, 8)) for f in (open_map, hard)], -1
    )
    init = np.full((h, w, 16), geodesic.UNREACHED, np.int32)
    init[1, 1, :] = 0
    state, rounds = raster.relax_fields(
        code, jnp.asarray(init), p, q, 1000, geodesic.UNREACHED, config=raster.RasterConfig(block=8)
    )
    rounds = np.asarray(rounds)
    assert rounds[0] < rounds[8]
    assert np.all(rounds[:8] == rounds[0]) and np.all(rounds[8:] == rounds[8])
    state = np.asarray(state)
    for k, free in ((0, open_map), (8, hard)):
        assert_dijkstra(free, np.array([[1, 1]]), decode(state[..., k], q)[None])


def test_geodesic_with_raster_kernel_equals_xla_path():
    """Through the public API with the kernel forced: bit for bit the XLA fields,
    for one map and for a batch of maps (the many-maps rule)."""
    rng = np.random.default_rng(7)
    maps = np.stack([rng.random((11, 16)) >= b for b in (0.1, 0.3, 0.5)])
    srcs = np.stack([np.argwhere(m)[:4] for m in maps]).astype(np.int32)
    out = {}
    for kernel in ("xla", "raster"):
        how = geodesic.Relaxation(kernel=kernel)
        many = jax.jit(jax.vmap(lambda f, s, how=how: geodesic.geodesic_distance(f, s, 0.25, how=how)))(maps, srcs)
        one = jax.jit(lambda f, s, how=how: geodesic.geodesic_distance(f, s, 0.25, how=how))(maps[1], srcs[1])
        out[kernel] = [np.asarray(x) for x in (many, one)]
    for a, b in zip(out["xla"], out["raster"]):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("block,warps", [(32, 1), (64, 2)])
def test_kernel_lowers_to_triton_for_gpus(block, warps):
    """The compiled (not interpreted) kernel, barriers included, lowers through
    Pallas's Triton path for CUDA on this GPU-less machine: every primitive it uses
    has a Triton lowering (the interpreter accepts more than Triton does)."""
    shape = (16, 24, 2 * block)
    config = raster.RasterConfig(block=block, warps=warps)

    def f(code, state):
        return raster.relax_fields(code, state, 7, 5, 100, geodesic.UNREACHED, config=config, interpret=False)

    args = (jax.ShapeDtypeStruct(shape, jnp.uint8), jax.ShapeDtypeStruct(shape, jnp.int32))
    text = jax.jit(f).trace(*args).lower(lowering_platforms=("cuda",)).as_text()
    assert "triton" in text


def test_auto_picks_raster_only_for_large_calls_on_gpus(monkeypatch):
    """``kernel = "auto"``: the raster kernel only on a GPU, for grids up to
    ``auto_max_side`` a side and calls of at least ``auto_min_fields`` fields; the
    XLA line sweeps for everything else (one map on a GPU, any call on a CPU)."""
    how = geodesic.Relaxation()
    assert how.kernel == "auto"
    big = how.auto_min_fields
    assert not geodesic.uses_raster((64, 64), big, how)  # this machine has no GPU
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert geodesic.uses_raster((64, 64), big, how)
    assert not geodesic.uses_raster((64, 64), big - 1, how)
    assert not geodesic.uses_raster((64, 64), 14, how)
    assert not geodesic.uses_raster((how.auto_max_side + 1, 8), big, how)
    for kernel, expected in (("xla", False), ("raster", True)):
        assert geodesic.uses_raster((64, 64), 14, how._replace(kernel=kernel)) is expected
