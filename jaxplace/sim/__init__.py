"""Closed-loop evaluation (issue 3, SPEC 10 and 11).

* ``config``: ``SimConfig``, every setting of the protocol and its default;
* ``people``: the ground-truth routine, training sequences, test trajectories;
* ``qlearning``: the Q-learning baseline's learned goal values and posterior;
* ``world``: environments padded into one batched ``World`` of cached arrays;
* ``dynamics``: the robot's pluggable motion step (``KINEMATIC``);
* ``policies``: the approaches (jaxplace, Predictive, Q-learning, Follower,
  Static, Oracle), one interface, ``register`` for your own;
* ``simulate``: the closed loop in JAX (``from jaxplace.sim.simulate import
  simulate``; the function is not re-exported here so that it does not hide the
  module), ``simulate_trace`` for one trajectory with its full record;
* ``metrics``: per-trajectory metrics of Table I;
* ``figures`` (matplotlib; import it yourself): Fig. 2, Fig. 4, an animation.
"""

from jaxplace.sim.config import SimConfig
from jaxplace.sim.dynamics import KINEMATIC, Dynamics, EdgeState
from jaxplace.sim.metrics import METRICS, Metrics
from jaxplace.sim.people import (
    RoutineModel,
    Trajectories,
    default_routine,
    environment_waypoints,
    load_waypoints,
    make_trajectories,
    training_sequences,
)
from jaxplace.sim.policies import (
    APPROACHES,
    LABELS,
    POLICIES,
    Decision,
    PolicyInfo,
    PolicyState,
    register,
)
from jaxplace.sim.simulate import (
    Result,
    SimParams,
    SimStatic,
    Trace,
    person_observations,
    settings,
    simulate_batch,
    simulate_trace,
    simulate_worlds,
)
from jaxplace.sim.world import EnvWorld, World, build_world, env_world

__all__ = [
    "SimConfig",
    "KINEMATIC",
    "Dynamics",
    "EdgeState",
    "METRICS",
    "Metrics",
    "RoutineModel",
    "Trajectories",
    "default_routine",
    "environment_waypoints",
    "load_waypoints",
    "make_trajectories",
    "training_sequences",
    "APPROACHES",
    "LABELS",
    "POLICIES",
    "Decision",
    "PolicyInfo",
    "PolicyState",
    "register",
    "Result",
    "SimParams",
    "SimStatic",
    "Trace",
    "person_observations",
    "settings",
    "simulate_batch",
    "simulate_trace",
    "simulate_worlds",
    "EnvWorld",
    "World",
    "build_world",
    "env_world",
]
