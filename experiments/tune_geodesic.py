"""Schedule/variant sweep for the distance transform on the current device (notes for
BENCHMARKS.md): in-row radix, and maps/s for batched 64x64 maps."""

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


def main():
    rng = np.random.default_rng(0)
    batch = int(sys.argv[1]) if len(sys.argv) > 1 else 4096
    frees = np.stack([random_map(64, 64, 0.1, rng) for _ in range(batch)])
    srcs = np.stack([sources_on(f, 14, rng) for f in frees])
    fd, sd = jnp.asarray(frees), jnp.asarray(srcs)
    print(f"device {jax.devices()[0]}, batch {batch}")
    for radix, packed in ((2, False), (4, False), (8, False), (2, True), (4, True), (8, True), (16, True)):
        geodesic.RADIX = radix
        geodesic.PACKED_MAX_CELLS = 1 << 30 if packed else 0
        fn = jax.jit(jax.vmap(geodesic.distance_cells))
        d, it = fn(fd, sd)
        d.block_until_ready()
        ts = []
        for _ in range(3):
            t = time.perf_counter()
            fn(fd, sd)[0].block_until_ready()
            ts.append(time.perf_counter() - t)
        print(f"radix {radix} packed {packed}: {batch / min(ts):,.0f} maps/s, max iterations {int(np.max(it))}", flush=True)


if __name__ == "__main__":
    main()
