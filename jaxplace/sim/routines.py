"""The ground-truth daily routine of the simulated people (SPEC 10), and the
training sequences the planner learns ``I`` from.

``RoutineModel`` / ``default_routine``: a Markov chain over the 17 classes built
from an activity-level chain (paper III-A's four activities) and a class choice
inside activities:

- from class ``a`` of activity ``A`` the person stays in ``A`` with probability
  ``P[A, A]`` and then uses another class ``b`` of ``A`` with probability
  ``W[a, b]`` (``W[a, a] = 0``: take the cup *then* the coffee machine);
- or switches to activity ``B != A`` with probability ``P[A, B]`` and enters it at
  class ``b`` with probability ``E[b]`` (the entry distribution of ``B``).

So ``M[a, b] = P[A, A] W[a, b]`` inside an activity and ``P[A, B] E[b]`` across,
rows summing to 1, no self-transitions. A sequence starts from the chain's
stationary distribution (the person is met at a random moment of the day). The
numbers (``ACTIVITY_TRANSITION``, ``ENTRY``, ``WITHIN``) are hand-set to plausible
habits and fixed before any evaluation was run.

Every draw comes from ``np.random.default_rng`` on a named stream of the seed
(``rng_for(seed, stream)``), so training and test data never share draws even with
the same seed. ``training_sequences(seed)``: 128 class sequences of 8 to 16
interactions from the routine (stream ``"training"``); the planner learns ``I`` from
them with ``interaction.learn_interaction``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxplace.core.interaction import ACTIVITIES, ACTIVITY_OF, CLASS_INDEX, CLASSES, NUM_CLASSES

ACTIVITY_NAMES: tuple[str, ...] = tuple(ACTIVITIES)

#: ``P[A, B]``: activity after activity (rows: from; order of ``ACTIVITY_NAMES``:
#: resting, food processing, office work, hygiene).
ACTIVITY_TRANSITION = np.array(
    [
        [0.25, 0.35, 0.15, 0.25],
        [0.25, 0.35, 0.25, 0.15],
        [0.15, 0.30, 0.45, 0.10],
        [0.40, 0.30, 0.20, 0.10],
    ]
)
#: ``E``: the class at which an activity is entered.
ENTRY: dict[str, float] = {
    "bed": 0.40,
    "wardrobe": 0.25,
    "sofa": 0.35,
    "bottle": 0.15,
    "cup": 0.20,
    "microwave": 0.10,
    "workbench": 0.10,
    "refrigerator": 0.30,
    "coffee machine": 0.15,
    "chair": 0.30,
    "table": 0.20,
    "laptop": 0.25,
    "whiteboard": 0.10,
    "cupboard": 0.15,
    "toilet": 0.45,
    "washbasin": 0.40,
    "bathtub": 0.15,
}
#: ``W[a, b]``: the next class inside the same activity.
WITHIN: dict[str, dict[str, float]] = {
    "bed": {"wardrobe": 0.6, "sofa": 0.4},
    "wardrobe": {"bed": 0.6, "sofa": 0.4},
    "sofa": {"bed": 0.5, "wardrobe": 0.5},
    "refrigerator": {"bottle": 0.25, "cup": 0.10, "microwave": 0.35, "workbench": 0.25, "coffee machine": 0.05},
    "microwave": {"cup": 0.20, "workbench": 0.30, "refrigerator": 0.30, "bottle": 0.10, "coffee machine": 0.10},
    "workbench": {"refrigerator": 0.30, "microwave": 0.30, "cup": 0.20, "bottle": 0.10, "coffee machine": 0.10},
    "cup": {"coffee machine": 0.50, "refrigerator": 0.20, "bottle": 0.10, "workbench": 0.10, "microwave": 0.10},
    "coffee machine": {"cup": 0.60, "refrigerator": 0.20, "workbench": 0.10, "bottle": 0.05, "microwave": 0.05},
    "bottle": {"cup": 0.40, "refrigerator": 0.30, "workbench": 0.15, "microwave": 0.05, "coffee machine": 0.10},
    "chair": {"laptop": 0.40, "table": 0.30, "whiteboard": 0.15, "cupboard": 0.15},
    "table": {"chair": 0.40, "laptop": 0.30, "cupboard": 0.20, "whiteboard": 0.10},
    "laptop": {"chair": 0.35, "whiteboard": 0.25, "table": 0.25, "cupboard": 0.15},
    "whiteboard": {"laptop": 0.40, "chair": 0.30, "table": 0.20, "cupboard": 0.10},
    "cupboard": {"table": 0.35, "chair": 0.25, "laptop": 0.25, "whiteboard": 0.15},
    "toilet": {"washbasin": 0.85, "bathtub": 0.15},
    "washbasin": {"toilet": 0.50, "bathtub": 0.50},
    "bathtub": {"washbasin": 0.70, "toilet": 0.30},
}

TRAINING_SEQUENCES = 128
TRAINING_LENGTHS = (8, 16)  # interactions per training sequence, inclusive
STREAMS = {"training": 1, "test": 2, "qlearning": 3}


class RoutineModel(NamedTuple):
    """Ground-truth routine: activity chain ``P[4, 4]``, entry ``E[17]`` (sums to 1
    within each activity), within-activity choice ``W[17, 17]`` (zero outside the
    class's activity and on the diagonal), activity of each class ``[17]``."""

    activity_transition: np.ndarray
    entry: np.ndarray
    within: np.ndarray
    activity: np.ndarray


# --------------------------------------------------------------------------- routine


def rng_for(seed: int, stream: str) -> np.random.Generator:
    """The generator of one named stream (``"training"``, ``"test"``, ...) of a seed."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(STREAMS[stream],)))


def default_routine() -> RoutineModel:
    """The documented ground truth (module doc)."""
    activity = np.array([ACTIVITY_NAMES.index(ACTIVITY_OF[c]) for c in CLASSES], np.int32)
    entry = np.array([ENTRY[c] for c in CLASSES])
    within = np.zeros((NUM_CLASSES, NUM_CLASSES))
    for a, row in WITHIN.items():
        for b, p in row.items():
            within[CLASS_INDEX[a], CLASS_INDEX[b]] = p
    return RoutineModel(ACTIVITY_TRANSITION.copy(), entry, within, activity)


def check_routine(model: RoutineModel, atol: float = 1e-9) -> None:
    """Raise ``ValueError`` unless the model is a valid routine."""
    p, e, w, act = model
    if p.shape != (4, 4) or np.any(p < 0) or not np.allclose(p.sum(1), 1, atol=atol):
        raise ValueError("activity_transition must be a row-stochastic 4x4 matrix")
    for k in range(4):
        if not np.isclose(e[act == k].sum(), 1, atol=atol):
            raise ValueError(f"entry probabilities of activity {ACTIVITY_NAMES[k]!r} must sum to 1")
    same = act[:, None] == act[None, :]
    if np.any(w < 0) or np.any(w[~same] != 0) or np.any(np.diag(w) != 0):
        raise ValueError("within must be zero across activities and on the diagonal")
    if not np.allclose(w.sum(1), 1, atol=atol):
        raise ValueError("within rows must sum to 1")


def class_transition(model: RoutineModel) -> np.ndarray:
    """``M[a, b]``: probability of class ``b`` right after class ``a``. Float64 [17, 17]."""
    p, e, w, act = model
    same = act[:, None] == act[None, :]
    stay = p[act, act][:, None]
    switch = p[act[:, None], act[None, :]] * e[None, :]
    return np.where(same, stay * w, switch)


def stationary(model: RoutineModel) -> np.ndarray:
    """Stationary distribution of the class chain, float64 [17]."""
    m = class_transition(model)
    vals, vecs = np.linalg.eig(m.T)
    v = np.real(vecs[:, np.argmin(np.abs(vals - 1.0))])
    v = np.abs(v)
    return v / v.sum()


def _sample_chain(m: np.ndarray, cum0: np.ndarray, length: int, rng: np.random.Generator) -> list[int]:
    cum = np.cumsum(m, axis=1)
    seq = [int(np.searchsorted(cum0, rng.random(), side="right"))]
    for _ in range(length - 1):
        seq.append(int(np.searchsorted(cum[seq[-1]], rng.random() * cum[seq[-1], -1], side="right")))
    return [min(s, NUM_CLASSES - 1) for s in seq]


def sample_class_sequences(
    model: RoutineModel, n: int, length: int | tuple[int, int], rng: np.random.Generator
) -> list[list[str]]:
    """``n`` class-name sequences from the routine; ``length`` fixed or ``(lo, hi)``
    inclusive (uniform per sequence)."""
    m = class_transition(model)
    cum0 = np.cumsum(stationary(model))
    cum0 = cum0 / cum0[-1]
    lo, hi = (length, length) if isinstance(length, int) else length
    if lo < 1 or hi < lo:
        raise ValueError(f"sample_class_sequences: bad length {length}")
    out = []
    for _ in range(n):
        k = int(rng.integers(lo, hi + 1))
        out.append([CLASSES[c] for c in _sample_chain(m, cum0, k, rng)])
    return out


def training_sequences(
    seed: int = 0, n: int = TRAINING_SEQUENCES, model: RoutineModel | None = None
) -> list[list[str]]:
    """The planner's training data: ``n`` class sequences of 8 to 16 interactions."""
    return sample_class_sequences(model or default_routine(), n, TRAINING_LENGTHS, rng_for(seed, "training"))


__all__ = [
    "ACTIVITY_NAMES",
    "ACTIVITY_TRANSITION",
    "ENTRY",
    "STREAMS",
    "TRAINING_LENGTHS",
    "TRAINING_SEQUENCES",
    "WITHIN",
    "RoutineModel",
    "check_routine",
    "class_transition",
    "default_routine",
    "rng_for",
    "sample_class_sequences",
    "stationary",
    "training_sequences",
]
