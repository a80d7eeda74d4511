"""Gradient tuning against random search at equal cost, and how well the assistance
surrogate ranks parameter settings like the exact closed loop.

On the default tuning split of ``jaxplace tune`` (homes generated with seed 1000, 4
for training and 2 for validation, 96 trajectories):

1. **Gradient**: ``tune.fit`` on the assistance surrogate (streams built, compiled and
   fitted); its wall time ``T`` is the budget.
2. **Random settings** from ``tune.RANDOM_BOX`` (``--settings`` of them, at least 30):
   each is evaluated with the exact closed loop on the training split (the cost unit
   of random search, timed) and with the surrogate on the same trajectories.
   Random search at equal cost is the best (by the exact training objective) of the
   settings whose cumulative exact-evaluation time fits in ``T``.
3. Both winners (and SPEC's defaults) are evaluated exactly on the validation split
   and on held-out homes (the 8 built-in ones).
4. Rank correlation (Spearman) of surrogate and exact metric over the random settings,
   for the time until assistance, the distance travelled and the objective; a scatter
   plot.

    python experiments/tune_compare.py --out experiments/results/tune_compare
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--settings", type=int, default=32, help="random settings (default 32)")
    ap.add_argument("--trajectories", type=int, default=96)
    ap.add_argument("--test-trajectories", type=int, default=128)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="output folder (results JSON and the scatter plot)")
    args = ap.parse_args(argv)

    from jaxplace.evaluation import pipeline, surrogate, tune
    from jaxplace.formats.files import write_folder
    from jaxplace.plots.tuning import figure_png, scatter_figure

    config = tune.TuneConfig(trajectories=args.trajectories, seed=args.seed)
    config = config._replace(fit=config.fit._replace(steps=args.steps))
    lam = config.surrogate.travel_weight
    t0 = time.perf_counter()
    su = pipeline.setup(tune.generated_homes(args.seed), args.trajectories, args.seed)
    train, val = tune.env_splits(su)
    setup_s = time.perf_counter() - t0
    n_max = su.protocol.static.n_max

    # ---- 1. gradient run (its wall time is the budget)
    t0 = time.perf_counter()
    n_cand = surrogate.candidate_count(su.world, su.model, range(len(su.envs)))
    ss = {
        sp.name: surrogate.build_streams(
            su.protocol, su.world, su.model, sp.trajectories, args.seed, sp.env_index, num_candidates=n_cand
        )
        for sp in (train, val)
    }
    inp = {
        k: surrogate.inputs_of(v, su.model, config.temps, config.surrogate, su.protocol.planner, su.protocol.sim) for k, v in ss.items()
    }

    def loss(z, i):
        return surrogate.objective(tune.decode(z), i, kind="assistance", n_max=n_max).loss

    defaults = tune.default_values()
    res = tune.fit(loss, inp["train"], inp["validation"], tune.encode(defaults), config.fit)
    grad_s = time.perf_counter() - t0
    tuned = tune.host_values(tune.decode(res.best))
    print(f"gradient: {grad_s:.1f} s, best step {res.best_step}", flush=True)

    def exact(values, trajs, su_=su):
        m = tune.mean_metrics(tune.exact_metrics(values, su_.protocol, su_.world, su_.model, trajs, args.seed))
        m["objective"] = m["time_to_assist_s"] + lam * m["distance_travelled_m"]
        return m

    def sur(values):
        jv = {k: jnp.asarray(v, jnp.float32) for k, v in values.items()}
        o = surrogate.objective_jit(jv, inp["train"], kind="assistance", n_max=n_max)
        return {
            "time_to_assist_s": float(o.time_to_assist_s),
            "distance_travelled_m": float(o.travelled_m),
            "objective": float(o.loss),
        }

    # ---- 2. random settings: exact (timed) and surrogate on the training split
    rng = np.random.default_rng(12345 + args.seed)
    exact(defaults, train.trajectories)  # compile the closed loop once before timing
    points = []
    for i in range(args.settings):
        v = tune.random_values(rng)
        t = time.perf_counter()
        ex = exact(v, train.trajectories)
        cost = time.perf_counter() - t
        points.append({"values": v, "exact_train": ex, "surrogate_train": sur(v), "exact_seconds": round(cost, 3)})
        print(i, json.dumps({k: round(x, 3) for k, x in ex.items()}), f"{cost:.1f}s", flush=True)
    cum = np.cumsum([p["exact_seconds"] for p in points])
    within = int(np.searchsorted(cum, grad_s, side="right"))
    within = max(within, 1)
    best_i = int(np.argmin([p["exact_train"]["objective"] for p in points[:within]]))
    best_all = int(np.argmin([p["exact_train"]["objective"] for p in points]))

    # ---- 3. winners on the validation split and on held-out homes
    su_test = pipeline.setup(None, args.test_trajectories, args.seed)
    out = {}
    for name, v in (
        ("default", defaults),
        ("gradient", tuned),
        ("random_search_equal_cost", points[best_i]["values"]),
        ("random_search_all", points[best_all]["values"]),
    ):
        out[name] = {
            "values": v,
            "exact_train": exact(v, train.trajectories),
            "exact_validation": exact(v, val.trajectories),
            "exact_test": exact(v, su_test.trajectories, su_test),
            "surrogate_train": sur(v),
        }
        print(name, json.dumps({k: round(x, 3) for k, x in out[name]["exact_validation"].items()}), flush=True)

    # ---- 4. rank correlation
    corr = {}
    for m in ("time_to_assist_s", "distance_travelled_m", "objective"):
        s = [p["surrogate_train"][m] for p in points]
        e = [p["exact_train"][m] for p in points]
        rho, p = scipy.stats.spearmanr(s, e)
        tau, pt = scipy.stats.kendalltau(s, e)
        corr[m] = {"spearman": float(rho), "spearman_p": float(p), "kendall": float(tau), "kendall_p": float(pt)}
    s_tta = [p["surrogate_train"]["time_to_assist_s"] for p in points]
    e_tta = [p["exact_train"]["time_to_assist_s"] for p in points]
    hl = {
        "SPEC defaults": (
            out["default"]["surrogate_train"]["time_to_assist_s"],
            out["default"]["exact_train"]["time_to_assist_s"],
        ),
        "gradient-tuned": (
            out["gradient"]["surrogate_train"]["time_to_assist_s"],
            out["gradient"]["exact_train"]["time_to_assist_s"],
        ),
    }
    fig = scatter_figure(
        s_tta,
        e_tta,
        f"{len(points)} random settings, training split: Spearman {corr['time_to_assist_s']['spearman']:.2f}",
        "surrogate time until assistance [s]",
        "exact closed-loop time until assistance [s]",
        hl,
    )
    record = {
        "device": str(jax.devices()[0]),
        "seed": args.seed,
        "splits": {sp.name: list(sp.envs) for sp in (train, val)},
        "trajectories": {sp.name: int(len(sp.trajectories.env)) for sp in (train, val)},
        "test": {"environments": [e.name for e in su_test.envs], "trajectories": args.test_trajectories},
        "travel_weight": lam,
        "setup_s": round(setup_s, 3),
        "gradient": {
            "seconds": round(grad_s, 3),
            "steps_run": res.history.step[-1],
            "best_step": res.best_step,
            "first_step_seconds": round(res.compile_seconds, 3),
            "history": res.history._asdict(),
        },
        "random_search": {
            "box": tune.RANDOM_BOX,
            "evaluations_within_budget": within,
            "seconds_within_budget": round(float(cum[within - 1]), 3),
            "mean_exact_evaluation_s": round(float(np.mean([p["exact_seconds"] for p in points])), 3),
            "best_within_budget": best_i,
            "best_of_all": best_all,
        },
        "winners": out,
        "rank_correlation": corr,
        "points": points,
    }
    from jaxplace.evaluation.report import json_safe

    write_folder(
        args.out,
        {"tune_compare.json": json.dumps(json_safe(record), indent=1) + "\n", "surrogate_rank.png": figure_png(fig)},
    )
    print(json.dumps(corr, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
