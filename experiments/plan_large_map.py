"""Experiment: ``jaxplace plan`` on a 1024 x 1024 map with 64 objects, its time and
peak memory, to show that a map of that size plans within a small machine's memory.

A random map (10 % blocked, seed 0) of 0.1 m cells with 64 objects and ``--scenarios``
scenarios on it (different person cells, headings and speeds), written as one
scenario file and planned by ``jaxplace plan`` in a fresh subprocess, twice in that
process (the second call warm). The child reports both times, its peak resident
memory (``resource.getrusage``) and the chunk budget it planned with
(``evaluation.planning.chunk_budget``). A benchmark, not a test.

Usage: ``python experiments/plan_large_map.py [--size 1024] [--objects 64]
[--scenarios 4] [--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from machine import record

CHILD = r"""
import json, resource, sys, time
from jaxplace.cli import main
from jaxplace.evaluation.planning import chunk_budget, field_bytes
f, out = sys.argv[1], sys.argv[2]
times = []
for _ in range(2):
    t = time.perf_counter()
    assert main(["plan", f, "--out", out, "--quiet"]) == 0
    times.append(time.perf_counter() - t)
res = json.load(open(out))["results"]
print(json.dumps({"seconds": times, "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
                  "chunk_budget_mib": chunk_budget() / 1024**2, "valid": sum(r["valid"] for r in res),
                  "targets": [r["target"] for r in res]}))
"""


def scenario_file(path: Path, size: int, objects: int, scenarios: int, seed: int = 0) -> None:
    import numpy as np

    rng = np.random.default_rng(seed)
    free = rng.random((size, size)) >= 0.1
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    cells = np.argwhere(free)
    pick = cells[rng.choice(len(cells), objects + scenarios, replace=False)]
    classes = ["cup", "refrigerator", "sofa", "bed", "table", "toilet", "laptop", "chair"]
    rows = ["".join("." if x else "#" for x in row) for row in free]
    objs = [{"class": classes[i % len(classes)], "cell": [int(r), int(c)]} for i, (r, c) in enumerate(pick[:objects])]
    items = [
        {
            "resolution": 0.1,
            "map": rows,
            "objects": objs,
            "human": {"cell": [int(r), int(c)], "theta": float(i), "speed": 0.3 + 0.1 * i, "last_object": i % objects},
        }
        for i, (r, c) in enumerate(pick[objects:])
    ]
    path.write_text(json.dumps({"scenarios": items}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--objects", type=int, default=64)
    ap.add_argument("--scenarios", type=int, default=4)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "large.json"
        scenario_file(f, args.size, args.objects, args.scenarios)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH")) if p)}
        r = subprocess.run(
            [sys.executable, "-c", CHILD, str(f), str(Path(tmp) / "out.json")], env=env, capture_output=True, text=True
        )
        if r.returncode != 0:
            print(r.stderr[-3000:], file=sys.stderr)
            return 1
        child = json.loads(r.stdout.strip().splitlines()[-1])
    rec = {
        "machine": record(),
        "map": [args.size, args.size],
        "objects": args.objects,
        "scenarios": args.scenarios,
        **child,
    }
    print(
        f"{args.size}x{args.size} map, {args.objects} objects, {args.scenarios} scenarios: "
        f"first call {child['seconds'][0]:.1f} s, second {child['seconds'][1]:.1f} s, "
        f"peak memory {child['peak_rss_gib']:.2f} GiB, chunk budget {child['chunk_budget_mib']:.0f} MiB, "
        f"{child['valid']} valid"
    )
    if args.out:
        args.out.write_text(json.dumps(rec, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
