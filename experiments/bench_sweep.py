"""Benchmark: a grid of dynamic settings as one vmapped program against the same
combinations run one after another.

A grid of ``robot_speed`` (a ``SimParams`` leaf) x ``eps_t`` (a planner ``Params``
leaf), 16 combinations by default, on the same trajectories, in one process:

* **vmapped**: ``evaluation.sweep.run_group``, what ``jaxplace sweep`` runs: every
  combination inside one compiled closed loop (``jax.vmap`` over the settings),
  ``--chunk`` (combination, trajectory) pairs per call;
* **one after another**: ``sim.driver.simulate`` once per combination (what running
  ``jaxplace evaluate --set ...`` per combination computes), every trajectory of a
  combination in one call. Every combination has the same static settings, so this
  compiles once too.

Each is run ``--repeat`` times; the first run includes compilation, later ones do
not. Reports seconds, trajectory-steps per second (combinations x trajectories x
steps, every approach stepped in each) and the ratio, and checks that both give the
same metrics. Runs on whatever ``jax.devices()[0]`` is. A benchmark, not a test.

Usage::

    python experiments/bench_sweep.py --out experiments/results/bench_sweep_cpu.json      # CPU, small
    python experiments/bench_sweep.py --envs home_0,home_1,home_2,home_3,home_4,home_5,home_6,home_7 \\
        --trajectories 1024 --max-time 600 --chunk 16384 --out experiments/results/bench_sweep_h100.json   # GPU
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from machine import load_average, record


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", default="home_0,home_1", help="--envs spec (default: two built-in homes)")
    p.add_argument("--trajectories", type=int, default=32, help="trajectories (shared by every combination)")
    p.add_argument("--max-time", type=float, default=120.0, help="s per trajectory")
    p.add_argument("--speeds", default="0.4,0.6,0.8,1.0", help="robot_speed values")
    p.add_argument("--eps-t", default="0.05,0.1,0.2,0.4", help="eps_t values")
    p.add_argument("--chunk", type=int, default=None, help="pairs per vmapped call (default: all in one call)")
    p.add_argument("--repeat", type=int, default=2, help="runs of each (the 2nd and later: compiled)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the record as JSON here")
    args = p.parse_args(argv)

    import numpy as np

    from jaxplace.evaluation import inputs, pipeline, sweep
    from jaxplace.sim import settings as settings_mod
    from jaxplace.sim.driver import simulate
    from jaxplace.sim.dynamics import KINEMATIC
    from jaxplace.sim.metrics import METRICS
    from jaxplace.sim.policies import APPROACHES

    machine = record()
    speeds = [float(x) for x in args.speeds.split(",")]
    eps_t = [float(x) for x in args.eps_t.split(",")]
    combos = [{"robot_speed": v, "eps_t": e} for v in speeds for e in eps_t]
    fixed = {"max_time": args.max_time}
    envs, labels = inputs.environments(args.envs)
    res = min(e.resolution for e in envs)
    protocols = [settings_mod.protocol({**fixed, **c}, resolution=res) for c in combos]
    t0 = time.perf_counter()
    su = pipeline.setup(list(zip(envs, labels)), args.trajectories, args.seed, protocol=protocols[0])
    t_setup = time.perf_counter() - t0
    n, g = len(su.trajectories.env), len(combos)
    chunk = args.chunk or g * n

    def vmapped():
        out = {m: np.empty((g, n, len(APPROACHES)), np.float32) for m in METRICS}
        for block, metrics in sweep.run_group(
            protocols, su.world, su.trajectories, APPROACHES, su.model, seed=args.seed, dynamics=KINEMATIC, chunk=chunk
        ):
            for m in METRICS:
                out[m][block] = metrics[m]
        return out

    def sequential():
        out = {m: np.empty((g, n, len(APPROACHES)), np.float32) for m in METRICS}
        for i, proto in enumerate(protocols):
            r = simulate(proto, su.world, su.trajectories, APPROACHES, su.model, seed=args.seed, chunk=n)
            for m in METRICS:
                out[m][i] = getattr(r.metrics, m)
        return out

    runs = {"vmapped": [], "one_after_another": []}
    results = {}
    for _ in range(args.repeat):
        for name, fn in (("vmapped", vmapped), ("one_after_another", sequential)):
            t = time.perf_counter()
            results[name] = fn()
            runs[name].append(round(time.perf_counter() - t, 3))
    worst = 0.0
    for m in METRICS:
        a, b = results["vmapped"][m], results["one_after_another"][m]
        ok = np.isfinite(a) & np.isfinite(b)
        assert np.array_equal(np.isfinite(a), np.isfinite(b)), m
        worst = max(worst, float(np.max(np.abs(a[ok] - b[ok]) / np.maximum(np.abs(b[ok]), 1e-6), initial=0.0)))
    steps = g * n * protocols[0].static.num_steps
    last = {k: v[-1] for k, v in runs.items()}
    rec = {
        **machine,
        "load_average_at_end": load_average(),
        "envs": [e.name for e in envs],
        "combinations": g,
        "grid": {"robot_speed": speeds, "eps_t": eps_t},
        "trajectories": n,
        "steps_per_trajectory": protocols[0].static.num_steps,
        "approaches": len(APPROACHES),
        "chunk_vmapped": chunk,
        "chunk_one_after_another": n,
        "seconds": {"setup": round(t_setup, 3), **runs},
        "trajectory_steps_per_s_last_run": {k: round(steps / v) for k, v in last.items()},
        "speedup_last_run": round(last["one_after_another"] / last["vmapped"], 3),
        "speedup_first_run": round(runs["one_after_another"][0] / runs["vmapped"][0], 3),
        "max_relative_difference": worst,
    }
    print("| | runs [s] (first incl. compilation) | trajectory-steps/s, last run |\n|---|---|---|")
    for k in runs:
        print(f"| {k} | {', '.join(map(str, runs[k]))} | {rec['trajectory_steps_per_s_last_run'][k]:,} |")
    print(
        f"\n{g} combinations x {n} trajectories x {protocols[0].static.num_steps} steps x {len(APPROACHES)} approaches "
        f"on {rec['device']}: vmapped {rec['speedup_last_run']}x the one-after-another speed (last run), "
        f"{rec['speedup_first_run']}x with compilation; largest relative difference of a metric {worst:.2g}"
    )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rec, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
