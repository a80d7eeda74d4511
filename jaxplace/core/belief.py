"""Likelihood, belief recursion and the help weights w(n) (SPEC 6 to 8)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxplace.core.interaction import NUM_CLASSES, TransitionOperator, apply_transition, class_counts
from jaxplace.core.params import Params, Temperatures


def wrap_angle(x: Array) -> Array:
    """Angle wrapped to [-pi, pi)."""
    return (x + jnp.pi) % (2 * jnp.pi) - jnp.pi


def speed_floor(
    speed: Float[Array, "*B"], min_speed: Float[Array, ""], tau_v: Float[Array, ""] | None = None
) -> Float[Array, "*B"]:
    """``max(speed, min_speed)`` (SPEC 5); with a temperature ``tau_v`` (m/s) the smooth
    ``min_speed + tau_v * softplus((speed - min_speed) / tau_v)``, which tends to the
    floor as ``tau_v -> 0`` (at most ``tau_v * log 2`` above it)."""
    if tau_v is None:
        return jnp.maximum(speed, min_speed)
    return min_speed + tau_v * jax.nn.softplus((speed - min_speed) / tau_v)


def moving_away(
    da: Float[Array, " K"], away_angle: Float[Array, ""], tau_away: Float[Array, ""] | None = None
) -> Float[Array, " K"]:
    """SPEC 6's moving-away indicator ``da > away_angle`` (as 0/1); with a temperature
    ``tau_away`` (rad) the sigmoid ``sigmoid((da - away_angle) / tau_away)`` (SPEC 12)."""
    if tau_away is None:
        return (da > away_angle).astype(da.dtype)
    return jax.nn.sigmoid((da - away_angle) / tau_away)


def log_likelihood(
    params: Params,
    dist: Float[Array, " K"],
    theta_opt: Float[Array, " K"],
    theta: Float[Array, ""],
    speed: Float[Array, ""],
    reach: Bool[Array, " K"],
    temps: Temperatures | None = None,
) -> Float[Array, " K"]:
    """``log P(S | o_j)`` (Eqs. 8-9 as pinned by SPEC 6); ``-inf`` for unreachable
    objects. Working in logs keeps large exponents ``alpha_a``, ``alpha_t`` (as a
    gradient-based tuner may reach) from underflowing float32.

    ``dist``: geodesic distance (m) from the person to each object; ``theta_opt``:
    path heading towards it (NaN where the person stands on it). ``temps``: ``None``
    for the exact model; ``Temperatures`` for SPEC 12's relaxed one (a sigmoid
    moving-away switch, a smooth speed floor).
    """
    on_obj = dist <= 0
    da = jnp.abs(wrap_angle(theta - jnp.where(on_obj, theta, jnp.nan_to_num(theta_opt))))
    da = jnp.where(on_obj, 0.0, da)
    v = speed_floor(speed, params.min_speed, None if temps is None else temps.tau_v)
    away = moving_away(da, params.away_angle, None if temps is None else temps.tau_away)
    d_safe = jnp.where(reach, dist, 0.0)
    dt = d_safe / v + away / params.f_update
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


def significance_threshold(
    bel: Float[Array, "N K"], reach: Bool[Array, " K"], sig_k: Float[Array, ""] | float = 1.0
) -> Float[Array, " N"]:
    """The threshold of SPEC 8's test for each ``bel^n``: ``mu_n + sig_k * sigma_n``
    (SPEC: ``sig_k = 1``), raised by the relative tie margin ``SIGNIFICANCE_RTOL``."""
    mu, sigma = significance_stats(bel, reach)
    return (mu + sig_k * sigma) * (1.0 + SIGNIFICANCE_RTOL)


def significant(
    bel: Float[Array, "N K"], reach: Bool[Array, " K"], sig_k: Float[Array, ""] | float = 1.0
) -> Bool[Array, "N K"]:
    """SPEC 8's significant objects of each ``bel^n``: ``bel^n_j > mu_n + sigma_n``
    over the reachable objects (``sig_k`` multiplies ``sigma_n``; 1 in SPEC 8); if
    none is, every reachable object counts.

    Exact ties at the threshold are structural (with two reachable objects the larger
    belief *is* ``mu + sigma``; likewise any two-valued belief with equal counts), and
    float32 rounding would put them on either side. A relative margin
    (``SIGNIFICANCE_RTOL``) makes them not significant, as in exact arithmetic."""
    sig = reach[None, :] & (bel > significance_threshold(bel, reach, sig_k)[:, None])
    return jnp.where(sig.any(axis=-1, keepdims=True), sig, reach[None, :])


def soft_significant(
    bel: Float[Array, "N K"],
    reach: Bool[Array, " K"],
    tau_w: Float[Array, ""],
    sig_k: Float[Array, ""] | float = 1.0,
) -> Float[Array, "N K"]:
    """Relaxed ``significant`` (SPEC 12): ``s_j = sigmoid((bel_j - threshold) / tau_w)``
    over the reachable objects, with the same threshold and tie margin as the exact
    test, plus ``prod_i (1 - s_i)`` on every reachable object: the soft "if none is
    significant, every reachable object counts". As ``tau_w -> 0`` each ``s_j``
    tends to the exact indicator (away from the threshold), so the product tends to
    1 when none is significant and to 0 otherwise."""
    r = reach.astype(bel.dtype)[None, :]
    thr = significance_threshold(bel, reach, sig_k)
    s = jax.nn.sigmoid((bel - thr[:, None]) / tau_w) * r
    none = jnp.prod(1.0 - s, axis=-1, keepdims=True)
    return s + none * r


def help_weights(
    bel: Float[Array, "N K"],
    reach: Bool[Array, " K"],
    obj_help: Bool[Array, " K"],
    sig_k: Float[Array, ""] | float = 1.0,
    tau_w: Float[Array, ""] | None = None,
) -> Float[Array, " N"]:
    """``w(n)``: share of helpable objects among the significantly likely ones
    (SPEC 8, ``significant``). 0 where no object is reachable. ``tau_w``: ``None``
    for the exact count, a temperature for the relaxed share of
    ``soft_significant`` (SPEC 12)."""
    if tau_w is None:
        sig = significant(bel, reach, sig_k)
        n_sig = sig.sum(axis=-1)
        n_help = (sig & obj_help[None, :]).sum(axis=-1)
        ratio = n_help.astype(bel.dtype) / jnp.maximum(n_sig, 1).astype(bel.dtype)
        return jnp.where(n_sig > 0, ratio, 0.0)
    s = soft_significant(bel, reach, tau_w, sig_k)
    n_sig = s.sum(axis=-1)
    n_help = (s * obj_help.astype(bel.dtype)[None, :]).sum(axis=-1)
    return jnp.where(n_sig > 0, n_help / jnp.where(n_sig > 0, n_sig, 1.0), 0.0)
