"""Grid topology (SPEC 1 and 2): the one place that says how cells connect.

A map is a boolean grid ``free[H, W]``; cells are ``(row, col)``. A body moves to one
of the 8 neighbours in ``NEIGHBOURS`` order (E, SE, S, SW, W, NW, N, NE), the order
every tie is broken in. A move is allowed when both cells are inside and free and,
for a diagonal move, both orthogonally adjacent cells are free (no corner cutting).
The rule is symmetric, and two free cells are connected exactly when they are
connected by orthogonal moves alone (a diagonal move needs both orthogonal detours
free), so components are the 4-connected components of the free cells.

Everything here is at the bottom of the package: the distance transform, the Pallas
kernel, the planner, the simulator's tables and the host-side checks all take their
moves and components from this module.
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
#: The four undirected move kinds (each move once): the first four of ``NEIGHBOURS``.
EDGES: tuple[tuple[int, int], ...] = tuple(map(tuple, NEIGHBOURS[:4].tolist()))


def shift(x: Array, dr: int, dc: int, fill) -> Array:
    """``y[..., r, c] = x[..., r + dr, c + dc]``, ``fill`` outside the grid."""
    h, w = x.shape[-2:]
    pad = [(0, 0)] * (x.ndim - 2) + [(max(-dr, 0), max(dr, 0)), (max(-dc, 0), max(dc, 0))]
    xp = jnp.pad(x, pad, constant_values=fill)
    r0, c0 = max(dr, 0), max(dc, 0)
    return xp[..., r0 : r0 + h, c0 : c0 + w]


def allowed_moves(free: Bool[Array, "H W"]) -> Bool[Array, "8 H W"]:
    """Whether each move (``NEIGHBOURS`` order) from each cell is allowed: both cells
    inside and free, and for a diagonal move both orthogonally adjacent cells free.
    Symmetric: the move from a cell to neighbour k is allowed exactly when the move
    from that neighbour back is."""
    out = []
    for dr, dc in NEIGHBOURS.tolist():
        ok = free & shift(free, dr, dc, False)
        if dr and dc:
            ok = ok & shift(free, dr, 0, False) & shift(free, 0, dc, False)
        out.append(ok)
    return jnp.stack(out)


def neighbour_values(
    field: Float[Array, "K H W"], free: Bool[Array, "H W"], fill=jnp.inf
) -> tuple[Float[Array, "8 K H W"], Bool[Array, "8 H W"]]:
    """``field`` at each neighbour (``NEIGHBOURS`` order) of every cell (``fill``
    outside the grid), and whether that move is allowed."""
    vals = [shift(field, dr, dc, fill) for dr, dc in NEIGHBOURS.tolist()]
    return jnp.stack(vals), allowed_moves(free)


def shortest_step(
    neighbour_dist: Float[Array, "8 ..."], allowed: Bool[Array, "8 ..."], resolution
) -> tuple[Int[Array, "..."], Float[Array, "..."]]:
    """SPEC 2's shortest-path step rule, given ``d(Y)`` (metres to the goal) at each
    neighbour Y of a cell (axis 0 in ``NEIGHBOURS`` order) and whether the move is
    allowed: the first Y with ``cost(X, Y) + d(Y) <= min_Y (cost(X, Y) + d(Y)) + 1e-4 r``.
    Returns that neighbour's index and the minimum (``inf`` where no move reaches the
    goal; the caller decides what a cell at the goal or off the map does)."""
    r = jnp.asarray(resolution, jnp.float32)
    extra = (1,) * (neighbour_dist.ndim - 1)
    cost = jnp.asarray(STEP_CELLS).reshape((8,) + extra) * r
    total = jnp.where(allowed, cost + neighbour_dist, jnp.inf)
    best = jnp.min(total, axis=0)
    first = jnp.argmax(total <= best[None] + 1e-4 * r, axis=0).astype(jnp.int32)
    return first, best


# --------------------------------------------------------------------------- components


def _segment_min(lab: Array, link: Array, axis: int, reverse: bool) -> Array:
    """Running minimum of ``lab`` along ``axis`` that restarts wherever ``link`` is
    False (``link[i]``: cell i is joined to the cell before it along the scan)."""

    def combine(a, b):
        (va, ja), (vb, jb) = a, b
        return jnp.where(jb, jnp.minimum(va, vb), vb), ja & jb

    out, _ = jax.lax.associative_scan(combine, (lab, link), axis=axis, reverse=reverse)
    return out


def components(free: Bool[ArrayLike, "H W"]) -> Int[Array, "H W"]:
    """Connected-component label of every free cell: the smallest row-major index of
    its component (SPEC 2 moves); -1 for blocked cells.

    Minimum-label propagation to a fixed point: each round takes the running minimum
    along every run of free cells of a row and of a column (both directions, one
    associative scan each) and then follows labels to their own labels (pointer
    jumping), so a round crosses whole corridors and long chains collapse in a few
    rounds."""
    free = jnp.asarray(free, bool)
    h, w = free.shape
    n = h * w
    idx = jnp.arange(n, dtype=jnp.int32).reshape(h, w)
    lab0 = jnp.where(free, idx, n)
    # a cell is joined to the previous one of its row (column) when both are free
    row_link = free & jnp.pad(free, ((0, 0), (1, 0)))[:, :-1]
    col_link = free & jnp.pad(free, ((1, 0), (0, 0)))[:-1, :]
    row_back = free & jnp.pad(free, ((0, 0), (0, 1)))[:, 1:]
    col_back = free & jnp.pad(free, ((0, 1), (0, 0)))[1:, :]

    def round_(lab):
        lab = _segment_min(lab, row_link, 1, False)
        lab = _segment_min(lab, row_back, 1, True)
        lab = _segment_min(lab, col_link, 0, False)
        lab = _segment_min(lab, col_back, 0, True)
        flat = jnp.concatenate([lab.reshape(-1), jnp.array([n], jnp.int32)])
        for _ in range(2):  # a label is a cell of the same component with a label <= its own
            flat = flat[flat]
        return jnp.where(free, flat[:n].reshape(h, w), n)

    def body(c):
        lab, _ = c
        new = round_(lab)
        return new, jnp.any(new != lab)

    lab, _ = jax.lax.while_loop(lambda c: c[1], body, (lab0, jnp.array(True)))
    return jnp.where(free, lab, -1)


def components_host(free: np.ndarray) -> np.ndarray:
    """``components`` in numpy, for host code (checks, generators, converters) that
    runs many small maps where compiling per shape would dominate. Int32 [H, W]."""
    from scipy import ndimage

    free = np.asarray(free, bool)
    lab, n = ndimage.label(free)  # 4-connectivity: the same components (module doc)
    out = np.full(free.shape, -1, np.int32)
    if n:
        flat = lab.reshape(-1)
        first = np.full(n + 1, -1, np.int64)
        cells = np.flatnonzero(flat)
        # the first (row-major) cell of each label
        uniq, pos = np.unique(flat[cells], return_index=True)
        first[uniq] = cells[pos]
        out.reshape(-1)[cells] = first[flat[cells]]
    return out


def component_of(free: np.ndarray, cell) -> np.ndarray:
    """The free cells connected to ``cell`` (host; empty if ``cell`` is blocked). Bool [H, W]."""
    lab = components_host(free)
    r, c = int(cell[0]), int(cell[1])
    return (lab == lab[r, c]) & (lab >= 0)


def is_connected(free: np.ndarray) -> bool:
    """All free cells form one component (host). False for a map with no free cell."""
    lab = components_host(free)
    ok = lab >= 0
    return bool(ok.any()) and bool(np.all(lab[ok] == lab[ok].min()))


def largest_component(free: np.ndarray) -> np.ndarray:
    """The largest component (first in row-major order on ties), host. Bool [H, W]."""
    lab = components_host(free)
    ok = lab >= 0
    if not ok.any():
        return np.zeros(np.shape(free), bool)
    labels, counts = np.unique(lab[ok], return_counts=True)
    return lab == labels[int(np.argmax(counts))]


__all__ = [
    "EDGES",
    "NEIGHBOURS",
    "SQRT2",
    "STEP_CELLS",
    "allowed_moves",
    "component_of",
    "components",
    "components_host",
    "is_connected",
    "largest_component",
    "neighbour_values",
    "shift",
    "shortest_step",
]
