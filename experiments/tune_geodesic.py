"""Schedule/variant sweep for the distance transform on the current device (notes for
BENCHMARKS.md): in-row radix, packed vs two-array state, row vs row+column sweeps;
maps/s for a batch of 64x64 maps (14 sources each)."""

import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxplace import geodesic  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_geodesic import random_map, sources_on  # noqa: E402

VARIANTS = [
    # (radix, packed, schedule)
    (4, False, "rows"),
    (2, True, "rows"),
    (4, True, "rows"),
    (2, True, "rows+cols"),
    (4, True, "rows+cols"),
    (4, False, "rows+cols"),
]


def main():
    rng = np.random.default_rng(0)
    batch = int(sys.argv[1]) if len(sys.argv) > 1 else 4096
    frees = np.stack([random_map(64, 64, 0.1, rng) for _ in range(batch)])
    srcs = np.stack([sources_on(f, 14, rng) for f in frees])
    fd, sd = jnp.asarray(frees), jnp.asarray(srcs)
    print(f"device {jax.devices()[0]}, batch {batch}")
    defaults = (geodesic.RADIX, geodesic.RADIX_PACKED, geodesic.PACKED_MAX_CELLS, geodesic.SCHEDULE)
    for radix, packed, schedule in VARIANTS:
        geodesic.RADIX = geodesic.RADIX_PACKED = radix
        geodesic.PACKED_MAX_CELLS = 1 << 30 if packed else 0
        geodesic.SCHEDULE = schedule
        fn = jax.jit(jax.vmap(geodesic.distance_cells))
        d, it = fn(fd, sd)
        d.block_until_ready()
        ts = []
        for _ in range(3):
            t = time.perf_counter()
            fn(fd, sd)[0].block_until_ready()
            ts.append(time.perf_counter() - t)
        print(
            f"radix {radix} packed {packed} {schedule}: {batch / min(ts):,.0f} maps/s, max iterations {int(np.max(it))}",
            flush=True,
        )
    geodesic.RADIX, geodesic.RADIX_PACKED, geodesic.PACKED_MAX_CELLS, geodesic.SCHEDULE = defaults


if __name__ == "__main__":
    main()
