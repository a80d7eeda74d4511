"""Benchmark: the closed-loop evaluation (issue 3).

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
import os
import platform
import sys
import time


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

    from jaxplace import evaluate
    from jaxplace.interaction import learn_interaction
    from jaxplace.params import Params
    from jaxplace.planner import make_model
    from jaxplace.sim import people, qlearning
    from jaxplace.sim.config import SimConfig
    from jaxplace.sim.metrics import METRICS
    from jaxplace.sim.simulate import simulate
    from jaxplace.sim.world import build_world

    t_import = time.perf_counter()
    config = SimConfig()
    loaded = evaluate.load_envs(None)
    comps = [evaluate.check_env(e, o, lab) for e, o, lab in loaded]
    wps = [evaluate.load_env_waypoints(e, o, lab, c) for (e, o, lab), c in zip(loaded, comps)]
    envs = [e for e, _, _ in loaded]
    training = people.training_sequences(args.seed)
    model = make_model(learn_interaction(training))
    t_setup = time.perf_counter()
    qms = qlearning.learn_all(envs, training, args.seed, config, wps)
    t_q = time.perf_counter()
    world, info = build_world(envs, wps, q_values=[q.values for q in qms], q_log_prior=[q.log_prior for q in qms])
    jax.block_until_ready(world)
    t_world = time.perf_counter()
    traj = people.make_trajectories(envs, args.trajectories, args.seed, config, waypoints=wps)
    t_traj = time.perf_counter()
    sims = []
    result = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = simulate(Params(), config, world, traj, model=model, seed=args.seed, chunk=args.chunk)
        sims.append(time.perf_counter() - t0)
    t_end = time.perf_counter()
    steps = args.trajectories * config.num_steps
    rec = {
        "device": str(jax.devices()[0]),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "trajectories": args.trajectories,
        "chunk": args.chunk,
        "approaches": 6,
        "steps_per_trajectory": config.num_steps,
        "world": {"shape": list(info.shape), "free_cells": list(info.free_cells), "objects": info.num_objects},
        "seconds": {
            "import": round(t_import - t_start, 2),
            "setup": round(t_setup - t_import, 2),
            "qlearning_values": round(t_q - t_setup, 2),
            "world_tables": round(t_world - t_q, 2),
            "trajectories": round(t_traj - t_world, 2),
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
    for k in ("import", "setup", "qlearning_values", "world_tables", "trajectories"):
        print(f"| {k} | {s[k]} |")
    for i, x in enumerate(s["simulation_runs"]):
        print(f"| simulation run {i + 1}{' (incl. compilation)' if i == 0 else ''} | {x} |")
    print(f"| **total, first run** | **{s['total_first_run']}** |")
    print(
        f"\n{args.trajectories} trajectories x {config.num_steps} steps x 6 approaches on {rec['device']}: "
        f"{rec['trajectory_steps_per_s_last_run']:,} trajectory-steps/s (last run)"
    )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rec, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
