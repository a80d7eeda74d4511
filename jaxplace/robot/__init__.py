"""The planner on a robot, one concept per module:

* ``track``: what the robot observes of people (``TrackSample``, ``Interaction``), in
  its metric map frame;
* ``online``: ``Planner``, built once per environment, updated from each observation
  of a person track; it keeps what it knew between calls (the map's fields, the last
  object used, the smoothed track, the current goal);
* ``perception``: the paper's perception step (Sec. III-B): the torso heading (and its
  variance) from shoulder and hip keypoints, interaction detection (the torso faces
  the object and a hand is close to it), ``TrackSample``s and debounced
  ``Interaction``s from keypoint frames (``observe_keypoints``), and interactions
  from a track alone, for a bag without an event topic (``track_events``);
* ``ros_messages``: ROS 2 messages (person tracks, events, robot poses) as the
  planner's inputs and its goals as ``PoseStamped``, on any object with the
  messages' fields (shared by the bag replay and the ROS 2 node, ``jaxplace.ros``);
* ``replay``: the planner fed a recorded stream of messages as a robot would feed
  it (``replay``, ``Session``), the replay's table;
* ``bag``: ROS 2 bags read and written without ROS (``rosbags``; sqlite3 and MCAP).
"""
