"""``jaxplace replay BAG --env ENV [--out DIR] ...``: the online planner run over a
recorded ROS 2 bag, without ROS (docs/replay.md).

Reads the person tracks, interaction events and robot poses of the bag
(``robot.bag.read_bag``; topics found by type unless named), runs
``robot.online.Planner`` at the track messages' stamps (``robot.replay.replay``)
and writes, into ``--out`` (default ``replay/``) as one set
(``formats.files.write_folder``):

* the goals as a ROS 2 bag: the folder itself is one (``metadata.yaml`` and
  ``goals.db3`` or ``goals.mcap``, the input's storage unless ``--storage``), each
  new goal a ``geometry_msgs/msg/PoseStamped`` in ``map`` on ``--goal-topic``;
* ``updates.csv``: one row per update (``robot.replay.CSV_COLUMNS``);
* ``replay.gif``: the person, the belief and the goal on the map (``plots.replay``;
  not with ``--no-animation``);
* ``report.json``: the provenance record, the bag, topics, frame transform,
  settings and counts.

Events: ``--events TOPIC`` (a ``std_msgs/String`` topic of object names), ``dwell``
(detected from the tracks: ``robot.perception.track_events``) or ``none``; by default
the bag's one ``String`` topic, else ``dwell``. Settings: ``--set KEY=VALUE`` for
the online planner's (base.settings group ``online``) and the dwell rule's
(``event_radius``, ``event_dwell``); ``--params FILE`` for the planner's.

Work sized first: the chosen topics' messages, counted from the bag's metadata
(``--max-messages``, default 1,000,000), and the memory of the messages, the
updates, the planner's fields and the animation's frames are checked before any
message is read.

Bad input (no such bag, not a bag, an unknown storage, a missing topic, a topic of
a type it cannot read, a message in a frame other than ``map`` without
``--transform``, an event naming no object of the environment) prints one line and
exits with status 2 before anything is written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from jaxplace.cli import args as cli_args

DEFAULT_OUT = "replay"
#: The goal bag's storages (``robot.bag.STORAGES``).
STORAGES = ("sqlite3", "mcap")
#: Most frames of replay.gif by default (``plots.replay.MAX_FRAMES``).
MAX_FRAMES = 300
#: Most messages read from a bag by default (``--max-messages``): a day of tracks at
#: 10 Hz, about 12 minutes of updates at 0.7 ms each (BENCHMARKS.md, section 9).
MAX_MESSAGES = 1_000_000
#: Bytes of one animation frame (``plots.replay.FRAME_BYTES``: matplotlib is imported
#: only when the animation is drawn).
FRAME_BYTES = 2 * 720 * 336
#: The files a replay writes (the goal bag's, the CSV, the report, the animation).
OUTPUT_FILES = ("updates.csv", "report.json", "replay.gif")


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def add_parser(subparsers):
    from jaxplace.robot.ros_messages import DEFAULT_GOAL_TOPIC

    p = subparsers.add_parser("replay", help="run the online planner over a recorded ROS 2 bag (no ROS needed)")
    p.add_argument("bag", metavar="BAG", help="a ROS 2 bag: the folder holding its metadata.yaml (sqlite3 or MCAP)")
    p.add_argument(
        "--env", required=True, metavar="FILE|NAME", help="the environment (a file, or a built-in name such as apartment)"
    )
    cli_args.add_out(p, DEFAULT_OUT)
    p.add_argument(
        "--tracks",
        default=None,
        metavar="TOPIC",
        help="person tracks (people_msgs/People, spencer_tracking_msgs/TrackedPersons or geometry_msgs/PoseArray); "
        "default: the bag's one topic of these types",
    )
    p.add_argument(
        "--events",
        default=None,
        metavar="TOPIC|dwell|none",
        help="interaction events: a std_msgs/String topic of object names, 'dwell' (detected from the tracks: "
        "the person stays within event_radius of an object for event_dwell seconds) or 'none'; default: the "
        "bag's one String topic, else dwell",
    )
    p.add_argument(
        "--robot",
        default=None,
        metavar="TOPIC|none",
        help="the robot's pose (nav_msgs/Odometry, geometry_msgs/PoseStamped or PoseWithCovarianceStamped); "
        "default: the bag's one topic of these types, else none",
    )
    p.add_argument(
        "--transform",
        nargs=3,
        type=_finite,
        default=None,
        metavar=("X", "Y", "YAW"),
        help="the pose (m, m, rad) in map of the frame the bag's messages are in, when that is not map "
        "(a static transform applied to positions, velocities and yaws)",
    )
    p.add_argument(
        "--person-id", default=None, metavar="ID", help="follow only this track (its id, or a people_msgs name)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an online setting (repeatable): track_window, heading_min_speed, track_lost_after, goal_margin, "
        "goal_interval, and for --events dwell event_radius, event_dwell (docs/settings.md)",
    )
    p.add_argument(
        "--params",
        default=None,
        metavar="FILE",
        help="planner parameters (keys of a scenario's 'params', e.g. jaxplace tune's params.json)",
    )
    p.add_argument("--goal-topic", default=DEFAULT_GOAL_TOPIC, metavar="TOPIC", help=f"the goals' topic (default {DEFAULT_GOAL_TOPIC})")
    p.add_argument(
        "--storage", choices=STORAGES, default=None, help="the goal bag's storage (default: the input's)"
    )
    p.add_argument("--no-animation", action="store_true", help="do not draw replay.gif")
    p.add_argument(
        "--max-frames",
        type=cli_args.at_most(10_000),
        default=MAX_FRAMES,
        metavar="N",
        help=f"most frames of replay.gif (default {MAX_FRAMES}; the updates are subsampled evenly)",
    )
    p.add_argument(
        "--max-messages",
        type=cli_args.positive_int,
        default=MAX_MESSAGES,
        metavar="N",
        help="refuse a bag whose chosen topics hold more than N messages (counted from its metadata before any "
        f"is read; default {MAX_MESSAGES:,})",
    )
    cli_args.add_quiet(p)
    p.set_defaults(func=run)
    return p


#: The settings ``--set`` takes: the online planner's and the dwell rule's.
def settable() -> tuple[str, ...]:
    from jaxplace.base import settings

    return settings.keys("online") + ("event_radius", "event_dwell")


def overrides(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items as ``{key: value}`` (``settable`` keys, checked)."""
    from jaxplace.evaluation import inputs

    return inputs.overrides(items, settable())


def _environment(spec: str):
    from jaxplace.base.errors import InputError
    from jaxplace.evaluation.inputs import load_envs

    loaded = load_envs(spec)
    if len(loaded) != 1:
        raise InputError(f"give one environment, got {len(loaded)}", field="--env")
    return loaded[0]


def _sizer(args, env):
    """``read_bag``'s ``before_reading``: refuse more messages than ``--max-messages``,
    or a replay whose messages, updates, fields and frames would not fit half the
    available memory, before any message is read."""
    from jaxplace.evaluation.planning import PREPARE_FACTOR, field_bytes
    from jaxplace.formats.memory import check_count, check_memory
    from jaxplace.robot.bag import BYTES_PER_MESSAGE
    from jaxplace.robot.replay import update_bytes

    def check(counts: dict[str, int]) -> None:
        n, tracks = sum(counts.values()), counts.get("tracks", 0)
        check_count(n, args.max_messages, "messages", "--max-messages", file=args.bag)
        h, w = env.shape
        frames = 0 if args.no_animation else min(tracks, args.max_frames)
        need = (n * BYTES_PER_MESSAGE + tracks * update_bytes(env.shape) + frames * FRAME_BYTES
                + PREPARE_FACTOR * field_bytes(h, w, max(env.num_objects, 1)))  # fmt: skip
        check_memory(need, f"replaying {n:,} messages on a map of {h} x {w} cells",
                     "replay a part of the bag, or a coarser map", file=args.bag, field="--max-messages")  # fmt: skip

    return check


def _person(spec: str | None, rec) -> int | None:
    from jaxplace.base.errors import InputError

    if spec is None:
        return None
    seen = sorted({int(s.track_id) for m in rec.recording.tracks for s in m.samples})
    tid = rec.ids.find(spec)
    if tid is None or tid not in seen:
        shown = ", ".join(map(str, seen[:10])) + (", ..." if len(seen) > 10 else "")
        raise InputError(
            f"no track {spec!r} in {rec.topics['tracks'].name} (its ids: {shown or 'none'})", field="--person-id"
        )
    return tid


def run(args) -> int:
    """The ``replay`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.base import settings
    from jaxplace.base.errors import InputError, Where
    from jaxplace.evaluation import provenance
    from jaxplace.formats.files import check_output_dir, output_lock, write_folder
    from jaxplace.formats.scenario import load_params_file, params_from
    from jaxplace.robot import bag as bags
    from jaxplace.robot import replay as rp
    from jaxplace.robot.online import Planner

    names = (*bags.GOAL_BAG_FILES, *OUTPUT_FILES)
    values = overrides(args.set)
    check_output_dir(args.out, names)
    env, label = _environment(args.env)
    from_file = {} if args.params is None else load_params_file(args.params)
    params, config, n_max = params_from(from_file)
    events_arg = args.events
    events_topic = "" if events_arg in ("dwell", "none") else events_arg
    rec = bags.read_bag(
        args.bag,
        tracks=args.tracks,
        events=events_topic,
        robot="" if args.robot == "none" else args.robot,
        transform=args.transform,
        object_names=env.obj_name or (),
        before_reading=_sizer(args, env),
    )
    recording = rec.recording
    if "events" in rec.topics:
        where = Where(file=args.bag, field=rec.topics["events"].name)
        recording = recording._replace(events=rp.resolve_events(recording.events, env, where))
        event_source = {"source": "topic", **_topic(rec.topics["events"])}
    elif events_arg != "none":
        perception = {k: values.get(k, settings.SETTINGS[k].default) for k in ("event_radius", "event_dwell")}
        samples = [s for m in recording.tracks for s in m.samples]
        from jaxplace.robot.perception import PerceptionSettings, track_events

        found = track_events(samples, rp.object_points(env), PerceptionSettings(**perception))
        recording = recording._replace(events=found)
        event_source = {"source": "dwell", "settings": perception, "messages": len(recording.events)}
    else:
        event_source = {"source": "none"}
    if not recording.tracks:
        raise InputError(f"topic {rec.topics['tracks'].name!r} holds no message", file=args.bag)
    person_id = _person(args.person_id, rec)
    online = {k: v for k, v in values.items() if k in settings.keys("online")}
    storage = args.storage or rec.storage
    with output_lock(args.out):
        try:
            planner = Planner(env, params=params, config=config, n_max=n_max, settings=online, person_id=person_id)
        except ValueError as e:  # an environment the planner cannot work on (no object)
            raise InputError(str(e).removeprefix("Planner: "), file=label, field="--env") from None
        bar = None
        if not args.quiet:
            from tqdm import tqdm

            bar = tqdm(total=len(recording.tracks), desc="replaying", unit="msg", file=sys.stderr)
        try:
            updates = rp.replay(planner, recording, progress=None if bar is None else (lambda n: bar.update(n - bar.n)))
        finally:
            if bar is not None:
                bar.close()
        sent = rp.goals(updates, recording)
        files = dict(bags.goal_bag(sent, storage, args.goal_topic))
        files["updates.csv"] = rp.csv_text(updates, env)
        if not args.no_animation:
            from jaxplace.plots.replay import replay_animation

            files["replay.gif"] = replay_animation(env, updates, max_frames=args.max_frames)
        record = {
            **provenance.header("replay"),
            "environment": provenance.environment(env, label, origin=list(env.origin)),
            "bag": {
                "path": args.bag,
                "storage": rec.storage,
                "ros_distro": rec.ros_distro,
                "messages": rec.messages,
            },
            "topics": {
                "tracks": _topic(rec.topics["tracks"]),
                "events": event_source,
                "robot": _topic(rec.topics["robot"]) if "robot" in rec.topics else None,
            },
            "transform": None
            if args.transform is None
            else dict(zip(("x", "y", "yaw"), args.transform), frame=rec.source_frame, to="map"),
            "settings": {"online": {**settings.defaults("online"), **online}, "params_file": args.params, "params": from_file},
            "person_id": person_id,
            "counts": rp.counts(recording, updates, sent),
            "output": {"goal_topic": args.goal_topic, "goal_type": "geometry_msgs/msg/PoseStamped", "frame": "map",
                       "storage": storage, "files": sorted(files)},  # fmt: skip
        }
        files["report.json"] = json.dumps(record, indent=1, allow_nan=False) + "\n"
        write_folder(args.out, files, names)
    if not args.quiet:
        c = record["counts"]
        print(f"{c['updates']} updates, {c['goals']} goals on {args.goal_topic}", file=sys.stderr)
        print(f"wrote {', '.join(os.path.join(args.out, f) for f in sorted(files))}", file=sys.stderr)
    return 0


def _topic(t) -> dict:
    return {"topic": t.name, "type": t.msgtype, "messages": t.messages, "frames": list(t.frames)}


__all__ = ["DEFAULT_OUT", "OUTPUT_FILES", "add_parser", "overrides", "run", "settable"]
