"""``jaxplace sweep CONFIG --out DIR``: the closed-loop evaluation over a grid of settings,
batched, resumable.

**The config** (YAML, read with a safe loader that refuses anchors and aliases, or
JSON; ``load_config``)::

    grid:                    # every combination of these values is run
      robot_speed: [0.5, 1.0]
      n_max: [2, 4]
    set: {max_time: 300}     # settings fixed for the whole sweep (optional)
    trajectories: 64         # test trajectories per combination (default 540)
    seed: 0                  # training data, trajectories and noise (default 0)
    envs: home_0,home_3      # built-in names or files (comma-separated or a list), or a folder
    approaches: [jaxplace, follower]   # default: every approach
    dynamics: kinematic      # a backend of sim.dynamics.BACKENDS (default kinematic)
    interaction: generated   # training data of I (optional, as ``evaluate --interaction``)
    next_model: next_model.json  # a fitted next-object model (optional, as ``evaluate --next-model``)

Grid and ``set`` keys are those of ``sim.settings.SETTINGS``. Relative paths in
``envs`` and ``next_model`` are read from the config file's folder; every environment
must be the model's home (its objects, by name and class), and the model's digest is
part of the fingerprint and of ``results.json`` (``next_model``).

**How it runs.** Each key has its declared kind (``base.settings``, ``kind``):
*dynamic* keys (the leaves of the planner's ``Params`` and of ``SimParams``) are
vmapped over inside one compiled closed loop (``simulate_grid``:
``loop.simulate_worlds`` under ``jax.vmap`` over the settings, the trajectories shared
by every combination); *static* keys (``SimStatic``, and ``f_update`` which sets the
loop's steps per update), *fields* keys (baked into the world's fields) and *host*
keys (the sampling, which changes the sampled trajectories) are grouped outside: one group per combination of their values, each with its own
``pipeline.setup`` (environments, training, world, trajectories) and one compiled
program, whose motion loops are sized for the largest speeds of the group
(``driver.fitted_static``, ``settings.fit_bounds``). A compiled call steps at most ``chunk`` (combination,
trajectory) pairs; the layout of a group's calls depends only on the config and
``chunk``, so a resumed sweep computes exactly what an uninterrupted one does.

**Outputs** (``DIR``):

* ``sweep.json``: the config and its fingerprint, written first;
* ``results.csv``: one row per combination and approach (the swept settings, in grid
  order, ``approach``, ``<metric>_mean``, ``<metric>_std`` and ``<metric>_n`` for every
  metric of ``sim.metrics.METRICS``, and ``n``, the trajectories simulated), the rows of
  a combination appended in one write and fsynced as soon as it finishes. Means and
  standard deviations (``ddof = 1``) are over the trajectories where the metric is
  defined (time until assistance: those with a call);
* at the end, ``results.json`` (every setting of every combination, the seeds, the
  rows) and ``<metric>.png``: each metric against each swept setting (the figures
  are drawn by the caller's ``figures``, e.g. ``plots.sweep.plot_sweep``).

Rerunning the same command resumes: finished combinations are skipped, and a row
left half written by a kill (or a combination with only some of its rows) is
discarded and recomputed. A different config (or different environment files) into a
folder that holds another sweep is refused, as is a folder holding anything else.
Bad input is an ``InputError`` naming the config file and the key, raised before
anything is written; so is a sweep of more than ``MAX_COMBINATIONS`` combinations or
``MAX_SIMULATIONS`` simulations (``trajectories`` x combinations).
"""

from jaxplace.evaluation.sweep.config import (
    CONFIG_KEYS,
    MAX_COMBINATIONS,
    MAX_CONFIG_BYTES,
    MAX_SIMULATIONS,
    Config,
    combinations,
    kind,
    load_config,
    read_config,
)
from jaxplace.evaluation.sweep.folder import RESULTS_CSV, RESULTS_JSON, STATE_FILE, Resume, check_out, output_names
from jaxplace.evaluation.sweep.report import Table, csv_header, format_value, read_results, summary_rows
from jaxplace.evaluation.sweep.run import (
    DEFAULT_CHUNK,
    Layout,
    Sweep,
    layout,
    run_group,
    run_sweep,
    simulate_grid,
    stack,
)

__all__ = [
    "CONFIG_KEYS",
    "DEFAULT_CHUNK",
    "MAX_COMBINATIONS",
    "MAX_SIMULATIONS",
    "MAX_CONFIG_BYTES",
    "RESULTS_CSV",
    "RESULTS_JSON",
    "STATE_FILE",
    "Config",
    "Layout",
    "Resume",
    "Sweep",
    "Table",
    "check_out",
    "combinations",
    "csv_header",
    "format_value",
    "kind",
    "layout",
    "load_config",
    "output_names",
    "read_config",
    "read_results",
    "run_group",
    "run_sweep",
    "simulate_grid",
    "stack",
    "summary_rows",
]
