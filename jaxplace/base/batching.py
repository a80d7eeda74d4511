"""One batch runner: many independent items through one compiled function, call by
call, the results scattered back into input order.

A compiled JAX function serves one batch shape, and one call must fit the memory of
the devices. So every batched program of jaxplace (closed-loop trajectories, sweep
combinations, planned scenarios) cuts its items into *calls*: a ``Call`` is the
padded array of item indices one compiled call works on (its shape is the batch
shape of the call's inputs) and a mask of the real entries; the padding repeats a
real item, whose copies are dropped from the results. The layouts:

* ``chunk_calls``: one axis, ``per`` items per call, every call padded to one size
  (``bucketed_size``: the chunk size, or a power-of-two bucket when one call holds
  everything, rounded up to the device count); ``memory_chunk`` sizes the chunk from a
  memory budget the caller computes.
* ``group_calls``: one row per group (for instance the trajectories of each
  environment), each call ``[G, per]``: ``per`` items of *every* group, as many calls
  as the largest group needs; ``balanced`` spreads the largest group evenly over the
  fewest calls of at most a given size.

``dispatch`` runs a function on each call (``fn(call, batch)``, ``batch`` the call's
inputs from ``inputs(call)``, split over a mesh's devices along one axis,
``base.devices``), keeping ``ahead`` calls dispatched beyond the one collected, so the
host prepares or writes one call while the devices compute the next; ``scatter``
writes a call's real results into arrays in input order; ``run`` is the two together
with a progress callback. ``merge`` joins the results of consecutive shares of the
items (one per process, ``devices.process_slice``) in order.

Items are independent and each is computed by the same program, so the results do not
depend on the layout, the padding or the devices.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import NamedTuple

import jax
import numpy as np

from jaxplace.base import devices as devices_mod
from jaxplace.base.padding import batch_size, round_up


class Call(NamedTuple):
    """One compiled call: the item at each entry of its batch."""

    index: np.ndarray  # int [*shape]: the item of each entry (a padding entry repeats a real item)
    real: np.ndarray  # bool [*shape]: False where the entry only pads the batch
    tag: object = None  # the caller's label (for instance the sweep block a call belongs to)

    @property
    def items(self) -> np.ndarray:
        """The call's real items, in the order of its entries."""
        return self.index[self.real]

    @property
    def count(self) -> int:
        """How many real items the call holds."""
        return int(self.real.sum())


# --------------------------------------------------------------------------- layouts


def memory_chunk(budget: int, item_bytes: int, most: int) -> int:
    """Items per call so that a call of ``item_bytes`` each stays within ``budget``
    bytes: at least 1, at most ``most``."""
    return max(1, min(int(most), int(budget) // max(1, int(item_bytes))))


def bucketed_size(n: int, per: int, multiple: int = 1) -> int:
    """The padded size of the calls of ``n`` items cut in chunks of ``per``: ``per``
    when they take several calls, else ``n``'s bucket (``padding.batch_size``, so that
    similar batches share a compilation); rounded up to a multiple of ``multiple``
    (the devices a call is split over)."""
    size = int(per) if n > per else batch_size(int(n))
    return round_up(size, multiple)


def chunk_calls(
    items, per: int, size: int | None = None, *, fill: str = "first", pad: bool = True, tag=None
) -> list[Call]:
    """``items`` (a 1-d array of indices) in calls of ``per`` each (the last may hold
    fewer), every call padded to ``size`` (default ``per``) by repeating the call's
    ``"first"`` or ``"last"`` item; ``pad=False``: no padding (a shorter last call is a
    batch shape of its own)."""
    items = np.asarray(items, np.int64).reshape(-1)
    per = max(1, int(per))
    size = per if size is None else int(size)
    if size < min(per, len(items)):
        raise ValueError(f"chunk_calls: calls of {per} items do not fit a batch of {size}")
    calls = []
    for start in range(0, len(items), per):
        part = items[start : start + per]
        n = size if pad else len(part)
        extra = np.full(n - len(part), part[0] if fill == "first" else part[-1], np.int64)
        calls.append(Call(np.concatenate([part, extra]), np.arange(n) < len(part), tag))
    return calls


def balanced(largest: int, most: int, multiple: int = 1) -> int:
    """Items per call for a group of ``largest`` items in the fewest calls of at most
    ``most`` (at least 1) each, spread evenly over them and rounded up to a multiple of
    ``multiple``."""
    calls = math.ceil(int(largest) / max(1, int(most)))
    return round_up(math.ceil(int(largest) / calls), multiple)


def group_calls(groups: Sequence, per: int, *, tag=None) -> list[Call]:
    """Calls of ``[G, per]``: row ``g`` holds ``per`` items of group ``g`` (arrays of
    indices), as many calls as the largest group needs; a group with fewer items left
    is padded by repeating its first item."""
    per = max(1, int(per))
    groups = [np.asarray(g, np.int64).reshape(-1) for g in groups]
    n_calls = math.ceil(max(len(g) for g in groups) / per)
    calls = []
    for c in range(n_calls):
        parts = [g[c * per : (c + 1) * per] for g in groups]
        index = np.stack([np.concatenate([p, np.full(per - len(p), g[0], np.int64)]) for p, g in zip(parts, groups)])
        real = np.stack([np.arange(per) < len(p) for p in parts])
        calls.append(Call(index, real, tag))
    return calls


# --------------------------------------------------------------------------- running


def to_host(tree):
    """Every array of ``tree`` as numpy (waits for the device)."""
    return jax.tree_util.tree_map(np.asarray, tree)


def dispatch(
    calls: Iterable[Call],
    fn: Callable,
    inputs: Callable[[Call], object] | None = None,
    *,
    mesh=None,
    shard_axis: int = 0,
    ahead: int = 0,
    host: Callable | None = to_host,
) -> Iterator[tuple[Call, object]]:
    """``fn(call, batch)`` for every call, in order; yields ``(call, result)`` with the
    result through ``host`` (default: numpy; None keeps it on the device).

    ``batch = inputs(call)`` (None without ``inputs``) is split over ``mesh``'s devices
    along ``shard_axis`` when the mesh has several (its size there a multiple of their
    count); ``fn`` holds everything else (replicated). Up to ``ahead`` further calls
    are dispatched before a call's result is collected: JAX dispatches asynchronously,
    so the devices compute them while the caller handles the yielded result."""
    pending: deque = deque()

    def collect():
        call, res = pending.popleft()
        return call, (res if host is None else host(res))

    for call in calls:
        batch = None if inputs is None else inputs(call)
        if batch is not None and mesh is not None and mesh.size > 1:
            batch = devices_mod.shard(batch, mesh, axis=shard_axis)
        pending.append((call, fn(call, batch)))
        if len(pending) > ahead:
            yield collect()
    while pending:
        yield collect()


def scatter(out, call: Call, result, n: int, axis: int = 0):
    """``result``'s real entries written into ``out`` at their items; returns ``out``.

    A leaf of ``result`` is ``[*lead, *call.index.shape, ...]`` (``axis`` leading axes
    kept as they are), its leaf of ``out`` ``[*lead, n, ...]``, allocated at the first
    call when ``out`` is None (numpy, the result's dtype)."""
    nd = call.index.ndim
    lead = (slice(None),) * axis
    if out is None:
        out = jax.tree_util.tree_map(
            lambda x: np.empty(x.shape[:axis] + (int(n),) + x.shape[axis + nd :], x.dtype), result
        )
    where, items = lead + (call.real,), lead + (call.items,)

    def put(o, x):
        o[items] = np.asarray(x)[where]

    jax.tree_util.tree_map(put, out, result)
    return out


def run(
    calls: Iterable[Call],
    fn: Callable,
    inputs: Callable[[Call], object] | None = None,
    *,
    n: int,
    mesh=None,
    shard_axis: int = 0,
    axis: int = 0,
    ahead: int = 0,
    progress: Callable[[int], None] | None = None,
):
    """Every call through ``fn`` (``dispatch``) and its real results scattered into
    arrays of ``n`` items in input order (``scatter`` at ``axis``), numpy.
    ``progress(k)`` after each call with the number ``k`` of real items it held."""
    out = None
    for call, res in dispatch(calls, fn, inputs, mesh=mesh, shard_axis=shard_axis, ahead=ahead):
        out = scatter(out, call, res, n, axis)
        if progress is not None:
            progress(call.count)
    return out


def merge(parts: Sequence, axis: int = 0):
    """The results of consecutive shares of the items (pytrees of numpy arrays, one per
    share, in order) as the result of all of them: every leaf concatenated along
    ``axis``."""
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=axis), *parts)


__all__ = [
    "Call",
    "balanced",
    "bucketed_size",
    "chunk_calls",
    "dispatch",
    "group_calls",
    "memory_chunk",
    "merge",
    "run",
    "scatter",
    "to_host",
]
