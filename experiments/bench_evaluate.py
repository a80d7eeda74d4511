"""Benchmark: the closed-loop evaluation.

Times the default evaluation exactly as ``jaxplace evaluate`` runs it (8 built-in
homes, 540 trajectories, 6 approaches, 600 s horizon, everything from a fresh
process, compilation included), stage by stage as ``evaluation.pipeline.setup`` runs
and times them: setup (training data, I), world tables (all-pairs distance tables,
planner fields), Q-learning values, trajectories; then the simulation (first call
includes compilation). A benchmark, not a test.

Usage::

    python experiments/bench_evaluate.py                 # default evaluation, CPU
    python experiments/bench_evaluate.py --trajectories 100000 --chunk 100000 --repeat 2   # GPU
    python experiments/bench_evaluate.py --trajectories 100000 --stage-runs 2 --repeat 0   # the stages only

``--repeat 2`` runs the simulation a second time on the same trajectories, so the
second figure excludes compilation; ``--repeat 0`` runs none. ``--stage-runs 2`` runs
the stages before the simulation a second time in the same process (with the
evaluation's in-process memo of world tables emptied first): its figures are
what the stages' compiled programs and host work cost without compilation (the cost
of a run whose programs come from the persistent compilation cache, less the cache's
loading). Prints a Markdown table; ``--out`` writes JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from machine import load_average, record


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trajectories", type=int, default=540)
    p.add_argument("--chunk", type=int, default=128, help="trajectories per compiled call (over all homes)")
    p.add_argument("--repeat", type=int, default=1, help="simulation runs (the 2nd and later: compiled; 0: none)")
    p.add_argument("--stage-runs", type=int, default=1, help="runs of the stages before the simulation (2nd: compiled)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    t_start = time.perf_counter()
    import jax  # noqa: F401  (its import counts as "import", as pipeline.setup would import it)
    import numpy as np

    from jaxplace.evaluation import pipeline
    from jaxplace.sim.driver import simulate
    from jaxplace.sim.metrics import METRICS

    t_import = time.perf_counter()
    machine = record()
    stage_runs = []
    for _ in range(max(args.stage_runs, 1)):
        if hasattr(pipeline, "TABLES"):  # the in-process memo of world tables and baselines: measure them
            pipeline.TABLES.clear()
        t0, c0 = time.perf_counter(), time.process_time()
        su = pipeline.setup(None, args.trajectories, args.seed)
        total = round(time.perf_counter() - t0, 3)
        stage_runs.append({**su.timing_s, "total": total, "total_cpu": round(time.process_time() - c0, 3)})
    t_traj = t_import + stage_runs[0]["total"]
    protocol, world, traj = su.protocol, su.world, su.trajectories
    sims = []
    result = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = simulate(protocol, world, traj, model=su.model, seed=args.seed, chunk=args.chunk)
        sims.append(time.perf_counter() - t0)
    t_end = time.perf_counter()
    steps = args.trajectories * protocol.static.num_steps
    rec = {
        **machine,
        "load_average_at_end": load_average(),
        "trajectories": args.trajectories,
        "chunk": args.chunk,
        "approaches": 6,
        "steps_per_trajectory": protocol.static.num_steps,
        "world": {
            "shape": list(np.asarray(world.free).shape[1:]),
            "free_cells": [int(x) for x in np.asarray(world.free).sum(axis=(1, 2))],
            "objects": int(np.asarray(world.obj_valid).shape[1]),
        },
        "seconds": {
            "import": round(t_import - t_start, 2),
            "setup": stage_runs[0]["setup"],
            "world_tables": stage_runs[0]["world"],
            "qlearning_values": stage_runs[0]["qlearning"],
            "trajectories": stage_runs[0]["trajectories"],
            "before_simulation": round(t_traj - t_import, 2),
            "stage_runs": stage_runs,
            "simulation_runs": [round(s, 2) for s in sims],
            "total_first_run": round(t_traj - t_start + (sims[0] if sims else 0.0), 2),
            "total_process": round(t_end - t_start, 2),
        },
    }
    if sims:
        rec["trajectory_steps_per_s_last_run"] = round(steps / sims[-1])
        rec["mean_metrics"] = {
            m: np.nanmean(np.asarray(getattr(result.metrics, m)), axis=0).round(3).tolist() for m in METRICS
        }
    s = rec["seconds"]
    runs = "".join(f" run {i + 1} |" for i in range(len(stage_runs)))
    print(f"| stage |{runs}\n|---|" + "---|" * len(stage_runs))
    print(f"| import | {s['import']} |")
    for k, label in (("setup", "setup"), ("world", "world_tables"), ("qlearning", "qlearning_values")):
        print(f"| {label} |" + "".join(f" {r[k]} |" for r in stage_runs))
    print("| trajectories |" + "".join(f" {r['trajectories']} |" for r in stage_runs))
    print("| before the simulation |" + "".join(f" {r['total']} |" for r in stage_runs))
    print("| ... its CPU time (all threads) |" + "".join(f" {r['total_cpu']} |" for r in stage_runs))
    for i, x in enumerate(s["simulation_runs"]):
        print(f"| simulation run {i + 1}{' (incl. compilation)' if i == 0 else ''} | {x} |")
    print(f"| **total, first run** | **{s['total_first_run']}** |")
    if sims:
        print(
            f"\n{args.trajectories} trajectories x {protocol.static.num_steps} steps x 6 approaches on "
            f"{rec['device']}: {rec['trajectory_steps_per_s_last_run']:,} trajectory-steps/s (last run)"
        )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rec, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
