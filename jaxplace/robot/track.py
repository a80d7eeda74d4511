"""What a robot observes of people: samples of person tracks and interaction events.

These are the inputs of the online planner (``robot.online.Planner``), whatever
produced them: a person tracker's messages (people_msgs, spencer, leg_tracker), a
replayed bag, or the perception step on keypoints (``robot.perception``). Positions,
velocities and yaws are in the robot's metric map frame (``base.frame``: ``x``,
``y`` in metres, yaw counter-clockwise from ``x``); a quantity the source does not
give is NaN (a yaw whose variance is unknown has ``yaw_var = inf``).
"""

from __future__ import annotations

import math
from typing import NamedTuple


class TrackSample(NamedTuple):
    """One observation of one tracked person."""

    stamp: float  # s, the observation's time
    x: float  # m, map frame
    y: float  # m, map frame
    vx: float = math.nan  # m/s; NaN: the tracker gives no velocity
    vy: float = math.nan  # m/s
    yaw: float = math.nan  # rad, body or torso orientation; NaN: none
    yaw_var: float = math.inf  # rad^2, the yaw's variance; inf: unknown (the yaw is not used)
    track_id: int = 0  # the tracker's id of the person


class Interaction(NamedTuple):
    """The person used an object (a detected or reported interaction)."""

    stamp: float  # s
    object: int | str  # the object's index in its environment, or its name
    track_id: int = 0  # who used it


__all__ = ["Interaction", "TrackSample"]
