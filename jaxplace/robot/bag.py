"""ROS 2 bags without ROS: person tracks, events and robot poses read from a bag
(``read_bag``), the planner's goals written to one (``goal_bag``), with ``rosbags``.

Both storages of rosbag2 are read and written: ``sqlite3`` (``.db3``) and ``mcap``.
Messages are deserialized with the types of ROS 2 Humble and the non-standard ones
shipped with jaxplace (``jaxplace/robot/msgs``: people_msgs ``Person``/``People``,
spencer_tracking_msgs ``TrackedPerson``/``TrackedPersons``). Where a bag carries
its own definition of a non-standard type (bags of ROS 2 Iron and later, and MCAP
bags, store them), that definition is used: it is the one the data was written
with.

Topics (the conversions are ``robot.ros_messages``'):

* ``tracks``: person tracks, ``ros_messages.TRACK_TYPES``;
* ``events``: interaction events, ``std_msgs/msg/String`` (optional);
* ``robot``: the robot's pose, ``ros_messages.POSE_TYPES`` (optional).

A topic not named is found by its type: the bag's one topic of a known type for the
role. No topic of that kind: an error for ``tracks``, none for the others; several:
an error naming them (name one, or ``""`` for none).

Stamps: tracks and poses are stamped by their headers (a header stamped 0, by a
tracker that does not stamp, by the time the bag recorded the message); a ``String``
has no header and is stamped by the time the bag recorded it.

Frames: every stamped message must be in ``map`` (``ros_messages.MAP_FRAME``),
unless a ``transform`` is given: the pose of the one other frame in ``map``, applied
to every message in that frame. A message in another frame without it, or in a
second non-map frame, is refused (``InputError`` naming the topic and the frame).

Every failure (no such folder, not a bag, an unknown storage, a missing topic, a
topic of a type that cannot be read, a message that cannot be deserialized) raises
``InputError`` naming the bag and, where it applies, the topic.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from typing import NamedTuple

from jaxplace.base.errors import InputError
from jaxplace.formats import yamlio
from jaxplace.robot import ros_messages as rm
from jaxplace.robot.replay import FOLLOWED, Goal, Recording, RobotPose, TrackMessage, sort_recording
from jaxplace.robot.track import Interaction

#: The storages read and written, and the file each writes.
STORAGES = {"sqlite3": "db3", "mcap": "mcap"}
#: The topic the goals go on by default.
DEFAULT_GOAL_TOPIC = rm.DEFAULT_GOAL_TOPIC
#: The rosbag2 format version written (ROS 2 Jazzy's; Humble reads it).
BAG_VERSION = 9
#: What each role reads.
ROLES = {"tracks": tuple(rm.TRACK_TYPES), "events": rm.EVENT_TYPES, "robot": rm.POSE_TYPES}
#: The flag that names each role's topic (for error messages).
ROLE_FLAGS = {"tracks": "--tracks", "events": "--events", "robot": "--robot"}


#: Largest ``metadata.yaml`` read (bytes): a bag of thousands of topics writes tens of KB.
MAX_METADATA_BYTES = 1024 * 1024
#: Memory a message read from a bag keeps (bytes): about 440 measured for a track message of
#: one person (``experiments/converter_memory.py``), rounded up.
BYTES_PER_MESSAGE = 1024


class Topic(NamedTuple):
    """A topic read for a role."""

    role: str
    name: str
    msgtype: str
    messages: int
    frames: tuple[str, ...]  # the frames its messages were in (none for a String)


class BagRecording(NamedTuple):
    """A bag's messages as a ``Recording``, with what was read."""

    recording: Recording
    storage: str  # "sqlite3" or "mcap"
    ros_distro: str | None
    messages: int  # in the whole bag
    topics: dict[str, Topic]  # by role, the roles read
    source_frame: str | None  # the frame the transform was applied to (None: all in map)
    ids: rm.TrackIds  # the track ids of people_msgs names


# --------------------------------------------------------------------------- types


def shipped_types() -> dict:
    """The parse trees of the message types shipped with jaxplace (module doc)."""
    from rosbags.typesys import get_types_from_msg

    typs = {}
    root = resources.files("jaxplace.robot").joinpath("msgs")
    for pkg in sorted(root.iterdir(), key=lambda p: p.name):
        if not pkg.is_dir():
            continue
        for f in sorted(pkg.joinpath("msg").iterdir(), key=lambda p: p.name):
            if f.name.endswith(".msg"):
                typs.update(get_types_from_msg(f.read_text(encoding="utf-8"), f"{pkg.name}/msg/{f.name[:-4]}"))
    return typs


def typestore(definitions: dict[str, tuple[str, str]] | None = None):
    """ROS 2 Humble's types, the types a bag defines (``{msgtype: (format, text)}``,
    format ``"msg"`` or ``"idl"``) where Humble lacks them, and the shipped ones
    for what is still missing."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    typs: dict = {}
    for msgtype, (fmt, text) in (definitions or {}).items():
        if msgtype in store.fielddefs:
            continue
        if fmt == "idl":
            sep = "=" * 80 + "\n"
            for part in text.split(sep)[1:]:
                typs.update(get_types_from_idl(part.split("\n", 1)[1]))
        else:
            typs.update(get_types_from_msg(text, msgtype))
    for name, tree in shipped_types().items():
        typs.setdefault(name, tree)
    store.register({k: v for k, v in typs.items() if k not in store.fielddefs})
    return store


# --------------------------------------------------------------------------- reading


def open_reader(path):
    """A ``rosbags`` reader of the bag folder ``path`` (not opened), or ``InputError``."""
    from rosbags.rosbag2 import Reader, ReaderError

    name = str(path)
    p = Path(path)
    if not p.exists():
        raise InputError("no such bag (a ROS 2 bag is a folder holding metadata.yaml)", file=name)
    if p.is_file():
        if p.suffix == ".bag":
            raise InputError("a ROS 1 bag: convert it to a ROS 2 bag first (rosbags-convert --src FILE --dst DIR)", file=name)
        hint = " (give its folder)" if (p.parent / "metadata.yaml").is_file() else ""
        raise InputError(f"not a ROS 2 bag: a ROS 2 bag is a folder holding metadata.yaml{hint}", file=name)
    if not (p / "metadata.yaml").is_file():
        raise InputError("not a ROS 2 bag: the folder holds no metadata.yaml", file=name)
    # the package's YAML reader first (a regular file of at most MAX_METADATA_BYTES, no
    # aliases, no key twice): rosbags parses it with a loader that expands aliases
    meta = yamlio.read_yaml(p / "metadata.yaml", max_bytes=MAX_METADATA_BYTES)
    if not isinstance(meta, dict) or "rosbag2_bagfile_information" not in meta:
        raise InputError("not a ROS 2 bag: no rosbag2_bagfile_information", file=str(p / "metadata.yaml"))
    try:
        return Reader(p)
    except ReaderError as e:
        raise InputError(f"not a readable ROS 2 bag: {_reason(e)}", file=name) from None
    except (OSError, ValueError, TypeError, AttributeError) as e:
        raise InputError(f"not a readable ROS 2 bag: {_reason(e)}", file=name) from None


def _reason(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text.rstrip(".")


def _pick(role: str, asked: str | None, topics: dict, bag: str) -> str | None:
    """The topic of ``role``: the one asked for (checked), or the bag's one topic of a
    known type; ``None`` if there is none (or ``""`` was asked)."""
    known = ROLES[role]
    flag = ROLE_FLAGS[role]
    if asked is not None:
        if asked == "":
            return None
        if asked not in topics:
            listed = ", ".join(f"{t} ({topics[t].msgtype})" for t in sorted(topics)) or "none"
            raise InputError(f"no topic {asked!r} in the bag (its topics: {listed})", file=bag, field=flag)
        if topics[asked].msgtype not in known:
            raise InputError(
                f"topic {asked!r} is a {topics[asked].msgtype}, which {flag} cannot read (it reads {', '.join(known)})",
                file=bag,
                field=flag,
            )
        return asked
    found = sorted(t for t, info in topics.items() if info.msgtype in known)
    if len(found) > 1:
        raise InputError(
            f"several topics could be the {role} ({', '.join(found)}): name one with {flag} TOPIC", file=bag, field=flag
        )
    if not found:
        if role == "tracks":
            raise InputError(
                f"no person-track topic in the bag (a topic of {', '.join(known)}; name one with {flag})", file=bag
            )
        return None
    return found[0]


class _Frames:
    """The frame rule (module doc) over the messages read."""

    def __init__(self, transform: rm.Transform2D | None, bag: str):
        self.transform, self.bag = transform, bag
        self.source: str | None = None
        self.seen: dict[str, set[str]] = {}

    def of(self, topic: str, msg) -> rm.Transform2D:
        frame = rm.frame_of(msg)
        self.seen.setdefault(topic, set()).add(frame)
        if frame == rm.MAP_FRAME:
            return rm.IDENTITY
        if self.transform is None:
            raise InputError(
                f"topic {topic!r} is in frame {frame!r}, not {rm.MAP_FRAME!r}: give the pose of {frame!r} in "
                f"{rm.MAP_FRAME!r} with --transform X Y YAW",
                file=self.bag,
            )
        if self.source is None:
            self.source = frame
        elif frame != self.source:
            raise InputError(
                f"topic {topic!r} is in frame {frame!r}, a second frame besides {rm.MAP_FRAME!r} and {self.source!r}: "
                "--transform moves one frame into map",
                file=self.bag,
            )
        return self.transform


def _definitions(connections) -> dict[str, tuple[str, str]]:
    from rosbags.interfaces import MessageDefinitionFormat

    out = {}
    for c in connections:
        d = c.msgdef
        if d.format == MessageDefinitionFormat.MSG and d.data:
            out[c.msgtype] = ("msg", d.data)
        elif d.format == MessageDefinitionFormat.IDL and d.data:
            out[c.msgtype] = ("idl", d.data)
    return out


def read_bag(
    path,
    *,
    tracks: str | None = None,
    events: str | None = None,
    robot: str | None = None,
    transform: rm.Transform2D | Sequence[float] | None = None,
    object_names: Sequence[str] = (),
    before_reading: Callable[[dict[str, int]], None] | None = None,
) -> BagRecording:
    """The recording of a bag (module doc). ``tracks``, ``events``, ``robot``: topic
    names (``None``: found by type; ``""``: none); ``transform``: the pose
    ``(x, y, yaw)`` of the bag's other frame in ``map``; ``object_names``: the
    environment's object names (how an event's text is read,
    ``ros_messages.event_object``). Events name no person (``replay.FOLLOWED``).
    ``before_reading({role: messages})``: called with the chosen topics' message
    counts from the bag's metadata before any message is read (it sizes the work and
    may refuse it: ``jaxplace replay --max-messages``)."""
    name = str(path)
    if transform is not None and not isinstance(transform, rm.Transform2D):
        transform = rm.Transform2D(*(float(v) for v in transform))
    reader = open_reader(path)
    try:
        reader.open()
    except Exception as e:  # a corrupt database or MCAP file: rosbags raises what its storage raises
        raise InputError(f"not a readable ROS 2 bag: {_reason(e)}", file=name) from None
    try:
        topics = reader.topics
        chosen = {role: _pick(role, asked, topics, name) for role, asked in (("tracks", tracks), ("events", events), ("robot", robot))}
        chosen = {role: t for role, t in chosen.items() if t is not None}
        if before_reading is not None:
            before_reading({role: int(topics[t].msgcount) for role, t in chosen.items()})
        conns = {role: [c for c in reader.connections if c.topic == t] for role, t in chosen.items()}
        try:
            store = typestore(_definitions([c for cs in conns.values() for c in cs]))
        except Exception as e:  # a definition rosbags cannot parse or that clashes with a standard one
            raise InputError(f"cannot read the bag's message definitions: {_reason(e)}", file=name) from None
        frames = _Frames(transform, name)
        ids = rm.TrackIds()
        by_conn = {c.id: role for role, cs in conns.items() for c in cs}
        track_msgs, event_list, poses = [], [], []
        counts = dict.fromkeys(chosen, 0)
        all_conns = [c for cs in conns.values() for c in cs]
        for conn, stamp, raw in reader.messages(connections=all_conns) if all_conns else ():
            role = by_conn[conn.id]
            try:
                msg = store.deserialize_cdr(raw, conn.msgtype)
            except Exception as e:
                raise InputError(
                    f"topic {conn.topic!r}: cannot read message {counts[role] + 1} as {conn.msgtype}: {_reason(e)}",
                    file=name,
                ) from None
            counts[role] += 1
            if role in ("tracks", "robot") and rm.stamp_ns(msg.header) == 0:  # unstamped: when it was recorded
                msg.header.stamp.sec, msg.header.stamp.nanosec = rm.split_ns(int(stamp))
            if role == "tracks":
                t = frames.of(conn.topic, msg)
                samples = rm.track_samples(rm.TRACK_TYPES[conn.msgtype], msg, t, ids)
                ns = rm.stamp_ns(msg.header)
                track_msgs.append(TrackMessage(ns * 1e-9, ns, tuple(samples)))
            elif role == "robot":
                t = frames.of(conn.topic, msg)
                pose = rm.robot_pose(msg, t)
                if pose is not None:
                    poses.append(RobotPose(rm.stamp_of(msg.header), *pose))
            else:
                event_list.append(Interaction(int(stamp) * 1e-9, rm.event_object(msg, object_names), FOLLOWED))
    finally:
        reader.close()
    found = {
        role: Topic(role, t, topics[t].msgtype, counts[role], tuple(sorted(frames.seen.get(t, ()))))
        for role, t in chosen.items()
    }
    return BagRecording(
        sort_recording(track_msgs, event_list, poses),
        reader.metadata["storage_identifier"],
        reader.ros_distro,
        int(reader.message_count),
        found,
        frames.source,
        ids,
    )


def bag_storage(path) -> str:
    """The storage of a bag folder (``InputError`` if it is not one)."""
    return open_reader(path).metadata["storage_identifier"]


# --------------------------------------------------------------------------- writing


def goal_bag(goals: Sequence[Goal], storage: str = "sqlite3", topic: str = DEFAULT_GOAL_TOPIC) -> dict[str, bytes]:
    """A bag of the goals as ``geometry_msgs/msg/PoseStamped`` in ``map`` on ``topic``,
    each at its stamp (header and record time): the bag's files ``{name: bytes}``,
    ``metadata.yaml`` and ``goals.db3`` or ``goals.mcap`` (a folder holding them is
    the bag)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    if storage not in STORAGES:
        raise ValueError(f"unknown storage {storage!r} (known: {', '.join(STORAGES)})")
    store = typestore()
    cls = store.types[rm.GOAL_TYPE]
    mods = {t: store.types[t] for t in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time", "geometry_msgs/msg/Pose",
                                          "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion")}  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="jaxplace-goals-") as tmp:
        path = Path(tmp) / "goals"
        with Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin[storage.upper()]) as w:
            conn = w.add_connection(topic, rm.GOAL_TYPE, typestore=store)
            for g in goals:
                msg = cls(
                    mods["std_msgs/msg/Header"](mods["builtin_interfaces/msg/Time"](0, 0), ""),
                    mods["geometry_msgs/msg/Pose"](
                        mods["geometry_msgs/msg/Point"](0.0, 0.0, 0.0), mods["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
                    ),
                )
                rm.fill_pose_stamped(msg, g.stamp_ns, g.x, g.y, g.yaw)
                w.write(conn, int(g.stamp_ns), bytes(store.serialize_cdr(msg, rm.GOAL_TYPE)))
        return {f.name: f.read_bytes() for f in sorted(path.iterdir()) if f.is_file()}


#: Every file ``goal_bag`` may write.
GOAL_BAG_FILES = ("metadata.yaml", *(f"goals.{ext}" for ext in STORAGES.values()))


def read_goals(path, topic: str = DEFAULT_GOAL_TOPIC) -> list[tuple[int, int, str, float, float, float]]:
    """The goals of a bag ``goal_bag`` wrote (or any bag with ``PoseStamped`` on
    ``topic``): ``(record ns, header ns, frame, x, y, yaw)`` each, in record order."""
    reader = open_reader(path)
    store = typestore()
    out = []
    with reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, stamp, raw in reader.messages(connections=conns) if conns else ():
            m = store.deserialize_cdr(raw, conn.msgtype)
            out.append(
                (int(stamp), rm.stamp_ns(m.header), m.header.frame_id, m.pose.position.x, m.pose.position.y,
                 rm.yaw_of_quaternion(m.pose.orientation))
            )  # fmt: skip
    return out


__all__ = [
    "BYTES_PER_MESSAGE",
    "MAX_METADATA_BYTES",
    "BAG_VERSION",
    "DEFAULT_GOAL_TOPIC",
    "GOAL_BAG_FILES",
    "ROLES",
    "STORAGES",
    "BagRecording",
    "Topic",
    "bag_storage",
    "goal_bag",
    "open_reader",
    "read_bag",
    "read_goals",
    "shipped_types",
    "typestore",
]
