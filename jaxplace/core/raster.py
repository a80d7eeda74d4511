"""Raster-sweep distance transform as one Pallas kernel (the GPU path of
``geodesic``'s relaxation).

Layout: many fields side by side, ``[H, W, N]`` with the field axis last, so that a
warp's 32 lanes hold one cell of 32 fields and every load and store is one
coalesced 128-byte line. Each program owns ``block`` fields and relaxes them to
their fixed point on its own, from start to stop, in one kernel launch:

* **Sweeps.** A sweep visits the lines (rows or columns) in order and, inside a
  line, the cells in order, relaxing each cell from the three cells of the
  previous line and the cell just visited: the classic raster distance transform.
  The running cell and a window of three cells of the previous line stay in
  registers, so a cell costs one load of the previous line, one of itself, one of
  its code byte and one store. Lines are ``fori_loop``s (cells unrolled by 8), with
  a barrier after each line, since the thread that stores a lane need not be the
  one that loads it in the next line. Loops rather than fully unrolled lines keep
  Triton's compile time to seconds.
* **Rounds.** A round is one cycle of the schedule's sweeps ("rows+cols": down
  left-to-right, up right-to-left, then the columns rightwards bottom-to-top and
  leftwards top-to-bottom); each sweep relaxes four of the eight moves. Once the
  sweeps since the last change have relaxed all eight moves without changing a cell,
  the state is the fixed point of the Bellman equations and the program stops
  (``lax.while_loop``, per program: programs of easy maps stop early).
* **Moves.** One byte per cell and field codes which incoming moves are allowed
  (bit k: from neighbour ``grid.NEIGHBOURS[k]``; free cells, no corner cutting).

Integer lengths as in ``geodesic``: ``p`` per diagonal, ``q`` per orthogonal step,
``UNREACHED`` where no path is known. Every relaxation is an integer add and min, so
the fixed point is the one every other schedule reaches, bit for bit.

It is fastest for large batches (thousands of fields): one program relaxes its
fields one cell after another, so a few fields leave a GPU idle (BENCHMARKS.md has
the measured crossover against the XLA line sweeps).

Static: the grid shape, ``RasterConfig``, ``p``, ``q``, ``max_rounds``. Dynamic: the
codes and the state. On a machine without a GPU the kernel runs in Pallas's
interpreter (tests); ``geodesic`` runs it where ``geodesic.Relaxation.kernel`` says.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Int, UInt8

from jaxplace.base.grid import NEIGHBOURS, allowed_moves

#: Neighbour offsets (row, col) in bit order: ``grid.NEIGHBOURS``.
_OFFSETS = tuple(map(tuple, NEIGHBOURS.tolist()))


def _bit(dr: int, dc: int) -> int:
    return 1 << _OFFSETS.index((dr, dc))


def move_codes(free: Bool[Array, "H W"]) -> UInt8[Array, "H W"]:
    """Bit k set where the move from neighbour ``_OFFSETS[k]`` into the cell is
    allowed (``grid.allowed_moves``: the rule is symmetric)."""
    bits = jnp.asarray([1 << k for k in range(len(_OFFSETS))], jnp.int32)[:, None, None]
    return jnp.sum(jnp.where(allowed_moves(free), bits, 0), axis=0).astype(jnp.uint8)


#: Sweeps of a cycle, each ``(axis, forward_lines, forward_cells)``: axis 0 visits
#: rows (lines) and the cells of a row, axis 1 columns and the cells of a column.
SCHEDULES = {
    # down left-to-right, up right-to-left, down right-to-left, up left-to-right
    "rows": ((0, True, True), (0, False, False), (0, True, False), (0, False, True)),
    # the first two rows sweeps, then right bottom-to-top and left top-to-bottom
    "rows+cols": ((0, True, True), (0, False, False), (1, True, False), (1, False, True)),
}


class RasterConfig(NamedTuple):
    """The kernel's settings (static, hashable): the sweep cycle (a key of
    ``SCHEDULES``), fields per program (lanes) and warps per program. The defaults
    are the fastest measured on an H100 (BENCHMARKS.md, section 1)."""

    schedule: str = "rows+cols"
    block: int = 32
    warps: int = 1


def sweep_moves(axis: int, fwd_lines: bool, fwd_cells: bool):
    """The four moves a sweep relaxes, as neighbour offsets (row, col) of the cell:
    straight from the previous line, along the line from the previous cell, and
    diagonally from the previous line's cells behind and ahead."""
    back_line = -1 if fwd_lines else 1
    back_cell = -1 if fwd_cells else 1
    line, cell = ((back_line, 0), (0, back_cell)) if axis == 0 else ((0, back_line), (back_cell, 0))
    diag_back = (line[0] + cell[0], line[1] + cell[1])
    diag_fwd = (line[0] - cell[0], line[1] - cell[1])
    return line, cell, diag_back, diag_fwd


def _unroll(n: int) -> int:
    """Cells per step of the loop along a line: the largest of 8, 4, 2, 1 dividing n."""
    return next(u for u in (8, 4, 2, 1) if n % u == 0)


def _kernel(code_ref, state_ref, out_ref, rounds_ref, *, h, w, p, q, max_rounds, unreached, schedule, barrier):
    del state_ref  # aliased to out_ref: the kernel updates the state in place
    lanes = out_ref.shape[-1]
    far = jnp.full((lanes,), unreached, jnp.int32)
    every_move = (1 << len(_OFFSETS)) - 1

    def sync():
        # a line reads what the previous line stored; the lanes of one field may sit
        # in different threads for a load and a store, so make the stores visible
        if barrier:
            from jax.experimental.pallas import triton as pltriton

            pltriton.debug_barrier()

    def sweep(axis: int, fwd_lines: bool, fwd_cells: bool):
        """One sweep; returns whether it changed a cell (scalar int32)."""
        n_lines, n_cells = (h, w) if axis == 0 else (w, h)
        straight, along, diag_back, diag_fwd = sweep_moves(axis, fwd_lines, fwd_cells)
        b_straight, b_back, b_fwd, b_along = _bit(*straight), _bit(*diag_back), _bit(*diag_fwd), _bit(*along)
        line_step = -1 if fwd_lines else 1  # index step to the previous line
        fwd = 1 if fwd_cells else -1  # index step to the next cell along the line
        unroll = _unroll(n_cells)

        def at(line, cell):
            return (line, cell, slice(None)) if axis == 0 else (cell, line, slice(None))

        def line(t, changed):
            i = t if fwd_lines else n_lines - 1 - t
            pi = jnp.clip(i + line_step, 0, n_lines - 1)  # moves off the grid have no code bit

            def cells(u, carry):
                run, prev_back, prev_mid, changed = carry
                for k in range(unroll):
                    s = u * unroll + k
                    j = s if fwd_cells else n_cells - 1 - s
                    prev_fwd = out_ref[at(pi, jnp.clip(j + fwd, 0, n_cells - 1))]
                    m = code_ref[at(i, j)].astype(jnp.int32)
                    old = out_ref[at(i, j)]
                    c = jnp.minimum(old, jnp.where(m & b_straight, prev_mid + q, unreached))
                    c = jnp.minimum(c, jnp.where(m & b_back, prev_back + p, unreached))
                    c = jnp.minimum(c, jnp.where(m & b_fwd, prev_fwd + p, unreached))
                    c = jnp.minimum(c, jnp.where(m & b_along, run + q, unreached))
                    changed = jnp.maximum(changed, (c < old).astype(jnp.int32))
                    out_ref[at(i, j)] = c
                    run, prev_back, prev_mid = c, prev_mid, prev_fwd
                return run, prev_back, prev_mid, changed

            first = 0 if fwd_cells else n_cells - 1
            start = (far, far, out_ref[at(pi, first)], changed)
            changed = jax.lax.fori_loop(0, n_cells // unroll, cells, start)[-1]
            sync()
            return changed

        changed = jax.lax.fori_loop(0, n_lines, line, jnp.zeros((lanes,), jnp.int32))
        return jnp.max(changed)

    def covered(sweep_kind) -> int:  # the moves a sweep relaxes, as code bits
        return sum(_bit(*m) for m in sweep_moves(*sweep_kind))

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
def _call(
    shape, p: int, q: int, max_rounds: int, unreached: int, block: int, warps: int, schedule: str, interpret: bool
):
    from jax.experimental import pallas as pl

    h, w, n = shape
    kernel = functools.partial(
        _kernel,
        h=h,
        w=w,
        p=p,
        q=q,
        max_rounds=max_rounds,
        unreached=unreached,
        schedule=SCHEDULES[schedule],
        barrier=not interpret,
    )
    spec = pl.BlockSpec((h, w, block), lambda f: (0, 0, f))
    params = {}
    if not interpret:
        from jax.experimental.pallas import triton as pltriton

        params["compiler_params"] = pltriton.CompilerParams(num_warps=warps, num_stages=1)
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
    config: RasterConfig = RasterConfig(),
    interpret: bool | None = None,
) -> tuple[Int[Array, "H W N"], Int[Array, " N"]]:
    """Relax ``N`` integer fields (field axis last) to their fixed point; returns the
    state and each field's round count (the rounds of its program, the last one
    being the round that changed nothing; capped at ``max_rounds``).

    ``code``: ``move_codes`` of each field's map; cells whose code is 0 (blocked)
    keep their value. ``interpret`` (default: no GPU) runs Pallas's interpreter."""
    h, w, n = state.shape
    block = config.block
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    pad = -n % block
    if pad:
        code = jnp.pad(code, ((0, 0), (0, 0), (0, pad)))
        state = jnp.pad(state, ((0, 0), (0, 0), (0, pad)), constant_values=unreached)
    args = (int(p), int(q), int(max_rounds), int(unreached), int(block), config.warps, config.schedule, bool(interpret))
    call = _call((h, w, n + pad), *args)
    out, rounds = call(code.astype(jnp.uint8), state.astype(jnp.int32))
    return out[..., :n], rounds[:n]


__all__ = ["SCHEDULES", "RasterConfig", "move_codes", "relax_fields"]
