"""Benchmark: the closed-loop evaluation.

Times the default evaluation exactly as ``jaxplace evaluate`` runs it (8 built-in
homes, 540 trajectories, 6 approaches, 600 s horizon, everything from a fresh
process, compilation included), stage by stage: setup (training data, I), world
(Q-learning values, all-pairs distance tables, planner fields), trajectories,
simulation (first call includes compilation). A benchmark, not a test.

Usage::

    python experiments/bench_evaluate.py                 # default evaluation, CPU
    python experiments/bench_evaluate.py --trajectories 100000 --chunk 100000 --repeat 2   # GPU

``--repeat 2`` runs the simulation a second time on the same trajectories, so the
second figure excludes compilation. Prints a Markdown table; ``--out`` writes JSON.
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
    p.add_argument("--repeat", type=int, default=1, help="simulation runs (the 2nd and later: compiled)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    t_start = time.perf_counter()
    import jax
    import numpy as np

    from jaxplace.core.interaction import learn_interaction
    from jaxplace.core.planner import make_model
    from jaxplace.evaluation import inputs
    from jaxplace.sim import qlearning, routines, sampling
    from jaxplace.sim.driver import simulate
    from jaxplace.sim.metrics import METRICS
    from jaxplace.sim.world import build_world, host_tables, with_goal_values

    t_import = time.perf_counter()
    machine = record()
    envs, _ = inputs.environments(None)
    protocol = inputs.protocol(None, envs)
    training = routines.training_sequences(args.seed)
    model = make_model(learn_interaction(training))
    t_setup = time.perf_counter()
    world, info = build_world(envs, field_config=protocol.fields)
    jax.block_until_ready(world)
    tables = [host_tables(world, e) for e in range(len(envs))]
    t_world = time.perf_counter()
    qms = qlearning.learn_all(envs, world, training, args.seed, protocol.sampling)
    world = with_goal_values(world, [q.values for q in qms], [q.log_prior for q in qms])
    t_q = time.perf_counter()
    traj = sampling.make_trajectories(
        envs, args.trajectories, args.seed, protocol.sampling, protocol.max_time, tables=tables
    )
    t_traj = time.perf_counter()
    sims = []
    result = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = simulate(protocol, world, traj, model=model, seed=args.seed, chunk=args.chunk)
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
        "world": {"shape": list(info.shape), "free_cells": list(info.free_cells), "objects": info.num_objects},
        "seconds": {
            "import": round(t_import - t_start, 2),
            "setup": round(t_setup - t_import, 2),
            "world_tables": round(t_world - t_setup, 2),
            "qlearning_values": round(t_q - t_world, 2),
            "trajectories": round(t_traj - t_q, 2),
            "simulation_runs": [round(s, 2) for s in sims],
            "total_first_run": round(t_traj - t_start + sims[0], 2),
            "total_process": round(t_end - t_start, 2),
        },
        "trajectory_steps_per_s_last_run": round(steps / sims[-1]),
        "mean_metrics": {
            m: np.nanmean(np.asarray(getattr(result.metrics, m)), axis=0).round(3).tolist() for m in METRICS
        },
    }
    s = rec["seconds"]
    print("| stage | seconds |\n|---|---|")
    for k in ("import", "setup", "world_tables", "qlearning_values", "trajectories"):
        print(f"| {k} | {s[k]} |")
    for i, x in enumerate(s["simulation_runs"]):
        print(f"| simulation run {i + 1}{' (incl. compilation)' if i == 0 else ''} | {x} |")
    print(f"| **total, first run** | **{s['total_first_run']}** |")
    print(
        f"\n{args.trajectories} trajectories x {protocol.static.num_steps} steps x 6 approaches on {rec['device']}: "
        f"{rec['trajectory_steps_per_s_last_run']:,} trajectory-steps/s (last run)"
    )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rec, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
