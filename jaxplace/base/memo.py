"""Results of deterministic host-side stages kept in memory, keyed by their inputs' content.

An evaluation's world tables (every home's all-pairs geodesic distances and fields)
and its Q-learning baseline depend only on the homes, the field settings, the
training sequences, the seed and the sampling settings, and they cost seconds per
home. A notebook or a test session that evaluates the same homes again (another
approach, another set of test trajectories, tuned parameters) gets them from here
instead of computing them again: the same arrays, so every result is the same.

``key`` digests the content of the inputs (numpy and JAX arrays by dtype, shape and
bytes; NamedTuples, dataclasses, tuples, lists and dicts field by field; scalars and
strings by ``repr``; anything else refused, as a ``repr`` may abbreviate), so equal inputs hit whatever object holds them and any changed element
misses. ``Memo`` is a bounded least-recently-used store; what it returns is shared
between the calls that hit it, so values must not be changed in place (numpy arrays
are stored read-only: a write raises instead of changing a later call's input).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np


def _feed(h, obj: Any) -> None:
    if isinstance(obj, np.ndarray) or hasattr(obj, "__array__") and hasattr(obj, "dtype"):
        a = np.ascontiguousarray(np.asarray(obj))
        h.update(f"array {a.dtype.str} {a.shape};".encode())
        h.update(a.tobytes())
    elif isinstance(obj, tuple) and hasattr(obj, "_fields"):  # NamedTuple: its type and fields
        h.update(f"{type(obj).__module__}.{type(obj).__qualname__}(".encode())
        for name, v in zip(obj._fields, obj):
            h.update(f"{name}=".encode())
            _feed(h, v)
        h.update(b")")
    elif isinstance(obj, list | tuple):
        h.update(f"{type(obj).__name__}[{len(obj)}](".encode())
        for v in obj:
            _feed(h, v)
        h.update(b")")
    elif isinstance(obj, dict):
        h.update(f"dict[{len(obj)}](".encode())
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
        h.update(b")")
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(f"{type(obj).__module__}.{type(obj).__qualname__}(".encode())
        for f in dataclasses.fields(obj):
            h.update(f"{f.name}=".encode())
            _feed(h, getattr(obj, f.name))
        h.update(b")")
    elif obj is None or isinstance(obj, str | bytes | bool | int | float | complex | np.generic):
        h.update(f"{type(obj).__qualname__}:{obj!r};".encode())
    else:  # a repr may abbreviate (large arrays inside): never key by one
        raise TypeError(f"memo.key cannot digest a {type(obj).__qualname__}")


def key(*parts: Any) -> str:
    """A digest of the content of ``parts`` (SHA-256, hex)."""
    h = hashlib.sha256()
    for p in parts:
        _feed(h, p)
    return h.hexdigest()


def _read_only(value: Any) -> Any:
    """``value`` with every numpy array in it made read-only (in place)."""
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, list | tuple):
        for v in value:
            _read_only(v)
    elif isinstance(value, dict):
        for v in value.values():
            _read_only(v)
    return value


class Memo:
    """At most ``size`` values by key, the least recently used dropped first."""

    def __init__(self, size: int):
        self.size = size
        self._store: OrderedDict[str, Any] = OrderedDict()

    def get_or_compute(self, k: str, compute: Callable[[], Any]) -> tuple[Any, bool]:
        """The value under ``k`` and True, or ``compute()`` stored under it and False."""
        if k in self._store:
            self._store.move_to_end(k)
            return self._store[k], True
        value = _read_only(compute())
        self._store[k] = value
        while len(self._store) > self.size:
            self._store.popitem(last=False)
        return value, False

    def clear(self) -> None:
        self._store.clear()

    def __len__(self) -> int:
        return len(self._store)
