"""Object classes, activities, help flags and the interaction model (SPEC 3 and 4).

``I[a, b] = I(class b | class a)`` is a row-stochastic 17x17 matrix; ``T`` is its
object-level counterpart among the valid objects of one map.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

#: The four activities and their classes, in SPEC order (paper III-A).
ACTIVITIES: dict[str, tuple[str, ...]] = {
    "resting": ("bed", "wardrobe", "sofa"),
    "food processing": (
        "bottle",
        "cup",
        "microwave",
        "workbench",
        "refrigerator",
        "coffee machine",
    ),
    "office work": ("chair", "table", "laptop", "whiteboard", "cupboard"),
    "hygiene": ("toilet", "washbasin", "bathtub"),
}
#: The 17 classes; a class index is a position in this tuple.
CLASSES: tuple[str, ...] = tuple(c for cs in ACTIVITIES.values() for c in cs)
NUM_CLASSES = len(CLASSES)
CLASS_INDEX: dict[str, int] = {c: i for i, c in enumerate(CLASSES)}
#: Activity of each class.
ACTIVITY_OF: dict[str, str] = {c: a for a, cs in ACTIVITIES.items() for c in cs}
#: Activities at which the robot helps by default (paper III-A).
HELP_ACTIVITIES = ("resting", "food processing")


def default_help() -> np.ndarray:
    """``h`` per class: 1 for resting and food processing, else 0. Bool [17]."""
    return np.array([ACTIVITY_OF[c] in HELP_ACTIVITIES for c in CLASSES], dtype=bool)


def class_index(name: str) -> int:
    """Index of a class name; ``KeyError`` with the known names otherwise."""
    try:
        return CLASS_INDEX[name]
    except KeyError:
        raise KeyError(f"unknown class {name!r}; known classes: {', '.join(CLASSES)}") from None


def learn_interaction(sequences: Iterable[Sequence[str]], alpha: float = 1.0) -> np.ndarray:
    """``I`` from sequences of class names: consecutive pairs counted, pseudo-count
    ``alpha`` added to every entry, rows normalised (SPEC 4). Float64 [17, 17]."""
    counts = np.zeros((NUM_CLASSES, NUM_CLASSES), np.float64)
    for seq in sequences:
        idx = [class_index(c) for c in seq]
        for a, b in zip(idx[:-1], idx[1:]):
            counts[a, b] += 1.0
    counts += float(alpha)
    rows = counts.sum(axis=1, keepdims=True)
    if np.any(rows <= 0):
        raise ValueError("learn_interaction: a row has no mass (alpha must be > 0 or data given)")
    return counts / rows


def uniform_interaction() -> np.ndarray:
    """The interaction model learned from no data with alpha = 1: uniform rows."""
    return learn_interaction([], alpha=1.0)


def _normalise_rows(m: Array, fallback: Array) -> Array:
    s = m.sum(axis=-1, keepdims=True)
    fb = fallback / jnp.maximum(fallback.sum(axis=-1, keepdims=True), 1.0)
    return jnp.where(s > 0, m / jnp.where(s > 0, s, 1.0), fb)


def class_counts(obj_class: Int[Array, " K"], obj_valid: Bool[Array, " K"]) -> Float[Array, " 17"]:
    """``m(c)``: number of valid objects of each class."""
    onehot = (obj_class[:, None] == jnp.arange(NUM_CLASSES)[None, :]) & obj_valid[:, None]
    return onehot.sum(axis=0).astype(jnp.float32)


def object_transition(
    interaction: Float[Array, "17 17"],
    obj_class: Int[Array, " K"],
    obj_valid: Bool[Array, " K"],
    obj_reach: Bool[Array, " K"],
) -> Float[Array, "K K"]:
    """Object-level transition ``T[j, i]`` among valid objects (SPEC 4).

    ``T[j, i] = I[class_j, class_i] / m(class_i)`` for ``i != j``, ``T[j, j] = 0``,
    rows renormalised; a row with no mass is uniform over the other valid objects.
    Unreachable objects are then removed (columns zeroed, rows renormalised; a row
    left with no mass is uniform over the other reachable objects). Rows and columns
    of invalid objects are zero.
    """
    t, pair_valid = _stage_one(interaction, obj_class, obj_valid)
    pair_reach = pair_valid & obj_reach[None, :]
    t = jnp.where(pair_reach, t, 0.0)
    t = _normalise_rows(t, pair_reach.astype(jnp.float32))
    return jnp.where(obj_valid[:, None], t, 0.0)


class TransitionOperator(NamedTuple):
    """``object_transition`` as an operator, for many observations of one scene.

    The first stage of SPEC 4 (valid objects only) does not depend on the
    observation and is kept once, as ``base``; the second stage (restrict to the
    reachable objects, renormalise, uniform fallback) is folded into per-object
    vectors, so ``bel @ T`` costs a ``[K] @ [K, K]`` product with the shared
    ``base`` instead of building a ``[K, K]`` matrix per observation.
    """

    base: Float[Array, "K K"]  # stage-1 T among valid objects (shared by all observations)
    reach: Bool[Array, " K"]  # objects reachable from the person
    scale: Float[Array, " K"]  # 1 / row mass on reachable objects (0 where that mass is 0)
    fallback: Float[Array, " K"]  # 1 / (other reachable objects) for rows with no mass, else 0


def _stage_one(interaction, obj_class, obj_valid):
    k = obj_class.shape[0]
    m = class_counts(obj_class, obj_valid)
    cls = jnp.clip(obj_class, 0, NUM_CLASSES - 1)
    pair_valid = obj_valid[:, None] & obj_valid[None, :] & ~jnp.eye(k, dtype=bool)
    base = interaction[cls[:, None], cls[None, :]] / jnp.maximum(m[cls], 1.0)[None, :]
    base = jnp.where(pair_valid, base, 0.0)
    return _normalise_rows(base, pair_valid.astype(jnp.float32)), pair_valid


def class_level_base(
    interaction: Float[Array, "17 17"], obj_class: Int[Array, " K"], obj_valid: Bool[Array, " K"]
) -> tuple[Float[Array, "K K"], Bool[Array, "K K"]]:
    """The first stage of SPEC 4: ``T`` among the valid objects before reachability
    (rows normalised), and the pairs it is defined on (valid, ``i != j``)."""
    return _stage_one(interaction, obj_class, obj_valid)


def transition_operator(
    interaction: Float[Array, "17 17"],
    obj_class: Int[Array, " K"],
    obj_valid: Bool[Array, " K"],
    obj_reach: Bool[Array, " K"],
) -> TransitionOperator:
    """The same ``T`` as ``object_transition``, as a ``TransitionOperator``."""
    base, _ = _stage_one(interaction, obj_class, obj_valid)
    return base_operator(base, obj_valid, obj_reach)


def base_operator(base: Float[Array, "K K"], obj_valid: Bool[Array, " K"], obj_reach: Bool[Array, " K"]) -> TransitionOperator:
    """The second stage of SPEC 4 (restrict to the reachable objects, renormalise,
    uniform fallback) over a first-stage ``base`` (SPEC's class-level one, or a
    learned object-level one), as a ``TransitionOperator``."""
    reach = obj_reach & obj_valid
    mass = jnp.dot(base, reach.astype(base.dtype), precision=jax.lax.Precision.HIGHEST)
    others = reach.sum().astype(base.dtype) - reach.astype(base.dtype)  # reachable j != i
    scale = jnp.where(obj_valid & (mass > 0), 1.0 / jnp.where(mass > 0, mass, 1.0), 0.0)
    fallback = jnp.where(obj_valid & (mass <= 0), 1.0 / jnp.maximum(others, 1.0), 0.0)
    return TransitionOperator(base, reach, scale, fallback)


def apply_transition(op: TransitionOperator, bel: Float[Array, "*B K"]) -> Float[Array, "*B K"]:
    """``bel @ T``: mass-carrying rows go through ``base`` restricted to the reachable
    objects; rows without mass spread uniformly over the other reachable objects."""
    lead = (1,) * (bel.ndim - 1)  # explicit broadcasting over leading batch axes
    scale, fallback, reach = (x.reshape(lead + x.shape) for x in (op.scale, op.fallback, op.reach))
    through = jnp.dot(bel * scale, op.base, precision=jax.lax.Precision.HIGHEST)
    spread = jnp.sum(bel * fallback, axis=-1, keepdims=True) - bel * fallback
    return jnp.where(reach, through + spread, 0.0)


def check_interaction(matrix, *, atol: float = 1e-4) -> np.ndarray:
    """Validate a user-supplied ``I``: 17x17, finite, non-negative, rows summing to 1.
    Returns it as float64; raises ``ValueError`` saying what is wrong."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (NUM_CLASSES, NUM_CLASSES):
        raise ValueError(f"must be {NUM_CLASSES}x{NUM_CLASSES}, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("has NaN or infinite entries")
    if np.any(m < 0):
        raise ValueError("has negative entries")
    bad = np.flatnonzero(np.abs(m.sum(axis=1) - 1.0) > atol)
    if bad.size:
        raise ValueError(f"row {int(bad[0])} ({CLASSES[bad[0]]}) sums to {m[bad[0]].sum():.6g}, not 1")
    return m
