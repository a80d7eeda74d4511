"""One evaluation shared by several processes (a multi-host run, ``jaxplace.base.devices``).

Every process builds the same setup (``pipeline.setup``), runs its contiguous share
of the trajectories (``devices.process_slice``, with the noise they have in the whole
set) and writes its results to ``SHARDS/part-I-of-N.npz``; process 0 waits for every
part (``JAXPLACE_MERGE_TIMEOUT`` seconds, default 3600), merges them in order into
the result of a run of one process (``base.batching.merge``), and removes the parts.
"""

from __future__ import annotations

import io
import os
import shutil
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxplace.base import batching, devices
from jaxplace.base.errors import InputError
from jaxplace.evaluation.pipeline import Evaluation, evaluation, run_loop, setup
from jaxplace.formats.files import write_file
from jaxplace.sim.dynamics import KINEMATIC


def part_name(index: int, count: int) -> str:
    """The file of process ``index``'s results."""
    return f"part-{index:04d}-of-{count:04d}.npz"


def wait_for_parts(shards: Path, count: int, timeout: float) -> list[Path]:
    """Every process's part, once all are there (``InputError`` naming the first
    missing one after ``timeout`` seconds)."""
    paths = [shards / part_name(i, count) for i in range(count)]
    deadline = time.monotonic() + timeout
    while not all(p.exists() for p in paths):
        if time.monotonic() > deadline:
            missing = [p for p in paths if not p.exists()]
            raise InputError(f"no result from {len(missing)} process(es) after {timeout:g} s", file=str(missing[0]))
        time.sleep(0.2)
    return paths


def evaluate_share(
    envs,
    trajectories,
    seed: int,
    approaches: tuple[str, ...],
    processes: devices.Processes,
    shards,
    *,
    protocol=None,
    training=None,
    interaction=None,
    dynamics=KINEMATIC,
    chunk: int = 128,
    progress: bool = False,
    devices: int | None = None,
    next_model=None,
) -> Evaluation | None:
    """This process's share of the evaluation (module doc; arguments as
    ``pipeline.evaluate``); process 0 returns the merged ``Evaluation``, the others
    None."""
    from jaxplace.base import devices as devices_mod

    t0 = time.perf_counter()
    mesh = devices_mod.local_mesh(devices)
    su = setup(envs, trajectories, seed, protocol=protocol, training=training, interaction=interaction, next_model=next_model)
    part = devices_mod.process_slice(len(su.trajectories.env), processes)
    result = run_loop(
        su, approaches, seed, dynamics=dynamics, chunk=chunk, progress=progress, devices=mesh.size, part=part
    )
    leaves, treedef = jax.tree_util.tree_flatten(result)
    shards = Path(shards)
    shards.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, *leaves)
    name = part_name(processes.index, processes.count)
    write_file(shards / name, buf.getvalue())
    if processes.index != 0:
        if progress:
            print(f"process {processes.index} wrote {shards / name}", file=sys.stderr)
        return None
    timeout = float(os.environ.get("JAXPLACE_MERGE_TIMEOUT", "3600"))
    parts = []
    for path in wait_for_parts(shards, processes.count, timeout):
        with np.load(path) as z:
            parts.append(jax.tree_util.tree_unflatten(treedef, [z[f"arr_{k}"] for k in range(len(leaves))]))
    merged = batching.merge(parts)  # the shares in process order: the items in input order
    shutil.rmtree(shards, ignore_errors=True)
    return evaluation(
        su,
        merged,
        approaches,
        seed,
        dynamics=dynamics,
        devices=devices_mod.describe(mesh),
        processes=processes.count,
        timing_s={"simulation_and_merge": round(time.perf_counter() - t0, 3)},
    )


__all__ = ["evaluate_share", "part_name", "wait_for_parts"]
