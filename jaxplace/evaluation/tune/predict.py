"""The prediction-fitted next-object model (``tune --next predicted``).

The terms of a ``core.next_object.NextObject`` fitted by gradient on the prediction
objective: the mean log-likelihood of the next objects of the training split's
trajectories (``next_object.log_likelihood``), from the counted model and drawn
towards it by ``penalty`` times the mean squared logit distance (summed over its
terms), with the optimiser of ``tune.fit`` (optax Adam, warm-up-cosine schedule,
gradient clipping), early-stopped on the validation split's log-likelihood (without
the penalty). The planner's eight parameters are then tuned with the model fixed,
as with the counted one.

Every term the counted model has is fitted (``tune`` counts the residual only: the
closed loop observes neither the object before the last nor the clock).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.core.next_object import Events, NextObject, event_count, log_likelihood, transition_events
from jaxplace.evaluation.tune.fit import Fit, FitSettings, fit

#: The fit's settings: the log-likelihood of a few hundred transitions costs
#: milliseconds per step, so it takes more steps than the eight parameters' fit.
PREDICT_FIT = FitSettings(steps=400, learning_rate=0.05, warmup=10, clip=1.0, eval_every=5, patience=8)

#: The terms of a ``NextObject`` (its fields), in order.
TERMS = ("residual", "second", "clock")


class Predicted(NamedTuple):
    """A prediction fit: the model and how it was reached."""

    model: NextObject  # the terms at the best validation log-likelihood (unpadded)
    fit: Fit  # the optimiser's history (objective: -log-likelihood + penalty x distance on training)
    log_likelihood: dict  # {"train" | "validation": {"counted": ..., "fitted": ...}}, mean per event
    events: dict  # {"train" | "validation": number of events}


def sequences(trajectories) -> list[list[int]]:
    """The objects each trajectory of a ``sampling.Trajectories`` uses, in order."""
    return [[int(o) for o in row if o >= 0] for row in np.asarray(trajectories.objects)]


def penalty_distance(z: dict, anchor: dict) -> jnp.ndarray:
    """The mean squared logit distance of each term to the anchor's, summed over terms."""
    return sum(jnp.mean((z[k] - anchor[k]) ** 2) for k in z)


def fit_predicted(
    counted: NextObject,
    interaction: np.ndarray,
    obj_class: np.ndarray,
    train: Sequence[Sequence[int]],
    validation: Sequence[Sequence[int]],
    *,
    penalty: float,
    settings: FitSettings = PREDICT_FIT,
    clocks: tuple | None = None,
) -> Predicted:
    """Fit the terms of ``counted`` (an unpadded model of one home's objects,
    ``obj_class``) on the log-likelihood of the ``train`` sequences of object indices,
    early-stopped on that of ``validation`` (``clocks``: each split's sequence start
    times, ``(train, validation)``, for a model with a clock term)."""
    i = jnp.asarray(interaction, jnp.float32)
    cls = jnp.asarray(obj_class, jnp.int32)
    valid = jnp.ones(cls.shape, bool)
    c_train, c_val = clocks if clocks is not None else (None, None)
    size = max(event_count(train), event_count(validation), 1)  # one shape: one compiled objective
    ev = {"train": transition_events(train, c_train, size), "validation": transition_events(validation, c_val, size)}
    anchor = {k: getattr(counted, k) for k in TERMS if getattr(counted, k) is not None}

    def model(z: dict) -> NextObject:
        return NextObject(**z)

    def mean_ll(z: dict, events: Events) -> jnp.ndarray:
        return log_likelihood(model(z), i, cls, valid, events)

    def loss(z: dict, args) -> jnp.ndarray:  # args: (events, the penalty's weight; 0 on validation)
        events, weight = args
        return -mean_ll(z, events) + weight * penalty_distance(z, anchor)

    args = {"train": (ev["train"], jnp.float32(penalty)), "validation": (ev["validation"], jnp.float32(0.0))}
    f = fit(loss, args["train"], args["validation"], anchor, settings)
    ll = jax.jit(mean_ll)
    scores = {
        name: {"counted": float(ll(anchor, ev[name])), "fitted": float(ll(f.best, ev[name]))} for name in ev
    }
    counts = {name: int(np.asarray(ev[name].weight).sum()) for name in ev}
    return Predicted(model(f.best), f, scores, counts)


def record(p: Predicted, settings: FitSettings = PREDICT_FIT) -> dict:
    """What ``report.json`` and the model file say of a prediction fit."""
    return {
        **settings._asdict(),
        "objective": "mean log-likelihood of the next objects (per event; the penalty on training only)",
        "events": p.events,
        "log_likelihood": p.log_likelihood,
        "best_step": p.fit.best_step,
        "steps_run": p.fit.history.step[-1],
        "stopped_early": p.fit.stopped_early,
        "seconds": round(p.fit.seconds, 3),
    }


__all__ = ["PREDICT_FIT", "TERMS", "Predicted", "fit_predicted", "penalty_distance", "record", "sequences"]
