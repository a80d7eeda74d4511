"""Devices: a batch axis sharded over the local devices (``jax.sharding``), and the
processes of a multi-host run (``jax.distributed``).

Every batched program of jaxplace (closed-loop trajectories, planned scenarios, sweep
combinations, tuning batches) maps independent items along one leading axis, so
sharding is data parallel: the batch is padded to a multiple of the device count (by
repeating an item; the copies are dropped from the results; ``batching`` lays the
calls out and runs them), placed with a
``NamedSharding`` over a one-axis ``Mesh`` named ``"batch"``, and the same jitted
program runs on every device on its shard; everything else is replicated. Results
come back in input order and are the same as on one device (the items are
independent and each is computed by the same program).

Several hosts: ``initialize_from_env`` calls ``jax.distributed.initialize`` when the
usual environment says so (``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES``,
``JAX_PROCESS_ID``, or a SLURM allocation); ``process_slice`` gives each process its
contiguous share of the items.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "batch"


def local_mesh(count: int | None = None) -> Mesh:
    """A one-axis mesh (``"batch"``) over the first ``count`` local devices (all by
    default). ``ValueError`` if more are asked for than there are."""
    devs = jax.local_devices()
    n = len(devs) if count is None else int(count)
    if not 1 <= n <= len(devs):
        raise ValueError(f"{n} devices asked for; this process has {len(devs)} ({devs[0].platform})")
    return Mesh(np.array(devs[:n]), (AXIS,))


def mesh_for(count: int | None, field: str = "--devices") -> Mesh:
    """``local_mesh(count)`` for a user's request: ``InputError`` naming ``field`` if
    more devices are asked for than there are."""
    from jaxplace.base.errors import InputError

    try:
        return local_mesh(count)
    except ValueError as e:
        raise InputError(str(e), field=field) from None


def padded_size(n: int, mesh: Mesh) -> int:
    """``n`` rounded up to a multiple of the mesh's device count."""
    d = mesh.size
    return -(-int(n) // d) * d


def shard(tree, mesh: Mesh, axis: int = 0):
    """Place every array of ``tree`` on ``mesh`` split along ``axis`` (its size a
    multiple of the device count)."""
    spec = PartitionSpec(*([None] * axis + [AXIS]))
    return jax.device_put(tree, NamedSharding(mesh, spec))


def replicate(tree, mesh: Mesh):
    """Place every array of ``tree`` whole on every device of ``mesh``."""
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec()))


def describe(mesh: Mesh) -> list[str]:
    """The devices of a mesh, for JSON records."""
    return [f"{d.platform}:{d.id} ({getattr(d, 'device_kind', '')})" for d in mesh.devices.reshape(-1)]


class Processes(NamedTuple):
    index: int  # this process
    count: int  # processes in the run


def initialize_from_env() -> Processes:
    """Join a multi-host run if the environment describes one, else a run of one.

    Read, in order: ``JAX_COORDINATOR_ADDRESS`` with ``JAX_NUM_PROCESSES`` and
    ``JAX_PROCESS_ID``; or a SLURM allocation with several tasks (``SLURM_NTASKS`` > 1:
    ``jax.distributed.initialize`` reads SLURM's variables itself). Call it before
    anything else touches JAX's devices; calling it twice is harmless."""
    if jax.distributed.is_initialized():
        return Processes(jax.process_index(), jax.process_count())
    addr = os.environ.get("JAX_COORDINATOR_ADDRESS")
    if addr:
        n = int(os.environ["JAX_NUM_PROCESSES"])
        i = int(os.environ["JAX_PROCESS_ID"])
        if n > 1:
            jax.distributed.initialize(coordinator_address=addr, num_processes=n, process_id=i)
        return Processes(i, n)
    if int(os.environ.get("SLURM_NTASKS", "1")) > 1:
        jax.distributed.initialize()
        return Processes(jax.process_index(), jax.process_count())
    return Processes(0, 1)


def process_slice(n: int, processes: Processes) -> slice:
    """The contiguous share of ``n`` items of process ``processes.index`` (the first
    ``n % count`` processes take one more)."""
    base, extra = divmod(int(n), processes.count)
    i = processes.index
    start = i * base + min(i, extra)
    return slice(start, start + base + (1 if i < extra else 0))


__all__ = [
    "AXIS",
    "Processes",
    "describe",
    "initialize_from_env",
    "local_mesh",
    "mesh_for",
    "padded_size",
    "process_slice",
    "replicate",
    "shard",
]
