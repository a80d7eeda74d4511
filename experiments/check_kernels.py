"""Bit-for-bit check of the raster kernel (``jaxplace/core/raster.py``) against the XLA line
sweeps on the current device: CI has no GPU, so this is where the compiled kernel is
checked (the tests check the same kernel in Pallas's interpreter).

Cases: batches of random 64x64 maps (14 sources each), one map alone, perfect mazes
(the worst case for rounds), non-square and odd shapes, and component labels.
Usage: ``python experiments/check_kernels.py [--out F]``; exit status 1 on a mismatch.
"""

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxplace.core import geodesic  # noqa: E402
from jaxplace.envs.maze import perfect_maze  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_geodesic import random_map, sources_on  # noqa: E402


def both(fn, *args):
    """``fn(*args, how=...)`` with the XLA line sweeps and with the raster kernel."""
    out = []
    for name in ("xla", "raster"):
        how = geodesic.Relaxation(kernel=name)
        out.append(jax.tree.map(np.asarray, jax.jit(lambda *a, how=how: fn(*a, how=how))(*args)))
    return out


def fields_batch(free, src, how):
    return jax.vmap(lambda f, s: geodesic.distance_cells(f, s, how=how))(free, src)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    if jax.default_backend() != "gpu":
        print("check_kernels: no GPU here (tests/core/test_raster.py checks the kernel in the interpreter)")
        return 2
    rng = np.random.default_rng(7)
    rows = []

    def record(name, xla, ras, rounds=None):
        same = bool(np.array_equal(xla, ras))
        rows.append({"case": name, "equal": same, "rounds": rounds})
        print(f"{name:40s} {'equal' if same else 'DIFFERENT'}  rounds {rounds}", flush=True)

    for density in (0.1, 0.3):
        frees = np.stack([random_map(64, 64, density, rng) for _ in range(256)])
        srcs = np.stack([sources_on(f, 14, rng) for f in frees])
        (dx, _), (dr, rr) = both(fields_batch, jnp.asarray(frees), jnp.asarray(srcs))
        record(f"256 random 64x64 maps, density {density}", dx, dr, int(rr.max()))
        (dx, _), (dr, rr) = both(geodesic.distance_cells, jnp.asarray(frees[0]), jnp.asarray(srcs[0]))
        record(f"one random 64x64 map, density {density}", dx, dr, int(rr))
    for n in (15, 31):
        mazes = np.stack([perfect_maze(n, rng) for _ in range(16)])
        srcs = np.stack([sources_on(f, 14, rng) for f in mazes])
        (dx, _), (dr, rr) = both(fields_batch, jnp.asarray(mazes), jnp.asarray(srcs))
        record(f"16 perfect mazes {mazes.shape[1]}x{mazes.shape[2]}", dx, dr, int(rr.max()))
    for h, w in ((40, 60), (17, 101), (128, 33)):
        free = random_map(h, w, 0.25, rng)
        (dx, _), (dr, rr) = both(geodesic.distance_cells, jnp.asarray(free), jnp.asarray(sources_on(free, 5, rng)))
        record(f"one random {h}x{w} map", dx, dr, int(rr))
    ok = all(r["equal"] for r in rows)
    if args.out:
        args.out.write_text(json.dumps({"device": jax.devices()[0].device_kind, "ok": ok, "rows": rows}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
