"""Benchmark: ``jaxplace plan`` time and peak memory for 1, 1,000 and 10,000 scenarios on
one map, the code before (a commit checked out in a temporary git worktree) against
the code of this checkout, in the same run.

A benchmark, not a test. Each case runs in a fresh subprocess (so peak memory is its
own): ``jaxplace.cli.main(["plan", FILE, "--out", OUT])`` twice, the first call
including compilation, the second warm; the child reports both times and its peak
resident memory (``resource.getrusage``). A child whose resident memory passes
``--cap-gib`` is killed (the parent watches ``/proc``), and the case is reported as
"above the cap": the old code grows by a few MB per scenario, so 10,000 scenarios
would not fit a workstation.

The scenarios share one 64 x 64 map (10 % blocked) with 14 objects and differ in the
person's cell, heading and speed (the map written into every scenario, as a scenario
file holds it).

Usage: ``python experiments/bench_plan_memory.py [--before 8196b35] [--sizes 1,1000,10000]
[--cap-gib 10] [--out results.json]``. Runs on CPU or a GPU as ``jax.devices()`` gives
(set ``JAX_PLATFORMS`` to choose); prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import record

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, resource, sys, time
from jaxplace.cli import main
path, out = sys.argv[1], sys.argv[2]
times = []
for _ in range(2):
    t = time.perf_counter()
    rc = main(["plan", path, "--out", out])
    times.append(time.perf_counter() - t)
    assert rc == 0, rc
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"first_s": times[0], "second_s": times[1], "peak_bytes": peak}))
"""


def scenario_file(path: Path, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    free = rng.random((64, 64)) >= 0.1
    rows = ["".join("." if f else "#" for f in r) for r in free]
    cells = np.argwhere(free)
    classes = ["bed", "sofa", "cup", "microwave", "refrigerator", "coffee machine", "chair", "table", "laptop"]
    classes += ["toilet", "washbasin", "bathtub", "wardrobe", "bottle"]
    objs = [{"class": c, "cell": cells[i].tolist()} for c, i in zip(classes, rng.choice(len(cells), 14, replace=False))]
    people = cells[rng.integers(0, len(cells), n)]
    scen = [
        {
            "resolution": 0.25,
            "map": rows,
            "objects": objs,
            "human": {"cell": p.tolist(), "theta": float(t), "speed": float(v)},
        }
        for p, t, v in zip(people, rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, 1.5, n))
    ]
    path.write_text(json.dumps({"scenarios": scen}))


def rss_bytes(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def run_case(code: Path, path: Path, out: Path, cap: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(code))
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=path.parent,
    )
    peak = 0
    while proc.poll() is None:
        peak = max(peak, rss_bytes(proc.pid))
        if peak > cap:
            proc.kill()
            proc.wait()
            return {"status": "above the cap", "peak_bytes": peak, "killed_after_s": time.perf_counter() - t0}
        time.sleep(0.05)
    stdout, stderr = proc.communicate()
    if proc.returncode != 0:
        m = re.search(r"Out of memory allocating (\d+) bytes", stderr)
        status = f"out of memory (tried {int(m.group(1)) / 1024**3:.1f} GiB)" if m else f"exit {proc.returncode}"
        return {"status": status, "error": (stderr.strip().splitlines() or [""])[-1][-300:]}  # no paths
    rec = json.loads(stdout.strip().splitlines()[-1])
    rec["status"] = "ok"
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="8196b35", help="commit of the code to compare against")
    ap.add_argument("--sizes", default="1,100,1000,10000")
    ap.add_argument("--cap-gib", type=float, default=10.0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    cap = int(args.cap_gib * 1024**3)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_plan_memory.") as tmp:
        tmp = Path(tmp)
        before = tmp / "before"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(before), args.before], check=True)
        try:
            for n in sizes:
                path = tmp / f"scenarios_{n}.json"
                scenario_file(path, n)
                for label, code in (("before", before), ("after", ROOT)):
                    rec = run_case(code, path, tmp / f"out_{label}_{n}.json", cap)
                    rec.update(code=label, scenarios=n, file_mb=path.stat().st_size / 1e6)
                    rows.append(rec)
                    print(json.dumps(rec), flush=True)
                if (tmp / f"out_before_{n}.json").exists() and (tmp / f"out_after_{n}.json").exists():
                    a = json.loads((tmp / f"out_before_{n}.json").read_text())["results"]
                    b = json.loads((tmp / f"out_after_{n}.json").read_text())["results"]
                    same = all(x["target"] == y["target"] and x["valid"] == y["valid"] for x, y in zip(a, b))
                    rows[-1]["same_targets_as_before"] = same and len(a) == len(b)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(before)], check=False)

    machine = record()
    print(f"\ndevice {machine['device']}, {machine['processor']}, cap {args.cap_gib:g} GiB")
    print("| scenarios | code | first call (s) | second call (s) | peak memory (GiB) |")
    print("|---:|---|---:|---:|---:|")
    for r in rows:
        gib = r.get("peak_bytes", 0) / 1024**3
        if r["status"] == "ok":
            print(f"| {r['scenarios']:,} | {r['code']} | {r['first_s']:.1f} | {r['second_s']:.1f} | {gib:.2f} |")
        else:
            peak = f"> {gib:.2f}" if r["status"] == "above the cap" else ""
            print(f"| {r['scenarios']:,} | {r['code']} | {r['status']} | | {peak} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        result = {
            "benchmark": "experiments/bench_plan_memory.py",
            **machine,
            "before": args.before,
            "cap_gib": args.cap_gib,
            "map": "64x64, 10% blocked, 14 objects, resolution 0.25 m; scenarios differ in the observation",
            "rows": rows,
        }
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
