"""Reproduce the paper's evaluation: Table I, Fig. 2, Fig. 4 and an animation.

Runs ``jaxplace evaluate`` with its defaults (8 built-in homes, 540 trajectories,
6 approaches, seed 0) and writes into ``--out`` (default ``results/table1``):

* ``table1.md``, ``table1.csv``, ``table1.json``, ``per_trajectory.csv`` (as
  ``jaxplace evaluate``);
* ``comparison.md``: our means next to the paper's Table I;
* ``fig2_belief_std.png``: mean std of ``bel^n`` over the objects, n = 1..8;
* ``fig4_paths.png`` and ``trajectory.gif``: trajectory ``--figure-trajectory``
  (default 0, chosen before any result was looked at) with every approach.

Usage: ``python experiments/table1.py [--trajectories N] [--seed S] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from jaxplace import evaluate


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trajectories", type=int, default=evaluate.DEFAULT_TRAJECTORIES)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", default=None)
    p.add_argument("--out", default="results/table1")
    p.add_argument("--figure-trajectory", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)

    from jaxplace.sim import figures
    from jaxplace.sim.simulate import simulate_trace
    from jaxplace.sim.world import env_world

    t0 = time.perf_counter()
    ev = evaluate.evaluate(args.envs, args.trajectories, args.seed, config=evaluate.sim_config(args.set), progress=True)
    out = Path(args.out)
    files = evaluate.output_files(ev)
    files["comparison.md"] = evaluate.paper_comparison_markdown(ev.summary, ev.approaches)
    evaluate.write_outputs(out, files)
    print(files["table1.md"])
    print(files["comparison.md"])

    curve = figures.belief_std_curve(ev.params, ev.config, ev.world, ev.trajectories, ev.model, n_max=8)
    figures.plot_belief_std(curve, out / "fig2_belief_std.png")
    print("Fig. 2, mean std of bel^n, n = 1..8:", " ".join(f"{x:.4f}" for x in curve))

    i = args.figure_trajectory
    res, trace = simulate_trace(
        ev.params, ev.config, ev.world, ev.trajectories, i, ev.approaches, ev.model, seed=args.seed
    )
    e = int(ev.trajectories.env[i])
    env = ev.envs[e]
    obj_help = __import__("numpy").asarray(env_world(ev.world, e).obj_help)[: env.num_objects]
    figures.plot_trajectory(
        env,
        trace,
        ev.approaches,
        out / "fig4_paths.png",
        obj_help=obj_help,
        title=f"Fig. 4: trajectory {i} in {env.name}; person black, robots coloured",
    )
    figures.animate_trajectory(env, trace, ev.approaches, out / "trajectory.gif", obj_help=obj_help)
    print(f"wrote {out}/ in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
