"""Benchmark: the latency of ``Planner.update`` (the online planner on a robot), against
the planner core's single ``jaxplace.plan`` call on the same map, in the same run.

A benchmark, not a test. On each map, ``--calls`` updates (default 1,000) with an
observation that changes at every call: a person walking at 0.8 m/s in a slowly
turning direction over the free cells (turning away from walls), sampled at 10 Hz,
with the tracker's velocity; the robot standing still on the free cell nearest
object 0; smoothing, heading and goal
policy at their defaults (``track_window`` 1 s, ``goal_interval`` 1 s, ...), no
utility map. Each update is timed from the call to its host result (``Update``)
after a warm-up of 20 calls (compilation excluded). Between two updates, one
``jaxplace.plan`` call (the candidates pruned, as the planner's are) on the same
observation as its cell, heading and speed, timed to its result ready: the
reference, measured under the same load. Reported: median and 99th percentile of
each, and the ratio of the medians.

Maps: the built-in ``apartment`` (38 x 56, 15 objects), a random 64 x 64 map (10 %
blocked, 14 objects, seed 0, as ``bench_plain_calls.py``'s) and MovingAI's
``random512-10-0`` (512 x 512, ``tests/data/movingai``) with 64 objects on free
cells of its largest component (seeded). Targets: 64 x 64 class median <= 1 ms and
p99 <= 3 ms; 512 x 512 median <= 20 ms.

Usage: ``python experiments/bench_online.py [--calls 1000] [--maps apartment,random64,movingai512]
[--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import cpu_model, load_average, record  # noqa: E402

import jaxplace as jp  # noqa: E402
from jaxplace.base.errors import Where  # noqa: E402
from jaxplace.base.frame import centre_of, theta_of_yaw  # noqa: E402
from jaxplace.base.grid import component_of  # noqa: E402
from jaxplace.envs import load_builtin  # noqa: E402
from jaxplace.formats.environment import Environment, load_map_file, to_scene  # noqa: E402
from jaxplace.robot.online import Planner  # noqa: E402
from jaxplace.robot.track import TrackSample  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def with_objects(free: np.ndarray, k: int, seed: int, name: str) -> Environment:
    """``k`` objects on free cells of the largest component (seeded), random classes."""
    rng = np.random.default_rng(seed)
    cells = np.argwhere(free)
    start = cells[rng.integers(len(cells))]
    comp = component_of(free, start)
    for _ in range(20):  # a start in the largest component
        if comp.sum() > 0.5 * free.sum():
            break
        start = cells[rng.integers(len(cells))]
        comp = component_of(free, start)
    pool = np.argwhere(comp)
    obj = pool[rng.choice(len(pool), k, replace=False)].astype(np.int32)
    return Environment(free & comp, 0.25, obj, rng.integers(0, jp.NUM_CLASSES, k).astype(np.int32), name=name)


def maps(names: list[str]) -> dict[str, Environment]:
    out = {}
    for n in names:
        if n == "apartment":
            out[n] = load_builtin("apartment")
        elif n == "random64":
            rng = np.random.default_rng(0)
            out[n] = with_objects(rng.random((64, 64)) >= 0.1, 14, 0, "random64")
        elif n == "movingai512":
            free = load_map_file(ROOT / "tests/data/movingai/random512-10-0.map", Where())
            out[n] = with_objects(free, 64, 0, "random512-10-0")
        else:
            raise SystemExit(f"unknown map {n!r}")
    return out


def person_walk(env: Environment, n: int, seed: int = 1, dt: float = 0.1, speed: float = 0.8):
    """``n`` samples of a person walking over the free cells (module doc)."""
    rng = np.random.default_rng(seed)
    f = env.frame
    free = np.argwhere(env.free & component_of(env.free, env.obj_cell[0]))
    x, y = centre_of(f, *free[rng.integers(len(free))])
    heading = rng.uniform(-math.pi, math.pi)
    h, w = env.shape
    out = []
    for i in range(n):
        for _ in range(32):
            nx, ny = x + speed * dt * math.cos(heading), y + speed * dt * math.sin(heading)
            r, c = int(math.floor(h - (ny - f.origin_y) / f.resolution)), int(math.floor((nx - f.origin_x) / f.resolution))
            if 0 <= r < h and 0 <= c < w and env.free[r, c]:
                break
            heading = rng.uniform(-math.pi, math.pi)
        else:
            nx, ny = x, y
        vx, vy = (nx - x) / dt, (ny - y) / dt
        x, y = nx, ny
        heading += rng.normal(0.0, 0.15)
        out.append(TrackSample(100.0 + i * dt, x, y, vx, vy, math.atan2(vy, vx), 0.1, 1))
    return out


def bench(env: Environment, calls: int) -> dict:
    t = time.perf_counter()
    planner = Planner(env)
    build = time.perf_counter() - t
    scene = to_scene(env)
    known = planner.known
    fields, model, params, cand = known.fields, known.model, known.params, known.candidates
    free = np.argwhere(env.free)
    robot_cell = tuple(int(v) for v in free[int(np.argmin(np.hypot(*(free - env.obj_cell[0]).T)))])  # by object 0
    robot = centre_of(env.frame, *robot_cell)
    samples = person_walk(env, calls + 20)
    f = env.frame

    def core_obs(s):
        r, c = math.floor(f.height - (s.y - f.origin_y) / f.resolution), math.floor((s.x - f.origin_x) / f.resolution)
        return jp.make_observation((r, c), theta_of_yaw(math.atan2(s.vy, s.vx)), math.hypot(s.vx, s.vy), -1, -1, robot_cell)

    t = time.perf_counter()
    planner.update(samples[0], robot_pose=robot)
    first_update = time.perf_counter() - t
    t = time.perf_counter()
    jax.block_until_ready(jp.plan(params, scene, fields, model, core_obs(samples[0]), candidates=cand))
    first_plan = time.perf_counter() - t
    ups, plans, goals = [], [], 0
    for i, s in enumerate(samples[1:]):
        obs = core_obs(s)
        t = time.perf_counter()
        u = planner.update(s, robot_pose=robot)
        du = time.perf_counter() - t
        t = time.perf_counter()
        jax.block_until_ready(jp.plan(params, scene, fields, model, obs, candidates=cand))
        dp = time.perf_counter() - t
        if i >= 19:
            ups.append(du)
            plans.append(dp)
            goals += u.new_goal
    ms = lambda xs, q: float(np.percentile(np.asarray(xs) * 1e3, q))  # noqa: E731
    return {
        "map": f"{env.name} {env.shape[0]}x{env.shape[1]}, {env.num_objects} objects, {int(env.free.sum())} free cells",
        "calls": len(ups),
        "build_s": build,
        "first_update_s": first_update,
        "first_plan_s": first_plan,
        "update_median_ms": ms(ups, 50),
        "update_p99_ms": ms(ups, 99),
        "update_max_ms": ms(ups, 100),
        "plan_median_ms": ms(plans, 50),
        "plan_p99_ms": ms(plans, 99),
        "update_over_plan": statistics.median(ups) / statistics.median(plans),
        "new_goals": int(goals),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--maps", default="apartment,random64,movingai512")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    machine = {**record(), "cpu_model": cpu_model()}
    results = {}
    for name, env in maps(a.maps.split(",")).items():
        results[name] = bench(env, a.calls)
        r = results[name]
        print(f"{r['map']}: update median {r['update_median_ms']:.3f} ms, p99 {r['update_p99_ms']:.3f} ms; "
              f"plan median {r['plan_median_ms']:.3f} ms, p99 {r['plan_p99_ms']:.3f} ms; "
              f"ratio {r['update_over_plan']:.2f}; {r['new_goals']} new goals", flush=True)  # fmt: skip
    out = {"benchmark": "bench_online", "machine": machine, "load_average_at_end": load_average(), "results": results}
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
