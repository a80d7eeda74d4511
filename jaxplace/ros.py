"""A thin ROS 2 node around the online planner: ``PlacementNode`` and ``main``.

The node subscribes to a person-track topic (``people_msgs/People``,
``spencer_tracking_msgs/TrackedPersons`` or ``geometry_msgs/PoseArray``), a
``std_msgs/String`` topic of interaction events (object names) and, optionally, the
robot's pose (``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` or
``PoseWithCovarianceStamped``). Each track message is one ``Planner.update`` at its
header stamp, with the newest robot pose and the events received since the last
update (``robot.replay.Session``, the rule the bag replay follows); each new goal is
published as a ``geometry_msgs/PoseStamped`` in ``map`` (``goal_mode`` ``topic``)
or sent to Nav2 as a ``nav2_msgs/action/NavigateToPose`` goal (``nav2``; a new goal
preempts the one Nav2 is driving to). The message conversions are
``robot.ros_messages``', shared with the replay.

Parameters (``PARAMETERS``; the online settings of base.settings group ``online``
are parameters of the same names). Frames: a message in ``map`` is used as is; one
in ``transform_frame`` is moved by ``transform`` (``[x, y, yaw]``, that frame's
pose in ``map``); any other is dropped with a warning (once per frame and topic).

ROS is needed only here and only when used: importing this module needs nothing
of ROS; ``PlacementNode()`` without ``rclpy`` raises ``RosUnavailable`` whose
message is the one line ``ROS_MISSING``, and ``main`` (``python -m jaxplace.ros``,
the ``jaxplace-ros`` script) prints that line and exits with status 2. A message
package the parameters need and ROS does not have (``people_msgs``,
``spencer_tracking_msgs``, ``nav2_msgs``) is one line too.
"""

from __future__ import annotations

import importlib
import sys

from jaxplace.base import settings as settings_mod
from jaxplace.robot import ros_messages as rm

#: The one line printed (and raised) where ``rclpy`` cannot be imported.
ROS_MISSING = (
    "jaxplace.ros needs ROS 2's rclpy: source your ROS 2 setup (e.g. /opt/ros/humble/setup.bash) "
    "and run it with the Python that ROS 2 uses"
)
EXIT_ERROR = 2

#: Message classes by ``tracks_type`` / ``robot_type``: (module, class, the ROS package).
TRACK_MESSAGES = {
    "people": ("people_msgs.msg", "People", "people_msgs"),
    "spencer": ("spencer_tracking_msgs.msg", "TrackedPersons", "spencer_tracking_msgs"),
    "pose_array": ("geometry_msgs.msg", "PoseArray", "geometry_msgs"),
}
ROBOT_MESSAGES = {
    "odometry": ("nav_msgs.msg", "Odometry", "nav_msgs"),
    "pose": ("geometry_msgs.msg", "PoseStamped", "geometry_msgs"),
    "pose_with_covariance": ("geometry_msgs.msg", "PoseWithCovarianceStamped", "geometry_msgs"),
}

#: The node's parameters: name -> (default, what it is). The online settings follow.
PARAMETERS: dict[str, tuple[object, str]] = {
    "env": ("apartment", "the environment: an environment file, or a built-in name"),
    "params_file": ("", "planner parameters (a parameters file such as jaxplace tune's params.json; '' defaults)"),
    "tracks_topic": ("/people", "the person tracks"),
    "tracks_type": ("people", "their type: people (people_msgs/People), spencer (TrackedPersons), pose_array"),
    "events_topic": ("/jaxplace/events", "interaction events, std_msgs/String of object names ('' none)"),
    "robot_topic": ("", "the robot's pose ('' none)"),
    "robot_type": ("odometry", "its type: odometry (nav_msgs/Odometry), pose (PoseStamped), pose_with_covariance"),
    "goal_mode": ("topic", "topic: publish each new goal as a PoseStamped; nav2: send it to Nav2's NavigateToPose"),
    "goal_topic": (rm.DEFAULT_GOAL_TOPIC, "the goals' topic (goal_mode topic)"),
    "nav2_action": ("navigate_to_pose", "Nav2's NavigateToPose action (goal_mode nav2)"),
    "person_id": (-1, "follow only this track id (-1: the planner's rule for several tracks)"),
    "transform_frame": ("", "a frame other than map the messages may be in ('' none)"),
    "transform": ([0.0, 0.0, 0.0], "that frame's pose [x, y, yaw] in map (m, m, rad)"),
    **{k: (float(settings_mod.SETTINGS[k].default), settings_mod.SETTINGS[k].doc) for k in settings_mod.keys("online")},
}


class RosUnavailable(ImportError):
    """ROS 2 (or a message package the node needs) cannot be imported: one line."""


def require_rclpy():
    """``rclpy``, or ``RosUnavailable(ROS_MISSING)``."""
    try:
        import rclpy
    except ImportError:
        raise RosUnavailable(ROS_MISSING) from None
    return rclpy


def message_class(module: str, name: str, package: str, why: str):
    """A ROS message class, or ``RosUnavailable`` naming the package to install."""
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        raise RosUnavailable(
            f"jaxplace.ros needs ROS 2's {package} package for {why}: install it "
            f"(e.g. apt install ros-$ROS_DISTRO-{package.replace('_', '-')}) and source its setup"
        ) from None


class PlacementNode:
    """The node (module doc). ``node_name``: its ROS name; ``parameter_overrides``:
    ``{name: value}`` over ``PARAMETERS`` (ROS's own ``--ros-args -p`` win as usual).
    The ROS node is ``self.node``; spin it with ``rclpy.spin(placement.node)``."""

    def __init__(self, node_name: str = "jaxplace_placement", *, parameter_overrides: dict | None = None):
        rclpy = require_rclpy()
        from jaxplace.evaluation.inputs import load_envs
        from jaxplace.formats.scenario import load_params_file, params_from
        from jaxplace.robot.online import Planner
        from jaxplace.robot.replay import Session

        self.node = rclpy.create_node(node_name)
        given = dict(parameter_overrides or {})
        unknown = set(given) - set(PARAMETERS)
        if unknown:
            raise ValueError(f"unknown parameter(s) {', '.join(sorted(unknown))} (known: {', '.join(PARAMETERS)})")
        p = {k: self.node.declare_parameter(k, given.get(k, d)).value for k, (d, _) in PARAMETERS.items()}
        self.parameters = p
        for key, choices in (("tracks_type", TRACK_MESSAGES), ("robot_type", ROBOT_MESSAGES), ("goal_mode", ("topic", "nav2"))):
            if p[key] not in choices:
                raise ValueError(f"parameter {key}: must be one of {', '.join(choices)}, got {p[key]!r}")
        self.kind = p["tracks_type"]  # the names of ros_messages.TRACK_TYPES' kinds
        (env, _), *more = load_envs(str(p["env"]))
        if more:
            raise ValueError(f"parameter env: give one environment, got {len(more) + 1}")
        self.env = env
        params, config, n_max = params_from(load_params_file(p["params_file"]) if p["params_file"] else {})
        online = {k: float(p[k]) for k in settings_mod.keys("online")}
        person = int(p["person_id"])
        self.planner = Planner(env, params=params, config=config, n_max=n_max, settings=online,
                               person_id=None if person < 0 else person)  # fmt: skip
        self.session = Session(self.planner)
        transform = [float(v) for v in p["transform"]]
        if len(transform) != 3:
            raise ValueError(f"parameter transform: must be [x, y, yaw], got {len(transform)} values")
        self.transform_frame = str(p["transform_frame"]).lstrip("/")
        self.transform = rm.Transform2D(*transform)
        self.ids = rm.TrackIds()
        self.warned: set[tuple[str, str]] = set()
        self.last_update = None
        log = self.node.get_logger()

        tracks_cls = message_class(*TRACK_MESSAGES[p["tracks_type"]], f"tracks_type {p['tracks_type']}")
        self.node.create_subscription(tracks_cls, p["tracks_topic"], self.on_tracks, 10)
        if p["events_topic"]:
            string = message_class("std_msgs.msg", "String", "std_msgs", "events_topic")
            self.node.create_subscription(string, p["events_topic"], self.on_event, 10)
        if p["robot_topic"]:
            robot_cls = message_class(*ROBOT_MESSAGES[p["robot_type"]], f"robot_type {p['robot_type']}")
            self.node.create_subscription(robot_cls, p["robot_topic"], self.on_robot, 10)
        self.pose_cls = message_class("geometry_msgs.msg", "PoseStamped", "geometry_msgs", "the goals")
        if p["goal_mode"] == "nav2":
            action = message_class("nav2_msgs.action", "NavigateToPose", "nav2_msgs", "goal_mode nav2")
            from rclpy.action import ActionClient

            self.nav2_goal = action.Goal
            self.client = ActionClient(self.node, action, p["nav2_action"])
            self.publisher = None
            where = f"Nav2's {p['nav2_action']}"
        else:
            self.client = None
            self.publisher = self.node.create_publisher(self.pose_cls, p["goal_topic"], 10)
            where = p["goal_topic"]
        log.info(f"jaxplace: planning on {env.name!r} from {p['tracks_topic']} ({p['tracks_type']}); goals to {where}")

    # ---- callbacks

    def _transform(self, topic: str, msg) -> rm.Transform2D | None:
        frame = rm.frame_of(msg)
        if frame == rm.MAP_FRAME:
            return rm.IDENTITY
        if frame and frame == self.transform_frame:
            return self.transform
        if (topic, frame) not in self.warned:
            self.warned.add((topic, frame))
            self.node.get_logger().warning(
                f"jaxplace: dropping {topic} messages in frame {frame!r}: the planner works in {rm.MAP_FRAME!r} "
                "(set transform_frame and transform for a static transform)"
            )
        return None

    def on_tracks(self, msg):
        """A track message: one update; a new goal is sent. Returns the ``Update``
        (``None`` for a message dropped)."""
        t = self._transform(self.parameters["tracks_topic"], msg)
        if t is None:
            return None
        samples = rm.track_samples(self.kind, msg, t, self.ids)
        ns = rm.stamp_ns(msg.header)
        try:
            u = self.session.tracks(ns * 1e-9, samples)
        except ValueError as e:  # a message older than the last one (clock jumps, a replayed bag restarting)
            self.node.get_logger().warning(f"jaxplace: dropped a track message: {e}")
            return None
        self.last_update = u
        if u.new_goal and u.goal_pose is not None:
            self.send(ns, *u.goal_pose)
        return u

    def on_event(self, msg):
        """An interaction event: the object it names, for the next update."""
        from jaxplace.base.errors import InputError, Where
        from jaxplace.robot.replay import FOLLOWED
        from jaxplace.robot.track import Interaction

        obj = rm.event_object(msg, self.env.obj_name or ())
        try:
            k = self.env.object_index(obj, Where(field=self.parameters["events_topic"]))
        except InputError as e:
            self.node.get_logger().warning(f"jaxplace: ignored an event: {e}")
            return
        now = self.node.get_clock().now().nanoseconds * 1e-9
        self.session.event(Interaction(now, k, FOLLOWED))

    def on_robot(self, msg):
        """The robot's pose, for the next update."""
        t = self._transform(self.parameters["robot_topic"], msg)
        pose = None if t is None else rm.robot_pose(msg, t)
        if pose is not None:
            self.session.robot(*pose)

    def send(self, ns: int, x: float, y: float, yaw: float) -> None:
        """Publish a goal, or send it to Nav2."""
        if self.client is None:
            self.publisher.publish(rm.fill_pose_stamped(self.pose_cls(), ns, x, y, yaw))
            return
        goal = self.nav2_goal()
        rm.fill_pose_stamped(goal.pose, ns, x, y, yaw)
        if not self.client.server_is_ready():
            self.node.get_logger().warning("jaxplace: Nav2's action server is not ready; the goal waits for the next one")
            return
        self.client.send_goal_async(goal)


def main(argv: list[str] | None = None) -> int:
    """Run the node until interrupted (``python -m jaxplace.ros [--ros-args ...]``);
    returns the exit status: 2 with one line on stderr if ROS 2 is missing or a
    parameter is wrong."""
    from jaxplace.base.errors import InputError

    try:
        rclpy = require_rclpy()
    except RosUnavailable as e:
        print(e, file=sys.stderr)
        return EXIT_ERROR
    rclpy.init(args=sys.argv if argv is None else argv)
    try:
        placement = PlacementNode()
        rclpy.spin(placement.node)
    except KeyboardInterrupt:
        pass
    except (RosUnavailable, InputError, ValueError) as e:
        print(f"jaxplace.ros: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_ERROR
    finally:
        if rclpy.ok():
            rclpy.shutdown()
    return 0


__all__ = [
    "EXIT_ERROR",
    "PARAMETERS",
    "ROBOT_MESSAGES",
    "ROS_MISSING",
    "TRACK_MESSAGES",
    "PlacementNode",
    "RosUnavailable",
    "main",
    "require_rclpy",
]

if __name__ == "__main__":
    sys.exit(main())
