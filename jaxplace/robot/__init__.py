"""The planner on a robot, one concept per module:

* ``track``: what the robot observes of people (``TrackSample``, ``Interaction``), in
  its metric map frame;
* ``online``: ``Planner``, built once per environment, updated from each observation
  of a person track; it keeps what it knew between calls (the map's fields, the last
  object used, the smoothed track, the current goal);
* ``perception``: the paper's perception step (Sec. III-B): torso heading from
  shoulder and hip keypoints, interaction detection, observations from keypoint
  frames.
"""
