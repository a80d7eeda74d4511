"""Tuning steps per second (``jaxplace tune``'s optimiser step) against the batch size,
on whatever device JAX runs on (CPU or GPU), with the exact closed loop as the
reference measured in the same run.

One step = the relaxed planner on every active planner update of the training
trajectories, the soft robot through all of them, the gradient and an Adam update
(``evaluation.tune.fit``'s step). The batch is the number of training trajectories
(and the planner updates they hold). Reference: one exact closed-loop evaluation of
the same trajectories (``sim.driver.simulate``, jaxplace only), the unit of cost of
random search. Numbers are medians of ``--repeats`` calls after a warm-up call.

    python experiments/bench_tune.py --out experiments/results/bench_tune_cpu.json
    python experiments/bench_tune.py --trajectories 64,256,1024 --lanes 16 --out experiments/results/bench_tune_gpu.json
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np
from machine import load_average, record


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectories", default="16,32,64", help="training trajectories per batch (comma-separated)")
    ap.add_argument("--homes", type=int, default=4, help="generated training homes (default 4)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--lanes", type=int, default=None, help="streams per home (default: 1 on CPUs, 16 else)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the results (JSON) here")
    args = ap.parse_args(argv)

    import optax

    machine = record()

    from jaxplace.evaluation import pipeline, surrogate, tune

    sizes = [int(x) for x in args.trajectories.split(",")]
    lanes = args.lanes or (1 if jax.default_backend() == "cpu" else 16)
    envs = tune.generated_homes(args.seed)[: args.homes]
    t0 = time.perf_counter()
    su = pipeline.setup(envs, max(sizes), args.seed)
    setup_s = time.perf_counter() - t0
    n_max = su.protocol.static.n_max
    n_cand = surrogate.candidate_count(su.world, su.model, range(len(envs)))
    opt = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(0.05))

    def loss(z, inp):
        return surrogate.objective(tune.decode(z), inp, kind="assistance", n_max=n_max).loss

    @jax.jit
    def step(z, state, inp):
        value, g = jax.value_and_grad(loss)(z, inp)
        upd, state = opt.update(g, state, z)
        return optax.apply_updates(z, upd), state, value

    def timed(fn, repeats):
        jax.block_until_ready(fn())  # warm-up (compiles)
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(fn())
            ts.append(time.perf_counter() - t)
        return float(np.median(ts))

    rows = []

    def save(complete: bool) -> None:
        """Write what is measured so far (after every batch size: a run cut short by a
        time limit keeps its finished rows; ``complete`` says whether every size ran)."""
        if not args.out:
            return
        from jaxplace.formats.files import write_file

        out = {
            **machine,
            "load_average_at_end": load_average(),
            "homes": [e.name for e, _ in envs],
            "setup_s": round(setup_s, 3),
            "repeats": args.repeats,
            "complete": complete,
            "rows": rows,
        }
        write_file(args.out, json.dumps(out, indent=1) + "\n", parents=True)

    defaults = tune.default_values()
    for n in sizes:
        idx = np.arange(n)
        trajs = tune.subset(su.trajectories, idx)
        t = time.perf_counter()
        ss = surrogate.build_streams(
            su.protocol, su.world, su.model, trajs, args.seed, range(len(envs)), num_candidates=n_cand, lanes=lanes
        )
        streams_s = time.perf_counter() - t
        inp = surrogate.inputs_of(ss, su.model)
        z = tune.encode(defaults)
        state = opt.init(z)
        t = time.perf_counter()
        jax.block_until_ready(step(z, state, inp))
        compile_s = time.perf_counter() - t
        step_s = timed(lambda z=z, state=state, inp=inp: step(z, state, inp), args.repeats)
        exact_s = timed(
            lambda trajs=trajs: tune.exact_metrics(defaults, su.protocol, su.world, su.model, trajs, args.seed).metrics,
            max(1, args.repeats // 2),
        )
        updates = int(np.asarray(ss.stream.active).sum())
        row = {
            "trajectories": n,
            "lanes": lanes,
            "planner_updates": updates,
            "padded_updates": int(np.prod(np.asarray(ss.stream.active).shape)),
            "candidates_padded": n_cand,
            "streams_s": round(streams_s, 3),
            "first_step_s": round(compile_s, 3),
            "step_s": round(step_s, 4),
            "steps_per_s": round(1.0 / step_s, 3),
            "planner_updates_per_s": round(updates / step_s, 1),
            "exact_evaluation_s": round(exact_s, 3),
            "step_vs_exact_evaluation": round(step_s / exact_s, 4),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
        save(len(rows) == len(sizes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
