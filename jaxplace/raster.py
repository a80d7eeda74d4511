"""Raster-sweep distance transform as one Pallas kernel (the GPU path of
``geodesic``'s relaxation).

Layout: many fields side by side, ``[H, W, N]`` with the field axis last, so that a
warp's 32 lanes hold one cell of 32 fields and every load and store is one
coalesced 128-byte line. Each program owns ``block`` fields and relaxes them to
their fixed point on its own, from start to stop, in one kernel launch:

* **Sweeps.** A sweep visits the rows in order (down or up) and, inside a row, the
  cells in order (left to right or right to left), relaxing each cell from the
  three cells of the previous row and the cell just visited: the classic raster
  distance transform. The previous row and the running cell stay in registers
  (the row loop over cells is unrolled, so ``W`` is static and bounded by
  ``MAX_WIDTH``); the state is read and written once per cell and sweep.
* **Rounds.** A round is two complementary sweeps (down left-to-right, then up
  right-to-left: together they relax all eight moves); odd rounds mirror the
  columns (down right-to-left, up left-to-right), so that paths that turn both
  ways settle in fewer rounds. A round that changes nothing is a fixed point of
  the Bellman equations: the loop stops there (``lax.while_loop``, per program).
* **Moves.** One byte per cell and field codes which incoming moves are allowed
  (bit k: from neighbour ``geodesic.NEIGHBOURS[k]``; free cells, no corner cutting).

Integer lengths as in ``geodesic``: ``p`` per diagonal, ``q`` per orthogonal step,
``UNREACHED`` where no path is known. Every relaxation is an integer add and min, so
the fixed point is the one every other schedule reaches, bit for bit.

Static: the grid shape, ``block``, ``p``, ``q``, ``max_rounds``. Dynamic: the codes
and the state. On a machine without a GPU the kernel runs in Pallas's interpreter
(tests); ``geodesic`` uses it on GPUs only.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Int, UInt8

#: Neighbour offsets (row, col) in bit order; the same order as ``geodesic.NEIGHBOURS``.
_OFFSETS = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))

#: Widest grid the kernel takes (its row loop over cells is unrolled).
MAX_WIDTH = 128

#: Fields per program (lanes), and warps per program.
BLOCK = 32
NUM_WARPS = 1


def _bit(dr: int, dc: int) -> int:
    return 1 << _OFFSETS.index((dr, dc))


def move_codes(free: Bool[Array, "H W"]) -> UInt8[Array, "H W"]:
    """Bit k set where the move from neighbour ``_OFFSETS[k]`` into the cell is
    allowed: both cells free, and for a diagonal move both cells beside it free."""
    h, w = free.shape
    fp = jnp.pad(free, 1, constant_values=False)

    def at(dr, dc):
        return fp[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]

    code = jnp.zeros((h, w), jnp.int32)
    for k, (dr, dc) in enumerate(_OFFSETS):
        ok = free & at(dr, dc)
        if dr and dc:
            ok = ok & at(dr, 0) & at(0, dc)
        code = code | jnp.where(ok, 1 << k, 0)
    return code.astype(jnp.uint8)


#: Sweeps of a cycle, each ``(axis, forward_lines, forward_cells)``: axis 0 visits
#: rows (lines) and the cells of a row, axis 1 columns and the cells of a column.
SCHEDULES = {
    # down left-to-right, up right-to-left, down right-to-left, up left-to-right
    "rows": ((0, True, True), (0, False, False), (0, True, False), (0, False, True)),
    # the first two rows sweeps, then right bottom-to-top and left top-to-bottom
    "rows+cols": ((0, True, True), (0, False, False), (1, True, False), (1, False, True)),
}
SCHEDULE = "rows+cols"


def _sweep_moves(axis: int, fwd_lines: bool, fwd_cells: bool):
    """(previous line offset, previous cell offset) in (row, col) cells."""
    back_line = -1 if fwd_lines else 1
    back_cell = -1 if fwd_cells else 1
    if axis == 0:
        return (back_line, 0), (0, back_cell)
    return (0, back_line), (back_cell, 0)


def _kernel(code_ref, state_ref, out_ref, rounds_ref, *, h, w, p, q, max_rounds, unreached, schedule):
    del state_ref  # aliased to out_ref: the kernel updates the state in place
    lanes = out_ref.shape[-1]
    far = jnp.full((lanes,), unreached, jnp.int32)
    every_move = (1 << len(_OFFSETS)) - 1

    def sweep(axis: int, fwd_lines: bool, fwd_cells: bool):
        """One sweep; returns whether it changed a cell (scalar int32)."""
        n_lines, n_cells = (h, w) if axis == 0 else (w, h)
        line_off, cell_off = _sweep_moves(axis, fwd_lines, fwd_cells)
        diag_back = (line_off[0] + cell_off[0], line_off[1] + cell_off[1])
        diag_fwd = (line_off[0] - cell_off[0], line_off[1] - cell_off[1])
        b_straight, b_back, b_fwd, b_along = _bit(*line_off), _bit(*diag_back), _bit(*diag_fwd), _bit(*cell_off)
        back = -1 if fwd_cells else 1  # index step to the previous cell along the line
        order = range(n_cells) if fwd_cells else range(n_cells - 1, -1, -1)

        def line(t, carry):
            prev, changed = carry[:-1], carry[-1]
            i = t if fwd_lines else n_lines - 1 - t
            new = list(prev)
            run = far
            for j in order:
                at = (i, j, slice(None)) if axis == 0 else (j, i, slice(None))
                m = code_ref[at].astype(jnp.int32)
                old = out_ref[at]
                c = jnp.minimum(old, jnp.where(m & b_straight, prev[j] + q, unreached))
                if 0 <= j + back < n_cells:
                    c = jnp.minimum(c, jnp.where(m & b_back, prev[j + back] + p, unreached))
                    c = jnp.minimum(c, jnp.where(m & b_along, run + q, unreached))
                if 0 <= j - back < n_cells:
                    c = jnp.minimum(c, jnp.where(m & b_fwd, prev[j - back] + p, unreached))
                changed = jnp.maximum(changed, (c < old).astype(jnp.int32))
                out_ref[at] = c
                new[j] = c
                run = c
            return (*new, changed)

        carry = jax.lax.fori_loop(0, n_lines, line, (*([far] * n_cells), jnp.zeros((lanes,), jnp.int32)))
        return jnp.max(carry[-1])

    def covered(sweep_kind) -> int:  # the moves a sweep relaxes, as code bits
        line_off, cell_off = _sweep_moves(*sweep_kind)
        moves = [line_off, cell_off, tuple(a + b for a, b in zip(line_off, cell_off))]
        moves.append(tuple(a - b for a, b in zip(line_off, cell_off)))
        return sum(_bit(*m) for m in moves)

    def body(carry):
        # quiet: the moves relaxed by the sweeps since the last change; all of them
        # quiet means the state is the fixed point
        rounds, quiet = carry
        for kind in schedule:

            def run(quiet, kind=kind):
                changed = sweep(*kind)
                return jnp.where(changed > 0, 0, quiet | covered(kind))

            quiet = jax.lax.cond(quiet == every_move, lambda x: x, run, quiet)
        return rounds + 1, quiet

    def cond(carry):
        rounds, quiet = carry
        return (quiet != every_move) & (rounds < max_rounds)

    rounds, _ = jax.lax.while_loop(cond, body, (jnp.int32(0), jnp.int32(0)))
    rounds_ref[...] = jnp.full((lanes,), rounds, jnp.int32)


@functools.cache
def _call(shape, p: int, q: int, max_rounds: int, unreached: int, block: int, schedule: str, interpret: bool):
    from jax.experimental import pallas as pl

    h, w, n = shape
    kernel = functools.partial(
        _kernel, h=h, w=w, p=p, q=q, max_rounds=max_rounds, unreached=unreached, schedule=SCHEDULES[schedule]
    )
    spec = pl.BlockSpec((h, w, block), lambda f: (0, 0, f))
    params = {}
    if not interpret:
        from jax.experimental.pallas import triton as pltriton

        params["compiler_params"] = pltriton.CompilerParams(num_warps=NUM_WARPS, num_stages=1)
    return pl.pallas_call(
        kernel,
        out_shape=(jax.ShapeDtypeStruct(shape, jnp.int32), jax.ShapeDtypeStruct((n,), jnp.int32)),
        grid=(n // block,),
        in_specs=[spec, spec],
        out_specs=(spec, pl.BlockSpec((block,), lambda f: (f,))),
        input_output_aliases={1: 0},
        interpret=interpret,
        **params,
    )


def relax_fields(
    code: UInt8[Array, "H W N"],
    state: Int[Array, "H W N"],
    p: int,
    q: int,
    max_rounds: int,
    unreached: int,
    *,
    block: int | None = None,
    interpret: bool | None = None,
) -> tuple[Int[Array, "H W N"], Int[Array, " N"]]:
    """Relax ``N`` integer fields (field axis last) to their fixed point; returns the
    state and each field's round count (the rounds of its program, the last one
    being the round that changed nothing; capped at ``max_rounds``).

    ``code``: ``move_codes`` of each field's map; cells whose code is 0 (blocked)
    keep their value. ``interpret`` (default: no GPU) runs Pallas's interpreter."""
    h, w, n = state.shape
    if max(h, w) > MAX_WIDTH:
        raise ValueError(f"relax_fields: grid {h}x{w} exceeds MAX_WIDTH={MAX_WIDTH}")
    block = BLOCK if block is None else block
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    pad = -n % block
    if pad:
        code = jnp.pad(code, ((0, 0), (0, 0), (0, pad)))
        state = jnp.pad(state, ((0, 0), (0, 0), (0, pad)), constant_values=unreached)
    args = (int(p), int(q), int(max_rounds), int(unreached), int(block), SCHEDULE, bool(interpret))
    call = _call((h, w, n + pad), *args)
    out, rounds = call(code.astype(jnp.uint8), state.astype(jnp.int32))
    return out[..., :n], rounds[:n]


__all__ = ["MAX_WIDTH", "move_codes", "relax_fields"]
