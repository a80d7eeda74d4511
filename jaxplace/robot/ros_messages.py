"""ROS 2 messages as the online planner's inputs, and its goals as ROS 2 poses.

The one conversion between ROS messages and ``robot.track``'s samples and events,
shared by the bag replay (``robot.bag``, messages deserialized by ``rosbags``) and
the ROS 2 node (``jaxplace.ros``, messages of ``rclpy``): every function reads
attributes only, so it takes either kind of message, or any object with the
message's fields (the tests use plain namespaces).

Person tracks (``TRACK_TYPES``):

* ``people_msgs/msg/People`` (wg-perception/people, the ROS navigation stack's
  people layer): a position and a velocity per person, no orientation; the track id
  is the person's ``name`` (``TrackIds``: a whole number is the id, any other name
  gets an id of its own in order of first appearance, from ``NAMED_IDS_FROM``);
* ``spencer_tracking_msgs/msg/TrackedPersons`` (SPENCER): position, orientation and
  velocity per track; the yaw is the pose's quaternion's, its variance the pose
  covariance's yaw element ``[5, 5]``. A variance above ``YAW_VAR_UNKNOWN`` (that of
  a yaw spread evenly over the circle) says nothing about the yaw (trackers write a
  large value such as 99999 for an unknown orientation) and is read as unknown;
* ``geometry_msgs/msg/PoseArray`` (leg_tracker and other detectors): positions only,
  no velocity, no yaw; the track id is the pose's index in the array.

A sample whose position is not finite is dropped (a tracker's placeholder); a
velocity that is not finite is read as none.

Interaction events: ``std_msgs/msg/String`` whose ``data`` names the object (its name
in the environment, or its index as a whole number when no object has that name).
The robot's pose (``POSE_TYPES``): ``nav_msgs/msg/Odometry``,
``geometry_msgs/msg/PoseStamped`` or ``geometry_msgs/msg/PoseWithCovarianceStamped``.

Frames: the planner works in the ``map`` frame (``base.frame``, REP 103). A message
in another frame is read through a ``Transform2D``, the pose of that frame in
``map`` (a static transform: positions are moved and rotated, velocities and yaws
rotated). ``frame_of`` drops a leading ``/`` (ROS 1's ``/map``).

Stamps are seconds as floats (``stamp_of``) for the planner and nanoseconds as
integers (``stamp_ns``) for writing, so that a goal carries its track message's
stamp exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from jaxplace.robot.track import TrackSample

#: The planner's frame (REP 103's ``map``; the frame of every goal it sends).
MAP_FRAME = "map"
#: Person-track message types and the name of their kind.
TRACK_TYPES = {
    "people_msgs/msg/People": "people",
    "spencer_tracking_msgs/msg/TrackedPersons": "spencer",
    "geometry_msgs/msg/PoseArray": "pose_array",
}
#: Interaction events: an object's name per message.
EVENT_TYPES = ("std_msgs/msg/String",)
#: The robot's pose.
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
#: The goals the planner sends, and their topic by default.
GOAL_TYPE = "geometry_msgs/msg/PoseStamped"
DEFAULT_GOAL_TOPIC = "/jaxplace/goal"
#: A yaw variance above this (rad^2; pi^2 / 3, that of a yaw uniform on the circle)
#: is read as an unknown yaw.
YAW_VAR_UNKNOWN = math.pi**2 / 3
#: Ids of people_msgs names that are not whole numbers start here (above any
#: 32-bit id a tracker writes as a name).
NAMED_IDS_FROM = 2**32


class Transform2D(NamedTuple):
    """The pose of a frame in ``map``: a point ``p`` of the frame is at
    ``(x, y) + R(yaw) p`` in ``map``."""

    x: float = 0.0  # m
    y: float = 0.0  # m
    yaw: float = 0.0  # rad

    def point(self, px: float, py: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return self.x + c * px - s * py, self.y + s * px + c * py

    def vector(self, vx: float, vy: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return c * vx - s * vy, s * vx + c * vy

    def angle(self, yaw: float) -> float:
        return yaw + self.yaw


IDENTITY = Transform2D()


class TrackIds:
    """Track ids of people_msgs names (module doc): ``"12"`` is 12, any other name the
    next id from ``NAMED_IDS_FROM`` in order of first appearance."""

    def __init__(self) -> None:
        self.named: dict[str, int] = {}

    def __call__(self, name: str) -> int:
        text = str(name).strip()
        if text.isdigit() and text.isascii():
            return int(text)
        if text not in self.named:
            self.named[text] = NAMED_IDS_FROM + len(self.named)
        return self.named[text]

    def find(self, name: str) -> int | None:
        """The id of ``name`` if it is a whole number or was seen, else ``None``."""
        text = str(name).strip()
        if text.isdigit() and text.isascii():
            return int(text)
        return self.named.get(text)


# --------------------------------------------------------------------------- stamps, frames, angles


def stamp_ns(header) -> int:
    """A header's stamp in nanoseconds."""
    t = header.stamp
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def stamp_of(header) -> float:
    """A header's stamp in seconds."""
    return stamp_ns(header) * 1e-9


def split_ns(ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of a stamp in nanoseconds (a ROS ``Time``)."""
    return ns // 1_000_000_000, ns % 1_000_000_000


def frame_of(msg) -> str:
    """A stamped message's frame, without a leading ``/``."""
    return str(msg.header.frame_id).lstrip("/")


def yaw_of_quaternion(q) -> float:
    """The rotation about ``z`` of a quaternion (``x, y, z, w`` attributes)."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_of_yaw(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` about ``z``."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _velocity(t: Transform2D, vx: float, vy: float) -> tuple[float, float]:
    if not _finite(vx, vy):
        return math.nan, math.nan
    return t.vector(vx, vy)


# --------------------------------------------------------------------------- person tracks


def people_samples(msg, transform: Transform2D = IDENTITY, ids: TrackIds | None = None) -> list[TrackSample]:
    """The samples of a ``people_msgs/People`` (module doc), in ``map``."""
    ids = TrackIds() if ids is None else ids
    stamp = stamp_of(msg.header)
    out = []
    for p in msg.people:
        px, py = float(p.position.x), float(p.position.y)
        if not _finite(px, py):
            continue
        x, y = transform.point(px, py)
        vx, vy = _velocity(transform, float(p.velocity.x), float(p.velocity.y))
        out.append(TrackSample(stamp, x, y, vx, vy, math.nan, math.inf, ids(p.name)))
    return out


def spencer_samples(msg, transform: Transform2D = IDENTITY) -> list[TrackSample]:
    """The samples of a ``spencer_tracking_msgs/TrackedPersons`` (module doc), in ``map``."""
    stamp = stamp_of(msg.header)
    out = []
    for track in msg.tracks:
        pose = track.pose.pose
        px, py = float(pose.position.x), float(pose.position.y)
        if not _finite(px, py):
            continue
        x, y = transform.point(px, py)
        twist = track.twist.twist.linear
        vx, vy = _velocity(transform, float(twist.x), float(twist.y))
        yaw_var = float(track.pose.covariance[35])
        yaw = yaw_of_quaternion(pose.orientation)
        if not (_finite(yaw, yaw_var) and 0.0 <= yaw_var <= YAW_VAR_UNKNOWN):
            yaw, yaw_var = math.nan, math.inf
        else:
            yaw = transform.angle(yaw)
        out.append(TrackSample(stamp, x, y, vx, vy, yaw, yaw_var, int(track.track_id)))
    return out


def pose_array_samples(msg, transform: Transform2D = IDENTITY) -> list[TrackSample]:
    """The samples of a ``geometry_msgs/PoseArray`` (module doc): positions only, the
    track id the pose's index."""
    stamp = stamp_of(msg.header)
    out = []
    for i, pose in enumerate(msg.poses):
        px, py = float(pose.position.x), float(pose.position.y)
        if _finite(px, py):
            x, y = transform.point(px, py)
            out.append(TrackSample(stamp, x, y, track_id=i))
    return out


def track_samples(kind: str, msg, transform: Transform2D = IDENTITY, ids: TrackIds | None = None) -> list[TrackSample]:
    """The samples of a track message of ``kind`` (a value of ``TRACK_TYPES``)."""
    if kind == "people":
        return people_samples(msg, transform, ids)
    if kind == "spencer":
        return spencer_samples(msg, transform)
    if kind == "pose_array":
        return pose_array_samples(msg, transform)
    raise ValueError(f"unknown track kind {kind!r} (known: {', '.join(TRACK_TYPES.values())})")


# --------------------------------------------------------------------------- the robot, events, goals


def robot_pose(msg, transform: Transform2D = IDENTITY) -> tuple[float, float, float] | None:
    """``(x, y, yaw)`` in ``map`` of an ``Odometry``, ``PoseStamped`` or
    ``PoseWithCovarianceStamped`` (``None`` if its position is not finite)."""
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    px, py = float(pose.position.x), float(pose.position.y)
    if not _finite(px, py):
        return None
    x, y = transform.point(px, py)
    return x, y, transform.angle(yaw_of_quaternion(pose.orientation))


def event_object(msg, names: Sequence[str]) -> int | str:
    """The object a ``std_msgs/String`` event names: its name (stripped) if an object
    has it, else its index if the text is a whole number, else the name as given
    (which the environment then refuses)."""
    text = str(msg.data).strip()
    if text in names:
        return text
    if text.isdigit() and text.isascii():
        return int(text)
    return text


def fill_pose_stamped(msg, ns: int, x: float, y: float, yaw: float, frame: str = MAP_FRAME):
    """Set a ``PoseStamped``'s header and pose (a goal): stamp ``ns``, position
    ``(x, y, 0)``, a rotation by ``yaw``. Returns ``msg``."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(ns)
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(x), float(y), 0.0
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_of_yaw(yaw)
    return msg


__all__ = [
    "DEFAULT_GOAL_TOPIC",
    "EVENT_TYPES",
    "GOAL_TYPE",
    "IDENTITY",
    "MAP_FRAME",
    "NAMED_IDS_FROM",
    "POSE_TYPES",
    "TRACK_TYPES",
    "YAW_VAR_UNKNOWN",
    "TrackIds",
    "Transform2D",
    "event_object",
    "fill_pose_stamped",
    "frame_of",
    "people_samples",
    "pose_array_samples",
    "quaternion_of_yaw",
    "robot_pose",
    "spencer_samples",
    "split_ns",
    "stamp_ns",
    "stamp_of",
    "track_samples",
    "yaw_of_quaternion",
]
