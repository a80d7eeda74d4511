"""The closed-loop evaluation of the paper's Table I, by concern:

* ``inputs``: checked environments, approaches and ``--set`` settings;
* ``pipeline``: ``evaluate``, the whole evaluation for a Python user (environments,
  training data, interaction model and settings in; metrics and a record out);
* ``report``: summaries with paired t-tests, Table I as Markdown, CSV and JSON;
* ``stats``: the paired t-test;
* ``cli``: ``jaxplace evaluate``;
* ``sweep``: ``jaxplace sweep``, the evaluation over a grid of settings (vmapped over
  the dynamic ones), resumable.
"""

from jaxplace.evaluation.pipeline import DEFAULT_TRAJECTORIES, Evaluation, evaluate

__all__ = ["DEFAULT_TRAJECTORIES", "Evaluation", "evaluate"]
