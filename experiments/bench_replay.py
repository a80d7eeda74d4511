"""Benchmark: ``jaxplace replay`` on a one-hour bag at 10 Hz (36,000 track messages).

A benchmark, not a test. Writes the bag of ``make_example_bag.py`` for ``--seconds``
(default 3600) of a person walking between the apartment's objects: 36,000
``people_msgs/People`` messages, the arrivals on a ``String`` topic and the robot's
AMCL pose at 1 Hz; then, in this process:

1. ``cold``: ``jaxplace replay BAG --env apartment --no-animation --quiet`` as a
   user runs it (``jaxplace.cli.main``): reading, building the planner (its
   compilations included: the first run of the process), planning every message,
   writing the goal bag, the CSV and the report;
2. ``phases``: the same work again through the library, each step timed: reading the
   bag (``robot.bag.read_bag``), building the planner (compiled programs now
   cached), the updates (``robot.replay.replay``), and the outputs (``goal_bag``,
   ``csv_text``).

Reported: seconds of each, updates per second (of the cold run and of the updates
alone) and the real-time factor (the bag's span over the cold run's seconds), which
is the figure's reference: a replay faster than the bag plays. Target: the cold run
within 60 s on a 2-core CPU.

Usage: ``python experiments/bench_replay.py [--seconds 3600] [--storage sqlite3|mcap] [--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import cpu_model, load_average, record  # noqa: E402
from make_example_bag import write_bag  # noqa: E402

from jaxplace.base.errors import Where  # noqa: E402
from jaxplace.cli import main as cli  # noqa: E402
from jaxplace.envs import load_builtin  # noqa: E402
from jaxplace.robot import bag as bags  # noqa: E402
from jaxplace.robot import replay as rp  # noqa: E402
from jaxplace.robot.online import Planner  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    machine = {**record(), "cpu_model": cpu_model()}
    env = load_builtin("apartment")
    with tempfile.TemporaryDirectory(prefix="jaxplace-bench-replay-") as tmp:
        path = Path(tmp) / "hour"
        t = time.perf_counter()
        counts = write_bag(path, env, a.seconds, storage=a.storage)
        written = time.perf_counter() - t
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f"bag: {counts}, {size / 2**20:.1f} MiB, written in {written:.1f} s", flush=True)

        out = Path(tmp) / "out"
        t = time.perf_counter()
        assert cli(["replay", str(path), "--env", "apartment", "--out", str(out), "--no-animation", "--quiet"]) == 0
        cold = time.perf_counter() - t
        report = json.loads((out / "report.json").read_text())
        n = report["counts"]["updates"]
        print(f"cold: {cold:.1f} s, {n / cold:.0f} updates/s, {a.seconds / cold:.0f}x real time", flush=True)

        phases = {}
        t = time.perf_counter()
        rec = bags.read_bag(path, object_names=env.obj_name)
        recording = rec.recording._replace(events=rp.resolve_events(rec.recording.events, env, Where(field="events")))
        phases["read_s"] = time.perf_counter() - t
        t = time.perf_counter()
        planner = Planner(env)
        phases["planner_s"] = time.perf_counter() - t
        t = time.perf_counter()
        updates = rp.replay(planner, recording)
        phases["updates_s"] = time.perf_counter() - t
        t = time.perf_counter()
        sent = rp.goals(updates, recording)
        files = bags.goal_bag(sent, rec.storage)
        text = rp.csv_text(updates, env)
        phases["outputs_s"] = time.perf_counter() - t
        phases["total_s"] = sum(phases.values())
        print("phases: " + ", ".join(f"{k} {v:.2f}" for k, v in phases.items()), flush=True)
        print(f"updates alone: {len(updates) / phases['updates_s']:.0f} updates/s", flush=True)
    result = {
        "benchmark": "bench_replay",
        "machine": machine,
        "bag": {"seconds": a.seconds, "storage": a.storage, "messages": counts, "bytes": size, "write_s": written},
        "cold": {"seconds": cold, "updates": n, "goals": report["counts"]["goals"], "updates_per_s": n / cold,
                 "real_time_factor": a.seconds / cold, "status": report["counts"]["status"]},  # fmt: skip
        "phases": {**phases, "updates_per_s": len(updates) / phases["updates_s"], "goals": len(sent),
                   "csv_bytes": len(text), "goal_bag_bytes": sum(len(v) for v in files.values())},  # fmt: skip
        "load_average_at_end": load_average(),
    }
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
