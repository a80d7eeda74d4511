"""Recorded trajectories: the objects a person used, in order, and how long at each.

The one type every source of recorded data is converted to (a user's trajectory
file, a converted activity log, the MIT PlaceLab replay); ``sim.sampling.replay``
turns them into simulated trajectories.
"""

from __future__ import annotations

from typing import NamedTuple


class Recorded(NamedTuple):
    """One recorded trajectory."""

    env: int  # index into the environments
    objects: tuple[int, ...]  # object indices (at least 2)
    dwell: tuple[float, ...]  # s at each object
    start: str | None = None  # when it began (ISO time), if known


__all__ = ["Recorded"]
