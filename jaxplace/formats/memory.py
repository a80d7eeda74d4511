"""How much memory the machine has left, to size work before it starts.

Commands estimate the memory a piece of work takes before allocating it and chunk
it or refuse it with an ``InputError`` (``jaxplace plan`` on a map too large,
``jaxplace evaluate --trajectories 1000000000``) instead of being killed half way.
"""

from __future__ import annotations

import os


def available_bytes() -> int | None:
    """Memory available to a new allocation (Linux ``MemAvailable``; elsewhere the
    physical memory), or None if the system does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def gib(n: float) -> str:
    """Bytes as a short human-readable size."""
    if n >= 1024**3:
        return f"{n / 1024**3:.1f} GiB"
    return f"{n / 1024**2:.0f} MiB"


__all__ = ["available_bytes", "gib"]
