"""Benchmark: how jaxplace scales with devices, map size and object count.

A benchmark, not a test. Three parts, each measured in one run on the machine it runs
on (compilation excluded: every timed call is the second of its shapes):

1. devices: the default evaluation's closed loop (8 built-in homes, 6 approaches) on
   ``--trajectories`` trajectories, sharded over 1, 2, 4 and 8 devices
   (``jaxplace.base.devices``); trajectories per second and the scaling efficiency against
   one device of the same run. On a CPU the devices are forced host devices sharing
   the machine's cores (``--xla_force_host_platform_device_count``, set here before
   JAX starts), so this measures the sharding's overhead, not more compute.
2. map size: the cost of planning on a square random map (10 % blocked, 16 objects)
   from 64^2 to 1024^2 cells: the fields (``prepare``) and one plan; and the cost of
   building an evaluation world (all-pairs distance table, O(free cells^2) memory)
   from 32^2 to 128^2 cells.
3. object count: the same planning costs on a 256^2 map with 8 to 64 objects.

For parts 2 and 3 the growth exponent is fitted (least squares of log time against
log size), so that the cost of a study can be predicted before it runs.

Usage: ``python experiments/bench_scaling.py [--trajectories N] [--devices 1,2,4,8]
[--skip devices,maps,objects] [--out F]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectories", type=int, default=128)
    ap.add_argument("--devices", default="1,2,4,8")
    ap.add_argument("--skip", default="")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    counts = [int(x) for x in args.devices.split(",")]
    if "--xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={max(counts)}"
        ).strip()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import jax

    skip = set(filter(None, args.skip.split(",")))
    from machine import load_average, record

    rec = record()
    print(f"# bench_scaling on {rec['device_kind']} x {rec['local_devices']} ({rec['cpu_count']} CPUs)", flush=True)
    if "devices" not in skip:
        rec["devices"] = bench_devices(args.trajectories, [c for c in counts if c <= len(jax.local_devices())])
    if "maps" not in skip:
        rec["map_size"] = bench_map_size()
    if "objects" not in skip:
        rec["object_count"] = bench_object_count()
    rec["load_average_at_end"] = load_average()
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rec, indent=1))
    return 0


def timed(fn, reps: int = 2) -> float:
    import jax

    jax.block_until_ready(fn())  # compile
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return best


def bench_devices(n: int, counts: list[int]) -> list[dict]:
    import numpy as np

    from jaxplace.evaluation.pipeline import setup
    from jaxplace.sim.driver import simulate

    su = setup(None, n, 0)
    rows, ref, base = [], None, None
    for d in counts:

        def run(d=d):
            return simulate(su.protocol, su.world, su.trajectories, model=su.model, seed=0, chunk=n, devices=d)

        run()  # compiles this device count's program
        t0 = time.perf_counter()
        res = run()
        t = time.perf_counter() - t0
        ref = res if ref is None else ref
        same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(_leaves(ref), _leaves(res)))
        tps = n / t
        base = tps if base is None else base
        rows.append(
            {"devices": d, "seconds": t, "trajectories_per_s": tps, "efficiency": tps / base / d, "equal_to_1": same}
        )
        print(f"  {d} devices: {tps:.1f} trajectories/s, efficiency {tps / base / d:.2f}, equal {same}", flush=True)
    return rows


def _leaves(res):
    import jax

    return jax.tree_util.tree_leaves(res)


def random_scene(side: int, objects: int, seed: int):
    import numpy as np

    from jaxplace.base import grid
    from jaxplace.core.planner import make_scene

    rng = np.random.default_rng(seed)
    free = rng.random((side, side)) >= 0.1
    free = grid.largest_component(free)
    cells = np.argwhere(free)
    pick = cells[rng.choice(len(cells), objects + 1, replace=False)]
    scene = make_scene(free, 0.25, pick[:objects], np.arange(objects) % 17)
    return scene, pick[objects], free


def plan_cost(side: int, objects: int) -> dict:
    import jax

    import jaxplace as jp

    scene, person, _ = random_scene(side, objects, side * 1000 + objects)
    sizes = jp.static_sizes(jp.FieldConfig(), 0.25)
    prep = jax.jit(jp.prepare, static_argnames=("max_steps", "snap_cells"))
    t_fields = timed(lambda: prep(scene, **sizes), reps=1 if side >= 512 else 2)
    fields = prep(scene, **sizes)
    obs = jp.make_observation(person, 0.3, 1.0, last_object=0)
    plan = jax.jit(jp.plan, static_argnums=5)
    params, model = jp.Params().as_arrays(), jp.default_model()
    t_plan = timed(lambda: plan(params, scene, fields, model, obs, 4), reps=3)
    return {"cells": side * side, "objects": objects, "fields_s": t_fields, "plan_s": t_plan}


def world_cost(side: int) -> dict:
    from jaxplace.base import grid
    from jaxplace.formats.environment import Environment
    from jaxplace.sim.world import build_world

    _, _, free = random_scene(side, 2, side)
    cells = grid.largest_component(free)
    import numpy as np

    rng = np.random.default_rng(side)
    pick = np.argwhere(cells)[rng.choice(int(cells.sum()), 8, replace=False)].astype(np.int32)
    env = Environment(cells, 0.25, pick, (np.arange(8) % 17).astype(np.int32), name=f"random {side}")
    build_world([env])  # compile
    t = time.perf_counter()
    build_world([env])
    return {"cells": side * side, "free_cells": int(cells.sum()), "world_s": time.perf_counter() - t}


def exponent(xs, ys) -> float:
    import numpy as np

    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def bench_map_size() -> dict:
    rows = []
    for side in (64, 128, 256, 512, 1024):
        r = plan_cost(side, 16)
        rows.append(r)
        print(f"  map {side}^2: fields {r['fields_s'] * 1e3:.1f} ms, plan {r['plan_s'] * 1e3:.2f} ms", flush=True)
    worlds = []
    for side in (32, 48, 64, 96, 128):
        w = world_cost(side)
        worlds.append(w)
        print(f"  world {side}^2 ({w['free_cells']} free cells): {w['world_s']:.2f} s", flush=True)
    cells = [r["cells"] for r in rows]
    fit = {
        "fields_exponent": exponent(cells, [r["fields_s"] for r in rows]),
        "plan_exponent": exponent(cells, [r["plan_s"] for r in rows]),
        "world_exponent_in_free_cells": exponent([w["free_cells"] for w in worlds], [w["world_s"] for w in worlds]),
    }
    print(f"  exponents (time ~ cells^x): {fit}", flush=True)
    return {"plans": rows, "worlds": worlds, "fit": fit}


def bench_object_count() -> dict:
    rows = []
    for k in (8, 16, 32, 64):
        r = plan_cost(256, k)
        rows.append(r)
        print(f"  {k} objects: fields {r['fields_s'] * 1e3:.1f} ms, plan {r['plan_s'] * 1e3:.2f} ms", flush=True)
    ks = [r["objects"] for r in rows]
    fit = {
        "fields_exponent": exponent(ks, [r["fields_s"] for r in rows]),
        "plan_exponent": exponent(ks, [r["plan_s"] for r in rows]),
    }
    print(f"  exponents (time ~ objects^x): {fit}", flush=True)
    return {"plans": rows, "fit": fit}


if __name__ == "__main__":
    sys.exit(main())
