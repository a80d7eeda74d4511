"""The machine a benchmark ran on, recorded beside its figures.

Every benchmark's JSON carries this block, so that a figure in BENCHMARKS.md can be
traced to the device, the host, the JAX version and how busy the host was. The load
average matters on a shared CPU machine: a figure measured at load 4 on 2 cores is
not comparable with one measured at load 0.
"""

from __future__ import annotations

import os
import platform


def record() -> dict:
    """The device JAX runs on, the host, the versions and the load average now."""
    import jax

    dev = jax.devices()[0]
    return {
        "device": str(dev),
        "device_kind": dev.device_kind,
        "local_devices": jax.local_device_count(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
    }


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``), else what ``platform`` says."""
    from pathlib import Path

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages now (for the end of a run)."""
    return [round(x, 2) for x in os.getloadavg()]
