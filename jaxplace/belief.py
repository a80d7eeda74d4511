"""Likelihood, belief recursion and the help weights w(n) (SPEC 6 to 8)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxplace.interaction import NUM_CLASSES, TransitionOperator, apply_transition, class_counts
from jaxplace.params import Params


def wrap_angle(x: Array) -> Array:
    """Angle wrapped to [-pi, pi)."""
    return (x + jnp.pi) % (2 * jnp.pi) - jnp.pi


def log_likelihood(
    params: Params,
    dist: Float[Array, " K"],
    theta_opt: Float[Array, " K"],
    theta: Float[Array, ""],
    speed: Float[Array, ""],
    reach: Bool[Array, " K"],
) -> Float[Array, " K"]:
    """``log P(S | o_j)`` (Eqs. 8-9 as pinned by SPEC 6); ``-inf`` for unreachable
    objects. Working in logs keeps large exponents ``alpha_a``, ``alpha_t`` (as a
    gradient-based tuner may reach) from underflowing float32.

    ``dist``: geodesic distance (m) from the person to each object; ``theta_opt``:
    path heading towards it (NaN where the person stands on it).
    """
    on_obj = dist <= 0
    da = jnp.abs(wrap_angle(theta - jnp.where(on_obj, theta, jnp.nan_to_num(theta_opt))))
    da = jnp.where(on_obj, 0.0, da)
    v = jnp.maximum(speed, params.min_speed)
    away = da > params.away_angle
    d_safe = jnp.where(reach, dist, 0.0)
    dt = d_safe / v + jnp.where(away, 1.0 / params.f_update, 0.0)
    log_lik = -params.alpha_a * jnp.log(da + params.eps_a) - params.alpha_t * jnp.log(dt + params.eps_t)
    return jnp.where(reach, log_lik, -jnp.inf)


def likelihood(
    params: Params,
    dist: Float[Array, " K"],
    theta_opt: Float[Array, " K"],
    theta: Float[Array, ""],
    speed: Float[Array, ""],
    reach: Bool[Array, " K"],
) -> Float[Array, " K"]:
    """``P(S | o_j)`` (Eqs. 8-9 as pinned by SPEC 6); 0 for unreachable objects."""
    return jnp.exp(log_likelihood(params, dist, theta_opt, theta, speed, reach))


def _normalise(x: Array) -> tuple[Array, Array]:
    s = x.sum()
    return x / jnp.where(s > 0, s, 1.0), s


def prior(
    transition: Float[Array, "K K"] | TransitionOperator,
    interaction: Float[Array, "17 17"],
    obj_class: Int[Array, " K"],
    obj_valid: Bool[Array, " K"],
    reach: Bool[Array, " K"],
    last_object: Int[Array, ""],
    last_class: Int[Array, ""],
) -> Float[Array, " K"]:
    """Prior over the first next object (SPEC 7), unnormalised, 0 off ``reach``.

    ``last_object >= 0``: row ``T[o0]``; else ``last_class >= 0``:
    ``I[c0, class_i] / m(class_i)``; else the column mean of ``T`` over valid rows.
    """
    k = obj_class.shape[0]
    m = class_counts(obj_class, obj_valid)
    cls = jnp.clip(obj_class, 0, NUM_CLASSES - 1)
    by_class = interaction[jnp.clip(last_class, 0, NUM_CLASSES - 1), cls] / jnp.maximum(m[cls], 1.0)
    n_valid = jnp.maximum(obj_valid.sum(), 1).astype(jnp.float32)
    if isinstance(transition, TransitionOperator):
        onehot = (jnp.arange(k) == jnp.clip(last_object, 0, k - 1)).astype(jnp.float32)
        by_object = apply_transition(transition, onehot)
        unknown = apply_transition(transition, obj_valid.astype(jnp.float32) / n_valid)
    else:
        by_object = transition[jnp.clip(last_object, 0, k - 1)]
        unknown = jnp.where(obj_valid[:, None], transition, 0.0).sum(axis=0) / n_valid
    p = jnp.where(last_object >= 0, by_object, jnp.where(last_class >= 0, by_class, unknown))
    return jnp.where(reach, p, 0.0)


def first_belief(lik: Float[Array, " K"], prior_: Float[Array, " K"], reach: Bool[Array, " K"]) -> Float[Array, " K"]:
    """``bel^1 = normalise(P(S|o) * prior)`` with SPEC 7's fallbacks (prior over the
    reachable objects, then uniform over them; all zero if none is reachable)."""
    post, mass = _normalise(lik * prior_)
    pri, pmass = _normalise(prior_)
    uni, _ = _normalise(reach.astype(jnp.float32))
    return jnp.where(mass > 0, post, jnp.where(pmass > 0, pri, uni))


def first_belief_log(
    log_lik: Float[Array, " K"], prior_: Float[Array, " K"], reach: Bool[Array, " K"]
) -> Float[Array, " K"]:
    """``first_belief`` from ``log P(S | o)``: the same SPEC 7 rule, normalised in log
    space. Every reachable object has ``P > 0``, so the posterior mass is 0 exactly
    when the prior has no mass on the reachable objects; then bel^1 is uniform over
    them (the prior fallback has nothing to add), all zero if none is reachable."""
    ok = reach & (prior_ > 0)
    logp = jnp.where(ok, jnp.where(ok, log_lik, 0.0) + jnp.log(jnp.where(ok, prior_, 1.0)), -jnp.inf)
    top = jnp.max(jnp.where(ok, logp, -jnp.inf))
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    w = jnp.where(ok, jnp.exp(jnp.where(ok, logp - top, 0.0)), 0.0)
    post, mass = _normalise(w)
    uni, _ = _normalise(reach.astype(jnp.float32))
    return jnp.where(mass > 0, post, uni)


def belief_sequence(
    bel1: Float[Array, " K"], transition: Float[Array, "K K"] | TransitionOperator, n_max: int
) -> Float[Array, "N K"]:
    """``bel^1 .. bel^n_max`` with ``bel^n = bel^(n-1) @ T`` (Eq. 4); ``T`` as a matrix
    or as a ``TransitionOperator``."""

    def step(b, _):
        if isinstance(transition, TransitionOperator):
            nb = apply_transition(transition, b)
        else:
            nb = jnp.dot(b, transition, precision=jax.lax.Precision.HIGHEST)
        return nb, nb

    _, rest = jax.lax.scan(step, bel1, None, length=n_max - 1)
    return jnp.concatenate([bel1[None], rest], axis=0)


def _safe_sqrt(x: Array) -> Array:
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def significance_stats(
    bel: Float[Array, "N K"], reach: Bool[Array, " K"]
) -> tuple[Float[Array, " N"], Float[Array, " N"]]:
    """Mean and population std of each ``bel^n`` over the reachable objects."""
    r = reach.astype(bel.dtype)[None, :]
    cnt = jnp.maximum(r.sum(), 1.0)
    mu = (bel * r).sum(axis=-1) / cnt
    var = (((bel - mu[:, None]) * r) ** 2).sum(axis=-1) / cnt
    return mu, _safe_sqrt(var)


#: Relative margin of the significance test (float32 rounding of ``mu + sigma``).
SIGNIFICANCE_RTOL = 1e-5


def significant(bel: Float[Array, "N K"], reach: Bool[Array, " K"]) -> Bool[Array, "N K"]:
    """SPEC 8's significant objects of each ``bel^n``: ``bel^n_j > mu_n + sigma_n``
    over the reachable objects; if none is, every reachable object counts.

    Exact ties at the threshold are structural (with two reachable objects the larger
    belief *is* ``mu + sigma``; likewise any two-valued belief with equal counts), and
    float32 rounding would put them on either side. A relative margin
    (``SIGNIFICANCE_RTOL``) makes them not significant, as in exact arithmetic."""
    mu, sigma = significance_stats(bel, reach)
    sig = reach[None, :] & (bel > ((mu + sigma) * (1.0 + SIGNIFICANCE_RTOL))[:, None])
    return jnp.where(sig.any(axis=-1, keepdims=True), sig, reach[None, :])


def help_weights(bel: Float[Array, "N K"], reach: Bool[Array, " K"], obj_help: Bool[Array, " K"]) -> Float[Array, " N"]:
    """``w(n)``: share of helpable objects among the significantly likely ones
    (SPEC 8, ``significant``). 0 where no object is reachable."""
    sig = significant(bel, reach)
    n_sig = sig.sum(axis=-1)
    n_help = (sig & obj_help[None, :]).sum(axis=-1)
    ratio = n_help.astype(bel.dtype) / jnp.maximum(n_sig, 1).astype(bel.dtype)
    return jnp.where(n_sig > 0, ratio, 0.0)


def soft_help_weights(
    bel: Float[Array, "N K"],
    reach: Bool[Array, " K"],
    obj_help: Bool[Array, " K"],
    tau: Float[Array, ""],
    floor: float = 1e-6,
) -> Float[Array, " N"]:
    """Relaxed ``w(n)`` (SPEC 12): significance ``sigmoid((bel - mu - sigma) / tau)``.
    A small ``floor`` on every reachable object reproduces the "none significant"
    rule as ``tau -> 0``."""
    mu, sigma = significance_stats(bel, reach)
    r = reach.astype(bel.dtype)[None, :]
    s = jax.nn.sigmoid((bel - (mu + sigma)[:, None]) / tau) * r + floor * r
    h = obj_help.astype(bel.dtype)[None, :]
    return (s * h).sum(-1) / jnp.maximum(s.sum(-1), 1e-30)
