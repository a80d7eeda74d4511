"""Geodesic distance fields on occupancy grids (SPEC section 2).

Graph: 8-connected cells, orthogonal step ``r``, diagonal step ``r*sqrt(2)``, no
corner cutting (a diagonal step needs both orthogonally adjacent cells free).

The distance transform is a Bellman-Ford relaxation with a Gauss-Seidel schedule of
line sweeps:

* **Integer lengths.** A cell holds the length of its best path so far as one int32,
  ``q * (orthogonal steps) + p * (diagonal steps)``, where ``p/q`` is a convergent of
  sqrt(2) chosen per grid size (the finest whose longest possible simple path fits
  in 2**30; ``|p/q - sqrt(2)|`` is 5e-11 at 64x64, 6e-8 at 512x512). Integer addition is
  exact and order-free, so every schedule reaches the same fixed point and lengths
  are rounded once, when decoded to float32 metres.
* **A round** is a row pass then a column pass. A pass runs the two opposite sweeps
  of its axis interleaved in one ``lax.fori_loop`` (step t updates line t from line
  t-1 and line n-1-t from line n-t, in place). A line update takes the straight and
  the two diagonal moves from the previous line plus moves of up to ``band`` cells
  along the line itself, all in one fused expression: each sweep settles every path
  whose steps stay in its cone (e.g. S, SE, SW and short E/W detours for the
  downward sweep).
* **Exact stop.** Rounds repeat (``lax.while_loop``) until the Bellman condition
  ``|d(x) - d(y)| <= w(x, y)`` holds on every allowed move, i.e. until the state is
  the fixed point of the Bellman equations: what Dijkstra returns, on any map, mazes
  included (where the round count grows with the number of turns of the longest
  path).

Large batches on a GPU go through ``raster.py`` instead (``Relaxation.kernel``).
Moves and components come from ``jaxplace.base.grid``.

Static vs dynamic: grid shapes, source counts and the ``Relaxation`` settings (which
program relaxes, and how) are static; the map, the sources and the resolution are
dynamic arrays, so one compilation serves every map of one padded shape.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base.entry import entry_point
from jaxplace.base.grid import EDGES, NEIGHBOURS, STEP_CELLS, allowed_moves, neighbour_values, shortest_step
from jaxplace.core import raster

_INF = jnp.inf


# --------------------------------------------------------------------------- relaxation

#: "Unreached" and "move not allowed" in the integer state; ``UNREACHED + UNREACHED``
#: still fits in an int32, so a sum never wraps.
UNREACHED = (1 << 30) - 1

#: Convergents ``(p, q)`` of sqrt(2): a diagonal step costs ``p``, an orthogonal one ``q``.
_SQRT2_CONVERGENTS = np.array(
    [
        (1, 1), (3, 2), (7, 5), (17, 12), (41, 29), (99, 70), (239, 169), (577, 408),
        (1393, 985), (3363, 2378), (8119, 5741), (19601, 13860), (47321, 33461),
        (114243, 80782), (275807, 195025),
    ],
    dtype=np.int32,
)  # fmt: skip


class Relaxation(NamedTuple):
    """How the distance transform runs (static, hashable: part of the compiled
    program, never read from a module global). Every choice reaches the same
    fixed point bit for bit; they differ in speed only (BENCHMARKS.md).

    ``kernel``: ``"xla"`` (the line sweeps of the module doc), ``"raster"``
    (``raster.relax_fields``: one Pallas kernel per batch; Pallas's interpreter where
    there is no GPU) or ``"auto"``: raster on GPUs for calls of at least
    ``auto_min_fields`` fields on grids up to ``auto_max_side`` cells a side, xla
    elsewhere (every call on a CPU, and one map at a time on a GPU, where a few
    raster programs leave most of the GPU idle).
    ``band``: moves along the line itself per line update (cells each way; the
    default is the fastest measured, BENCHMARKS.md, section 1).
    ``column_pass``: ``"native"`` (strided in-place column updates), ``"transpose"``
    (transpose, run as a row pass, transpose back) or ``"auto"``: native on the CPU,
    transpose on GPUs, where strided columns coalesce badly.
    ``sweep``: ``"interleaved"`` (one ``fori_loop`` per pass updating lines in place)
    or ``"scan"`` (one ``lax.scan`` per sweep carrying the previous line).
    ``raster``: the raster kernel's own settings.
    """

    kernel: str = "auto"
    band: int = 1
    column_pass: str = "auto"
    sweep: str = "interleaved"
    raster: raster.RasterConfig = raster.RasterConfig()
    auto_min_fields: int = 2048 * 14
    auto_max_side: int = 128


#: The default settings.
DEFAULT_RELAXATION = Relaxation()


def step_units(shape: tuple[int, int]) -> tuple[int, int]:
    """Integer costs ``(p, q)`` of a diagonal and an orthogonal step on grids of
    ``shape`` (static): the finest convergent of sqrt(2) for which the longest simple
    path (at most one step per cell, each costing at most ``p``) stays below the
    unreached marker. 64x64: 114243/80782 (off by 5e-11 a diagonal step);
    512x512: 3363/2378 (6e-8); 1024x1024: 577/408 (2e-6)."""
    cells = int(shape[0]) * int(shape[1])
    fits = [(p, q) for p, q in _SQRT2_CONVERGENTS.tolist() if p * (cells + 1) < 0.99 * UNREACHED]
    if not fits:
        raise ValueError(f"grid {shape} is too large for int32 path lengths")
    return fits[-1]


def _sweep_weights(free: Bool[Array, "H W"], diag: int, ortho: int, band: int):
    """Move costs for the four sweeps (down, up, right, left) and the four undirected
    move kinds (E, SE, S, SW), ``UNREACHED`` where a move is not allowed.

    A sweep updates line i from line i-1 (down, right) or i+1 (up, left); its
    weights are ``[lines, 3 + 2*band, length + 2*band]``: per line, the straight move,
    the two diagonal moves (from the lower and the higher neighbour along the line),
    then moves along the line itself from ``m`` cells below and above (m = 1..band),
    each padded by ``band`` so that cell ``c+m`` of a line reads index ``c+m+band``.
    Everything is a shift of the four move kinds, which are symmetric."""
    edges = _edge_weights(free, diag, ortho)  # [4, H, W]
    pw = band + 1
    e = jnp.pad(edges, ((0, 0), (pw, pw), (pw, pw)), constant_values=UNREACHED)
    h, w = free.shape
    east, south_east, south, south_west = range(4)

    def at(kind, dr, dc):  # edges[kind] at (r + dr, c + dc)
        return e[kind, pw + dr : pw + dr + h, pw + dc : pw + dc + w]

    def along(kind, axis):  # m-step moves along rows (axis 1) or columns (axis 0)
        out = []
        lo = hi = jnp.zeros((h, w), jnp.int32)
        for m in range(1, band + 1):
            lo = jnp.minimum(lo + (at(kind, 0, -m) if axis == 1 else at(kind, -m, 0)), UNREACHED)
            hi = jnp.minimum(hi + (at(kind, 0, m - 1) if axis == 1 else at(kind, m - 1, 0)), UNREACHED)
            out += [lo, hi]
        return out

    in_rows, in_cols = along(east, 1), along(south, 0)
    down = [at(south, -1, 0), at(south_east, -1, -1), at(south_west, -1, 1), *in_rows]
    up = [at(south, 0, 0), at(south_west, 0, 0), at(south_east, 0, 0), *in_rows]
    right = [at(east, 0, -1), at(south_east, -1, -1), at(south_west, 0, 0), *in_cols]
    left = [at(east, 0, 0), at(south_west, -1, 1), at(south_east, 0, 0), *in_cols]

    def lay(moves, columns: bool):
        x = jnp.stack(moves)  # [M, H, W]
        if columns:
            x = x.transpose(0, 2, 1)
        x = jnp.pad(x, ((0, 0), (0, 0), (band, band)), constant_values=UNREACHED)
        return x.transpose(1, 0, 2)

    return lay(down, False), lay(up, False), lay(right, True), lay(left, True), edges


def _update_line(prev: Int[Array, "L2 B"], cur: Int[Array, "L2 B"], w: Int[Array, "M L1"], band: int) -> Array:
    """New values of one line from the previous line and from itself (one fused
    expression). ``prev``, ``cur``: ``[L + 2*(band+1), B]``, padded with unreached
    cells; ``w``: the line's weights from ``_sweep_weights``. Returns ``[L, B]``."""
    n = w.shape[1] - 2 * band
    o = band + 1

    def across(m):  # cell c+m after the moves from the previous line, c = 0..n-1
        s, a = o + m, band + m
        straight = prev[s : s + n] + w[0, a : a + n, None]
        from_lo = prev[s - 1 : s - 1 + n] + w[1, a : a + n, None]
        from_hi = prev[s + 1 : s + 1 + n] + w[2, a : a + n, None]
        return jnp.minimum(jnp.minimum(cur[s : s + n], straight), jnp.minimum(from_lo, from_hi))

    best = across(0)
    for m in range(1, band + 1):
        best = jnp.minimum(best, across(-m) + w[1 + 2 * m, band : band + n, None])
        best = jnp.minimum(best, across(m) + w[2 + 2 * m, band : band + n, None])
    return best


def _pass(state: Int[Array, "H2 W2 B"], w_fwd: Array, w_bwd: Array, band: int, axis: int) -> Array:
    """Both sweeps over ``axis`` (0: rows, 1: columns) of the padded state, interleaved."""
    n = w_fwd.shape[0]
    o = band + 1

    def line(x, i):
        return jax.lax.dynamic_index_in_dim(x, i, axis, keepdims=False)

    def put(x, new, i):
        start = (i, o, 0) if axis == 0 else (o, i, 0)
        return jax.lax.dynamic_update_slice(x, jnp.expand_dims(new, axis), start)

    def body(t, x):
        i = t + o  # forward sweep: line t from line t-1
        x = put(x, _update_line(line(x, i - 1), line(x, i), w_fwd[t], band), i)
        i = n - 1 - t + o  # backward sweep: line n-1-t from line n-t
        return put(x, _update_line(line(x, i + 1), line(x, i), w_bwd[n - 1 - t], band), i)

    return jax.lax.fori_loop(0, n, body, state)


def _scan_pass(state: Int[Array, "H2 W2 B"], w_fwd: Array, w_bwd: Array, band: int) -> Array:
    """Both sweeps over the rows of the padded state, one ``lax.scan`` each."""
    n = w_fwd.shape[0]
    o = band + 1

    def sweep(x, w, reverse):
        def step(prev, xs):
            cur, w_line = xs
            new = jnp.pad(_update_line(prev, cur, w_line, band), ((o, o), (0, 0)), constant_values=UNREACHED)
            return new, new

        edge = x[o + n] if reverse else x[o - 1]
        _, lines = jax.lax.scan(step, edge, (x[o : o + n], w), reverse=reverse)
        return x.at[o : o + n].set(lines)

    return sweep(sweep(state, w_fwd, False), w_bwd, True)


def _edge_weights(free: Bool[Array, "H W"], diag, ortho) -> Int[Array, "4 H W"]:
    cost = jnp.array([ortho if not (dr and dc) else diag for dr, dc in EDGES], jnp.int32)
    return jnp.where(allowed_moves(free)[:4], cost[:, None, None], UNREACHED).astype(jnp.int32)


def _unsettled(state: Int[Array, "H2 W2 B"], w_edge: Int[Array, "4 H W"], o: int) -> Array:
    """Whether some allowed move still shortens a path: ``|d(x) - d(y)| > w(x, y)``."""
    h, w = w_edge.shape[1:]
    core = state[o : o + h, o : o + w]
    bad = jnp.zeros(core.shape, bool)
    for (dr, dc), we in zip(EDGES, w_edge):
        nb = state[o + dr : o + dr + h, o + dc : o + dc + w]
        bad = bad | (jnp.abs(core - nb) > we[..., None])
    return jnp.any(bad)


def _relax(
    free: Bool[Array, "H W"],
    state: Int[Array, "B H W"],
    diag: int,
    ortho: int,
    max_rounds: int | None,
    how: Relaxation,
):
    """Relax an integer state of [B, H, W] (``UNREACHED`` = no path yet) to its Bellman
    fixed point on ``free`` with move costs ``ortho``/``diag``. Returns it and the rounds.

    Under ``vmap`` (see ``_batched_relax``): states over one shared map join the
    source axis; over many maps, the CPU runs the maps one after another (faster than
    a vectorised batch, which outgrows the caches and runs every map for as many
    rounds as the slowest; BENCHMARKS.md, section 1) and accelerators vectorise them."""
    if max_rounds is None:
        max_rounds = free.shape[-2] * free.shape[-1]  # Bellman-Ford bound; never reached in practice
    return _batched_relax(diag, ortho, max_rounds, how)(free, state)


def uses_raster(shape: tuple[int, ...], fields: int, how: Relaxation) -> bool:
    """Whether ``fields`` fields (static) on grids of ``shape`` go through the raster
    kernel (``how.kernel``)."""
    if how.kernel == "auto":
        return jax.default_backend() == "gpu" and max(shape[-2:]) <= how.auto_max_side and fields >= how.auto_min_fields
    return how.kernel == "raster"


def _raster_relax(
    free: Bool[Array, "M H W"], state: Int[Array, "M B H W"], diag, ortho, max_rounds: int, how: Relaxation
):
    """``_relax`` of M maps with B fields each through ``raster.relax_fields``."""
    m, b, h, w = state.shape
    code = jax.vmap(raster.move_codes)(free)  # [M, H, W]
    code = jnp.broadcast_to(code.transpose(1, 2, 0)[..., None], (h, w, m, b)).reshape(h, w, m * b)
    state = jnp.where(free[:, None], state, UNREACHED).astype(jnp.int32)
    lanes = state.transpose(2, 3, 0, 1).reshape(h, w, m * b)
    out, rounds = raster.relax_fields(code, lanes, diag, ortho, max_rounds, UNREACHED, config=how.raster)
    out = out.reshape(h, w, m, b).transpose(2, 3, 0, 1)
    return out, rounds.reshape(m, b).max(axis=1)


@functools.cache
def _batched_relax(diag: int, ortho: int, max_rounds: int, how: Relaxation):
    @jax.custom_batching.custom_vmap
    def relax(free, state):
        return _relax_one(free, state, diag, ortho, max_rounds, how)

    @relax.def_vmap
    def rule(axis_size, in_batched, free, state):
        free_batched, state_batched = in_batched
        if not free_batched:  # one map: the batch joins the sources
            flat = state.reshape((-1,) + state.shape[2:])
            out, rounds = relax(free, flat)
            return (out.reshape(state.shape), jnp.broadcast_to(rounds, (axis_size,))), (True, True)
        if not state_batched:
            state = jnp.broadcast_to(state, (axis_size,) + state.shape)
        if uses_raster(free.shape, state.shape[0] * state.shape[1], how):
            out = _raster_relax(free, state, diag, ortho, max_rounds, how)
        elif jax.default_backend() == "cpu":
            out = jax.lax.map(lambda args: relax(*args), (free, state))
        else:
            out = jax.vmap(lambda f, x: _relax_one(f, x, diag, ortho, max_rounds, how))(free, state)
        return out, (True, True)

    return relax


def _relax_one(free: Bool[Array, "H W"], state: Int[Array, "B H W"], diag, ortho, max_rounds: int, how: Relaxation):
    """``_relax`` for one map."""
    h, w = free.shape
    if uses_raster(free.shape, state.shape[0], how):
        out, rounds = _raster_relax(free[None], state[None], diag, ortho, max_rounds, how)
        return out[0], rounds[0]
    band = how.band
    o = band + 1
    column_pass = how.column_pass
    if column_pass == "auto":
        column_pass = "native" if jax.default_backend() == "cpu" else "transpose"
    w_down, w_up, w_right, w_left, w_edge = _sweep_weights(free, diag, ortho, band)
    state = jnp.where(free[None], state, UNREACHED).astype(jnp.int32).transpose(1, 2, 0)
    padded = jnp.pad(state, ((o, o), (o, o), (0, 0)), constant_values=UNREACHED)

    def body(carry):
        x, _, rounds = carry
        if how.sweep == "scan":
            x = _scan_pass(x, w_down, w_up, band)
            x = _scan_pass(x.transpose(1, 0, 2), w_right, w_left, band).transpose(1, 0, 2)
            return x, _unsettled(x, w_edge, o), rounds + 1
        x = _pass(x, w_down, w_up, band, axis=0)
        if column_pass == "transpose":
            x = _pass(x.transpose(1, 0, 2), w_right, w_left, band, axis=0).transpose(1, 0, 2)
        else:
            x = _pass(x, w_right, w_left, band, axis=1)
        return x, _unsettled(x, w_edge, o), rounds + 1

    def cond(carry):
        return carry[1] & (carry[2] < max_rounds)

    padded, _, rounds = jax.lax.while_loop(cond, body, (padded, jnp.array(True), jnp.array(0)))
    return padded[o : o + h, o : o + w].transpose(2, 0, 1), rounds


def relax_distance(
    free: Bool[Array, "H W"],
    init: Float[Array, "B H W"],
    max_rounds: int | None = None,
    *,
    how: Relaxation = DEFAULT_RELAXATION,
) -> tuple[Float[Array, "B H W"], Int[Array, ""]]:
    """Distance transform in cells of ``init`` (0 at sources, ``inf`` elsewhere).

    Returns the field (float32 cells, ``inf`` unreachable or blocked) and the number
    of rounds used (a row pass and a column pass; where the raster kernel runs, one
    cycle of its sweeps, the most of any of its programs).
    Lengths are integers ``q*a + p*b`` during the relaxation (see the module
    docstring) and decoded once:
    ``a + b*p/q``, split as quotient and remainder so that float32 rounds only the sum.
    ``max_rounds`` caps the rounds (default ``H*W``, the Bellman-Ford bound, never
    reached); a capped result is an upper bound on every distance, not the field.
    ``how`` (static): which program relaxes (``Relaxation``).
    """
    init = jnp.asarray(init, jnp.float32)
    diag, ortho = step_units(free.shape)
    start = jnp.where(init == 0, 0, UNREACHED).astype(jnp.int32)
    state, rounds = _relax(free, start, diag, ortho, max_rounds, how)
    whole = state // ortho
    frac = (state - whole * ortho).astype(jnp.float32) / jnp.float32(ortho)
    return jnp.where(state >= UNREACHED, _INF, whole.astype(jnp.float32) + frac), rounds


# --------------------------------------------------------------------------- public API


def distance_cells(
    free: Bool[ArrayLike, "H W"], sources: Int[ArrayLike, "K 2"], *, how: Relaxation = DEFAULT_RELAXATION
) -> tuple[Float[Array, "K H W"], Int[Array, ""]]:
    """Distance fields in cells from each source, and the iteration count used."""
    free = jnp.asarray(free, bool)
    sources = jnp.asarray(sources, jnp.int32)
    h, w = free.shape
    k = sources.shape[0]
    r = jnp.clip(sources[:, 0], 0, h - 1)
    c = jnp.clip(sources[:, 1], 0, w - 1)
    inside = (sources[:, 0] >= 0) & (sources[:, 0] < h) & (sources[:, 1] >= 0) & (sources[:, 1] < w)
    ok = inside & free[r, c]
    init = jnp.full((k, h, w), _INF, jnp.float32)
    init = init.at[jnp.arange(k), r, c].set(jnp.where(ok, 0.0, _INF))
    return relax_distance(free, init, how=how)


@entry_point(static_argnames=("how",))
def geodesic_distance(
    free: Bool[ArrayLike, "H W"],
    sources: Int[ArrayLike, "K 2"],
    resolution: Float[Array, ""] | float,
    *,
    how: Relaxation = DEFAULT_RELAXATION,
) -> Float[Array, "K H W"]:
    """Geodesic distance in metres from each source cell ``(row, col)`` to every cell.

    ``inf`` where unreachable or blocked; a source on a blocked cell (or outside the
    grid) gives an all-``inf`` field. Jit-able and vmappable (over maps, sources and
    resolutions); equal to Dijkstra on the same graph up to float32 rounding.
    A plain call runs one compiled program per grid shape and source count
    (``entry.entry_point``); inside a user's ``jit``/``vmap``/``grad`` it traces as is.
    """
    # shapes are static (also under jit/vmap): check them without touching the data
    if len(np.shape(free)) != 2:
        raise ValueError(f"geodesic_distance: free must be [H, W], got shape {np.shape(free)}")
    if len(np.shape(sources)) != 2 or np.shape(sources)[-1] != 2:
        raise ValueError(f"geodesic_distance: sources must be [K, 2], got shape {np.shape(sources)}")
    d, _ = distance_cells(free, sources, how=how)
    fin = jnp.isfinite(d)  # scale the finite lengths only, so that d/dr is the cell count, not inf * 0
    return jnp.where(fin, jnp.where(fin, d, 0.0) * jnp.asarray(resolution, jnp.float32), _INF)


def step_field(
    dist: Float[Array, "K H W"], free: Bool[Array, "H W"], resolution: Float[Array, ""] | float
) -> Int[Array, "K H W"]:
    """Index (0..7, SPEC order) of the shortest-path step from each cell towards each
    source; -1 at the source itself and where no step exists (unreachable, blocked).

    Rule (SPEC 2): the first allowed neighbour Y with
    ``cost(X,Y) + d(Y) <= min_Y(cost(X,Y) + d(Y)) + 1e-4 * r``.
    """
    vals, allowed = neighbour_values(dist, free)  # [8,K,H,W], [8,H,W]
    first, best = shortest_step(vals, allowed[:, None], resolution)
    has_step = jnp.isfinite(dist) & (dist > 0) & jnp.isfinite(best)
    return jnp.where(has_step, first, -1)


def max_lookahead_steps(lookahead: float, resolution: float, shape: tuple[int, int] | None = None) -> int:
    """Static bound on the steps ``theta_opt`` takes (each step is at least one cell).
    With ``shape``: at most ``H * W`` (a shortest path visits a cell at most once, so
    the walk reaches its source within that many steps whatever the lookahead)."""
    look, r = float(lookahead), float(resolution)
    if not (math.isfinite(look) and look >= 0 and math.isfinite(r) and r > 0):
        raise ValueError(f"max_lookahead_steps: need a finite lookahead >= 0 and resolution > 0, got {look}, {r}")
    cap = float(2**31 - 1) if shape is None else float(max(1, int(shape[0]) * int(shape[1])))
    return max(1, int(min(math.ceil(min(look / r, cap) - 1e-9), cap)))


def heading_field(
    dist: Float[Array, "K H W"],
    free: Bool[Array, "H W"],
    resolution: Float[Array, ""] | float,
    lookahead: Float[Array, ""] | float = 1.0,
    *,
    max_steps: int,
) -> Float[Array, "K H W"]:
    """``theta_opt(X, j)`` for every cell X and source j (SPEC 2), in radians.

    From X, shortest-path steps are taken towards j until the length walked is at
    least ``lookahead`` metres (0: exactly one step) or j is reached; the heading
    is from X to the cell reached. NaN where undefined (at j, unreachable, blocked).
    ``max_steps`` (static) must be at least ``max_lookahead_steps(lookahead, r)``.
    """
    r = jnp.asarray(resolution, jnp.float32)
    look = jnp.asarray(lookahead, jnp.float32)
    k, h, w = dist.shape
    steps = step_field(dist, free, r)  # [K,H,W]
    flat_steps = steps.reshape(k, h * w)
    nb = jnp.asarray(NEIGHBOURS)
    step_len = jnp.asarray(STEP_CELLS) * r
    rows0 = jnp.broadcast_to(jnp.arange(h)[:, None], (h, w))
    cols0 = jnp.broadcast_to(jnp.arange(w)[None, :], (h, w))
    rows = jnp.broadcast_to(rows0, (k, h, w))
    cols = jnp.broadcast_to(cols0, (k, h, w))
    walked = jnp.zeros((k, h, w), jnp.float32)

    def step(_, carry):
        rows, cols, walked = carry
        s = jnp.take_along_axis(flat_steps, (rows * w + cols).reshape(k, -1), axis=1).reshape(k, h, w)
        go = (s >= 0) & ((walked == 0) | (walked < look - 1e-6))
        s_ = jnp.maximum(s, 0)
        rows = jnp.where(go, rows + nb[s_, 0], rows)
        cols = jnp.where(go, cols + nb[s_, 1], cols)
        return rows, cols, walked + jnp.where(go, step_len[s_], 0.0)

    # a bounded loop (a scan: reverse-differentiable), unrolled a few steps at a time
    # so that the default bound (4 steps) compiles to straight-line code and a long
    # lookahead compiles in constant time
    rows, cols, walked = jax.lax.fori_loop(0, max_steps, step, (rows, cols, walked), unroll=min(max_steps, 8))
    dr = (rows - rows0[None]).astype(jnp.float32)
    dc = (cols - cols0[None]).astype(jnp.float32)
    defined = steps >= 0
    return jnp.where(defined, jnp.arctan2(dr, dc), jnp.nan)


def shortest_path(
    dist: Float[ArrayLike, "H W"],
    free: Bool[ArrayLike, "H W"],
    resolution: Float[Array, ""] | float,
    start: Int[ArrayLike, "2"],
    max_len: int,
) -> tuple[Int[Array, "L 2"], Int[Array, ""]]:
    """Cells of the shortest path from ``start`` to the field's source, following the
    SPEC step rule: ``[max_len + 1, 2]`` (padded with the last cell) and the number of
    steps taken. If ``start`` cannot reach the source the path is just ``start``."""
    steps = step_field(dist[None], free, resolution)[0]
    nb = jnp.asarray(NEIGHBOURS)
    start = jnp.asarray(start, jnp.int32)

    def body(carry, _):
        cell, n = carry
        s = steps[cell[0], cell[1]]
        nxt = jnp.where(s >= 0, cell + nb[jnp.maximum(s, 0)], cell)
        return (nxt, n + (s >= 0).astype(jnp.int32)), nxt

    (_, n), cells = jax.lax.scan(body, (start, jnp.array(0, jnp.int32)), None, length=max_len)
    return jnp.concatenate([start[None], cells]), n
