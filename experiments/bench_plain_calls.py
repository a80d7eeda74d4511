"""Benchmark: the public entry points called plainly, against the same function under
``jax.jit``, second call, in the same run (goal: plain within 2x of jitted).

A benchmark, not a test. On one 64 x 64 map (10 % blocked) with 14 objects, for each
entry point:

* ``eager``: the function itself without any compilation (``entry_point``'s ``.plain``),
  which is what a plain call cost before the entry points were compiled and cached;
* ``plain``: ``jaxplace.<fn>(...)`` as a notebook user calls it: the first call
  (compiles) and the median of the following calls;
* ``jitted``: ``jax.jit`` of the plain function, median of calls after the first;
* ``plain / jitted``: the ratio of the two medians.

``geodesic_distance`` is also timed against scipy's Dijkstra (C, graph prebuilt) on the
same map. ``prune`` cannot be jitted (its result's size depends on the data): its
reference is the time of its two compiled kernels alone, so the ratio is the host
work around them.

Plain and jitted calls alternate (``reps`` rounds), so that a change of the machine's
load during the run affects both alike; each figure is a median.

Usage: ``python experiments/bench_plain_calls.py [--reps N] [--out results.json]``
(``--quick`` for a smoke run). Runs on whatever ``jax.devices()`` gives: on a GPU
machine run it as is; prints a Markdown table and writes the numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import load_average, record  # noqa: E402

import jaxplace as jp  # noqa: E402
from jaxplace.core import candidates  # noqa: E402


def first_call(fn) -> float:
    t = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t


def interleaved(fns, reps: int) -> list[float]:
    """Median seconds of each of ``fns`` (already warm), called in turn ``reps`` times,
    so that a change of the machine's load during the run hits them alike."""
    ts = [[] for _ in fns]
    for _ in range(reps):
        for i, fn in enumerate(fns):
            t = time.perf_counter()
            jax.block_until_ready(fn())
            ts[i].append(time.perf_counter() - t)
    return [statistics.median(t) for t in ts]


def timed(fn, reps: int) -> tuple[float, float]:
    """(first call, median of ``reps`` further calls), seconds, results ready."""
    t = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return first, statistics.median(ts)


def scipy_dijkstra(free: np.ndarray, sources: np.ndarray):
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dr, dc in jp.NEIGHBOURS.tolist():
        for r in range(h):
            for c in range(w):
                rr, cc = r + dr, c + dc
                if not (0 <= rr < h and 0 <= cc < w and free[r, c] and free[rr, cc]):
                    continue
                if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                    continue
                rows.append(idx[r, c])
                cols.append(idx[rr, cc])
                vals.append(np.sqrt(2.0) if dr and dc else 1.0)
    graph = sp.csr_matrix((vals, (rows, cols)), shape=(h * w, h * w))
    flat = sources[:, 0] * w + sources[:, 1]
    return lambda: dijkstra(graph, indices=flat)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    reps = 3 if args.quick else args.reps
    machine = record()

    rng = np.random.default_rng(0)
    free = rng.random((64, 64)) >= 0.1
    cells = np.argwhere(free)
    src = cells[rng.choice(len(cells), 14, replace=False)].astype(np.int32)
    classes = rng.integers(0, 17, 14)
    scene = jp.make_scene(free, 0.25, src, classes)
    config = jp.FieldConfig()
    sizes = jp.static_sizes(config, 0.25, free.shape)
    setup_prepare = jax.jit(jp.prepare.plain, static_argnames=("max_steps", "snap_cells"))  # warms no timed cache
    fields = setup_prepare(scene, config, **sizes)
    model, params = jp.default_model(), jp.Params().as_arrays()
    people = cells[rng.choice(len(cells), 256, replace=False)].astype(np.int32)
    obs_all = jax.vmap(lambda c, t: jp.make_observation(c, t, 0.8))(
        jnp.asarray(people), jnp.asarray(rng.uniform(-np.pi, np.pi, 256), jnp.float32)
    )
    obs1 = jax.tree.map(lambda x: x[0], obs_all)
    b = 16
    stack = lambda x: jax.tree.map(lambda y: jnp.stack([y] * b), x)  # noqa: E731
    batch = (stack(params), stack(scene), stack(fields), stack(model), jax.tree.map(lambda x: x[:b], obs_all))
    cand = jp.prune(scene, fields, model)

    free_j, src_j = jnp.asarray(free), jnp.asarray(src)
    jit = {
        "geodesic_distance": jax.jit(jp.geodesic_distance.plain),
        "prepare": jax.jit(jp.prepare.plain, static_argnames=("max_steps", "snap_cells")),
        "plan": jax.jit(jp.plan.plain, static_argnums=5),
        "plan_with_utility": jax.jit(jp.plan_with_utility.plain, static_argnums=5),
        "plan_states": jax.jit(jp.plan_states.plain, static_argnums=5),
        "plan_batch": jax.jit(jp.plan_batch.plain, static_argnums=5),
    }
    cases = {
        # name: (plain call, jitted call, eager call or None)
        "geodesic_distance": (
            lambda: jp.geodesic_distance(free, src, 0.25),
            lambda: jit["geodesic_distance"](free_j, src_j, 0.25),
            lambda: jp.geodesic_distance.plain(free_j, src_j, 0.25),
        ),
        "prepare": (
            lambda: jp.prepare(scene, config),
            lambda: jit["prepare"](scene, config, **sizes),
            lambda: jp.prepare.plain(scene, config, **sizes),
        ),
        "plan": (
            lambda: jp.plan(params, scene, fields, model, obs1),
            lambda: jit["plan"](params, scene, fields, model, obs1, 4, None),
            lambda: jp.plan.plain(params, scene, fields, model, obs1),
        ),
        "plan (pruned candidates)": (
            lambda: jp.plan(params, scene, fields, model, obs1, 4, cand),
            lambda: jit["plan"](params, scene, fields, model, obs1, 4, cand),
            None,
        ),
        "plan_with_utility": (
            lambda: jp.plan_with_utility(params, scene, fields, model, obs1),
            lambda: jit["plan_with_utility"](params, scene, fields, model, obs1, 4),
            None,
        ),
        "plan_states (256 observations)": (
            lambda: jp.plan_states(params, scene, fields, model, obs_all),
            lambda: jit["plan_states"](params, scene, fields, model, obs_all, 4, None),
            None,
        ),
        f"plan_batch ({b} scenes)": (
            lambda: jp.plan_batch(*batch),
            lambda: jit["plan_batch"](*batch, 4, None),
            None,
        ),
    }
    rows = []
    for name, (plain, jitted, eager) in cases.items():
        p_first, j_first = first_call(plain), first_call(jitted)
        p_med, j_med = interleaved([plain, jitted], reps)
        e_med = timed(eager, max(1, reps // 10))[1] if eager is not None and not args.quick else None
        rows.append(
            {
                "entry point": name,
                "eager_s": e_med,
                "plain_first_s": p_first,
                "plain_s": p_med,
                "jitted_first_s": j_first,
                "jitted_s": j_med,
                "plain_over_jitted": p_med / j_med,
            }
        )

    # prune: a host call; its reference is its two compiled kernels alone
    helpable = jnp.asarray(candidates.helpable_objects(scene, model))
    prune = lambda: jp.prune(scene, fields, model)  # noqa: E731

    def kernels():
        keep = np.asarray(candidates._keep_mask_jit(fields.inv_dist, scene.free, fields.label, helpable))
        idx = np.flatnonzero(keep)
        g = jnp.asarray(np.asarray(fields.inv_dist).reshape(14, -1)[:, idx].T)
        support = jnp.asarray(np.argsort(-np.asarray(g).sum(axis=1))[:128].astype(np.int32))
        return candidates._hull_keep_jit(g, jnp.asarray(np.asarray(fields.label).reshape(-1)[idx]), support, 256)

    k_first = first_call(kernels)
    p_med, k_med = interleaved([prune, kernels], max(3, reps // 4))
    rows.append(
        {
            "entry point": "prune (host call; reference: its compiled kernels)",
            "eager_s": None,
            "plain_first_s": None,  # its kernels were compiled by the setup (the candidates of "plan (pruned)")
            "plain_s": p_med,
            "jitted_first_s": k_first,
            "jitted_s": k_med,
            "plain_over_jitted": p_med / k_med,
        }
    )
    dij_first, dij = timed(scipy_dijkstra(free, src), reps)

    print(f"device {machine['device']}, {machine['processor']}, jax {machine['jax']}, reps {reps}")
    print("| entry point | eager (ms) | plain 1st call (s) | plain (ms) | jitted (ms) | plain / jitted |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        eager = "" if r["eager_s"] is None else f"{1e3 * r['eager_s']:.1f}"
        first = "" if r["plain_first_s"] is None else f"{r['plain_first_s']:.2f}"
        print(
            f"| {r['entry point']} | {eager} | {first} | {1e3 * r['plain_s']:.3f} | "
            f"{1e3 * r['jitted_s']:.3f} | {r['plain_over_jitted']:.2f}x |"
        )
    geo = rows[0]
    print(
        f"\ngeodesic_distance plain {1e3 * geo['plain_s']:.2f} ms vs scipy Dijkstra {1e3 * dij:.2f} ms "
        f"({dij / geo['plain_s']:.2f}x scipy's speed)"
    )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        result = {
            "benchmark": "experiments/bench_plain_calls.py",
            **machine,
            "load_average_at_end": load_average(),
            "map": "64x64, 10% blocked, 14 objects, resolution 0.25 m, default FieldConfig",
            "reps": reps,
            "rows": rows,
            "scipy_dijkstra_s": dij,
        }
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
