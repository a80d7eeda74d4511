"""The closed-loop simulation of SPEC 10 and 11, one concept per module:

* ``settings``: the closed loop's settings as pytrees, built from their one
  declaration (``base.settings``): dynamic ``SimParams``, static ``SimStatic`` and
  its loop bounds, host ``Sampling``; ``Protocol``, ``SETTINGS``, ``protocol``;
* ``routines``: the ground-truth daily routine and the training sequences;
* ``sampling``: test trajectories and training paths (host);
* ``world``: environments padded into one batched ``World`` of cached tables;
* ``bounded``: bounded while loops (early exit evaluated, a scan differentiated);
* ``motion``: bodies moving along the grid graph;
* ``person``: the simulated person and what the robot observes;
* ``dynamics``: the robot's pluggable motion backend (``KINEMATIC``);
* ``policies``: the approaches (jaxplace, Predictive, Q-learning, Follower, Static,
  Oracle), one interface, ``register`` for your own;
* ``qlearning``: the Q-learning baseline's learned goal values and posterior;
* ``metrics``: the per-trajectory metrics;
* ``loop``: the closed loop in JAX (jit, vmap, grad);
* ``driver``: the host driver (``simulate``, ``simulate_trace``).
"""

from jaxplace.sim.driver import simulate, simulate_trace
from jaxplace.sim.dynamics import BACKENDS, KINEMATIC, Dynamics
from jaxplace.sim.loop import Result, Trace, person_observations, simulate_batch, simulate_worlds
from jaxplace.sim.metrics import METRICS, Metrics
from jaxplace.sim.motion import EdgeState
from jaxplace.sim.policies import APPROACHES, LABELS, POLICIES, Decision, PolicyInfo, PolicyState, register
from jaxplace.sim.routines import RoutineModel, default_routine, training_sequences
from jaxplace.sim.sampling import Trajectories, make_trajectories
from jaxplace.sim.settings import SETTINGS, Protocol, Sampling, SimParams, SimStatic, protocol
from jaxplace.sim.world import EnvWorld, World, build_world, env_world, with_goal_values

__all__ = [
    "APPROACHES",
    "BACKENDS",
    "KINEMATIC",
    "LABELS",
    "METRICS",
    "POLICIES",
    "SETTINGS",
    "Decision",
    "Dynamics",
    "EdgeState",
    "EnvWorld",
    "Metrics",
    "PolicyInfo",
    "PolicyState",
    "Protocol",
    "Result",
    "RoutineModel",
    "Sampling",
    "SimParams",
    "SimStatic",
    "Trace",
    "Trajectories",
    "World",
    "build_world",
    "default_routine",
    "env_world",
    "make_trajectories",
    "person_observations",
    "protocol",
    "register",
    "simulate",
    "simulate_batch",
    "simulate_trace",
    "simulate_worlds",
    "training_sequences",
    "with_goal_values",
]
