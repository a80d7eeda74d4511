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
import tempfile
import time
from pathlib import Path

from jaxplace.evaluation import DEFAULT_TRAJECTORIES, evaluate, inputs, report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trajectories", type=int, default=DEFAULT_TRAJECTORIES)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", default=None)
    p.add_argument("--out", default="results/table1")
    p.add_argument("--figure-trajectory", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)

    import numpy as np

    from jaxplace.evaluation.spread import belief_std_curve
    from jaxplace.formats.files import write_folder
    from jaxplace.plots import simulation as figures
    from jaxplace.sim.driver import simulate_trace
    from jaxplace.sim.world import env_world

    t0 = time.perf_counter()
    envs, labels = inputs.environments(args.envs)
    protocol = inputs.protocol(inputs.overrides(args.set), envs)
    ev = evaluate(list(zip(envs, labels)), args.trajectories, args.seed, protocol=protocol, progress=True)
    out = Path(args.out)
    files = report.output_files(ev)
    files["comparison.md"] = report.paper_comparison_markdown(ev.summary, ev.approaches)
    print(files["table1.md"])
    print(files["comparison.md"])

    curve = belief_std_curve(ev.protocol, ev.world, ev.trajectories, ev.model, n_max=8)
    print("Fig. 2, mean std of bel^n, n = 1..8:", " ".join(f"{x:.4f}" for x in curve))
    i = args.figure_trajectory
    res, trace = simulate_trace(ev.protocol, ev.world, ev.trajectories, i, ev.approaches, ev.model, seed=args.seed)
    e = int(ev.trajectories.env[i])
    env = ev.envs[e]
    obj_help = np.asarray(env_world(ev.world, e).obj_help)[: env.num_objects]
    with tempfile.TemporaryDirectory() as tmp:  # the figures join the tables as one output set
        tmp = Path(tmp)
        figures.plot_belief_std(curve, tmp / "fig2_belief_std.png")
        figures.plot_trajectory(
            env,
            trace,
            ev.approaches,
            tmp / "fig4_paths.png",
            obj_help=obj_help,
            title=f"Fig. 4: trajectory {i} in {env.name}; person black, robots coloured",
        )
        figures.animate_trajectory(env, trace, ev.approaches, tmp / "trajectory.gif", obj_help=obj_help)
        for f in sorted(tmp.iterdir()):
            files[f.name] = f.read_bytes()
    write_folder(out, files)
    print(f"wrote {out}/ in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
