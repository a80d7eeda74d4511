"""Perfect mazes: the distance transform's worst case (benchmarks and tests).

A perfect maze has exactly one path between any two free cells, corridors one cell
wide (so no diagonal move is ever allowed) and many turns, which is what makes a
sweep-based relaxation need many rounds.
"""

from __future__ import annotations

import numpy as np


def perfect_maze(n_cells: int, rng: np.random.Generator) -> np.ndarray:
    """A ``(2n+1) x (2n+1)`` free mask carved by randomised depth-first search over an
    ``n x n`` lattice of rooms (odd cells), walls between them removed as it goes."""
    size = 2 * n_cells + 1
    free = np.zeros((size, size), bool)
    seen = np.zeros((n_cells, n_cells), bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    free[1, 1] = True
    while stack:
        i, j = stack[-1]
        nxt = [
            (i + di, j + dj)
            for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0))
            if 0 <= i + di < n_cells and 0 <= j + dj < n_cells and not seen[i + di, j + dj]
        ]
        if not nxt:
            stack.pop()
            continue
        a, b = nxt[rng.integers(len(nxt))]
        seen[a, b] = True
        free[2 * a + 1, 2 * b + 1] = True
        free[i + a + 1, j + b + 1] = True  # the wall between (i, j) and (a, b)
        stack.append((a, b))
    return free
