"""Benchmark: a second evaluation of the same homes in one process, with the world
tables and the Q-learning baseline reused (``evaluation.pipeline.TABLES``) against
computed again.

One interpreter runs ``jaxplace.evaluation.evaluate`` once to compile every program,
then alternates, ``--rounds`` times: **fresh** (``TABLES.clear()`` first: the world
tables and the baseline computed again, the reference) and **reused** (the same call
again: both come from memory). The kinds alternate within each round so that the load
of a shared machine falls on both alike; the ratio is taken within a round. The same
per-trajectory metrics either way is checked on every round. JSON with the machine
record to ``--out``.

Usage::

    python experiments/bench_memo.py --out experiments/results/bench_memo_cpu.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from machine import record


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trajectories", type=int, default=64, help="test trajectories (default 64: 8 per home)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    from jaxplace.evaluation import evaluate, pipeline

    def timed():
        t = time.perf_counter()
        ev = evaluate(None, a.trajectories, 0)
        return time.perf_counter() - t, np.asarray(ev.result.metrics), ev.record["timing_s"]

    first, reference, _ = timed()  # compiles every program
    rows = []
    for r in range(a.rounds):
        pipeline.TABLES.clear()
        t_fresh, m_fresh, timing_fresh = timed()
        t_reused, m_reused, timing_reused = timed()
        assert not timing_fresh["tables_reused"] and timing_reused["tables_reused"]
        same = bool(np.array_equal(m_fresh, reference, equal_nan=True) and np.array_equal(m_reused, reference, equal_nan=True))
        rows.append({"round": r, "fresh_s": round(t_fresh, 3), "reused_s": round(t_reused, 3),
                     "ratio": round(t_reused / t_fresh, 3), "same_metrics": same,
                     "fresh_world_s": timing_fresh["world"], "fresh_qlearning_s": timing_fresh["qlearning"]})
        print(rows[-1], flush=True)
    out = {"benchmark": "bench_memo", "machine": record(), "trajectories": a.trajectories, "first_call_s": round(first, 3),
           "rounds": rows, "median": {k: statistics.median(x[k] for x in rows) for k in ("fresh_s", "reused_s", "ratio")}}
    with open(a.out, "w") as f:
        json.dump(out, f, indent=2)
    print(json.dumps(out["median"]))


if __name__ == "__main__":
    main()
