"""Public entry points that are fast when called plainly and stay pure JAX functions.

A notebook user calls ``jaxplace.geodesic_distance(free, sources, r)`` or
``jaxplace.plan(...)`` directly, without ``jax.jit``. Run eagerly, a JAX function
dispatches every operation on its own (hundreds of times the compiled program's
time). ``entry_point`` wraps such a function so that

* a **plain call** (no argument is a JAX tracer) goes through one ``jax.jit`` of the
  function, compiled once per set of static arguments and argument shapes and dtypes,
  and cached: the second call runs the compiled program;
* a call **inside a user's own transformation** (some argument is a tracer: under
  ``jax.jit``, ``jax.vmap``, ``jax.grad``, ``lax.scan``, ...) calls the function
  itself, so it traces into the user's program like any other JAX code.

``static_argnames`` are the hashable arguments that set shapes, loop bounds or a choice
of program (``n_max``, ``how``, ...): each distinct value compiles its own program.
``fill`` (optional) computes static arguments left out on a plain call from the
concrete inputs (``planner.prepare`` derives its loop bounds from the map and the
settings); under tracing the function must be given them.

Top-level arguments given as Python lists or tuples (a map written as nested lists)
are turned into numpy arrays on a plain call, so they become one array argument of
the compiled program instead of one scalar per entry.

Every plain call passes its arguments the same way (defaults filled in), so calls
that only name their arguments differently share one program.

``traces(fn)`` counts how many times the compiled path traced ``fn`` (one per cache
miss): the tests use it to check that a second plain call compiles nothing.
"""

from __future__ import annotations

import collections
import functools
import inspect
from collections.abc import Callable

import jax
import numpy as np

#: Traces of each wrapped function's compiled path, by qualified name (a cache miss each).
TRACE_COUNTS: collections.Counter = collections.Counter()


def _is_tracer(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def any_tracer(tree) -> bool:
    """Whether any leaf of ``tree`` is a JAX tracer (the call is being transformed)."""
    return any(_is_tracer(x) for x in jax.tree.leaves(tree))


def _as_array(x):
    if type(x) in (list, tuple):  # not a NamedTuple: those are pytrees of their own
        return np.asarray(x)
    return x


def entry_point(
    fn: Callable | None = None,
    *,
    static_argnames: tuple[str, ...] = (),
    fill: Callable | None = None,
):
    """Wrap ``fn`` as a public entry point (module doc). Use as a decorator, with or
    without arguments. The wrapper keeps ``fn``'s name, signature and docstring;
    ``wrapper.jitted`` is the compiled path and ``wrapper.plain`` the function itself."""
    if fn is None:
        return functools.partial(entry_point, static_argnames=tuple(static_argnames), fill=fill)
    name = f"{fn.__module__}.{fn.__qualname__}"

    @functools.wraps(fn)
    def counted(*args, **kwargs):
        TRACE_COUNTS[name] += 1  # runs only while jax.jit traces: once per cache miss
        return fn(*args, **kwargs)

    jitted = jax.jit(counted, static_argnames=tuple(static_argnames))
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if any_tracer((args, kwargs)):
            return fn(*args, **kwargs)
        # one way of passing every argument (defaults filled in), so that calls that
        # differ only in how they name their arguments share one compiled program
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        args = tuple(_as_array(a) for a in bound.args)
        kwargs = {k: _as_array(v) for k, v in bound.kwargs.items()}
        if fill is not None:
            args, kwargs = fill(args, kwargs)
        return jitted(*args, **kwargs)

    wrapper.jitted = jitted
    wrapper.plain = fn
    wrapper.trace_name = name
    return wrapper


def traces(fn) -> int:
    """How many times the compiled path of entry point ``fn`` has been traced."""
    return TRACE_COUNTS[fn.trace_name]


__all__ = ["TRACE_COUNTS", "any_tracer", "entry_point", "traces"]
