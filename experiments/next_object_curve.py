"""The next-object models against the number of training days on the real home, with
``--next best``'s fallback, and a figure of the learned against the counted transitions.

MIT subject 1 (``jaxplace tune --trajectories real``): for each count ``d`` of
training days (``--days``; the last ``d`` of the first week's five training days,
``TuneConfig.train_days``; the validation days 6-7 stay the same), every method of
``tune --next`` (``none``, ``counted``, ``predicted``, ``decision``) is fitted on the
training days (``--steps`` optimiser steps for the eight parameters, early-stopped on
the validation days, as ``jaxplace tune``), scored by the exact closed loop on the
validation days (what ``--next best`` chooses by: time until assistance plus
``travel_weight`` times the distance travelled) and on the second week (158
trajectories, data not used for fitting); ``best`` is the method the validation
days choose. SPEC's jaxplace (SPEC's parameters and ``T``), Predictive and Follower on
the second week are the references. For each method at the largest ``d``: the exact
Table I on the second week (all approaches, comfort, paired t-tests), and top-1 /
top-3 of the exact planner's ``bel^1`` over the second week's planner updates
(``surrogate.exact_prediction``), also for the ``params.json`` files of ``--accuracy``.

Writes into ``--out``: ``curve.json`` (every number, the settings, the machine) and
``curve.md`` (the tables); and ``--figure``: the transition matrices (SPEC's
class-level ``T``, counted, prediction-fitted, decision-fitted) at the largest ``d``
and the decision-fitted model's logit change from the counted one
(``plots.next_object``).

    python experiments/next_object_curve.py --out experiments/results/next_object_curve \\
        --figure experiments/figures/next_object_transitions.png
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--days", default="1,2,4,5", help="training-day counts (default 1,2,4,5)")
    ap.add_argument("--steps", type=int, default=10, help="optimiser steps of each fit (default 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="output folder (curve.json, curve.md)")
    ap.add_argument("--figure", default=None, help="the transitions figure (PNG)")
    ap.add_argument(
        "--accuracy", nargs="*", default=[], metavar="PARAMS",
        help="params.json files of jaxplace tune (with their next_model) whose top-1 / top-3 on the second week to add",
    )
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp

    from jaxplace.core.interaction import class_level_base
    from jaxplace.core.next_object import first_order
    from jaxplace.evaluation import provenance, surrogate
    from jaxplace.evaluation.tune import TuneConfig, decode, default_values, host_values, predict, report, run
    from jaxplace.evaluation.tune.config import week_splits
    from jaxplace.formats.files import write_file, write_folder

    say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    mach = machine.record()
    days = [int(x) for x in args.days.split(",")]
    config = TuneConfig(trajectories="real", next="best", seed=args.seed)
    config = config._replace(fit=config.fit._replace(steps=args.steps))
    lam = config.surrogate.travel_weight
    t0 = time.perf_counter()
    data = run.prepare(config, say)
    su, seed = data.setup, int(args.seed)
    k = su.envs[0].num_objects
    defaults = default_values(float(su.envs[0].resolution))
    n_max = su.protocol.static.n_max

    def exact(values, model, trajectories, approaches=("jaxplace",)):
        return run.exact_metrics(values, su.protocol, su.world, model, trajectories, seed, approaches, config.chunk)

    def scored(result) -> dict:
        m = run.mean_metrics(result)
        m["objective"] = m["time_to_assist_s"] + lam * m["distance_travelled_m"]
        return m

    say("the references on the second week (SPEC's parameters and T, every approach)")
    approaches = tuple(config.approaches)
    base = exact(defaults, su.model, su.trajectories, approaches)
    spec_val = scored(exact(defaults, su.model, data.validation.trajectories))
    references = {a: run.mean_metrics(base, i) for i, a in enumerate(approaches)}
    tta = {a: np.asarray(base.metrics.time_to_assist_s)[:, i] for i, a in enumerate(approaches)}

    def paired(x, ref):
        from jaxplace.evaluation.stats import paired_ttest

        tt = paired_ttest(x, tta[ref])
        return {"t": tt.t, "p": tt.p, "mean_diff": tt.mean_diff, "pairs": tt.n}

    curve, last = [], None
    for d in days:
        t_d = time.perf_counter()
        train, val = week_splits(su, seed, d)
        data_d = data._replace(train=train, validation=val)
        cfg = config._replace(train_days=d)
        st = run.streams(cfg, data_d, say)
        models, predicted = run.next_models(cfg, data_d, say)
        fits = {}
        same = all(
            np.array_equal(np.asarray(getattr(models["predicted"], t)), np.asarray(getattr(models["counted"], t)))
            for t in ("residual", "second", "clock")
        )
        for method in run.BEST_OF:
            if method == "predicted" and same:  # the prediction fit kept its start: the same fit, to the float
                fits[method] = fits["counted"]
                continue
            say(f"{d} training days: --next {method} ({args.steps} steps)")
            fits[method] = run.fit_method(method, cfg, data_d, st, models[method])
        scored_fits = {m: f for m, f in fits.items() if not (m == "predicted" and same)}
        chosen, choice = run.choose_method(cfg, data_d, scored_fits, models, say)
        if same:  # the same setting and model as counted: the same exact scores (and min keeps counted, listed first)
            choice["validation"]["predicted"] = choice["validation"]["counted"]
        entry = {
            "train_days": d,
            "train": train.description,
            "train_trajectories": int(np.asarray(train.trajectories.env).shape[0]),
            "prediction_fit": predict.record(predicted),
            "predicted_is_counted": bool(same),
            "validation": choice["validation"],
            "validation_spec": spec_val,
            "best": chosen,
            "why": choice["why"],
            "test": {},
            "fit": {m: {"best_step": f.best_step, "steps_run": f.history.step[-1], "seconds": round(f.seconds, 3)} for m, f in fits.items()},
        }
        tuned = {}
        for method, f in fits.items():
            if method == "predicted" and same:
                entry["test"][method], tuned[method] = entry["test"]["counted"], tuned["counted"]
                continue
            values = host_values(decode(f.best))
            nxt = run.with_next({}, f.best, models[method]).get("next")
            model = su.model if nxt is None else su.model._replace(next=nxt)
            res = exact(values, model, su.trajectories)
            x = np.asarray(res.metrics.time_to_assist_s)[:, 0]
            entry["test"][method] = {
                **scored(res),
                "against_spec": paired(x, "jaxplace"),
                "against_predictive": paired(x, "predictive"),
                "against_follower": paired(x, "follower"),
            }
            tuned[method] = (values, nxt, model, res)
        entry["test"]["best"] = entry["test"][chosen]
        entry["seconds"] = round(time.perf_counter() - t_d, 1)
        curve.append(entry)
        say(json.dumps({"days": d, "best": chosen, **{m: round(v["time_to_assist_s"], 3) for m, v in entry["test"].items()}}))
        last = (d, models, fits, tuned)

    # ---- at the largest d: Table I per method, top-1 / top-3 on the second week, the figure
    d, models, fits, tuned = last
    say("top-1 / top-3 of bel^1 over the second week's planner updates")
    n_cand = surrogate.candidate_count(su.world, su.model, range(len(su.envs)))
    week2 = surrogate.build_streams(su.protocol, su.world, su.model, su.trajectories, seed, (0,), num_candidates=n_cand, dims=config.dims, lanes=1)
    inp = surrogate.inputs_of(week2, su.model, config.temps, config.surrogate, su.protocol.planner, su.protocol.sim)

    def accuracy(values, nxt) -> dict:
        jv = {kk: jnp.asarray(v, jnp.float32) for kk, v in values.items()}
        if nxt is not None:
            jv["next"] = nxt
        nll, top1, top3 = surrogate.exact_prediction_jit(jv, inp, n_max=n_max)
        return {"top1": float(top1), "top3": float(top3), "nll": float(nll)}

    tables, acc = {}, {"spec": accuracy(defaults, None)}
    names = (report.TUNED_NAME, *approaches)
    for method, (values, nxt, _model, res) in tuned.items():
        merged = jax.tree_util.tree_map(lambda a, b: np.concatenate([b, a], axis=1) if np.ndim(a) == 2 else a, base, res)
        summ = report.summary(merged, names)
        tables[method] = {"summary": summ, "markdown": report.table(summ, names, su, seed)}
        acc[method] = accuracy(values, nxt)

    from jaxplace.evaluation import inputs

    for path in args.accuracy:
        values, f = inputs.params_with_model(path)
        nxt = None if f is None else inputs.next_model_for(f, su.envs, int(np.asarray(su.world.obj_class).shape[-1]))
        acc[path] = {**accuracy({**defaults, **values}, nxt), "method": None if f is None else f.header["fit"].get("method")}

    record = {
        **provenance.header("experiments/next_object_curve.py"),
        "machine": mach,
        "settings": {"days": days, "steps": args.steps, "seed": seed, "travel_weight": lam, "next_strength": config.next_strength,
                     "next_penalty": config.next_penalty, "fit": config.fit._asdict(), "prediction_fit": predict.PREDICT_FIT._asdict()},
        "test": su.trajectory_source,
        "references_test": references,
        "curve": curve,
        "largest": {"train_days": d, "table1": tables, "accuracy": acc},
        "seconds": round(time.perf_counter() - t0, 1),
        "load_average_at_end": [round(x, 2) for x in os.getloadavg()],
    }
    md = markdown(record)
    write_folder(args.out, {"curve.json": json.dumps(json_safe(record), indent=1) + "\n", "curve.md": md})
    if args.figure:
        from jaxplace.plots.next_object import transitions_png

        icls = jnp.asarray(su.envs[0].obj_class, jnp.int32)
        t0_, pairs = class_level_base(jnp.asarray(su.interaction, jnp.float32), icls, jnp.ones(k, bool))

        def rows(nxt):
            return np.asarray(first_order(nxt, t0_, pairs)) if nxt is not None else np.asarray(t0_)

        cut = lambda nxt: None if nxt is None else nxt._replace(residual=nxt.residual[:k, :k])  # noqa: E731
        mats = {
            "SPEC's class-level T": rows(None),
            "counted": rows(cut(models["counted"])),
            "prediction-fitted": rows(cut(models["predicted"])),
            "decision-fitted": rows(cut(tuned["decision"][1])),
        }
        png = transitions_png(mats, su.envs[0].obj_class, difference=("decision-fitted", "counted"),
                              title=f"mitlab1: first-order next-object rows, {d} training days ({args.steps} steps)")
        write_file(args.figure, png)
    print(md)
    return 0


def json_safe(x):
    from jaxplace.evaluation.report import json_safe as safe

    return safe(x)


def markdown(r: dict) -> str:
    ref = r["references_test"]
    out = [
        f"Learning curve on mitlab1 (seed {r['settings']['seed']}, {r['settings']['steps']} optimiser steps per fit; "
        f"second week: SPEC's jaxplace {ref['jaxplace']['time_to_assist_s']:.2f} s, Predictive "
        f"{ref['predictive']['time_to_assist_s']:.2f} s, Follower {ref['follower']['time_to_assist_s']:.2f} s)",
        "",
        "| training days | none | counted | predicted | decision | best (its choice) | best's validation objective against none's |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in r["curve"]:
        t = e["test"]
        cells = [f"{t[m]['time_to_assist_s']:.2f} s / {t[m]['distance_travelled_m']:.1f} m" for m in ("none", "counted", "predicted", "decision")]
        v = e["validation"]
        out.append(
            f"| {e['train_days']} | " + " | ".join(cells) + f" | {t['best']['time_to_assist_s']:.2f} s ({e['best']}) | "
            f"{v[e['best']]['objective']:.3f} vs {v['none']['objective']:.3f} |"
        )
    out += ["", "Top-1 / top-3 of bel^1 on the second week (largest training-day count):", ""]
    for m, a in r["largest"]["accuracy"].items():
        out.append(f"- {m}: top-1 {100 * a['top1']:.1f} %, top-3 {100 * a['top3']:.1f} %, NLL {a['nll']:.2f}")
    for m, tb in r["largest"]["table1"].items():
        out += ["", f"Table I, --next {m}:", "", tb["markdown"]]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
