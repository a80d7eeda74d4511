"""Tuning the planner's likelihood and weighting parameters by gradient (``jaxplace tune``).

The planner's parameters act on the closed loop only through discrete decisions
(which cell is the target), so the exact metrics are step functions of them (see
``sim.loop``). Tuning differentiates one of the objectives of ``surrogate`` instead
(``prediction``: NLL of the next objects; ``assistance``: a soft robot driven by the
relaxed planner of SPEC 12), batched over every planner update of many trajectories,
and checks every result with the exact closed loop (``exact_metrics``).

* **Parameters** (``TUNED``: the likelihood's exponents and regularisers, the
  moving-away angle, the speed floor, the significance multiplier ``sig_k`` of
  ``w(n)`` and the utility's ``eps_d``) are kept in their valid ranges by
  reparametrisation (``encode`` / ``decode``): ``exp`` for the positive scales,
  ``softplus`` for the exponents and ``sig_k``, ``pi * sigmoid`` for the angle.
  Nothing is clipped.
* **Optimiser** (``fit``): optax Adam with a warm-up-cosine schedule and gradient
  clipping, early stopping on the validation objective; its state after each
  validation step (``FitState``) is what a checkpoint holds (``checkpoint``), so that a
  killed run resumes to the result of one never stopped.
* **Splits** (``tune``): by environment (generated homes, or the given ones) for
  training and validation, and held-out homes (default: the 8 built-in ones) for the
  exact Table I; for the real home (``--trajectories real``, the MIT activity data) subject 1's
  first week, split by day into training and validation, and its second week for
  the exact Table I.
* **Next-object model** (``tune --next``): counted, prediction-fitted
  (``predict``: by gradient on the log-likelihood of the training split's next
  objects), decision-fitted (its residual jointly with the parameters), or the best
  of them on the validation data.
* **Baseline** (``random_values``): the box random search draws from, at equal cost
  (``experiments/tune_compare.py``).
"""

from jaxplace.evaluation.surrogate import OBJECTIVES
from jaxplace.evaluation.tune import checkpoint
from jaxplace.evaluation.tune.config import (
    DEFAULT_STEPS,
    DEFAULT_TEST_TRAJECTORIES,
    DEFAULT_TRAJECTORIES,
    GENERATED_HOMES,
    GENERATOR_SEED,
    NEXT_METHODS,
    Split,
    TuneConfig,
    check_config,
    env_splits,
    generated_homes,
    order_splits,
    subset,
    week_splits,
)
from jaxplace.evaluation.tune.fit import Fit, FitSettings, FitState, History, fit
from jaxplace.evaluation.tune.report import (
    OUTPUT_FILES,
    TUNED_LABEL,
    TUNED_NAME,
    history_csv,
    output_files,
    params_json,
)
from jaxplace.evaluation.tune.run import TuneResult, exact_metrics, mean_metrics, tune
from jaxplace.evaluation.tune.space import (
    RANDOM_BOX,
    TUNED,
    decode,
    default_values,
    encode,
    host_values,
    protocol_with,
    random_values,
    world_with_eps_d,
)

__all__ = [
    "DEFAULT_STEPS",
    "DEFAULT_TEST_TRAJECTORIES",
    "DEFAULT_TRAJECTORIES",
    "GENERATED_HOMES",
    "GENERATOR_SEED",
    "OBJECTIVES",
    "OUTPUT_FILES",
    "NEXT_METHODS",
    "RANDOM_BOX",
    "TUNED",
    "TUNED_LABEL",
    "TUNED_NAME",
    "Fit",
    "FitSettings",
    "FitState",
    "History",
    "Split",
    "TuneConfig",
    "TuneResult",
    "checkpoint",
    "decode",
    "default_values",
    "encode",
    "env_splits",
    "exact_metrics",
    "fit",
    "generated_homes",
    "history_csv",
    "host_values",
    "mean_metrics",
    "output_files",
    "params_json",
    "protocol_with",
    "random_values",
    "order_splits",
    "subset",
    "tune",
    "week_splits",
    "world_with_eps_d",
    "check_config",
]
