"""Padding to static shapes (host, numpy): the one place that says how inputs of
different sizes share one compiled program.

A compiled JAX function serves one shape. Maps are padded with blocked cells at the
bottom and right (a blocked cell adds no move, so distances and components inside
the map are unchanged), object lists with invalid entries, batches by repeating an
item (the copies are dropped from the results). Sizes are rounded up to buckets so
that similar inputs reuse one compilation.
"""

from __future__ import annotations

import numpy as np

#: Bucket sizes: map sides to a multiple of 8 cells, object counts to a multiple of
#: 4, batches to a power of two up to 16 and then to a multiple of 16.
MAP_BUCKET, OBJECT_BUCKET, BATCH_BUCKET = 8, 4, 16


def round_up(n: int, m: int) -> int:
    """``n`` rounded up to a multiple of ``m``."""
    return -(-int(n) // int(m)) * int(m)


def batch_size(n: int, bucket: int = BATCH_BUCKET) -> int:
    """The padded size of a batch of ``n``: a power of two up to ``bucket``, then a
    multiple of ``bucket``."""
    return 1 << (n - 1).bit_length() if n <= bucket else round_up(n, bucket)


def pad_axis(x: np.ndarray, axis: int, size: int, fill) -> np.ndarray:
    """``x`` padded at the end of ``axis`` to ``size`` with ``fill``."""
    x = np.asarray(x)
    extra = size - x.shape[axis]
    if extra < 0:
        raise ValueError(f"pad_axis: axis {axis} has {x.shape[axis]} entries, more than {size}")
    if extra == 0:
        return x
    width = [(0, 0)] * x.ndim
    width[axis] = (0, extra)
    return np.pad(x, width, constant_values=fill)


def pad_grid(x: np.ndarray, shape: tuple[int, int] | None, fill=False) -> np.ndarray:
    """The last two axes of ``x`` padded at the bottom and right to ``shape`` (blocked
    cells for a ``free`` mask)."""
    if shape is None:
        return np.asarray(x)
    return pad_axis(pad_axis(x, -2, shape[0], fill), -1, shape[1], fill)


def repeat_to(x: np.ndarray, size: int, axis: int = 0) -> np.ndarray:
    """``x`` padded along ``axis`` to ``size`` by repeating its first entry."""
    x = np.asarray(x)
    extra = size - x.shape[axis]
    if extra <= 0:
        return x
    first = np.take(x, [0] * extra, axis=axis)
    return np.concatenate([x, first], axis=axis)


__all__ = ["BATCH_BUCKET", "MAP_BUCKET", "OBJECT_BUCKET", "batch_size", "pad_axis", "pad_grid", "repeat_to", "round_up"]
