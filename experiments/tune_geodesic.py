"""Schedule variants of the distance transform on the current device (notes for
BENCHMARKS.md, which set the defaults in ``jaxplace/geodesic.py``): the in-line band
(``BAND``), how the column pass reaches the columns (``COLUMN_PASS``) and how a pass
runs its sweeps (``SWEEP``).

For each variant: one 64x64 map with 14 sources (median ms, rounds), and a batch of
64x64 maps (maps/s). Usage: ``python experiments/tune_geodesic.py [BATCH] [--out F]``.
"""

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxplace import geodesic  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_geodesic import median_time, random_map, sources_on  # noqa: E402

VARIANTS = [(band, col, "interleaved") for band in (0, 1, 2) for col in ("native", "transpose")]
VARIANTS += [(1, "transpose", "scan"), (2, "transpose", "scan")]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("batch", type=int, nargs="?", default=64)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--variants", help="comma list of BAND:COLUMN_PASS:SWEEP (default: all)")
    args = ap.parse_args(argv)
    variants = VARIANTS
    if args.variants:
        variants = [(int(b), c, w) for b, c, w in (v.split(":") for v in args.variants.split(","))]
    rng = np.random.default_rng(0)
    frees = np.stack([random_map(64, 64, 0.1, rng) for _ in range(args.batch)])
    srcs = np.stack([sources_on(f, 14, rng) for f in frees])
    fd, sd = jnp.asarray(frees), jnp.asarray(srcs)
    print(f"device {jax.devices()[0].device_kind}, batch {args.batch}", flush=True)
    defaults = (geodesic.BAND, geodesic.COLUMN_PASS, geodesic.SWEEP)
    rows = []
    try:
        for band, col, sweep in variants:
            geodesic.BAND, geodesic.COLUMN_PASS, geodesic.SWEEP = band, col, sweep
            # fresh function objects: jit's trace cache is keyed on the function
            one = jax.jit(lambda f, s: geodesic.distance_cells(f, s))
            many = jax.jit(jax.vmap(lambda f, s: geodesic.distance_cells(f, s)))
            t_one = median_time(lambda: one(fd[0], sd[0]), max(args.reps, 20))
            t_many = median_time(lambda: many(fd, sd), args.reps)
            rounds = int(one(fd[0], sd[0])[1])
            row = {"band": band, "column_pass": col, "sweep": sweep, "one_map_ms": t_one * 1e3, "rounds": rounds,
                   "maps_per_s": args.batch / t_many, "max_rounds_batch": int(np.max(many(fd, sd)[1]))}  # fmt: skip
            rows.append(row)
            print(
                f"band {band} {col:9s} {sweep:11s}: one map {t_one * 1e3:.2f} ms ({rounds} rounds), "
                f"batch {args.batch / t_many:,.0f} maps/s",
                flush=True,
            )
    finally:
        geodesic.BAND, geodesic.COLUMN_PASS, geodesic.SWEEP = defaults
    if args.out:
        args.out.write_text(
            json.dumps({"device": jax.devices()[0].device_kind, "batch": args.batch, "rows": rows}, indent=1)
        )


if __name__ == "__main__":
    main()
