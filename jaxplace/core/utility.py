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


def inverse_distance(dist: Float[Array, "*D"], eps_d: Float[Array, ""] | float) -> Float[Array, "*D"]:
    """``1 / (d_j(X) + eps_d)`` (elementwise, e.g. ``[K, H, W]``), 0 where ``d`` is infinite."""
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


def soft_argmax(u: Float[Array, " P"], ok: Bool[Array, " P"], tau_u: Float[Array, ""]) -> Float[Array, " P"]:
    """Relaxed argmax (SPEC 12): a softmax of ``log U`` with temperature ``tau_u`` over
    the entries ``ok`` with ``U > 0``, i.e. ``p ∝ (U / max U)^(1 / tau_u)``. Taking
    the log makes the temperature free of ``U``'s scale (which ``eps_d`` and the
    belief set). As ``tau_u -> 0`` it tends to the one-hot of the largest ``U``
    (shared equally among exact ties). All zero if no entry has ``U > 0``."""
    pos = ok & (u > 0)
    log_u = jnp.log(jnp.where(pos, u, 1.0))
    top = jnp.max(jnp.where(pos, log_u, -jnp.inf))
    z = jnp.where(pos, (log_u - jnp.where(jnp.isfinite(top), top, 0.0)) / tau_u, -jnp.inf)
    e = jnp.where(pos, jnp.exp(jnp.where(pos, z, 0.0)), 0.0)
    return e / jnp.maximum(e.sum(), 1e-30)


def soft_select_target(
    u: Float[Array, "H W"], candidates: Bool[Array, "H W"], stay: Int[Array, "2"], tau_u: Float[Array, ""]
) -> Float[Array, "H W"]:
    """Relaxed ``select_target``: the probability of each cell being the target
    (``soft_argmax`` over the candidates); all on ``stay`` if no candidate has
    ``U > 0``. Tends to the one-hot of ``select_target``'s cell as ``tau_u -> 0``."""
    h, w = u.shape
    p = soft_argmax(u.reshape(-1), candidates.reshape(-1), tau_u)
    stay_hot = (jnp.arange(h * w) == stay[0] * w + stay[1]).astype(u.dtype)
    return jnp.where(p.sum() > 0, p, stay_hot).reshape(h, w)
