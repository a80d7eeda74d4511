"""Schedule variants of the distance transform on the current device (notes for
BENCHMARKS.md, which set the defaults in ``jaxplace/core/geodesic.py`` and
``jaxplace/core/raster.py``).

A variant is ``xla:BAND:COLUMN_PASS:SWEEP`` (the line sweeps: in-line band, how the
column pass reaches the columns, how a pass runs its sweeps) or
``raster:BLOCK:WARPS[:SCHEDULE]`` (the Pallas raster kernel: fields per program, warps
per program, sweep cycle from ``raster.SCHEDULES``; interpreted where there is no GPU, so only for small checks there).

For each variant: one 64x64 map with 14 sources (median ms, rounds) and a batch of
64x64 maps (maps/s); every variant's batch result is compared bit for bit with the
first variant's. Usage: ``python experiments/tune_geodesic.py [BATCH] [--variants V,V]
[--out F]``.
"""

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxplace.core import geodesic, raster  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_geodesic import median_time, random_map, sources_on  # noqa: E402

VARIANTS = [f"xla:{band}:{col}:interleaved" for band in (0, 1, 2) for col in ("native", "transpose")]
VARIANTS += ["xla:1:transpose:scan", "xla:2:transpose:scan"]
VARIANTS += [f"raster:{b}:{w}" for b, w in ((32, 1), (64, 2), (128, 4))] + ["raster:32:1:rows"]


def relaxation(variant: str) -> geodesic.Relaxation:
    """The ``geodesic.Relaxation`` of a variant name (module doc)."""
    kind, *rest = variant.split(":")
    if kind == "xla":
        return geodesic.Relaxation(kernel="xla", band=int(rest[0]), column_pass=rest[1], sweep=rest[2])
    if kind == "raster":
        schedule = rest[2] if len(rest) > 2 else "rows+cols"
        return geodesic.Relaxation(kernel="raster", raster=raster.RasterConfig(schedule, int(rest[0]), int(rest[1])))
    raise ValueError(f"unknown variant {variant!r}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("batch", type=int, nargs="?", default=64)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--variants", help="comma list (default: all, see the module docstring)")
    args = ap.parse_args(argv)
    variants = args.variants.split(",") if args.variants else VARIANTS
    rng = np.random.default_rng(0)
    frees = np.stack([random_map(64, 64, 0.1, rng) for _ in range(args.batch)])
    srcs = np.stack([sources_on(f, 14, rng) for f in frees])
    fd, sd = jnp.asarray(frees), jnp.asarray(srcs)
    print(f"device {jax.devices()[0].device_kind}, batch {args.batch}", flush=True)
    rows, first = [], None
    for variant in variants:
        how = relaxation(variant)
        one = jax.jit(lambda f, s, how=how: geodesic.distance_cells(f, s, how=how))
        many = jax.jit(jax.vmap(lambda f, s, how=how: geodesic.distance_cells(f, s, how=how)))
        t_one = median_time(lambda: one(fd[0], sd[0]), max(args.reps, 20))
        t_many = median_time(lambda: many(fd, sd), args.reps)
        rounds = int(one(fd[0], sd[0])[1])
        fields, batch_rounds = many(fd, sd)
        fields = np.asarray(fields)
        first = fields if first is None else first
        same = bool(np.array_equal(fields, first))
        row = {"variant": variant, "one_map_ms": t_one * 1e3, "rounds": rounds, "maps_per_s": args.batch / t_many,
               "max_rounds_batch": int(np.max(batch_rounds)), "equal_to_first": same}  # fmt: skip
        rows.append(row)
        print(
            f"{variant:26s}: one map {t_one * 1e3:.2f} ms ({rounds} rounds), "
            f"batch {args.batch / t_many:,.0f} maps/s (max {row['max_rounds_batch']} rounds), "
            f"{'equal' if same else 'DIFFERENT'}",
            flush=True,
        )
    if args.out:
        args.out.write_text(
            json.dumps({"device": jax.devices()[0].device_kind, "batch": args.batch, "rows": rows}, indent=1)
        )


if __name__ == "__main__":
    main()
