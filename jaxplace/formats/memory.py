"""How much memory the machine has left, and the two refusals of work sized before
it starts.

Commands estimate what a request costs before allocating it and chunk it or refuse
it with an ``InputError`` (``jaxplace plan`` on a map too large, ``jaxplace evaluate
--trajectories 1000000000``) instead of being killed half way. ``check_count``
refuses a count of work (rows, pixels, objects, messages) above its limit, naming
the figure, the limit and the flag that raises it; ``check_memory`` refuses work
whose estimated memory exceeds half of what is available, naming both figures.
"""

from __future__ import annotations

import os

from jaxplace.base.errors import InputError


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


def device_free_bytes(device=None) -> int | None:
    """Memory free on ``device`` (default: JAX's first device): its allocator's limit
    less what is in use where the device reports it (GPUs), else the host's
    ``available_bytes`` (CPUs, whose arrays live in host memory)."""
    import jax

    device = device or jax.devices()[0]
    try:
        stats = device.memory_stats() or {}
    except Exception:  # a backend without memory statistics
        stats = {}
    if "bytes_limit" in stats:
        return max(0, int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0)))
    return available_bytes()


def gib(n: float) -> str:
    """Bytes as a short human-readable size."""
    if n >= 1024**3:
        return f"{n / 1024**3:.1f} GiB"
    if n >= 1024**2:
        return f"{n / 1024**2:.0f} MiB"
    return f"{n / 1024:.0f} KiB"


def check_count(figure: int, limit: int, unit: str, flag: str, *, file: str | None = None) -> None:
    """Refuse ``figure`` units of work above ``limit``: ``InputError`` naming the
    figure, the limit and ``flag``, the option that raises the limit."""
    if figure > limit:
        raise InputError(f"{figure:,} {unit}, more than the limit of {limit:,} (raise it with {flag})", file=file, field=flag)


def check_memory(need: int, what: str, hint: str, *, file: str | None = None, field: str | None = None) -> None:
    """Refuse work whose memory estimate ``need`` (bytes) exceeds half of what is
    available (``available_bytes``): ``InputError`` naming both and what to do (``hint``)."""
    free = available_bytes()
    if free is not None and need > free // 2:
        raise InputError(
            f"{what} needs about {gib(need)} of memory, more than half of the {gib(free)} available; {hint}",
            file=file,
            field=field,
        )


__all__ = ["available_bytes", "check_count", "check_memory", "device_free_bytes", "gib"]
