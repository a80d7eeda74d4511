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
  from a track alone, for a bag without an event topic (``track_events``).
"""
