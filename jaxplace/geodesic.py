"""Geodesic distance fields on occupancy grids (SPEC section 2).

Graph: 8-connected cells, orthogonal step ``r``, diagonal step ``r*sqrt(2)``, no
corner cutting (a diagonal step needs both orthogonally adjacent cells free).

The distance transform is a Bellman-Ford relaxation with a Gauss-Seidel schedule:
one *iteration* is a downward then an upward sweep over the rows (``lax.scan``);
each row first takes the vertical and diagonal moves from the row just finished,
then is relaxed along itself exactly by log2(W) doubling steps (a path inside a
free run of a row costs its length). One iteration therefore settles every path
that is monotone in the row direction; iterations repeat (``lax.while_loop``) until
nothing changes, so the result is the exact fixed point of the Bellman equations,
i.e. what Dijkstra returns, on any map, mazes included.

Static vs dynamic: grid shapes and source counts are static (they set the traced
shapes); the map, the sources and the resolution are dynamic arrays, so one
compilation serves every map of one padded shape.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Array, Bool, Float, Int

SQRT2 = math.sqrt(2.0)

#: Neighbour order used wherever a tie is broken (SPEC section 1): E, SE, S, SW, W, NW, N, NE.
NEIGHBOURS = np.array([(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)], dtype=np.int32)
#: Step length of each neighbour move, in cells.
STEP_CELLS = np.array([1.0, SQRT2, 1.0, SQRT2, 1.0, SQRT2, 1.0, SQRT2], dtype=np.float32)

_INF = jnp.inf


# --------------------------------------------------------------------------- helpers


def _shift_cols(x: Array, s: int, fill) -> Array:
    """``y[..., c] = x[..., c - s]`` (s may be negative); outside filled with ``fill``."""
    if s == 0:
        return x
    w = x.shape[-1]
    pad = jnp.full(x.shape[:-1] + (min(abs(s), w),), fill, x.dtype)
    if s > 0:
        return jnp.concatenate([pad, x[..., : w - s]], axis=-1) if s < w else pad
    s = -s
    return jnp.concatenate([x[..., s:], pad], axis=-1) if s < w else pad


def _shift2d(x: Array, dr: int, dc: int, fill) -> Array:
    """``y[..., r, c] = x[..., r + dr, c + dc]``, ``fill`` outside the grid."""
    h, w = x.shape[-2:]
    pad = [(0, 0)] * (x.ndim - 2) + [(max(-dr, 0), max(dr, 0)), (max(-dc, 0), max(dc, 0))]
    xp = jnp.pad(x, pad, constant_values=fill)
    r0, c0 = max(dr, 0), max(dc, 0)
    return xp[..., r0 : r0 + h, c0 : c0 + w]


def _run_lengths(free: Bool[Array, "H W"]) -> tuple[Array, Array]:
    """Consecutive free cells ending at each cell, counted leftwards and rightwards."""

    def run(carry, f):
        n = jnp.where(f, carry + 1, 0)
        return n, n

    f_t = free.T  # scan over columns
    zeros = jnp.zeros(free.shape[0], jnp.int32)
    _, left = jax.lax.scan(run, zeros, f_t)
    _, right = jax.lax.scan(run, zeros, f_t, reverse=True)
    return left.T, right.T


def _shift_lead(x: Array, s: int, fill) -> Array:
    """``y[c, ...] = x[c - s, ...]`` along the leading axis; ``fill`` outside."""
    n = x.shape[0]
    if s == 0:
        return x
    pad = jnp.full((min(abs(s), n),) + x.shape[1:], fill, x.dtype)
    if abs(s) >= n:
        return pad
    if s > 0:
        return jnp.concatenate([pad, x[: n - s]], axis=0)
    return jnp.concatenate([x[-s:], pad], axis=0)


def _better(cand: tuple, cur: tuple, key) -> tuple:
    """Per cell, the state with the smaller key (``cur`` on ties)."""
    take = key(cand) < key(cur)
    return tuple(jnp.where(take, c, x) for c, x in zip(cand, cur))


#: "Unreached" in the packed integer state (see ``relax_distance``).
_PACK_INF = 1 << 30
_PACK_SHIFT = 16


def _unreached(dtype):
    return _PACK_INF if jnp.issubdtype(dtype, jnp.integer) else _INF


def _moved(state: tuple, mask: Array, shift: int, offset: tuple) -> tuple:
    """State arriving from ``shift`` cells back along the row, plus the move's counts."""
    out = []
    for x, o in zip(state, offset):
        fill = _unreached(x.dtype)
        out.append(jnp.where(mask, _shift_lead(x, shift, fill) + jnp.asarray(o, x.dtype), fill))
    return tuple(out)


#: Radix of the in-row relaxation: each level looks at offsets m * radix**l (m < radix)
#: in both directions at once, so a row of width W takes ceil(log_radix(W)) levels.
#: Measured (experiments/tune_geodesic.py, BENCHMARKS.md): 4 for the two-array state,
#: 2 for the packed one.
RADIX = 4
RADIX_PACKED = 2


def _row_levels(width: int, radix: int) -> int:
    levels, reach = 0, 1
    while reach < width:
        reach *= radix
        levels += 1
    return max(levels, 1)


def _row_relax(row: tuple, run_l: Array, run_r: Array, ortho: tuple, n_levels: tuple, key) -> tuple:
    """Exact relaxation of a row along itself: afterwards each cell holds the best
    state over its whole free run, reached by ``|c - c'|`` orthogonal steps.

    Level l relaxes every cell from the offsets ``m * RADIX**l`` (m = 1..RADIX-1) on
    both sides, all read from the previous level's row (a single fused pass); any
    offset below ``RADIX**n_levels`` is a sum of one digit per level, so the levels
    together cover the whole run. ``row``: states of [W, B] (cells leading, batch
    minor); runs: [W, 1], free cells in a row ending at / starting from each cell.
    """
    n_levels, radix = n_levels
    unit = 1
    for _ in range(n_levels):
        best = row
        for m in range(1, radix):
            s = m * unit
            if s >= row[0].shape[0]:
                break
            step = tuple(o * s for o in ortho)
            best = _better(_moved(row, run_l > s, s, step), best, key)
            best = _better(_moved(row, run_r > s, -s, step), best, key)
        row = best
        unit *= radix
    return row


def _masks(free: Bool[Array, "H W"], prev_free: Bool[Array, "H W"]):
    """Per-row masks for moves into row r from the previous row of a sweep, [H, W, 1]."""
    vert = free & prev_free
    # from (prev, c-1): corner cells (prev, c) and (r, c-1) must be free
    from_left = vert & _shift_cols(free, 1, False) & _shift_cols(prev_free, 1, False)
    from_right = vert & _shift_cols(free, -1, False) & _shift_cols(prev_free, -1, False)
    return vert[..., None], from_left[..., None], from_right[..., None]


def _sweep(state: tuple, masks, runs, ortho: tuple, diag: tuple, n_doubling: tuple, key, reverse: bool):
    """One pass over the rows. States: [H, W, B] (rows leading, batch minor)."""
    vert, from_left, from_right = masks
    run_l, run_r = runs

    def step(prev, xs):
        row, mv, ml, mr, rl, rr = xs
        row = _better(_moved(prev, mv, 0, ortho), row, key)
        row = _better(_moved(prev, ml, 1, diag), row, key)
        row = _better(_moved(prev, mr, -1, diag), row, key)
        row = _row_relax(row, rl, rr, ortho, n_doubling, key)
        return row, row

    init = tuple(jnp.full(x.shape[1:], _unreached(x.dtype), x.dtype) for x in state)
    xs = (state, vert, from_left, from_right, run_l, run_r)
    _, out = jax.lax.scan(step, init, xs, reverse=reverse)
    return out


#: Relaxation schedule: "rows" = one iteration is a down and an up sweep over the
#: rows; "rows+cols" adds a right and a left sweep over the columns, which settles
#: paths that are monotone in either axis per iteration.
SCHEDULE = "rows"


def _sweep_pair(free: Bool[Array, "H W"], radix: int):
    """Masks and run lengths for the down and up sweeps over the rows of ``free``."""
    down = _masks(free, _shift2d(free, -1, 0, False))
    up = _masks(free, _shift2d(free, 1, 0, False))
    run_l, run_r = _run_lengths(free)
    return down, up, (run_l[..., None], run_r[..., None]), (_row_levels(free.shape[1], radix), radix)


def _relax(free: Bool[Array, "H W"], state: tuple, ortho: tuple, diag: tuple, key, max_iterations):
    """Relax a state of [B, H, W] arrays to its Bellman fixed point on ``free``."""
    h, w = free.shape
    if max_iterations is None:
        max_iterations = h * w  # Bellman-Ford bound; never reached in practice
    radix = RADIX_PACKED if state[0].dtype == jnp.int32 else RADIX
    rows = _sweep_pair(free, radix)
    cols = _sweep_pair(free.T, radix) if SCHEDULE == "rows+cols" else None
    state = tuple(jnp.transpose(jnp.where(free[None], x, _unreached(x.dtype)), (1, 2, 0)) for x in state)

    def both(st, plan):
        down, up, runs, levels = plan
        st = _sweep(st, down, runs, ortho, diag, levels, key, reverse=False)
        return _sweep(st, up, runs, ortho, diag, levels, key, reverse=True)

    def body(carry):
        st, _, it = carry
        new = both(st, rows)
        if cols is not None:
            new = tuple(
                jnp.transpose(x, (1, 0, 2)) for x in both(tuple(jnp.transpose(x, (1, 0, 2)) for x in new), cols)
            )
        return new, jnp.any(key(new) < key(st)), it + 1

    def cond(carry):
        return carry[1] & (carry[2] < max_iterations)

    state, _, iterations = jax.lax.while_loop(cond, body, (state, jnp.array(True), jnp.array(0)))
    return tuple(jnp.transpose(x, (2, 0, 1)) for x in state), iterations


def _length(state: tuple) -> Array:
    ortho_steps, diag_steps = state
    return ortho_steps + diag_steps * jnp.float32(SQRT2)


def _packed_length(state: tuple) -> Array:
    (p,) = state
    ortho_steps = (p >> _PACK_SHIFT).astype(jnp.float32)
    diag_steps = (p & ((1 << _PACK_SHIFT) - 1)).astype(jnp.float32)
    return jnp.where(p >= _PACK_INF, _INF, ortho_steps + diag_steps * jnp.float32(SQRT2))


#: Grids up to this many cells use the packed one-array state (paths there have
#: fewer than 2**14 orthogonal and 2**16 diagonal steps); larger ones carry two arrays.
PACKED_MAX_CELLS = 128 * 128


def relax_distance(
    free: Bool[Array, "H W"],
    init: Float[Array, "B H W"],
    max_iterations: int | None = None,
    packed: bool | None = None,
) -> tuple[Float[Array, "B H W"], Int[Array, ""]]:
    """Distance transform in cells of ``init`` (0 at sources, ``inf`` elsewhere).

    Each cell carries the counts of orthogonal and diagonal steps of its best path,
    exact integers, so a length ``a + b*sqrt(2)`` is rounded once rather than
    accumulating a rounding error at every relaxation. On grids of at most
    ``PACKED_MAX_CELLS`` cells both counts share one int32 (``a << 16 | b``), which
    halves the memory traffic; larger grids keep two float32 arrays.
    Returns the field and the number of iterations (down+up sweep pairs) used.
    """
    init = jnp.asarray(init, jnp.float32)
    h, w = free.shape
    if packed is None:
        packed = h * w <= PACKED_MAX_CELLS
    if packed:
        p0 = jnp.where(init == 0, 0, _PACK_INF).astype(jnp.int32)
        state, iterations = _relax(free, (p0,), (1 << _PACK_SHIFT,), (1,), _packed_length, max_iterations)
        return _packed_length(state), iterations
    state, iterations = _relax(free, (init, init), (1.0, 0.0), (0.0, 1.0), _length, max_iterations)
    return _length(state), iterations


def relax_labels(free: Bool[Array, "H W"], init: Float[Array, "B H W"]) -> Float[Array, "B H W"]:
    """Min-label propagation over the same moves (zero costs)."""
    (lab,), _ = _relax(free, (jnp.asarray(init, jnp.float32),), (0.0,), (0.0,), lambda s: s[0], None)
    return lab


# --------------------------------------------------------------------------- public API


def distance_cells(
    free: Bool[ArrayLike, "H W"], sources: Int[ArrayLike, "K 2"]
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
    return relax_distance(free, init)


def geodesic_distance(
    free: Bool[ArrayLike, "H W"], sources: Int[ArrayLike, "K 2"], resolution: Float[Array, ""] | float
) -> Float[Array, "K H W"]:
    """Geodesic distance in metres from each source cell ``(row, col)`` to every cell.

    ``inf`` where unreachable or blocked; a source on a blocked cell (or outside the
    grid) gives an all-``inf`` field. Jit-able and vmappable (over maps, sources and
    resolutions); equal to Dijkstra on the same graph up to float32 rounding.
    """
    # shapes are static (also under jit/vmap): check them without touching the data
    if len(np.shape(free)) != 2:
        raise ValueError(f"geodesic_distance: free must be [H, W], got shape {np.shape(free)}")
    if len(np.shape(sources)) != 2 or np.shape(sources)[-1] != 2:
        raise ValueError(f"geodesic_distance: sources must be [K, 2], got shape {np.shape(sources)}")
    d, _ = distance_cells(free, sources)
    return d * jnp.asarray(resolution, jnp.float32)


def components(free: Bool[ArrayLike, "H W"]) -> Int[Array, "H W"]:
    """Connected-component label of every free cell (the smallest row-major index in
    its component, under the same no-corner-cutting moves); -1 for blocked cells."""
    free = jnp.asarray(free, bool)
    h, w = free.shape
    idx = jnp.arange(h * w, dtype=jnp.float32).reshape(1, h, w)  # exact below 2**24 cells
    lab = relax_labels(free, idx)
    return jnp.where(free, lab[0], -1).astype(jnp.int32)


def neighbour_values(
    field: Float[Array, "K H W"], free: Bool[Array, "H W"]
) -> tuple[Float[Array, "8 K H W"], Bool[Array, "8 H W"]]:
    """``field`` at each neighbour (SPEC order) of every cell, and whether that move is
    allowed (inside, target free, no corner cutting)."""
    vals, allowed = [], []
    for dr, dc in NEIGHBOURS.tolist():
        vals.append(_shift2d(field, dr, dc, _INF))
        ok = free & _shift2d(free, dr, dc, False)
        if dr != 0 and dc != 0:
            ok = ok & _shift2d(free, dr, 0, False) & _shift2d(free, 0, dc, False)
        allowed.append(ok)
    return jnp.stack(vals), jnp.stack(allowed)


def step_field(
    dist: Float[Array, "K H W"], free: Bool[Array, "H W"], resolution: Float[Array, ""] | float
) -> Int[Array, "K H W"]:
    """Index (0..7, SPEC order) of the shortest-path step from each cell towards each
    source; -1 at the source itself and where no step exists (unreachable, blocked).

    Rule (SPEC 2): the first allowed neighbour Y with
    ``cost(X,Y) + d(Y) <= min_Y(cost(X,Y) + d(Y)) + 1e-4 * r``.
    """
    r = jnp.asarray(resolution, jnp.float32)
    vals, allowed = neighbour_values(dist, free)  # [8,K,H,W], [8,H,W]
    cost = jnp.asarray(STEP_CELLS)[:, None, None, None] * r
    total = jnp.where(allowed[:, None], cost + vals, _INF)
    best = jnp.min(total, axis=0)
    ok = total <= best[None] + 1e-4 * r
    first = jnp.argmax(ok, axis=0).astype(jnp.int32)
    has_step = jnp.isfinite(dist) & (dist > 0) & jnp.isfinite(best)
    return jnp.where(has_step, first, -1)


def max_lookahead_steps(lookahead: float, resolution: float) -> int:
    """Static bound on the steps ``theta_opt`` takes (each step is at least one cell)."""
    return max(1, int(math.ceil(float(lookahead) / float(resolution) - 1e-9)))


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
    for _ in range(max_steps):
        s = jnp.take_along_axis(flat_steps, (rows * w + cols).reshape(k, -1), axis=1).reshape(k, h, w)
        go = (s >= 0) & ((walked == 0) | (walked < look - 1e-6))
        s_ = jnp.maximum(s, 0)
        rows = jnp.where(go, rows + nb[s_, 0], rows)
        cols = jnp.where(go, cols + nb[s_, 1], cols)
        walked = walked + jnp.where(go, step_len[s_], 0.0)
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
