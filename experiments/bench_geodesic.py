"""Benchmark: geodesic distance fields and the planner core.

A benchmark, not a test. Everything is measured in ONE run on the machine it runs
on, each figure next to its reference measured in the same run:

1. distance fields, 14 sources, jaxplace vs scipy's Dijkstra (C implementation,
   graph prebuilt, i.e. the reference's best case) on 40x60, 64x64, 256x256 and
   512x512 random maps (10 % blocked) and a worst case (a perfect maze);
2. throughput of batched maps (14 fields each) at 64x64, maps/s;
3. planner core with fields cached, states/s on one 64x64 map with 14 objects,
   against a vectorised numpy implementation of the same SPEC 5-9 pipeline
   (batched over states, float32), and against a plain ``argmax(a @ invD)``.

Usage: ``python experiments/bench_geodesic.py [--quick] [--out results.json]``.
Prints a Markdown table; ``--out`` writes the numbers as JSON.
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

from machine import record  # noqa: E402

import jaxplace as jp  # noqa: E402
from jaxplace.base import grid
from jaxplace.core import geodesic  # noqa: E402
from jaxplace.envs.maze import perfect_maze as _perfect_maze  # noqa: E402

NB = grid.NEIGHBOURS


def median_time(fn, reps: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        jax.block_until_ready(fn())
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


# ----------------------------------------------------------------------------- maps


def random_map(h: int, w: int, p: float, rng) -> np.ndarray:
    return rng.random((h, w)) >= p


def sources_on(free: np.ndarray, k: int, rng) -> np.ndarray:
    cells = np.argwhere(free)
    return cells[rng.choice(len(cells), k, replace=False)].astype(np.int32)


def scipy_graph(free: np.ndarray):
    import scipy.sparse as sp

    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dr, dc in NB.tolist():
        a = free[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
        b = free[max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)]
        ok = a & b
        if dr and dc:
            ok &= free[max(0, dr) : h - max(0, -dr), max(0, -dc) : w - max(0, dc)]
            ok &= free[max(0, -dr) : h - max(0, dr), max(0, dc) : w - max(0, -dc)]
        ia = idx[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)][ok]
        ib = idx[max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)][ok]
        rows.append(ia)
        cols.append(ib)
        vals.append(np.full(ia.size, np.sqrt(2.0) if dr and dc else 1.0))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w))


# ----------------------------------------------------------------------------- 1. fields


def bench_fields(cases, reps: int, rng, how: geodesic.Relaxation = geodesic.DEFAULT_RELAXATION) -> list[dict]:
    from scipy.sparse.csgraph import dijkstra

    fields = jax.jit(lambda f, s: geodesic.distance_cells(f, s, how=how))
    out = []
    for name, free in cases:
        src = sources_on(free, 14, rng)
        free_d, src_d = jnp.asarray(free), jnp.asarray(src)
        t_jax = median_time(lambda: fields(free_d, src_d), reps)
        d, it = fields(free_d, src_d)
        g = scipy_graph(free)
        w = free.shape[1]
        t_ref = median_time(lambda: dijkstra(g, indices=src[:, 0] * w + src[:, 1]), reps, warmup=0)
        ref = dijkstra(g, indices=src[:, 0] * w + src[:, 1]).reshape(d.shape)
        fin = np.isfinite(ref)
        err = float(np.max(np.abs(np.asarray(d)[fin] - ref[fin])))
        same_inf = bool(np.array_equal(np.isinf(np.asarray(d)), ~fin))
        out.append(
            {
                "case": name,
                "shape": list(free.shape),
                "jaxplace_s": t_jax,
                "scipy_dijkstra_s": t_ref,
                "speedup_vs_scipy": t_ref / t_jax,
                "iterations": int(it),
                "max_abs_err_cells": err,
                "inf_pattern_equal": same_inf,
            }
        )
        print(f"  fields {name}: {t_jax * 1e3:.2f} ms vs scipy {t_ref * 1e3:.2f} ms ({t_ref / t_jax:.2f}x)", flush=True)
    return out


# ----------------------------------------------------------------------------- 2. batched maps


def bench_map_batch(batch: int, reps: int, rng, how: geodesic.Relaxation = geodesic.DEFAULT_RELAXATION) -> dict:
    from scipy.sparse.csgraph import dijkstra

    frees = np.stack([random_map(64, 64, 0.1, rng) for _ in range(batch)])
    srcs = np.stack([sources_on(f, 14, rng) for f in frees])
    fn = jax.jit(jax.vmap(lambda f, s: geodesic.distance_cells(f, s, how=how)))
    fd, sd = jnp.asarray(frees), jnp.asarray(srcs)
    t = median_time(lambda: fn(fd, sd), reps)
    # reference: scipy Dijkstra, one map after another (a sample of maps, scaled)
    n_ref = min(batch, 32)
    graphs = [scipy_graph(f) for f in frees[:n_ref]]

    def ref():
        for g, s in zip(graphs, srcs[:n_ref]):
            dijkstra(g, indices=s[:, 0] * 64 + s[:, 1])

    t_ref = median_time(ref, max(1, reps // 2), warmup=0) / n_ref
    print(f"  batch of {batch} 64x64 maps: {batch / t:,.0f} maps/s vs scipy {1 / t_ref:,.0f} maps/s", flush=True)
    return {
        "batch": batch,
        "maps_per_s": batch / t,
        "scipy_maps_per_s": 1.0 / t_ref,
        "speedup_vs_scipy": (batch / t) * t_ref,
    }


# ----------------------------------------------------------------------------- 3. planner core


def numpy_planner(
    params: jp.Params,
    dist,
    heading,
    inv,
    label,
    free,
    obj_class,
    interaction,
    help_cls,
    cells,
    theta,
    speed,
    last,
    robot,
):
    """Vectorised numpy SPEC 5-9 over a batch of states on one map (float32, all
    objects reachable from every state, no snapping: the benchmark's states are on
    free cells of one component). The reference for the states/s figure."""
    f32 = np.float32
    k = dist.shape[0]
    d_h = dist[:, cells[:, 0], cells[:, 1]].T  # [B,K]
    th = heading[:, cells[:, 0], cells[:, 1]].T
    on = d_h <= 0
    da = np.abs((theta[:, None] - np.where(on, theta[:, None], np.nan_to_num(th)) + np.pi) % (2 * np.pi) - np.pi)
    da = np.where(on, 0, da).astype(f32)
    v = np.maximum(speed, params.min_speed)[:, None]
    dt = d_h / v + np.where(da > params.away_angle, 1 / params.f_update, 0)
    lik = (da + params.eps_a) ** -params.alpha_a * (dt + params.eps_t) ** -params.alpha_t
    m = np.bincount(obj_class, minlength=17).astype(f32)
    base = interaction[obj_class[:, None], obj_class[None, :]] / m[obj_class][None, :]
    np.fill_diagonal(base, 0)
    t_mat = (base / base.sum(1, keepdims=True)).astype(f32)
    prior = t_mat[last]  # [B,K]
    b1 = lik * prior
    b1 /= b1.sum(1, keepdims=True)
    bels = [b1]
    for _ in range(3):
        bels.append(bels[-1] @ t_mat)
    bel = np.stack(bels, 1)  # [B,N,K]
    mu = bel.mean(-1, keepdims=True)
    sd = bel.std(-1, keepdims=True)
    sig = bel > mu + sd
    sig = np.where(sig.any(-1, keepdims=True), sig, True)
    h = help_cls[obj_class]
    w = (sig & h).sum(-1) / sig.sum(-1)
    keep = np.cumprod(1 - w, axis=1)
    c = w * np.concatenate([np.ones((len(w), 1)), keep[:, :-1]], 1)
    a = ((c[..., None] * bel).sum(1) * h).astype(f32)
    u = a @ inv.reshape(k, -1)
    cand = (free & (label == label[robot[0, 0], robot[0, 1]])).reshape(-1)
    u = np.where(cand[None], u, -np.inf)
    idx = u.argmax(1)
    return idx, bel, w


def bench_planner(n_states: int, reps: int, rng, with_numpy: bool = True) -> dict:
    free = random_map(64, 64, 0.1, rng)
    lab = np.asarray(grid.components(free))
    main = np.bincount(lab[free]).argmax()
    free = lab == main  # one component
    objs = sources_on(free, 14, rng)
    classes = np.arange(14) % 17
    scene = jp.make_scene(free, 0.25, objs, classes)
    sizes = jp.static_sizes(jp.FieldConfig(), 0.25)
    fields = jax.jit(jp.prepare, static_argnames=("max_steps", "snap_cells"))(scene, **sizes)
    inter = rng.random((17, 17)).astype(np.float32) + 0.05
    inter /= inter.sum(1, keepdims=True)
    model = jp.make_model(inter)
    params = jp.Params().as_arrays()
    cells = np.argwhere(free)[rng.integers(0, free.sum(), n_states)].astype(np.int32)
    robot = np.argwhere(free)[rng.integers(0, free.sum())].astype(np.int32)
    obs = jp.Observation(
        jnp.asarray(cells),
        jnp.asarray(rng.uniform(-np.pi, np.pi, n_states), jnp.float32),
        jnp.asarray(rng.uniform(0.0, 1.5, n_states), jnp.float32),
        jnp.asarray(rng.integers(0, 14, n_states), jnp.int32),
        jnp.full(n_states, -1, jnp.int32),
        jnp.broadcast_to(jnp.asarray(robot), (n_states, 2)),
    )
    fn = jax.jit(jp.plan_states, static_argnums=5)
    # the dense utility map is [states, H*W] floats: compare on at most 1M states
    n_dense = min(n_states, 1_000_000)
    obs_d = jax.tree.map(lambda x: x[:n_dense], obs)
    t_dense = median_time(lambda: fn(params, scene, fields, model, obs_d, 4, None), reps) * n_states / n_dense
    cand = jp.prune(scene, fields, model)
    t = median_time(lambda: fn(params, scene, fields, model, obs, 4, cand), reps)
    res = fn(params, scene, fields, model, obs, 4, cand)
    dense = fn(params, scene, fields, model, obs_d, 4, None)
    out = {
        "states": n_states,
        "states_per_s": n_states / t,
        "dense_states_per_s": n_states / t_dense,
        "candidates": int((np.asarray(cand.index) >= 0).sum()),
        "free_cells": int(free.sum()),
        "pruned_equals_dense": float(
            np.mean(np.all(np.asarray(res.target)[:n_dense] == np.asarray(dense.target), axis=1))
        ),
    }

    # plain argmax(a @ invD) (no belief at all), dense like the utility map above:
    # on at most 1M states ([states, H*W] floats: 4M states would take 61 GiB)
    inv = fields.inv_dist.reshape(14, -1)
    a_rand = jnp.asarray(rng.random((n_dense, 14)), jnp.float32)
    plain = jax.jit(lambda a: jnp.argmax(jnp.dot(a, inv, precision=jax.lax.Precision.HIGHEST), axis=1))
    t_plain = median_time(lambda: plain(a_rand), reps)
    out["plain_argmax_states_per_s"] = n_dense / t_plain

    if with_numpy:
        n_np = min(n_states, 20000)
        args = [np.asarray(x) for x in (fields.dist, fields.heading, fields.inv_dist, fields.label)]
        p_np = jp.Params()
        sl = slice(0, n_np)
        np_args = (
            p_np,
            *args,
            free,
            classes,
            inter,
            np.asarray(jp.default_help()),
            cells[sl],
            np.asarray(obs.theta)[sl],
            np.asarray(obs.speed)[sl],
            np.asarray(obs.last_object)[sl],
            np.asarray(obs.robot_cell)[sl],
        )
        t_np = median_time(lambda: numpy_planner(*np_args), max(1, reps // 2), warmup=1)
        idx_np, bel_np, _ = numpy_planner(*np_args)
        tgt = np.asarray(res.target)[sl]
        agree = float(np.mean(tgt[:, 0] * 64 + tgt[:, 1] == idx_np))
        out.update(
            {
                "numpy_states_per_s": n_np / t_np,
                "speedup_vs_numpy": (n_states / t) / (n_np / t_np),
                "target_agreement_with_numpy": agree,
                "belief_max_abs_diff_vs_numpy": float(np.max(np.abs(np.asarray(res.belief)[sl] - bel_np))),
            }
        )
    print(f"  planner: {out['states_per_s']:,.0f} states/s", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes only (smoke run)")
    ap.add_argument("--out", type=Path, help="write results as JSON here")
    ap.add_argument("--map-batch", type=int, default=None, help="maps per batch (default: 256 CPU, 16384 GPU)")
    ap.add_argument("--states", type=int, default=None, help="planner states (default: 100k CPU, 4M GPU)")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: fields,batch,planner")
    ap.add_argument("--kernel", choices=("xla", "raster", "auto"), help="Relaxation.kernel (default: the library's)")
    args = ap.parse_args(argv)
    how = geodesic.DEFAULT_RELAXATION._replace(**({"kernel": args.kernel} if args.kernel else {}))
    skip = set(filter(None, args.skip.split(",")))
    rng = np.random.default_rng(0)
    dev = jax.devices()[0]
    gpu = dev.platform == "gpu"
    info = {**record(), "kernel": how.kernel}
    print(
        f"# bench_geodesic on {info['device_kind']} ({info['cpu_count']} CPUs), jax {info['jax']}, "
        f"kernel {info['kernel']}",
        flush=True,
    )
    results: dict = {"machine": info}
    sizes = [(40, 60), (64, 64)] if args.quick else [(40, 60), (64, 64), (256, 256), (512, 512)]
    if "fields" not in skip:
        cases = [(f"random {h}x{w}", random_map(h, w, 0.1, rng)) for h, w in sizes]
        cases.append(("maze 63x63", _perfect_maze(31, rng)))
        if not args.quick:
            cases.append(("maze 127x127", _perfect_maze(63, rng)))
        results["fields"] = bench_fields(cases, reps=3 if not args.quick else 2, rng=rng, how=how)
    if "batch" not in skip:
        batch = args.map_batch or (16384 if gpu else (32 if args.quick else 256))
        results["map_batch"] = bench_map_batch(batch, reps=3, rng=rng, how=how)
    if "planner" not in skip:
        n = args.states or (4_000_000 if gpu else (10_000 if args.quick else 100_000))
        results["planner"] = bench_planner(n, reps=5, rng=rng)

    print("\n| part | case | jaxplace | reference | ratio |\n|---|---|---|---|---|")
    for r in results.get("fields", []):
        print(
            f"| fields | {r['case']} | {r['jaxplace_s'] * 1e3:.2f} ms ({r['iterations']} rounds) | scipy {r['scipy_dijkstra_s'] * 1e3:.2f} ms | {r['speedup_vs_scipy']:.2f}x |"
        )
    if "map_batch" in results:
        r = results["map_batch"]
        print(
            f"| map batch | {r['batch']} x 64x64, 14 fields | {r['maps_per_s']:,.0f} maps/s | scipy {r['scipy_maps_per_s']:,.0f} maps/s | {r['speedup_vs_scipy']:.1f}x |"
        )
    if "planner" in results:
        r = results["planner"]
        if "numpy_states_per_s" in r:
            print(
                f"| planner | {r['states']:,} states, 64x64, 14 obj | {r['states_per_s']:,.0f} states/s | numpy {r['numpy_states_per_s']:,.0f} states/s | {r['speedup_vs_numpy']:.1f}x |"
            )
        print(f"| planner | dense utility (no pruning) | {r['dense_states_per_s']:,.0f} states/s | | |")
        print(f"| planner | plain argmax(a @ invD) | {r['plain_argmax_states_per_s']:,.0f} states/s | | |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
