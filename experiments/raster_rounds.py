"""Sweeps the raster kernel needs, counted with a plain numpy model of its sweeps
(no GPU needed): for each schedule in ``jaxplace.core.raster.SCHEDULES``, on random 64x64
maps with 14 sources (as in bench_geodesic), the number of sweeps until the last
change and until the stop rule holds (the sweeps since the last change have relaxed
all eight moves). The model's fields are checked against scipy's Dijkstra.

Usage: ``python experiments/raster_rounds.py [--maps N] [--blocked P ...] [--out F]``.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxplace.core import raster  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_geodesic import random_map, scipy_graph, sources_on  # noqa: E402

INF = np.inf


def allowed(free: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """Where the move from neighbour (r+dr, c+dc) into (r, c) is allowed."""
    h, w = free.shape
    fp = np.pad(free, 1)

    def at(a, b):
        return fp[1 + a : 1 + a + h, 1 + b : 1 + b + w]

    ok = free & at(dr, dc)
    if dr and dc:
        ok = ok & at(dr, 0) & at(0, dc)
    return ok


def sweep(d: np.ndarray, free: np.ndarray, fwd_lines: bool, fwd_cells: bool) -> bool:
    """One row sweep of ``d`` [H, W, N] in place; whether it changed a cell."""
    h, w, _ = d.shape
    dr, dc = (-1 if fwd_lines else 1), (-1 if fwd_cells else 1)
    ok = {m: allowed(free, *m) for m in ((dr, 0), (dr, dc), (dr, -dc), (0, dc))}
    changed = False
    for i in range(h) if fwd_lines else range(h - 1, -1, -1):
        c = d[i].copy()
        if 0 <= i + dr < h:
            prev = d[i + dr]
            back, fwd = np.full_like(prev, INF), np.full_like(prev, INF)
            if dc == -1:
                back[1:], fwd[:-1] = prev[:-1], prev[1:]
            else:
                back[:-1], fwd[1:] = prev[1:], prev[:-1]
            c = np.minimum(c, np.where(ok[(dr, 0)][i][:, None], prev + 1.0, INF))
            c = np.minimum(c, np.where(ok[(dr, dc)][i][:, None], back + np.sqrt(2), INF))
            c = np.minimum(c, np.where(ok[(dr, -dc)][i][:, None], fwd + np.sqrt(2), INF))
        for j in range(w) if fwd_cells else range(w - 1, -1, -1):
            if 0 <= j + dc < w and ok[(0, dc)][i, j]:
                c[j] = np.minimum(c[j], c[j + dc] + 1.0)
        changed |= bool((c < d[i]).any())
        d[i] = c
    return changed


def moves(kind) -> set:
    return set(raster.sweep_moves(*kind))


def count(free: np.ndarray, d: np.ndarray, schedule) -> tuple[int, int]:
    """(sweeps until the last change, sweeps until the stop rule holds)."""
    last, quiet, s = 0, set(), 0
    while len(quiet) < 8:
        axis, fwd_lines, fwd_cells = schedule[s % len(schedule)]
        if axis == 0:
            changed = sweep(d, free, fwd_lines, fwd_cells)
        else:
            dt = d.transpose(1, 0, 2).copy()
            changed = sweep(dt, free.T.copy(), fwd_lines, fwd_cells)
            d[:] = dt.transpose(1, 0, 2)
        s += 1
        if changed:
            last, quiet = s, set()
        else:
            quiet |= moves(schedule[(s - 1) % len(schedule)])
    return last, s


def main(argv=None) -> int:
    from scipy.sparse.csgraph import dijkstra

    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", type=int, default=8)
    ap.add_argument("--blocked", type=float, nargs="+", default=[0.1, 0.3])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = []
    for p in args.blocked:
        for _ in range(args.maps):
            free = random_map(64, 64, p, rng)
            src = sources_on(free, 14, rng)
            want = dijkstra(scipy_graph(free), indices=src[:, 0] * 64 + src[:, 1]).reshape(14, 64, 64)
            row = {"blocked": p}
            for name, schedule in raster.SCHEDULES.items():
                d = np.full((64, 64, 14), INF)
                d[src[:, 0], src[:, 1], np.arange(14)] = 0.0
                row[name] = count(free, d, schedule)
                got = d.transpose(2, 0, 1)
                assert np.array_equal(np.isinf(got), np.isinf(want)), "model differs from Dijkstra"
                assert np.allclose(got[np.isfinite(want)], want[np.isfinite(want)]), "model differs from Dijkstra"
            rows.append(row)
            print(
                f"blocked {p}: "
                + ", ".join(
                    f"{k}: {v[0]} sweeps to the last change, {v[1]} to stop" for k, v in row.items() if k != "blocked"
                ),
                flush=True,
            )
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
