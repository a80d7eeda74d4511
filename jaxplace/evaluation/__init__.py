"""The closed-loop evaluation of the paper's Table I, by concern:

* ``inputs``: checked environments, approaches and ``--set`` settings;
* ``pipeline``: ``evaluate``, the whole evaluation for a Python user (environments,
  training data, interaction model and settings in; metrics and a record out);
* ``report``: summaries with paired t-tests, Table I as Markdown, CSV and JSON;
* ``stats``: the paired t-test;
* ``spread``: the sharpness of ``bel^n`` along the closed loop (the paper's Fig. 2);
* ``processes``: one evaluation shared by several processes (a multi-host run);
* ``provenance``: what every JSON output's record starts with (command, versions,
  devices, seeds, environments);
* ``sweep``: the evaluation over a grid of settings (vmapped over the dynamic ones),
  resumable (``jaxplace sweep``): ``config``, ``folder``, ``run``, ``report``;
* ``surrogate`` and ``tune``: the differentiable objectives of tuning and the
  pipeline that fits the planner's parameters (``jaxplace tune``): ``space``, ``fit``,
  ``config``, ``run``, ``report``;
* ``planning``: scenarios planned in batches (``jaxplace plan``).

The commands themselves (argument parsing, output) are in ``jaxplace.cli``.
"""

from jaxplace.evaluation.pipeline import DEFAULT_TRAJECTORIES, Evaluation, evaluate

__all__ = ["DEFAULT_TRAJECTORIES", "Evaluation", "evaluate"]
