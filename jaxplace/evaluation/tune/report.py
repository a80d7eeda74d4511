"""What tuning reports: Table I on the held-out data, the record (``report.json``)
and the files ``jaxplace tune`` writes.
"""

from __future__ import annotations

import math

import numpy as np

from jaxplace.evaluation.tune.fit import History
from jaxplace.evaluation.tune.space import TUNED

TUNED_NAME = "jaxplace_tuned"


TUNED_LABEL = "jaxplace, tuned parameters"


def summary(result, names) -> dict:
    from jaxplace.evaluation.report import summarise
    from jaxplace.sim.metrics import METRICS

    per = {m: np.asarray(getattr(result.metrics, m)) for m in METRICS}
    return summarise(per, tuple(names), names[0])


def table(summary_: dict, names: tuple, test, seed: int) -> str:
    """Table I on the held-out data ``test`` (a ``pipeline.Setup``): tuned jaxplace
    (``TUNED_NAME``) against every approach at SPEC's parameters, in Markdown."""
    from jaxplace.evaluation.report import table_markdown

    n_test = int(np.asarray(test.trajectories.env).shape[0])
    meta = {"trajectories": n_test, "environments": len(test.envs), "seed": seed}
    return table_markdown(
        summary_,
        names,
        TUNED_NAME,
        meta,
        title="Table I on held-out data (jaxplace tune)",
        labels={TUNED_NAME: TUNED_LABEL, "jaxplace": "jaxplace, SPEC parameters"},
    )


def objective_record(o) -> dict:
    return {k: float(np.asarray(v)) for k, v in o._asdict().items()}


def record(config, data, st, defaults: dict, tuned: dict, result, objectives: dict, exact_val: dict, table_, names, timing) -> dict:
    """``report.json`` (without its Markdown table): every setting and seed, the
    splits, the fit, the objectives and the exact closed-loop metrics. ``st`` and
    ``objectives`` are None for a black-box search (no surrogate: its keys are null)."""
    from jaxplace.base import devices
    from jaxplace.evaluation import provenance
    from jaxplace.evaluation.tune.config import GENERATOR_SEED

    su, su_test, seed = data.setup, data.test, int(config.seed)
    real = config.trajectories == "real"
    ss = None if st is None else st.streams  # None: a black-box search, which builds no surrogate
    moved = {
        k: {"default": defaults[k], "tuned": tuned[k], "ratio": tuned[k] / defaults[k] if defaults[k] else None}
        for k in TUNED
    }
    gen = f"envs.generator seed {GENERATOR_SEED + seed}"
    n_test = int(np.asarray(su_test.trajectories.env).shape[0])
    return {
        **provenance.header("jaxplace tune", devices.describe(data.mesh)),
        "objective": config.objective,
        "seed": seed,
        "seeds": {
            "tuning_environments": gen if config.envs is None and not real else "given (--envs)",
            "training_sequences": su.training_source,
            "interaction": su.interaction_given or f"learned from {su.interaction_source}",
            "tuning_trajectories": [data.train.description, data.validation.description],
            "test_trajectories": su_test.trajectory_source,
            "heading_noise": provenance.HEADING_NOISE.format(seed=seed, within=" within each split"),
        },
        "splits": {
            sp.name: {
                "environments": list(sp.envs),
                "trajectories": int(np.asarray(sp.trajectories.env).shape[0]),
                "calls": None if ss is None else int(ss[sp.name].calls.sum()),
                "planner_updates": None if ss is None else int(np.asarray(ss[sp.name].stream.active).sum()),
                "description": sp.description,
            }
            for sp in (data.train, data.validation)
        },
        "test": {
            "environments": [e.name for e in su_test.envs],
            "trajectories": n_test,
            "description": su_test.trajectory_source,
        },
        "tuned_parameters": dict(TUNED),
        "defaults": defaults,
        "params": tuned,
        "moved": moved,
        "fit": {
            **config.fit._asdict(),
            "best_step": result.best_step,
            "steps_run": result.history.step[-1],
            "stopped_early": result.stopped_early,
            "seconds": round(result.seconds, 3),
            "first_step_seconds": round(result.compile_seconds, 3),
            "seconds_at_step": [round(x, 3) for x in result.history.seconds],
            "optimizer": "optax.chain(clip_by_global_norm(clip), "
            "adam(warmup_cosine_decay_schedule(0, learning_rate, warmup, steps)))",
        },
        "temperatures": config.temps._asdict(),
        "surrogate_settings": config.surrogate._asdict(),
        "embedding": None if ss is None else {n: [e._asdict() for e in v.embedding] for n, v in ss.items()},
        "candidates_padded": None if st is None else st.candidates,
        "lanes": None if st is None else st.lanes,
        "dynamics": config.dynamics,
        "settings": su.protocol.to_dict(),
        "objectives": objectives,
        "exact": {"validation": exact_val, "test": {"approaches": list(names), "summary": table_}},
        "timing_s": timing,
    }


#: The fitted next-object model beside ``params.json`` (``tune --next``), named by its
#: ``next_model`` key.
NEXT_MODEL_FILE = "next_model.json"


def params_json(values: dict, next_model: str | None = None) -> str:
    """``params.json``: the tuned parameters under the keys of a scenario's ``params``,
    and ``next_model``, the file of the fitted next-object model beside it, if any."""
    import json

    out: dict = {k: float(values[k]) for k in TUNED}
    if next_model is not None:
        out["next_model"] = next_model
    return json.dumps(out, indent=1, allow_nan=False) + "\n"


def history_csv(h: History) -> str:
    """``history.csv``: step, training and validation objective (what the run computed,
    the same for the same settings and seed; the wall time is in ``report.json``)."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["step", "train", "validation"])
    for step, tr, va in zip(h.step, h.train, h.validation):
        w.writerow([step] + ["" if not math.isfinite(x) else repr(float(x)) for x in (tr, va)])
    return buf.getvalue()


def search_record(config, found) -> dict:
    """``report.json``'s ``search``: the black-box method, its budget, population, seed
    and what it spent (``search.Search``)."""
    ss = config.search
    h = found.history
    return {
        "method": config.method,
        "algorithm": found.algorithm,
        "space": "eight parameters and the next-object residual" if config.next == "decision" else "eight parameters",
        "dimensions": len(TUNED) + (int(np.asarray(found.fit.best["residual"]).size) if "residual" in found.fit.best else 0),
        "population": int(ss.population),
        "budget": {"trajectory_evaluations": ss.evaluations, "seconds": ss.seconds},
        "sigma": ss.sigma,
        "residual_scale": ss.residual_scale,
        "seed": int(config.seed),
        "generations": h.generation[-1],
        "trajectory_evaluations": found.evaluations,
        "stopped_by": found.stopped_by,
        "best_generation": found.fit.best_step,
        "best_validation_objective": h.validation[h.generation.index(found.fit.best_step)],
        "seconds": round(found.fit.seconds, 3),
        "first_generation_seconds": round(found.fit.compile_seconds, 3),
        "seconds_at_generation": [round(x, 3) for x in h.seconds],
        "selection": "the lowest exact validation objective of the start and each generation's best by training "
        "objective (never the test data)",
    }


def search_csv(h) -> str:
    """``history.csv`` of a black-box search (``search.SearchHistory``): per generation,
    the exact trajectory evaluations so far, the best and mean training objective and the
    validation objective of the generation's best (the wall time is in ``report.json``)."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["generation", "evaluations", "train_best", "train_mean", "validation"])
    for row in zip(h.generation, h.evaluations, h.train_best, h.train_mean, h.validation):
        w.writerow(list(row[:2]) + ["" if not math.isfinite(x) else repr(float(x)) for x in row[2:]])
    return buf.getvalue()


#: The files ``jaxplace tune`` writes.
OUTPUT_FILES = ("params.json", "history.csv", "loss.png", "report.json", "next_model.json")


def output_files(res, loss_png: bytes) -> dict[str, str | bytes]:
    """The contents of every file ``jaxplace tune`` writes for a ``run.TuneResult``
    (``loss_png``: the figure)."""
    import json

    from jaxplace.evaluation.report import json_safe
    from jaxplace.formats import next_model

    report = json_safe({**res.record, "table1_markdown": res.table_markdown})
    files = {
        "params.json": params_json(res.values, None if res.next_model is None else NEXT_MODEL_FILE),
        "history.csv": history_csv(res.fit.history) if res.search is None else search_csv(res.search.history),
        "loss.png": loss_png,
        "report.json": json.dumps(report, indent=1, allow_nan=False) + "\n",
    }
    if res.next_model is not None:
        files[NEXT_MODEL_FILE] = next_model.dumps(res.next_model)
    return files


__all__ = [
    "objective_record",
    "record",
    "NEXT_MODEL_FILE",
    "search_csv",
    "search_record",
    "table","OUTPUT_FILES", "TUNED_LABEL", "TUNED_NAME", "history_csv", "output_files", "params_json", "summary"]
