"""Settings of the closed-loop evaluation (SPEC section 10): every sampling
distribution and its default, fixed before any result was looked at and reported
with every result.

Defaults and why:

- ``dt = 0.1 s`` and ``f_update = 2 Hz``: SPEC 10.
- ``robot_speed = 0.6 m/s``: a home service robot base indoors (Pepper's top speed
  is about 0.55 m/s, the robot of the paper's VR study; TIAGo and similar bases are
  limited to 0.5-1.0 m/s near people). Slower than the person on purpose: a robot
  that cannot outrun its user is the reason placement matters.
- ``assist_radius = 0.5 m``: SPEC 10 ("0 if already within 0.5 m").
- ``follow_distance = 1.0 m``: SPEC 11 (Follower).
- Walking speed per leg: normal ``N(speed_mean, speed_std)`` = ``N(1.0, 0.2)`` m/s,
  clipped to ``[0.5, 1.5]``; indoor walking speeds of adults are around 1 m/s,
  slower than the ~1.3 m/s measured outdoors.
- Dwell at each object: lognormal with mean ``dwell_mean = 25 s`` and standard
  deviation ``dwell_std = 15 s`` (of the unclipped lognormal), clipped to
  ``[5, 60] s``: a short interaction (take a cup, open the fridge, sit down) of tens
  of seconds, right-skewed.
- ``detour_prob = 0.2``: a leg goes through one random waypoint of the environment
  (the person does not always walk the shortest way).
- ``heading_noise = 0.2 rad``: standard deviation of the torso-heading noise
  (about 11 degrees) while walking.
- Trajectory length: ``min_objects = 4`` to ``max_objects = 12`` objects, uniform;
  ``max_objects`` is also the static padded length ``L``.
- ``max_time = 600 s``: the horizon of one trajectory (``max_time / dt`` = 6000
  steps). ``people.make_trajectories`` drops trailing objects of a trajectory whose
  planned duration (every dwell plus every leg walked at its speed, detours
  included) would exceed ``max_time - time_margin``, so every trajectory fits; it
  always keeps at least 2 objects, which fit by a wide margin (2 x 60 s dwell plus
  one leg).
- ``time_margin = 5 s``: slack for time discretisation (at most one ``dt`` per leg
  and per dwell).
"""

from __future__ import annotations

from typing import NamedTuple


class SimConfig(NamedTuple):
    """Every setting of the simulation protocol (SPEC 10); see the module doc."""

    dt: float = 0.1  # s, simulation step
    f_update: float = 2.0  # Hz, planner rate
    robot_speed: float = 0.6  # m/s, robot top speed
    assist_radius: float = 0.5  # m, "already there"
    follow_distance: float = 1.0  # m, Follower
    speed_mean: float = 1.0  # m/s, person walking speed ~ N(mean, std), per leg
    speed_std: float = 0.2
    speed_min: float = 0.5
    speed_max: float = 1.5
    dwell_mean: float = 25.0  # s, dwell ~ lognormal with this mean and std, clipped
    dwell_std: float = 15.0
    dwell_min: float = 5.0
    dwell_max: float = 60.0
    detour_prob: float = 0.2  # chance a leg goes through a random waypoint
    heading_noise: float = 0.2  # rad, std of torso-heading noise while walking
    max_objects: int = 12  # L, padded length of a trajectory (static)
    max_time: float = 600.0  # s, horizon of one trajectory (static steps = max_time / dt)
    min_objects: int = 4  # fewest objects a sampled trajectory starts with (>= 2)
    time_margin: float = 5.0  # s, slack kept below max_time for discretisation

    @property
    def num_steps(self) -> int:
        """Static number of simulation steps, ``round(max_time / dt)``."""
        return int(round(self.max_time / self.dt))

    def to_dict(self) -> dict:
        """Plain dict for the JSON record of a run."""
        return {k: (float(v) if isinstance(v, float) else v) for k, v in self._asdict().items()}
