"""Where the raster kernel overtakes the XLA line sweeps on a GPU (sets
``geodesic.Relaxation.auto_min_fields``, the field count from which ``kernel = "auto"``
picks the raster kernel; notes in BENCHMARKS.md).

One program of the raster kernel relaxes ``RasterConfig.block`` fields one cell after
another, so a few fields leave the GPU idle, while the XLA path is launch-bound for
small batches and memory-bound for large ones. For batches of N maps (14 fields
each; random 64x64 maps with 10 % and 30 % blocked, perfect 63x63 mazes) this times
both kernels in the same run, checks they agree bit for bit, and reports the ratio.
Usage: ``python experiments/kernel_crossover.py [--sizes 1,16,...] [--out F]``.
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
from bench_geodesic import median_time, random_map, sources_on  # noqa: E402

SIZES = (1, 4, 16, 64, 128, 256, 512, 1024, 2048, 4096, 16384)


def time_kernel(name: str, frees, srcs, reps: int):
    how = geodesic.Relaxation(kernel=name)
    fn = jax.jit(jax.vmap(lambda f, s: geodesic.distance_cells(f, s, how=how)))
    t = median_time(lambda: fn(frees, srcs), reps)
    out, rounds = fn(frees, srcs)
    return t, np.asarray(out), int(np.max(rounds))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    if jax.default_backend() != "gpu":
        print("kernel_crossover: no GPU here (the raster kernel would run in Pallas's interpreter)")
        return 2
    sizes = [int(s) for s in args.sizes.split(",")]
    rng = np.random.default_rng(3)
    cases = {
        "random 64x64, 10 % blocked": lambda: random_map(64, 64, 0.1, rng),
        "random 64x64, 30 % blocked": lambda: random_map(64, 64, 0.3, rng),
        "perfect maze 63x63": lambda: perfect_maze(31, rng),
    }
    print(f"device {jax.devices()[0].device_kind}", flush=True)
    rows, ok = [], True
    for name, make in cases.items():
        pool = np.stack([make() for _ in range(max(sizes))])
        pool_src = np.stack([sources_on(f, 14, rng) for f in pool])
        for n in sizes:
            if name.startswith("perfect") and n > 4096:
                continue  # hundreds of ms per call already at 4096
            frees, srcs = jnp.asarray(pool[:n]), jnp.asarray(pool_src[:n])
            reps = 10 if n <= 1024 else 3
            t_x, d_x, r_x = time_kernel("xla", frees, srcs, reps)
            t_r, d_r, r_r = time_kernel("raster", frees, srcs, reps)
            same = bool(np.array_equal(d_x, d_r))
            ok &= same
            row = {"case": name, "maps": n, "fields": 14 * n, "xla_ms": t_x * 1e3, "raster_ms": t_r * 1e3,
                   "raster_over_xla": t_x / t_r, "xla_rounds": r_x, "raster_rounds": r_r, "equal": same}  # fmt: skip
            rows.append(row)
            print(
                f"{name:28s} {n:6d} maps: xla {t_x * 1e3:8.2f} ms ({n / t_x:9,.0f} maps/s), "
                f"raster {t_r * 1e3:8.2f} ms ({n / t_r:9,.0f} maps/s), raster {t_x / t_r:5.2f}x"
                f"{'' if same else '  DIFFERENT'}",
                flush=True,
            )
            if args.out:  # written as it goes: a run cut short keeps what it measured
                args.out.write_text(json.dumps({"device": jax.devices()[0].device_kind, "rows": rows}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
