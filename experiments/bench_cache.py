"""Benchmark: ``jaxplace evaluate`` with the compilation cache, a first run and a second.

Each round runs, one after the other, each in a fresh interpreter (what ``python -m
jaxplace.cli`` runs: ``jaxplace.cli.main``):

* ``off``: ``--no-cache``, the reference (a run without the cache);
* ``first``: with a new, empty cache folder;
* ``second``: the same command again on the folder ``first`` filled;

and, for each ``--thresholds`` value ``T``, a ``first``/``second`` pair with JAX's
compile-time threshold set to ``T`` seconds (``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS``;
JAX's default is 1 s, the command line's own 0: every program). The kinds alternate
within each round, so that the load of other work on a shared machine falls on all of
them alike; the ratios are taken within a round.

Per run: the wall time from starting the interpreter to its exit; the time to the
result, from the start until ``table1.md`` (the table, the command's only result,
committed with its other files as one set) is in ``--out`` (polled every 20 ms); the
command's own stage timings (``timing_s`` of ``table1.json``: setup, world tables,
Q-learning, trajectories, simulation, after the imports); the compilations JAX was
asked for, how many the persistent cache served and the seconds spent in them
(``jax.monitoring``: XLA compilations including cache reads; cache reads), and the
seconds spent writing entries (JAX's internal ``compiler._cache_write`` timed, where it
exists); the entries and bytes in the cache folder after the run.

The platform is the environment's: on a GPU machine (``JAX_PLATFORMS`` unset, CUDA
installed) the runs use the GPU. This process never starts a JAX backend itself (it
would hold GPU memory the runs need). Results go to ``--out``/bench_cache.json,
rewritten after every run, so a cut-off run keeps the rounds it finished.

Usage::

    python experiments/bench_cache.py --out experiments/results/cache_cpu
    python experiments/bench_cache.py --out OUT --trajectories 60,540 --rounds 3 --thresholds 1
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

from machine import cpu_model, load_average

ROOT = Path(__file__).resolve().parents[1]
#: ``jaxplace.cli.main(argv)`` with JAX's compilations and cache hits counted
#: (argv after the counts file).
COUNTING = """
import json, sys, time
from jax import monitoring
counts = {"compiles": 0, "hits": 0, "compile_s": 0.0, "read_s": 0.0, "write_s": None}
def on_duration(event, duration, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        counts["compiles"] += 1
        counts["compile_s"] += duration
    elif event == "/jax/compilation_cache/cache_retrieval_time_sec":
        counts["read_s"] += duration
def on_event(event, **kw):
    if event == "/jax/compilation_cache/cache_hits":
        counts["hits"] += 1
monitoring.register_event_duration_secs_listener(on_duration)
monitoring.register_event_listener(on_event)
try:  # the time spent writing entries (serialising, compressing, writing), from JAX's internals
    from jax._src import compiler
    _write = compiler._cache_write
    counts["write_s"] = 0.0
    def timed_write(*args, **kwargs):
        t = time.perf_counter()
        try:
            return _write(*args, **kwargs)
        finally:
            counts["write_s"] += time.perf_counter() - t
    compiler._cache_write = timed_write
except (ImportError, AttributeError):
    pass
from jaxplace.cli import main
rc = main(sys.argv[2:])
open(sys.argv[1], "w").write(json.dumps(counts))
sys.exit(rc)
"""
#: Cache settings of the caller's environment that the runs must not inherit.
CLEARED = (
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
    "JAX_ENABLE_COMPILATION_CACHE",
    "JAXPLACE_CACHE_DIR",
    "JAXPLACE_NO_CACHE",
)


def gpus() -> list[str]:
    if shutil.which("nvidia-smi") is None:
        return []
    try:
        out = subprocess.run(
            ["nvidia-smi", "--query-gpu=name,memory.total", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            timeout=30,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [line.strip() for line in out.splitlines() if line.strip()]


def machine() -> dict:
    def version(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "gpus": gpus(),
        "jax_platforms_env": os.environ.get("JAX_PLATFORMS"),
        "jax": version("jax"),
        "jaxlib": version("jaxlib"),
        "python": platform.python_version(),
        "load_average_at_start": load_average(),
    }


def folder_size(folder: Path) -> tuple[int, int]:
    files = [p for p in folder.rglob("*") if p.is_file()] if folder.exists() else []
    return len(files), sum(p.stat().st_size for p in files)


def run_once(kind: str, trajectories: int, cache: Path | None, threshold: str | None, work: Path) -> dict:
    """One ``jaxplace evaluate`` in a fresh interpreter; its times and counts."""
    out = work / f"out-{kind}-{time.monotonic_ns()}"
    counts = work / "counts.json"
    counts.unlink(missing_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in CLEARED}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if threshold is not None:
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = threshold
    flags = ["--no-cache"] if cache is None else ["--cache-dir", str(cache)]
    argv = [*flags, "evaluate", "--trajectories", str(trajectories), "--out", str(out), "--quiet"]
    load = load_average()
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-c", COUNTING, str(counts), *argv],
        cwd=work,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    to_result = None
    while proc.poll() is None:
        if to_result is None and (out / "table1.md").exists():
            to_result = time.perf_counter() - t0
        time.sleep(0.02)
    wall = time.perf_counter() - t0
    stdout, stderr = proc.communicate()
    rec = {
        "kind": kind,
        "trajectories": trajectories,
        "threshold_s": threshold,
        "returncode": proc.returncode,
        "wall_s": round(wall, 3),
        "to_result_s": round(to_result if to_result is not None else wall, 3),
        "load_average_before": load,
    }
    if proc.returncode != 0:
        rec["stderr_tail"] = stderr[-2000:]
        return rec
    if stderr.strip():
        rec["stderr"] = stderr[-2000:]
    table = json.loads((out / "table1.json").read_text())
    rec["timing_s"] = table.get("timing_s")
    rec["device"] = table.get("device")
    rec["compilation_cache"] = table.get("compilation_cache")
    rec.update(json.loads(counts.read_text()))
    if cache is not None:
        rec["cache_files"], rec["cache_bytes"] = folder_size(cache)
    shutil.rmtree(out, ignore_errors=True)
    return rec


def spread(values: list[float]) -> dict:
    return {
        "median": round(statistics.median(values), 3),
        "min": round(min(values), 3),
        "max": round(max(values), 3),
        "n": len(values),
    }


def _round(x):
    return None if x is None else round(x, 3)


def summarise(runs: list[dict]) -> dict:
    """Per trajectory count and threshold: the median and range of each kind's times
    and of the ratios second/first, first/off and second/off within a round."""
    summary: dict = {}
    ok = [r for r in runs if r["returncode"] == 0]
    for n in sorted({r["trajectories"] for r in ok}):
        by_round: dict = {}
        for r in ok:
            if r["trajectories"] == n:
                by_round.setdefault(r["round"], {})[(r["kind"], r["threshold_s"])] = r
        variants = sorted({t for rs in by_round.values() for (k, t) in rs if k != "off"}, key=lambda t: (t is not None, str(t)))
        entry: dict = {}
        offs = [rs[("off", None)] for rs in by_round.values() if ("off", None) in rs]
        for measure in ("wall_s", "to_result_s"):
            entry[measure] = {"off": spread([r[measure] for r in offs])} if offs else {}
        for t in variants:
            name = "cli default" if t is None else f"threshold {t} s"
            pairs = [rs for rs in by_round.values() if ("first", t) in rs and ("second", t) in rs]
            if not pairs:
                continue
            for measure in ("wall_s", "to_result_s"):
                e = entry[measure][name] = {
                    "first": spread([rs[("first", t)][measure] for rs in pairs]),
                    "second": spread([rs[("second", t)][measure] for rs in pairs]),
                    "second/first": spread([rs[("second", t)][measure] / rs[("first", t)][measure] for rs in pairs]),
                }
                with_off = [rs for rs in pairs if ("off", None) in rs]
                if with_off:
                    off = [rs[("off", None)][measure] for rs in with_off]
                    e["first/off"] = spread([rs[("first", t)][measure] / o for rs, o in zip(with_off, off)])
                    e["second/off"] = spread([rs[("second", t)][measure] / o for rs, o in zip(with_off, off)])
            last = pairs[-1][("second", t)]
            entry.setdefault("cache", {})[name] = {
                "files": last.get("cache_files"),
                "bytes": last.get("cache_bytes"),
                "second_run_compiles": [rs[("second", t)].get("compiles") for rs in pairs],
                "second_run_hits": [rs[("second", t)].get("hits") for rs in pairs],
                "first_run_compile_s": [_round(rs[("first", t)].get("compile_s")) for rs in pairs],
                "first_run_write_s": [_round(rs[("first", t)].get("write_s")) for rs in pairs],
                "second_run_compile_s": [_round(rs[("second", t)].get("compile_s")) for rs in pairs],
                "second_run_read_s": [_round(rs[("second", t)].get("read_s")) for rs in pairs],
            }
        if offs:
            entry.setdefault("cache", {})["off"] = {"compile_s": [_round(r.get("compile_s")) for r in offs]}
        summary[str(n)] = entry
    return summary


def print_summary(summary: dict) -> None:
    """Medians (min-max) per count and variant, as a Markdown table."""
    print("| trajectories | variant | measure | off | first | second | second/first | first/off |")
    print("|---|---|---|---|---|---|---|---|")

    def cell(s: dict | None) -> str:
        return "" if not s else f"{s['median']:.3g} ({s['min']:.3g}-{s['max']:.3g}, n={s['n']})"

    for n, entry in summary.items():
        for measure in ("wall_s", "to_result_s"):
            off = entry[measure].get("off")
            for name, e in entry[measure].items():
                if name == "off":
                    continue
                row = [n, name, measure, cell(off), cell(e["first"]), cell(e["second"]), cell(e["second/first"])]
                print("| " + " | ".join([*row, cell(e.get("first/off"))]) + " |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="folder for bench_cache.json")
    p.add_argument("--trajectories", default="60", help="comma-separated counts (540: the default Table I run)")
    p.add_argument("--rounds", type=int, default=3, help="rounds of (off, first, second, ...) per count")
    p.add_argument(
        "--thresholds",
        default="",
        help="comma-separated JAX compile-time thresholds (s) to run beside the command line's own, e.g. 1",
    )
    p.add_argument("--no-off", action="store_true", help="leave out the --no-cache reference runs")
    p.add_argument("--max-time", type=float, default=None, help="start no new round after this many seconds")
    args = p.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    counts = [int(x) for x in args.trajectories.split(",") if x.strip()]
    variants: list[str | None] = [None, *[t.strip() for t in args.thresholds.split(",") if t.strip()]]
    doc = {
        "benchmark": "bench_cache",
        "command": "jaxplace [--no-cache | --cache-dir NEW] evaluate --trajectories N --out TMP --quiet",
        "machine": machine(),
        "rounds": args.rounds,
        "runs": [],
    }
    path = out / "bench_cache.json"
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-cache-") as tmp:
        work = Path(tmp)
        # the libraries read once from disk before anything is timed (no backend started)
        subprocess.run([sys.executable, "-c", "import jaxplace.cli.evaluate, jaxplace.evaluation.pipeline"], cwd=ROOT)
        for rnd in range(args.rounds):
            if args.max_time is not None and rnd > 0:
                spent = time.perf_counter() - t_start
                if spent / rnd * (rnd + 1) > args.max_time:
                    print(f"stopping after {rnd} rounds ({spent:.0f} s)", file=sys.stderr)
                    break
            for n in counts:
                plan: list[tuple[str, str | None]] = [] if args.no_off else [("off", None)]
                for t in variants:
                    plan += [("first", t), ("second", t)]
                caches: dict = {}
                for kind, t in plan:
                    cache = None
                    if kind != "off":
                        if kind == "first":
                            caches[t] = work / f"cache-{rnd}-{n}-{t}"
                        cache = caches[t]
                    rec = run_once(kind, n, cache, t, work)
                    rec["round"] = rnd
                    doc["runs"].append(rec)
                    tag = "" if t is None else f" (threshold {t} s)"
                    print(
                        f"round {rnd} n={n} {kind}{tag}: wall {rec['wall_s']:.1f} s, to result {rec['to_result_s']:.1f} s, "
                        f"compiles {rec.get('compiles')}, hits {rec.get('hits')}, rc {rec['returncode']}",
                        flush=True,
                    )
                    doc["summary"] = summarise(doc["runs"])
                    doc["machine"]["load_average_now"] = load_average()
                    path.write_text(json.dumps(doc, indent=1))
                for c in caches.values():
                    shutil.rmtree(c, ignore_errors=True)
    print_summary(doc.get("summary", {}))
    print(f"wrote {path}")
    return 0 if all(r["returncode"] == 0 for r in doc["runs"]) else 1


if __name__ == "__main__":
    sys.exit(main())
