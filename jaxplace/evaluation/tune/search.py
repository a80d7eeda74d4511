"""Black-box searches of the tuned setting (``jaxplace tune --method random|cmaes``):
random search and CMA-ES, every candidate scored by the exact closed loop.

* **Space** (``Space``): a flat vector ``x``. Its first coordinates are the
  unconstrained coordinates ``z`` of the eight parameters (``space.TUNED``'s order, the
  gradient's coordinates); in the full space (``--next decision``) the others are the
  next-object model's residual, ``R = R_counted + residual_scale * x[8:]`` (``[K, K]``,
  row-major), so that ``x = 0`` there is the counted model the gradient starts from.
* **Random search**: each generation draws ``population`` settings of the eight from
  ``space.RANDOM_BOX`` (uniform, log-uniform for scales; the box of BENCHMARKS
  section 6) and, in the full space, residual coordinates from a standard normal.
* **CMA-ES** (evosax, the optional ``blackbox`` extra, imported only here and only
  when asked for): ``CMA_ES`` (full covariance) in the eight; ``Sep_CMA_ES`` (a diagonal
  covariance, Ros and Hansen 2008) in the full space, where a full covariance over
  ``8 + K^2`` coordinates (3,257 for the MIT home's 57 objects: a 10.6M-entry matrix and
  its eigendecomposition each generation) is not feasible. Mean ``x0`` (the gradient's
  start), step size ``sigma``.
* **Scoring**: ``score(z, split)`` (``run.exact_scorer``) gives the exact objective of a
  batch of candidates, one batched closed loop per call (``population``).
* **Selection on validation**, as the gradient's early stopping: the start is scored on
  the validation split (generation 0), then each generation's best candidate by
  training objective; the setting returned is the one with the lowest validation
  objective (the start if none beats it). The test data are never seen.
* **Budget**: exact trajectory evaluations (training and validation, every candidate
  counted) and wall seconds; a generation starts only if its evaluations fit the
  budget and the seconds are not spent.

The same ``seed`` gives the same candidates, scores and result.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.evaluation.tune.fit import Fit, History
from jaxplace.evaluation.tune.space import TUNED, encode_array, random_population

#: How ``jaxplace tune`` fits (``--method``): by gradient on the surrogate (the default),
#: or by a black-box search scored with the exact closed loop.
METHODS = ("gradient", "random", "cmaes")


class SearchSettings(NamedTuple):
    """Settings of a black-box search (host)."""

    population: int = 8  # candidates per generation
    evaluations: int | None = 5000  # budget: exact trajectory evaluations; None: no limit
    seconds: float | None = None  # budget: wall seconds; None: no limit
    sigma: float = 1.0  # CMA-ES: initial step size in the search coordinates
    residual_scale: float = 0.25  # full space: residual logits per search coordinate


class Space(NamedTuple):
    """The search coordinates (module doc)."""

    x0: np.ndarray  # [D] float32: the start (the gradient's z0; 0 for the residual)
    residual_base: np.ndarray | None  # [K, K] float32: R at x = 0; None: the eight only
    residual_scale: float

    @property
    def dims(self) -> int:
        return int(self.x0.shape[0])

    def z(self, x) -> dict:
        """The unconstrained coordinates of candidates ``x`` ``[P, D]``: each ``TUNED``
        key ``[P]`` float32, and ``"residual"`` ``[P, K, K]`` in the full space."""
        x = np.asarray(x, np.float32)
        out = {k: jnp.asarray(x[:, i]) for i, k in enumerate(TUNED)}
        if self.residual_base is not None:
            k = self.residual_base.shape[0]
            r = self.residual_base[None] + np.float32(self.residual_scale) * x[:, len(TUNED) :].reshape(-1, k, k)
            out["residual"] = jnp.asarray(r, jnp.float32)
        return out


def space_of(z0: dict, residual_base=None, residual_scale: float = 0.25) -> Space:
    """The space around the start ``z0`` (``TUNED`` keys); ``residual_base``: the
    counted model's residual ``[K, K]`` for the full space, else None."""
    head = np.asarray([float(np.asarray(z0[k])) for k in TUNED], np.float32)
    if residual_base is None:
        return Space(head, None, float(residual_scale))
    base = np.asarray(residual_base, np.float32)
    return Space(np.concatenate([head, np.zeros(base.size, np.float32)]), base, float(residual_scale))


class SearchHistory(NamedTuple):
    """One row per generation (0: the start, scored on validation only)."""

    generation: list
    evaluations: list  # exact trajectory evaluations so far
    train_best: list  # the generation's lowest training objective (NaN for 0)
    train_mean: list
    validation: list  # validation objective of the generation's best (0: of the start)
    seconds: list  # wall time since the start of the search


class Search(NamedTuple):
    fit: Fit  # best: ``z`` of the returned setting; history: generations as steps
    history: SearchHistory
    evaluations: int
    algorithm: str
    stopped_by: str  # "evaluations" or "seconds"


@contextlib.contextmanager
def _evosax_rules():
    """JAX's default promotion rules, which evosax is written for (it mixes integer
    counters with floats and broadcasts ranks implicitly), whatever the caller set."""
    with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
        yield


def _algorithm(method: str, space: Space, settings: SearchSettings, seed: int):
    """``(name, propose(g) -> x [P, D], learn(g, x, fitness))`` of a method."""
    p, d = int(settings.population), space.dims
    if method == "random":
        rng = np.random.default_rng(int(seed))

        def propose(g):
            head = encode_array(random_population(rng, p))
            x = np.stack([head[k] for k in TUNED], axis=1)
            if space.residual_base is not None:
                x = np.concatenate([x, rng.standard_normal((p, d - len(TUNED))).astype(np.float32)], axis=1)
            return x

        return "random search (space.RANDOM_BOX; residual coordinates standard normal)", propose, lambda g, x, f: None
    from evosax.algorithms import CMA_ES, Sep_CMA_ES

    cls = Sep_CMA_ES if space.residual_base is not None else CMA_ES
    es = cls(population_size=p, solution=jnp.zeros(d, jnp.float32))
    key = jax.random.PRNGKey(int(seed))
    with _evosax_rules():
        params = es.default_params.replace(std_init=jnp.asarray(settings.sigma, jnp.float32))
        box = {"state": es.init(jax.random.fold_in(key, 0), jnp.asarray(space.x0), params)}

    def propose(g):
        with _evosax_rules():
            x, box["state"] = es.ask(jax.random.fold_in(key, 2 * g), box["state"], params)
        return np.asarray(x, np.float32)

    def learn(g, x, fitness):
        f = jnp.asarray(np.where(np.isfinite(fitness), fitness, 1e30), jnp.float32)  # a candidate without calls: worst
        with _evosax_rules():
            box["state"], _ = es.tell(jax.random.fold_in(key, 2 * g + 1), jnp.asarray(x), f, box["state"], params)

    return f"evosax {cls.__name__} (sigma {settings.sigma:g})", propose, learn


def search(
    method: str,
    score: Callable[[dict, str], np.ndarray],
    space: Space,
    sizes: tuple[int, int],
    settings: SearchSettings = SearchSettings(),
    seed: int = 0,
    progress: Callable[[int, float, float], None] | None = None,
) -> Search:
    """Search ``space`` with ``method`` (``"random"`` or ``"cmaes"``; module doc).
    ``score(z, split)``: the exact objective ``[P]`` of candidates ``z`` (``Space.z``) on
    ``"train"`` or ``"validation"``; ``sizes``: the trajectories of the two splits (the
    cost of a score); ``progress(generation, train_best, validation)`` after each."""
    if method not in ("random", "cmaes"):
        raise ValueError(f"search: unknown method {method!r}")
    name, propose, learn = _algorithm(method, space, settings, seed)
    n_train, n_val = sizes
    per_generation = int(settings.population) * n_train + n_val
    t0 = time.perf_counter()
    x0 = space.x0[None]
    best_val = float(score(space.z(x0), "validation")[0])
    best_x, best_gen, used = x0, 0, n_val
    hist = SearchHistory([0], [used], [math.nan], [math.nan], [best_val], [time.perf_counter() - t0])
    if progress is not None:
        progress(0, math.nan, best_val)
    first_s, g, stopped_by = 0.0, 0, "evaluations"
    while True:
        if settings.evaluations is not None and used + per_generation > settings.evaluations:
            break
        if settings.seconds is not None and time.perf_counter() - t0 >= settings.seconds:
            stopped_by = "seconds"
            break
        g += 1
        t_g = time.perf_counter()
        x = propose(g)
        f = np.asarray(score(space.z(x), "train"), np.float64)
        learn(g, x, f)
        i = int(np.nanargmin(np.where(np.isfinite(f), f, np.inf))) if np.isfinite(f).any() else 0
        v = float(score(space.z(x[i : i + 1]), "validation")[0])
        used += per_generation
        if v < best_val - 1e-6:
            best_val, best_x, best_gen = v, x[i : i + 1], g
        if g == 1:
            first_s = time.perf_counter() - t_g
        finite = f[np.isfinite(f)]
        hist.generation.append(g)
        hist.evaluations.append(used)
        hist.train_best.append(float(finite.min()) if finite.size else math.nan)
        hist.train_mean.append(float(finite.mean()) if finite.size else math.nan)
        hist.validation.append(v)
        hist.seconds.append(time.perf_counter() - t0)
        if progress is not None:
            progress(g, hist.train_best[-1], v)
    best = {k: v[0] for k, v in space.z(best_x).items()}
    steps = History(list(hist.generation), list(hist.train_best), list(hist.validation), list(hist.seconds))
    fit = Fit(best, best_gen, steps, False, time.perf_counter() - t0, first_s)
    return Search(fit, hist, used, name, stopped_by)


__all__ = ["METHODS", "Search", "SearchHistory", "SearchSettings", "Space", "search", "space_of"]
