"""The optimiser: optax Adam with a warm-up-cosine schedule and gradient clipping,
early stopping on the validation objective (``fit``), and where a fit stands after a
step (``FitState``: what a checkpoint holds, so that a killed fit continues to the
result it would have reached).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np


class FitSettings(NamedTuple):
    """Settings of ``fit`` (host)."""

    steps: int = 150
    learning_rate: float = 0.05
    warmup: int = 10  # steps of linear warm-up
    clip: float = 1.0  # global gradient norm
    eval_every: int = 5  # steps between validation evaluations
    patience: int = 6  # validation evaluations without improvement before stopping


class History(NamedTuple):
    step: list
    train: list  # training objective at each step
    validation: list  # validation objective (NaN between evaluations)
    seconds: list  # wall time since the start of fitting


class FitState(NamedTuple):
    """Where a fit stands after a validation step (host values). A fit resumed from it
    takes the same steps, to the same floats, as one that was never stopped."""

    step: int  # the last step taken
    z: dict  # unconstrained coordinates after it (numpy float32 scalars)
    opt: list  # the optimiser state's leaves (numpy arrays, in its tree's order)
    best: dict  # the best validation setting so far
    best_step: int
    best_val: float
    bad: int  # validation evaluations without improvement
    history: History  # rows 0..step (the last row's training objective still NaN)


class Fit(NamedTuple):
    best: dict  # unconstrained coordinates of the best validation setting
    best_step: int
    history: History
    stopped_early: bool
    seconds: float
    compile_seconds: float


def fit(
    loss: Callable,
    train: object,
    validation: object,
    z0: dict,
    settings: FitSettings = FitSettings(),
    progress: Callable[[int, float, float], None] | None = None,
    *,
    resume: FitState | None = None,
    checkpoint: Callable[[FitState], None] | None = None,
) -> Fit:
    """Minimise ``loss(z, train)`` with optax Adam (warm-up-cosine schedule, gradient
    clipping), evaluating ``loss(z, validation)`` every ``eval_every`` steps and
    stopping after ``patience`` evaluations without improvement; returns the best
    validation setting. ``train``/``validation``: pytrees passed to the compiled
    ``loss`` as arguments. ``progress(step, train, validation)`` is called after each
    step (validation NaN between evaluations). ``checkpoint(state)`` is called after
    each validation step that does not end the fit; ``resume``: a state it was given,
    to continue from (same ``loss``, data, ``z0`` and ``settings``)."""
    import optax

    schedule = optax.warmup_cosine_decay_schedule(
        0.0, settings.learning_rate, max(settings.warmup, 1), max(settings.steps, settings.warmup + 1)
    )
    opt = optax.chain(optax.clip_by_global_norm(settings.clip), optax.adam(schedule))

    @jax.jit
    def step_fn(z, state, args):
        value, g = jax.value_and_grad(loss)(z, args)
        with jax.numpy_dtype_promotion("standard"):  # optax mixes its int32 step count with floats
            upd, state = opt.update(g, state, z)
            z = optax.apply_updates(z, upd)
        return z, state, value

    val = jax.jit(loss)
    t0 = t_start = time.perf_counter()
    state = opt.init(z0)
    if resume is None:
        z, first = z0, 1
        best_val = float(val(z0, validation))
        best, best_step, bad = z0, 0, 0
        hist = History([0], [float("nan")], [best_val], [time.perf_counter() - t0])
    else:
        leaves, tree = jax.tree_util.tree_flatten(state)
        if len(resume.opt) != len(leaves):
            raise ValueError("fit: the checkpoint's optimiser state is not this optimiser's")
        state = jax.tree_util.tree_unflatten(tree, [jax.numpy.asarray(x) for x in resume.opt])
        as_z = lambda d: {k: jax.numpy.asarray(v) for k, v in d.items()}  # noqa: E731
        z, best, first = as_z(resume.z), as_z(resume.best), resume.step + 1
        best_val, best_step, bad = resume.best_val, resume.best_step, resume.bad
        hist = History(*(list(x) for x in resume.history))
        t0 -= hist.seconds[-1]  # wall time counts on from the checkpoint's
    compile_s = 0.0
    stopped = False
    for step in range(first, settings.steps + 1):
        z, state, value = step_fn(z, state, train)
        hist.train[-1] = float(value)  # the loss at the previous row's setting
        if step == first:
            compile_s = time.perf_counter() - t_start
        v = float("nan")
        if step % settings.eval_every == 0 or step == settings.steps:
            v = float(val(z, validation))
            if v < best_val - 1e-6:
                best_val, best, best_step, bad = v, z, step, 0
            else:
                bad += 1
        hist.step.append(step)
        hist.train.append(float("nan"))
        hist.validation.append(v)
        hist.seconds.append(time.perf_counter() - t0)
        if progress is not None:
            progress(step, float(value), v)
        if bad >= settings.patience:
            stopped = True
            break
        if checkpoint is not None and math.isfinite(v) and step < settings.steps:
            host = lambda d: {k: np.asarray(x) for k, x in d.items()}  # noqa: E731
            opt_leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(state)]
            history = History(*(list(x) for x in hist))
            checkpoint(FitState(step, host(z), opt_leaves, host(best), best_step, best_val, bad, history))
    hist.train[-1] = float(val(z, train))
    return Fit(best, best_step, hist, stopped, time.perf_counter() - t0, compile_s)


__all__ = ["Fit", "FitSettings", "FitState", "History", "fit"]
