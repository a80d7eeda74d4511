"""Utility map (Eqs. 10-11 unrolled, SPEC 9) and the robot's target."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


def horizon_coefficients(w: Float[Array, " N"]) -> Float[Array, " N"]:
    """``c_1 = w(1)``, ``c_n = w(n) * prod_{m<n} (1 - w(m))``."""
    keep = jnp.cumprod(1.0 - w)
    return w * jnp.concatenate([jnp.ones((1,), w.dtype), keep[:-1]])


def object_weights(bel: Float[Array, "N K"], w: Float[Array, " N"], obj_help: Bool[Array, " K"]) -> Float[Array, " K"]:
    """``a_j = sum_n c_n bel^n_j h_j``, so that ``U(X) = sum_j a_j / (d_j(X) + eps_d)``."""
    c = horizon_coefficients(w)
    return (c[:, None] * bel).sum(axis=0) * obj_help.astype(bel.dtype)


def inverse_distance(dist: Float[Array, "K H W"], eps_d: Float[Array, ""] | float) -> Float[Array, "K H W"]:
    """``1 / (d_j(X) + eps_d)``, 0 where ``d`` is infinite."""
    fin = jnp.isfinite(dist)
    return jnp.where(fin, 1.0 / (jnp.where(fin, dist, 0.0) + eps_d), 0.0)


def utility_map(a: Float[Array, " K"], inv_dist: Float[Array, "K H W"]) -> Float[Array, "H W"]:
    """``U(X)`` over the whole grid."""
    k, h, w = inv_dist.shape
    u = jnp.dot(a, inv_dist.reshape(k, h * w), precision=jax.lax.Precision.HIGHEST)
    return u.reshape(h, w)


def select_target(
    u: Float[Array, "H W"], candidates: Bool[Array, "H W"], stay: Int[Array, "2"]
) -> tuple[Int[Array, "2"], Float[Array, ""]]:
    """Candidate with the largest ``U`` (first in row-major order on ties); ``stay``
    if that maximum is not above 0. Returns the cell and the maximum (0 if none)."""
    h, w = u.shape
    masked = jnp.where(candidates, u, -jnp.inf).reshape(-1)
    idx = jnp.argmax(masked)
    umax = masked[idx]
    best = jnp.stack([idx // w, idx % w]).astype(jnp.int32)
    go = umax > 0
    return jnp.where(go, best, stay), jnp.where(jnp.isfinite(umax), jnp.maximum(umax, 0.0), 0.0)
