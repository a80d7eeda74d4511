"""``sim.bounded.bounded_while``: a while loop when evaluated, a scan when differentiated.

Checked on a loop with a known answer, ``x <- a * x + b`` while ``x < limit``, where
``a``, ``b`` and ``limit`` are closed over (traced, and ``limit`` an integer under
``vmap``, the case ``jax.closure_convert`` leaves in the closure):

* evaluated, it equals a plain Python while loop cut at the bound, in every lane of
  a ``vmap``, with bounds within, at and past its inline iterations (the GPU's
  choice, forced here on the CPU) and none, and reports the lanes the bound cut short;
* the evaluated program is a ``while`` with no scan; its gradient program has the scan;
* ``jax.grad`` and ``jax.jvp`` with respect to the start and to closed-over values
  equal central finite differences, also under ``vmap``;
* lowered for the CPU the platform's choice runs no iteration inline, lowered for a
  GPU ``INLINE`` (lowering needs no GPU).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from jaxplace.sim.bounded import INLINE, bounded_while

BOUND = 6


def loop(x0, a, b, limit, bound=BOUND, inline=None):
    """``(x, iterations)`` at the end, and whether the bound cut it short."""

    def cond(c):
        return c[0] < jnp.asarray(limit).astype(jnp.float32)

    def body(c):
        return a * c[0] + b, c[1] + 1

    return bounded_while(cond, body, (jnp.asarray(x0, jnp.float32), jnp.int32(0)), bound, inline)


def reference(x0, a, b, limit, bound=BOUND):
    x, k = float(x0), 0
    while x < limit and k < bound:
        x, k = a * x + b, k + 1
    return x, k, x < limit


X0 = jnp.array([0.3, 1.0, 2.5, 9.0, 0.01, 5.5], jnp.float32)
LIMITS = jnp.array([4, 4, 30, 8, 1000, 6], jnp.int32)  # lane 4 runs into the bound


@pytest.mark.parametrize("inline", [None, 0, INLINE])  # the platform's choice, and each one forced
@pytest.mark.parametrize("bound", [1, INLINE, BOUND])  # within, at and past the inline iterations
def test_values_equal_a_python_while_loop_in_every_lane(bound, inline):
    (x, k), short = jax.jit(jax.vmap(lambda x0, lim: loop(x0, 1.5, 0.5, lim, bound, inline)))(X0, LIMITS)
    for i in range(len(X0)):
        rx, rk, rshort = reference(X0[i], 1.5, 0.5, int(LIMITS[i]), bound)
        assert int(k[i]) == rk and bool(short[i]) == rshort
        assert float(x[i]) == pytest.approx(rx, rel=1e-6)
    assert bool(short[4]) and not bool(short[3])


def test_evaluated_is_a_while_loop_and_its_gradient_a_scan():
    def final(x0):
        return loop(x0, 1.5, 0.5, 4)[0][0]

    evaluated = str(jax.make_jaxpr(final)(1.0))
    differentiated = str(jax.make_jaxpr(jax.grad(final))(1.0))
    assert "while" in evaluated and "scan" not in evaluated
    assert "scan" in differentiated


def central(f, x, h=1e-3):
    return (float(f(x + h)) - float(f(x - h))) / (2 * h)


@pytest.mark.parametrize("x0", [0.3, 1.0, 2.5])
def test_gradients_equal_finite_differences(x0):
    def of_start(x):
        return loop(x, 1.5, 0.5, 4)[0][0]

    def of_factor(a):  # ``a`` is closed over by the body
        return loop(x0, a, 0.5, 4)[0][0]

    for f, at in ((of_start, x0), (of_factor, 1.5)):
        g = float(jax.grad(f)(jnp.float32(at)))
        _, t = jax.jvp(f, (jnp.float32(at),), (jnp.float32(1.0),))
        fd = central(f, at)
        assert abs(g) > 0.1
        assert g == pytest.approx(fd, rel=2e-2)
        assert float(t) == pytest.approx(g, rel=1e-6)


def test_gradient_under_vmap_with_integer_tracers_closed_over():
    def total(b):
        (x, _), _ = jax.vmap(lambda x0, lim: loop(x0, 1.5, b, lim))(X0, LIMITS)
        return jnp.sum(x)

    g = float(jax.jit(jax.grad(total))(jnp.float32(0.5)))
    assert g == pytest.approx(central(jax.jit(total), 0.5), rel=2e-2)
    assert g > 0  # each iteration adds b, and most lanes iterate


def test_platform_choice_runs_inline_iterations_off_the_cpu_only():
    def lowered_sines(inline, platform):
        def f(x):
            return bounded_while(lambda c: c < 100.0, lambda c: 1.5 * c + jnp.sin(c), x, BOUND, inline)[0]

        lowered = jax.jit(f).trace(jnp.float32(1.0)).lower(lowering_platforms=(platform,))
        return lowered.as_text().count("stablehlo.sine")

    # one sine in the while loop's body, and one more per inline iteration
    for platform in ("cpu", "cuda"):
        assert lowered_sines(0, platform) == 1 and lowered_sines(INLINE, platform) == 1 + INLINE
    assert lowered_sines(None, "cpu") == 1  # the platform's choice: none on a CPU
    assert lowered_sines(None, "cuda") == 1 + INLINE  # and INLINE on a GPU
