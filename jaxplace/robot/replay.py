"""The online planner fed a stream of recorded messages, as a robot would feed it.

A ``Recording`` is what a robot heard: person-track messages (each a stamp and the
samples of every person seen), interaction events and robot poses, in the ``map``
frame (``robot.track``; ``robot.bag`` reads one from a ROS 2 bag). ``replay`` runs
``robot.online.Planner`` over it:

* one update per track message, in stamp order (messages of equal stamps in the
  order recorded), at the message's stamp;
* the robot's pose of an update is the newest pose stamped at or before it (none
  before the first pose);
* the events of an update are those stamped after the previous update, up to and
  including its stamp; an event that names no person (``FOLLOWED``: a topic of
  object names) is the followed person's. Events after the last track message are
  not used.

``Session`` is the same rule one message at a time (the ROS 2 node's): poses and
events are kept until the next track message.

Events from the tracks alone come from ``robot.perception.track_events`` (the person
stays within ``event_radius`` of an object for ``event_dwell`` seconds).

Outputs: ``goals`` (each new goal with its track message's stamp), ``csv_text`` (one
row per update, ``CSV_COLUMNS``) and ``counts``.
"""

from __future__ import annotations

import csv
import io
from collections import Counter
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from jaxplace.base.errors import Where
from jaxplace.base.frame import centre_of
from jaxplace.robot.online import Planner, Update
from jaxplace.robot.track import Interaction, TrackSample

#: The track id of an event that names no person: the person followed at its update.
FOLLOWED = -1
#: Memory an update of a replay keeps (bytes): about 1,480 measured on the apartment
#: (``experiments/converter_memory.py``), rounded up; its path grows with the map
#: (``update_bytes``).
BYTES_PER_UPDATE = 2048


def update_bytes(shape: tuple[int, int]) -> int:
    """The memory one update keeps on a map of ``shape`` cells: ``BYTES_PER_UPDATE`` and
    a path (int64 row and column) as long as the map's height and width together."""
    return BYTES_PER_UPDATE + 16 * (int(shape[0]) + int(shape[1]))


class TrackMessage(NamedTuple):
    """One person-track message: its stamp and the samples of everyone it holds."""

    stamp: float  # s
    stamp_ns: int  # the same stamp in nanoseconds (the goals carry it)
    samples: tuple[TrackSample, ...]


class RobotPose(NamedTuple):
    stamp: float  # s
    x: float  # m, map frame
    y: float  # m
    yaw: float  # rad


class Recording(NamedTuple):
    """What a robot heard (module doc); each list in stamp order."""

    tracks: list[TrackMessage]
    events: list[Interaction]
    poses: list[RobotPose]


class Goal(NamedTuple):
    """A goal sent: the stamp of the track message that set it and its pose in ``map``."""

    stamp_ns: int
    x: float
    y: float
    yaw: float
    cell: tuple[int, int]


def sort_recording(tracks, events, poses) -> Recording:
    """A ``Recording`` of the messages in stamp order (stable: equal stamps keep their order)."""
    return Recording(
        sorted(tracks, key=lambda m: m.stamp_ns),
        sorted(events, key=lambda e: float(e.stamp)),
        sorted(poses, key=lambda p: p.stamp),
    )


# --------------------------------------------------------------------------- events from tracks


def object_points(env) -> np.ndarray:
    """float [K, 2]: the map-frame centre of each object's cell."""
    return np.array([centre_of(env.frame, int(r), int(c)) for r, c in env.obj_cell], np.float64).reshape(-1, 2)


# --------------------------------------------------------------------------- running the planner


class Session:
    """The planner fed one message at a time (module doc)."""

    def __init__(self, planner: Planner):
        self.planner = planner
        self.pose: tuple[float, float, float] | None = None
        self.pending: list[Interaction] = []

    def robot(self, x: float, y: float, yaw: float = 0.0) -> None:
        """The robot's newest pose, for the next update."""
        self.pose = (float(x), float(y), float(yaw))

    def event(self, event: Interaction) -> None:
        """An interaction, for the next update."""
        self.pending.append(event)

    def tracks(self, stamp: float, samples: Sequence[TrackSample], with_utility: bool = False) -> Update:
        """One update at a track message's ``stamp`` with the pending events."""
        chosen = self.planner.choose_track(list(samples))
        who = chosen.track_id if chosen is not None else self.planner.track_id
        events = [e._replace(track_id=who) if int(e.track_id) == FOLLOWED and who is not None else e for e in self.pending]
        self.pending = []
        return self.planner.update(
            list(samples) or None, robot_pose=self.pose, events=events, stamp=stamp, with_utility=with_utility
        )


def resolve_events(events: Sequence[Interaction], env, where: Where) -> list[Interaction]:
    """Events with objects as indices (``InputError`` at ``where`` for an object the
    environment does not have), so that a bad name fails before any planning."""
    return [e._replace(object=env.object_index(e.object, where)) for e in events]


def replay(planner: Planner, recording: Recording, progress: Callable[[int], None] | None = None) -> list[Update]:
    """The planner's updates over a recording (module doc), one per track message.
    ``progress(n)``: called with the number of updates done, every 256 and at the end."""
    session = Session(planner)
    poses, events = recording.poses, recording.events
    pi = ei = 0
    out = []
    for n, m in enumerate(recording.tracks, 1):
        while pi < len(poses) and poses[pi].stamp <= m.stamp:
            session.robot(poses[pi].x, poses[pi].y, poses[pi].yaw)
            pi += 1
        while ei < len(events) and float(events[ei].stamp) <= m.stamp:
            session.event(events[ei])
            ei += 1
        u = session.tracks(m.stamp, m.samples)
        out.append(u._replace(path=np.array(u.path)))  # its own copy: not a view of the padded path buffer
        if progress is not None and (n % 256 == 0 or n == len(recording.tracks)):
            progress(n)
    return out


# --------------------------------------------------------------------------- outputs


def goals(updates: Sequence[Update], recording: Recording) -> list[Goal]:
    """The goals sent: each update with a new goal, at its track message's stamp."""
    return [
        Goal(m.stamp_ns, *u.goal_pose, u.goal)
        for u, m in zip(updates, recording.tracks)
        if u.new_goal and u.goal_pose is not None
    ]


#: The columns of ``csv_text``: the stamp (s), the planner's status, the smoothed
#: person (m, rad, m/s; empty before any sample), the followed track, the planner's
#: target and the goal (cells; the goal's pose in m and rad), whether the goal is new,
#: U at the target and at the goal, the last object used and the most likely next
#: object (bel^1's top) with its probability.
CSV_COLUMNS = (
    "stamp",
    "status",
    "person_x",
    "person_y",
    "person_yaw",
    "person_speed",
    "track_id",
    "target_row",
    "target_col",
    "goal_row",
    "goal_col",
    "goal_x",
    "goal_y",
    "goal_yaw",
    "new_goal",
    "utility",
    "goal_utility",
    "last_object",
    "top_object",
    "top_belief",
)


def _name(env, k: int) -> str:
    if k < 0:
        return ""
    names = env.obj_name
    return names[k] if names and names[k] else str(k)


def _num(x) -> str:
    return "" if x is None else f"{x:.9g}"


def csv_rows(updates: Sequence[Update], env) -> list[list[str]]:
    """The rows of ``csv_text`` (without the header)."""
    rows = []
    for u in updates:
        person = u.person if u.person is not None else (None,) * 4
        target = u.target if u.target is not None else ("", "")
        goal = u.goal if u.goal is not None else ("", "")
        pose = u.goal_pose if u.goal_pose is not None else (None,) * 3
        bel = np.asarray(u.belief)
        top = int(np.argmax(bel[0])) if bel.size and u.person is not None else -1
        rows.append(
            [
                f"{u.stamp:.9f}",
                u.status,
                *(_num(v) for v in person),
                "" if u.track_id is None else str(u.track_id),
                *(str(v) for v in target),
                *(str(v) for v in goal),
                *(_num(v) for v in pose),
                "1" if u.new_goal else "0",
                _num(u.utility),
                _num(u.goal_utility),
                _name(env, u.last_object),
                _name(env, top),
                _num(float(bel[0, top])) if top >= 0 else "",
            ]
        )
    return rows


def csv_text(updates: Sequence[Update], env) -> str:
    """One row per update (``CSV_COLUMNS``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    w.writerows(csv_rows(updates, env))
    return buf.getvalue()


def counts(recording: Recording, updates: Sequence[Update], sent: Sequence[Goal]) -> dict:
    """How many messages went in and what came out."""
    return {
        "track_messages": len(recording.tracks),
        "track_samples": sum(len(m.samples) for m in recording.tracks),
        "events": len(recording.events),
        "robot_poses": len(recording.poses),
        "updates": len(updates),
        "goals": len(sent),
        "status": dict(sorted(Counter(u.status for u in updates).items())),
    }


__all__ = [
    "BYTES_PER_UPDATE",
    "update_bytes",
    "CSV_COLUMNS",
    "FOLLOWED",
    "Goal",
    "Recording",
    "RobotPose",
    "Session",
    "TrackMessage",
    "counts",
    "csv_rows",
    "csv_text",
    "goals",
    "object_points",
    "replay",
    "resolve_events",
    "sort_recording",
]
