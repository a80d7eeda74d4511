"""The exact validation objective against cost for the gradient, CMA-ES and random
search (issue 24, item 3), in both spaces, on MIT subject 1 (``tune --trajectories real``:
days 1-5 of the first week train, days 6-7 validate, the second week tests).

Spaces: ``eight`` (the eight parameters, SPEC's ``T``: ``--next none``) and ``full``
(the eight and the next-object residual, ``--next decision``). In each:

1. **Gradient** (``tune.fit`` on the assistance surrogate, ``--steps`` at most, early
   stopping as ``jaxplace tune``): its cost is the wall time of building the streams
   (once, the same for both spaces) plus that of the fit. After each of its validation steps its incumbent (the best by the
   surrogate's validation objective) is recorded; afterwards every incumbent is scored by
   the exact closed loop on the validation days (measurement, not charged to it).
2. **Random search** and **CMA-ES** (``tune --method random|cmaes``) with the gradient's
   wall time as their budget of seconds, ``--population`` candidates per generation, each
   scored by the exact closed loop on the training days (one batched call per
   generation); the incumbent after each generation is the one of lowest exact
   validation objective.
3. Every method's final setting (and the start, SPEC's parameters with SPEC's ``T`` or
   the counted model) scored exactly on the test week, in one batched call per space.

Cost in exact trajectory evaluations: counted for the searches; for the gradient, its
seconds times the searches' rate of trajectory evaluations per second in the same run
(its equivalent). Objective: time until assistance + 0.01 s/m x distance travelled.

    python experiments/bench_blackbox.py --out experiments/results/bench_blackbox_cpu.json
    python experiments/bench_blackbox.py --figure docs/blackbox_curves.png --from experiments/results/bench_blackbox_cpu.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def exact_of(run, config, data, zs: list[dict], counted, split: str) -> np.ndarray:
    """The exact objective of settings ``zs`` (each ``TUNED`` keys and maybe "residual")
    on a split ("validation" or "test"), one batched call."""
    from jaxplace.evaluation import tune
    from jaxplace.evaluation.tune.population import exact_objective, population_metrics

    su = data.setup
    stack = {k: np.stack([np.asarray(z[k], np.float32) for z in zs]) for k in zs[0]}
    values = tune.decode({k: v for k, v in stack.items() if k != "residual"})
    trajs = data.validation.trajectories if split == "validation" else data.test.trajectories
    model = su.model._replace(next=counted) if config.next == "counted" else su.model
    m = population_metrics(
        values, su.protocol, su.world, model, trajs, int(config.seed), residual=stack.get("residual")
    )
    return exact_objective(m, config.surrogate.travel_weight), m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spaces", default="eight,full")
    ap.add_argument("--population", type=int, default=8)
    ap.add_argument("--steps", type=int, default=100, help="gradient steps at most (default 100, as tune)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the results (JSON) here")
    ap.add_argument("--figure", default=None, help="draw the learning curves (PNG) from --from")
    ap.add_argument("--from", dest="source", default=None, help="a results JSON to draw")
    args = ap.parse_args(argv)
    if args.figure:
        from jaxplace.formats.files import write_file
        from jaxplace.plots.tuning import figure_png, learning_curves_figure

        rec = json.loads(open(args.source).read())
        write_file(args.figure, figure_png(learning_curves_figure(rec)), parents=True)
        return 0

    import machine

    from jaxplace.evaluation import tune
    from jaxplace.evaluation.tune import run
    from jaxplace.formats.files import write_file

    out = {"machine": machine.record(), "seed": args.seed, "population": args.population, "steps": args.steps}
    base = tune.TuneConfig(trajectories="real", seed=args.seed)
    base = base._replace(fit=base.fit._replace(steps=args.steps))
    t0 = time.perf_counter()
    data = run.prepare(base, print)
    counted = run.counted_model(base, data)
    out["setup_s"] = round(time.perf_counter() - t0, 3)
    out["splits"] = {sp.name: sp.description for sp in (data.train, data.validation)}
    out["test"] = data.test.trajectory_source
    sizes = {sp.name: int(np.asarray(sp.trajectories.env).shape[0]) for sp in (data.train, data.validation)}
    out["trajectories"] = {**sizes, "test": int(np.asarray(data.test.trajectories.env).shape[0])}
    out["spaces"] = {}
    z0 = tune.encode(tune.default_values(float(data.setup.envs[0].resolution)))
    t0 = time.perf_counter()
    st = run.streams(base, data, print)  # the same for both spaces; charged to the gradient in each
    streams_s = time.perf_counter() - t0
    for space in args.spaces.split(","):
        nxt = "none" if space == "eight" else "decision"
        config = base._replace(next=nxt)
        start = dict(z0) if nxt == "none" else {**z0, "residual": counted.residual}
        res = {}
        # ---- 1. gradient
        print(f"== {space}: gradient", flush=True)
        t0 = time.perf_counter() - streams_s  # the gradient's clock starts with building its streams
        marks = []  # (seconds since t0, step, incumbent)

        def note(state, marks=marks, t0=t0):
            marks.append((time.perf_counter() - t0, state.step, state.best_step, dict(state.best)))

        f = run.fit_method(nxt, config, data, st, counted, checkpoint=note)
        grad_s = time.perf_counter() - t0
        marks.append((grad_s, f.history.step[-1], f.best_step, {k: np.asarray(v) for k, v in f.best.items()}))
        distinct = {}
        for _, _, b, z in marks:
            distinct.setdefault(b, z)
        steps = sorted(distinct)
        vals, _ = exact_of(run, config, data, [distinct[b] for b in steps], counted, "validation")
        by_step = dict(zip(steps, (float(v) for v in vals)))
        res["gradient"] = {
            "seconds": round(grad_s, 3),
            "streams_seconds": round(streams_s, 3),
            "first_step_seconds": round(f.compile_seconds, 3),
            "steps_run": f.history.step[-1],
            "best_step": f.best_step,
            "curve": [
                {"seconds": round(s, 3), "step": k, "best_step": b, "validation": by_step[b]} for s, k, b, _ in marks
            ],
            "final_validation": by_step[f.best_step],
        }
        print(json.dumps({k: v for k, v in res["gradient"].items() if k != "curve"}), flush=True)
        bests = {"start": start, "gradient": {k: np.asarray(v) for k, v in f.best.items()}}
        # ---- 2. black-box searches at the gradient's wall time
        for method in ("random", "cmaes"):
            print(f"== {space}: {method} for {grad_s:.0f} s", flush=True)
            ss = tune.SearchSettings(population=args.population, evaluations=None, seconds=grad_s)
            cm = config._replace(method=method, search=ss)
            found = run.search_method(cm, data, counted)
            h = found.history
            inc = np.minimum.accumulate(np.asarray(h.validation))
            res[method] = {
                "algorithm": found.algorithm,
                "seconds": round(found.fit.seconds, 3),
                "first_generation_seconds": round(found.fit.compile_seconds, 3),
                "generations": h.generation[-1],
                "trajectory_evaluations": found.evaluations,
                "best_generation": found.fit.best_step,
                "curve": [
                    {"seconds": round(s, 3), "evaluations": e, "train_best": tb, "validation": v, "incumbent": float(i)}
                    for s, e, tb, v, i in zip(h.seconds, h.evaluations, h.train_best, h.validation, inc)
                ],
                "final_validation": float(inc[-1]),
            }
            # trajectory evaluations per second after the first (compiling) generation
            if h.generation[-1] >= 2:
                res[method]["evaluations_per_second"] = (h.evaluations[-1] - h.evaluations[1]) / (
                    h.seconds[-1] - h.seconds[1]
                )
            print(json.dumps({k: v for k, v in res[method].items() if k != "curve"}), flush=True)
            bests[method] = {k: np.asarray(v) for k, v in found.fit.best.items()}
        rates = [res[m]["evaluations_per_second"] for m in ("random", "cmaes") if "evaluations_per_second" in res[m]]
        if rates:
            rate = float(np.mean(rates))
            res["gradient"]["evaluations_equivalent"] = round(grad_s * rate, 1)
            for p in res["gradient"]["curve"]:
                p["evaluations_equivalent"] = round(p["seconds"] * rate, 1)
        # ---- 3. the final settings on the test week
        names = list(bests)
        test, m = exact_of(run, config, data, [bests[n] for n in names], counted, "test")
        tta = np.asarray(m.time_to_assist_s)[..., 0]
        travel = np.asarray(m.distance_travelled_m)[..., 0]
        res["test"] = {
            n: {
                "objective": float(test[i]),
                "time_to_assist_s": float(np.nanmean(tta[i])),
                "distance_travelled_m": float(np.mean(travel[i])),
            }
            for i, n in enumerate(names)
        }
        res["start_validation"] = float(exact_of(run, config, data, [start], counted, "validation")[0][0])
        print(json.dumps(res["test"]), flush=True)
        out["spaces"][space] = res
        if args.out:  # each finished space kept
            from jaxplace.evaluation.report import json_safe

            write_file(args.out, json.dumps(json_safe(out), indent=1) + "\n", parents=True)
    out["machine"]["load_average_at_end"] = [round(x, 2) for x in __import__("os").getloadavg()]
    if args.out:
        from jaxplace.evaluation.report import json_safe

        write_file(args.out, json.dumps(json_safe(out), indent=1) + "\n", parents=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
