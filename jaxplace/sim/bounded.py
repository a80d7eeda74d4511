"""Bounded while loops that stop early when evaluated and differentiate as scans.

The simulation's inner loops (a body moving along the grid graph, the person's events
within a step, the Follower's walk back, the path tracker's look down a straight run)
repeat a step until a condition fails, and a static bound is known for each. Most
calls end after one or two iterations, far below the bound. ``bounded_while`` is such
a loop:

* evaluated, it is a ``lax.while_loop`` that stops as soon as the condition fails
  (under ``vmap``: once it fails in every lane), so a time step pays for the
  iterations it needs, not for the bound. Off the CPU its first ``INLINE``
  iterations run inline before the ``while_loop`` (masked where the condition
  already failed): on a GPU each ``while_loop`` iteration waits for its predicate on
  the host, so inline iterations save time there, while on a CPU they cost time,
  since there the masked iterations cost full work and a loop iteration little
  (measured in BENCHMARKS.md, section 3). The choice is made when the program is
  lowered for its platform (``lax.platform_dependent``);
* differentiated (``jax.jvp``, and so ``jax.grad``, which transposes the JVP), it is
  the fixed-length loop it equals, ``max_iterations`` iterations that apply the body
  only where the condition holds: a scan, which reverse mode can transpose (a
  ``while_loop`` it cannot).

Both give the same result whenever the loop ends within the bound; the second value
returned says whether it did not.
"""

from __future__ import annotations

import jax
import jax.extend
import jax.numpy as jnp
from jaxtyping import Array, Bool

INLINE = 2  # iterations an evaluated ``bounded_while`` runs before its ``while_loop``, off the CPU


def bounded_while(cond, body, carry, max_iterations: int, inline: int | None = None) -> tuple[object, Bool[Array, ""]]:
    """``lax.while_loop(cond, body, carry)`` cut at ``max_iterations`` (static).

    Returns the carry and whether ``cond`` still holds for it (the bound was too small).
    ``inline`` (static) is how many iterations the evaluated loop runs before its
    ``while_loop``; ``None``: none on a CPU, ``INLINE`` elsewhere. Every value ``cond``
    and ``body`` close over crosses the custom derivative as an explicit argument
    (``_explicit``), so gradients reach those values too.
    """
    cond_fn, cond_consts = _explicit(cond, carry)
    body_fn, body_consts = _explicit(body, carry)
    carry = _bounded_while(cond_fn, body_fn, max_iterations, inline, cond_consts, body_consts, carry)
    return carry, cond(carry)


def _explicit(fun, carry):
    """``fun`` traced at ``carry``'s shapes, as ``(f, consts)`` with ``f(carry, *consts)
    == fun(carry)``: everything ``fun`` closes over (arrays and the tracers of enclosing
    transformations alike) becomes an argument. ``jax.closure_convert`` lifts only the
    values that may carry tangents and leaves integer tracers in the closure, where a
    ``vmap`` of the derivative rule cannot reach them."""
    closed, out_shape = jax.make_jaxpr(fun, return_shape=True)(carry)
    out_tree = jax.tree_util.tree_structure(out_shape)
    jaxpr = closed.jaxpr

    def f(c, *consts):
        run = jax.extend.core.jaxpr_as_fun(jax.extend.core.ClosedJaxpr(jaxpr, list(consts)))
        return jax.tree_util.tree_unflatten(out_tree, run(*jax.tree_util.tree_leaves(c)))

    return f, tuple(jnp.asarray(c) for c in closed.consts)  # numpy constants as jax arrays


def _masked_step(cond_fn, body_fn, cond_consts, body_consts, c):
    live = cond_fn(c, *cond_consts)
    new = body_fn(c, *body_consts)
    return jax.tree_util.tree_map(lambda x, y: jnp.where(live, x, y), new, c)


def _while(cond_fn, body_fn, n, inline, cond_consts, body_consts, carry):
    def run(k, carry):
        k = min(k, n)
        for _ in range(k):
            carry = _masked_step(cond_fn, body_fn, cond_consts, body_consts, carry)

        def live(ic):
            return (ic[0] < n) & cond_fn(ic[1], *cond_consts)

        def step(ic):
            return ic[0] + 1, body_fn(ic[1], *body_consts)

        return jax.lax.while_loop(live, step, (jnp.int32(k), carry))[1]

    if inline is not None:
        return run(inline, carry)
    return jax.lax.platform_dependent(carry, cpu=lambda c: run(0, c), default=lambda c: run(INLINE, c))


def _masked_scan(cond_fn, body_fn, n, cond_consts, body_consts, carry):
    return jax.lax.fori_loop(0, n, lambda _, c: _masked_step(cond_fn, body_fn, cond_consts, body_consts, c), carry)


_bounded_while = jax.custom_jvp(_while, nondiff_argnums=(0, 1, 2, 3))


@_bounded_while.defjvp
def _bounded_while_jvp(cond_fn, body_fn, n, inline, primals, tangents):
    return jax.jvp(lambda cc, bc, c: _masked_scan(cond_fn, body_fn, n, cc, bc, c), primals, tangents)


__all__ = ["INLINE", "bounded_while"]
