"""The object-level next-object model (docs/model.md section 13).

SPEC 4's ``T`` shares a class's probability evenly among the objects of the class
and depends only on the last object's class. A person's own history says more:
which of the cupboards, after which object, at which hour. ``NextObject`` adds
logit terms to SPEC's first-stage ``T`` among the valid objects:

    logit(j -> i | context) = log T0[j, i] + R[j, i] + S[p, j, i] + C[b, j, i]

with ``T0`` SPEC's class-level first stage (``interaction.class_level_base``), ``R``
an object-level residual, ``S`` a second-order term for the object ``p`` used before
the last one ``j`` (optional), and ``C`` a time-of-day term for the bin ``b`` of the
clock (optional). The rows are normalised over the valid objects ``i != j``
(softmax); SPEC 4's reachability rule then applies, as for ``T``. With ``R = 0`` and
no context the rows are ``T0``'s (to float32 rounding).

The prior of the first next object uses every term the observation can fill (the
object before the last, ``Observation.prev_object``; the clock,
``Observation.clock``); the later steps of the belief (Eq. 4) use the first-order
``T0 + R`` rows, since the context of step ``n > 1`` is not observed. A model
without ``S`` or ``C`` (``None``), or an observation without the field, falls back
to the first-order, time-free terms.

``Model.next`` is ``None`` by default: the planner then runs SPEC's class-level code
path, unchanged. ``count_model`` fits the terms by smoothed counts with backoff
(the paper's learning is its first-order, class-level case); ``log_likelihood`` is
the prediction objective (the mean log-probability of observed next objects,
``Events``) that the terms are fitted on by gradient (``tune --next predicted``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace.core.interaction import TransitionOperator, apply_transition, base_operator, class_level_base

#: Seconds of a day (the clock of ``Observation.clock`` is seconds since midnight).
DAY = 86400.0


class NextObject(NamedTuple):
    """Logit terms over SPEC's first-stage ``T`` (module doc); dynamic leaves."""

    residual: Float[Array, "K K"]  # R[j, i]: object-level residual (0: SPEC's T)
    second: Float[Array, "K K K"] | None = None  # S[p, j, i]: the object before the last; None: off
    clock: Float[Array, "B K K"] | None = None  # C[b, j, i]: bin b of the day (B bins); None: off


def zero_model(num_objects: int) -> NextObject:
    """The model whose rows are SPEC's: zero residual, no context."""
    return NextObject(jnp.zeros((num_objects, num_objects), jnp.float32))


def _softmax_rows(logits: Float[Array, "*B K"], ok: Bool[Array, "*B K"]) -> Float[Array, "*B K"]:
    """Softmax over ``ok`` entries with a finite logit; a row with none is uniform
    over its ``ok`` entries (SPEC 4's fallback), all 0 if it has none."""
    finite = ok & jnp.isfinite(logits)
    top = jnp.max(jnp.where(finite, logits, -jnp.inf), axis=-1, keepdims=True)
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    e = jnp.where(finite, jnp.exp(jnp.where(finite, logits - top, 0.0)), 0.0)
    s = e.sum(axis=-1, keepdims=True)
    uni = ok.astype(logits.dtype)
    return jnp.where(s > 0, e / jnp.where(s > 0, s, 1.0), uni / jnp.maximum(uni.sum(axis=-1, keepdims=True), 1.0))


def _log(x: Array) -> Array:
    return jnp.where(x > 0, jnp.log(jnp.where(x > 0, x, 1.0)), -jnp.inf)


def learned_base(
    nxt: NextObject, interaction: Float[Array, "17 17"], obj_class: Int[Array, " K"], obj_valid: Bool[Array, " K"]
) -> tuple[Float[Array, "K K"], Bool[Array, "K K"]]:
    """The first-order rows ``softmax(log T0 + R)`` over the valid pairs, and the pairs."""
    t0, pairs = class_level_base(interaction, obj_class, obj_valid)
    return first_order(nxt, t0, pairs), pairs


def first_order(nxt: NextObject, t0: Float[Array, "K K"], pairs: Bool[Array, "K K"]) -> Float[Array, "K K"]:
    """``softmax(log T0 + R)`` over ``pairs``, from SPEC's first stage ``t0``."""
    return _softmax_rows(_log(t0) + nxt.residual, pairs)


def clock_bin(clock: Float[Array, ""], bins: int) -> Int[Array, ""]:
    """The bin of a clock time (s since midnight; any real number, taken modulo a day)."""
    frac = jnp.mod(clock, DAY) / DAY
    return jnp.clip(jnp.floor(frac * bins), 0, bins - 1).astype(jnp.int32)


def first_row(
    nxt: NextObject,
    base: Float[Array, "K K"],
    pairs: Bool[Array, "K K"],
    interaction_base: Float[Array, "K K"],
    last: Int[Array, ""],
    prev: Int[Array, ""] | None,
    clock: Float[Array, ""] | None,
) -> Float[Array, " K"]:
    """The distribution of the first next object after ``last`` (valid objects only,
    before reachability) with the context the model and the observation both have."""
    k = base.shape[0]
    j = jnp.clip(last, 0, k - 1)
    logits = _log(interaction_base[j]) + nxt.residual[j]
    use = False
    if nxt.second is not None and prev is not None:
        p = jnp.clip(prev, 0, k - 1)
        logits = logits + jnp.where(prev >= 0, nxt.second[p, j], 0.0)
        use = True
    if nxt.clock is not None and clock is not None:
        b = clock_bin(clock, nxt.clock.shape[0])
        logits = logits + jnp.where(jnp.isfinite(clock), nxt.clock[b, j], 0.0)
        use = True
    if not use:
        return base[j]
    return _softmax_rows(logits, pairs[j])


def restrict(row: Float[Array, " K"], reach: Bool[Array, " K"], last: Int[Array, ""]) -> Float[Array, " K"]:
    """SPEC 4's reachability rule on one row: unreachable objects removed, the row
    renormalised; a row left without mass uniform over the other reachable objects."""
    k = row.shape[0]
    r = jnp.where(reach, row, 0.0)
    s = r.sum()
    others = (reach & (jnp.arange(k) != last)).astype(row.dtype)
    return jnp.where(s > 0, r / jnp.where(s > 0, s, 1.0), others / jnp.maximum(others.sum(), 1.0))


def transition_and_prior(
    nxt: NextObject,
    interaction: Float[Array, "17 17"],
    obj_class: Int[Array, " K"],
    obj_valid: Bool[Array, " K"],
    reach: Bool[Array, " K"],
    last_object: Int[Array, ""],
    last_class: Int[Array, ""],
    prev_object: Int[Array, ""] | None,
    clock: Float[Array, ""] | None,
    class_prior,
) -> tuple[TransitionOperator, Float[Array, " K"]]:
    """``T`` of the learned model as a ``TransitionOperator`` (the belief's later
    steps) and the prior of the first next object (SPEC 7 with the model's rows;
    ``class_prior`` is ``belief.prior``, used where only the last class, or nothing,
    is known)."""
    t0, pairs = class_level_base(interaction, obj_class, obj_valid)
    base = first_order(nxt, t0, pairs)
    op = base_operator(base, obj_valid, reach)
    row = restrict(first_row(nxt, base, pairs, t0, last_object, prev_object, clock), reach & obj_valid, last_object)
    fallback = class_prior(op, interaction, obj_class, obj_valid, reach, last_object, last_class)
    return op, jnp.where(reach, jnp.where(last_object >= 0, row, fallback), 0.0)


def transition_matrix(op: TransitionOperator) -> Float[Array, "K K"]:
    """``T`` as a matrix (rows: ``apply_transition`` of each one-hot)."""
    k = op.base.shape[0]
    return apply_transition(op, jnp.eye(k, dtype=op.base.dtype))


# --------------------------------------------------------------------------- the prediction objective


class Events(NamedTuple):
    """Next-object events: after ``last`` (with ``prev`` before it, at ``clock``) the
    person used ``next``; dynamic leaves, ``E`` events (padding has weight 0)."""

    last: Int[Array, " E"]
    next: Int[Array, " E"]
    prev: Int[Array, " E"]  # the object before ``last``; -1: not known
    clock: Float[Array, " E"]  # s since midnight; NaN: not known
    weight: Float[Array, " E"]  # 1 for an event, 0 for padding


def transition_events(
    sequences: Sequence[Sequence[int]], clocks: Sequence[float] | None = None, size: int | None = None
) -> Events:
    """The events of sequences of object indices (host numpy; consecutive repeats
    merged, as ``count_model`` counts them): one per consecutive pair, with the object
    before the pair's first (or -1) and the sequence's clock (``clocks``: each
    sequence's start, s since midnight; ``None``: NaN). ``size``: padded to this many
    events with weight 0 (one shape for several sets: one compiled objective)."""
    rows = []
    for n, seq in enumerate(sequences):
        s = _merge(seq)
        c = float("nan") if clocks is None else float(clocks[n])
        rows += [(s[t], s[t + 1], s[t - 1] if t > 0 else -1, c) for t in range(len(s) - 1)]
    n = len(rows)
    if size is not None:
        if size < n:
            raise ValueError(f"transition_events: {n} events do not fit size {size}")
        rows += [(0, 1, -1, float("nan"))] * (size - n)
    a = np.asarray(rows, np.float64).reshape(-1, 4)
    i32 = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    weight = jnp.asarray(np.arange(len(a)) < n, jnp.float32)
    return Events(i32(a[:, 0]), i32(a[:, 1]), i32(a[:, 2]), jnp.asarray(a[:, 3], jnp.float32), weight)


def event_count(sequences: Sequence[Sequence[int]]) -> int:
    """How many events ``transition_events`` makes of ``sequences``."""
    return sum(max(len(_merge(s)) - 1, 0) for s in sequences)


def event_log_prob(
    nxt: NextObject,
    t0: Float[Array, "K K"],
    pairs: Bool[Array, "K K"],
    last: Int[Array, ""],
    next_object: Int[Array, ""],
    prev: Int[Array, ""],
    clock: Float[Array, ""],
) -> Float[Array, ""]:
    """``log P(next | last, prev, clock)`` under the model's rows (before
    reachability), with every term the model has and the event fills (``first_row``'s
    logits, as a log-softmax); ``-inf`` where the row gives ``next`` no mass."""
    k = t0.shape[0]
    j = jnp.clip(last, 0, k - 1)
    logits = _log(t0[j]) + nxt.residual[j]
    if nxt.second is not None:
        logits = logits + jnp.where(prev >= 0, nxt.second[jnp.clip(prev, 0, k - 1), j], 0.0)
    if nxt.clock is not None:
        known = jnp.isfinite(clock)
        b = clock_bin(jnp.where(known, clock, 0.0), nxt.clock.shape[0])
        logits = logits + jnp.where(known, nxt.clock[b, j], 0.0)
    ok = pairs[j] & jnp.isfinite(logits)
    masked = jnp.where(ok, logits, -jnp.inf)
    top = jnp.max(masked)
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    mass = jnp.sum(jnp.where(ok, jnp.exp(jnp.where(ok, logits - top, 0.0)), 0.0))
    lse = top + jnp.log(jnp.where(mass > 0, mass, 1.0))
    i = jnp.clip(next_object, 0, k - 1)
    return jnp.where(ok[i], jnp.where(ok[i], logits[i], 0.0) - lse, -jnp.inf)


def log_likelihood(
    nxt: NextObject,
    interaction: Float[Array, "17 17"],
    obj_class: Int[Array, " K"],
    obj_valid: Bool[Array, " K"],
    events: Events,
) -> Float[Array, ""]:
    """The mean log-likelihood of ``events`` under the model (weighted by
    ``events.weight``): the prediction objective the model is fitted on by gradient
    (``tune --next predicted``). Differentiable in every leaf of ``nxt``."""
    t0, pairs = class_level_base(interaction, obj_class, obj_valid)
    lp = jax.vmap(event_log_prob, in_axes=(None, None, None, 0, 0, 0, 0))(
        nxt, t0, pairs, events.last, events.next, events.prev, events.clock
    )
    w = events.weight
    return jnp.sum(jnp.where(w > 0, w * lp, 0.0)) / jnp.maximum(jnp.sum(w), 1e-30)


# --------------------------------------------------------------------------- counting


def count_model(
    sequences: Sequence[Sequence[int]],
    interaction: np.ndarray,
    obj_class: np.ndarray,
    *,
    strength: float = 5.0,
    second: bool = False,
    clock_bins: int = 0,
    clocks: Sequence[float] | None = None,
) -> NextObject:
    """The terms by smoothed counts with backoff (host numpy, float64 counts).

    ``sequences``: object indices in order of use (consecutive repeats merged here);
    ``interaction``: SPEC's ``I``; ``strength``: the pseudo-count of the backoff. The
    first-order rows are ``(n[j, i] + s T0[j, i]) / (n[j] + s)``, which backs off to
    SPEC's class-level row where ``j`` was seldom seen; the second-order rows back
    off to the first-order ones, ``(n[p, j, i] + s P1[j, i]) / (n[p, j] + s)``, and the
    time-of-day rows likewise (``clocks``: each sequence's start, s since midnight;
    ``clock_bins`` bins of the day, 0 for none). Each term is the log ratio of a
    row to the one it backs off to, so the model's rows are exactly these."""
    k = int(np.asarray(obj_class).shape[0])
    valid = np.ones(k, bool)
    t0 = np.asarray(class_level_base(jnp.asarray(interaction, jnp.float32), jnp.asarray(obj_class, jnp.int32), jnp.asarray(valid))[0], np.float64)
    pairs = ~np.eye(k, dtype=bool)
    seqs = [_merge(s) for s in sequences]
    c1 = np.zeros((k, k))
    for s in seqs:
        for a, b in zip(s[:-1], s[1:]):
            c1[a, b] += 1
    s_ = float(strength)
    p1 = (c1 + s_ * t0) / (c1.sum(axis=1, keepdims=True) + s_)
    residual = np.where(pairs, _logratio(p1, t0), 0.0)
    out_second = None
    if second:
        c2 = np.zeros((k, k, k))
        for s in seqs:
            for p, a, b in zip(s[:-2], s[1:-1], s[2:]):
                c2[p, a, b] += 1
        p2 = (c2 + s_ * p1[None]) / (c2.sum(axis=2, keepdims=True) + s_)
        out_second = np.where(pairs[None], _logratio(p2, p1[None]), 0.0)
    out_clock = None
    if clock_bins:
        if clocks is None or len(clocks) != len(seqs):
            raise ValueError("count_model: clock_bins needs one clock per sequence")
        ct = np.zeros((clock_bins, k, k))
        for s, c in zip(seqs, clocks):
            b = int(min(max(np.floor((float(c) % DAY) / DAY * clock_bins), 0), clock_bins - 1))
            for a, n in zip(s[:-1], s[1:]):
                ct[b, a, n] += 1
        pt = (ct + s_ * p1[None]) / (ct.sum(axis=2, keepdims=True) + s_)
        out_clock = np.where(pairs[None], _logratio(pt, p1[None]), 0.0)
    f32 = lambda x: None if x is None else jnp.asarray(x, jnp.float32)  # noqa: E731
    return NextObject(f32(residual), f32(out_second), f32(out_clock))


def _merge(seq: Sequence[int]) -> list[int]:
    out: list[int] = []
    for o in seq:
        if not out or out[-1] != int(o):
            out.append(int(o))
    return out


def _logratio(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    ok = (p > 0) & (q > 0)
    return np.where(ok, np.log(np.where(ok, p, 1.0)) - np.log(np.where(ok, q, 1.0)), 0.0)


def pad(nxt: NextObject, num_objects: int) -> NextObject:
    """The model for a scene padded to ``num_objects`` (padding objects get 0 terms;
    they are invalid, so no row or column of theirs is used)."""

    def p(x, axes):
        if x is None:
            return None
        widths = [(0, 0)] * x.ndim
        for a in axes:
            widths[a] = (0, num_objects - x.shape[a])
        return jnp.pad(x, widths)

    return NextObject(p(nxt.residual, (0, 1)), p(nxt.second, (0, 1, 2)), p(nxt.clock, (1, 2)))


__all__ = [
    "DAY",
    "Events",
    "NextObject",
    "clock_bin",
    "count_model",
    "event_count",
    "event_log_prob",
    "first_order",
    "first_row",
    "learned_base",
    "log_likelihood",
    "pad",
    "restrict",
    "transition_and_prior",
    "transition_events",
    "transition_matrix",
    "zero_model",
]
