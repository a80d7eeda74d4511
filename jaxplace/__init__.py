"""jaxplace: human-aware placement of service robots, in JAX.

The public face of the planner core (grid, distance fields, interaction model,
belief, utility, planner, and the relaxed planner of SPEC 12): everything a user of the planner needs is re-exported
here. The file formats (``jaxplace.formats``), datasets (``jaxplace.datasets``,
``jaxplace.envs``), the closed-loop simulation (``jaxplace.sim``), the evaluation
(``jaxplace.evaluation``), the command line and the figures (``jaxplace.plots``)
live in their own packages and are imported only when used.
"""

from jaxplace.belief import (
    belief_sequence,
    first_belief,
    first_belief_log,
    help_weights,
    likelihood,
    log_likelihood,
    prior,
    significant,
    soft_significant,
)
from jaxplace.candidates import Candidates, Pruning, prune
from jaxplace.geodesic import (
    DEFAULT_RELAXATION,
    Relaxation,
    geodesic_distance,
    heading_field,
    shortest_path,
    step_field,
)
from jaxplace.grid import NEIGHBOURS, allowed_moves, components
from jaxplace.interaction import (
    ACTIVITIES,
    CLASSES,
    NUM_CLASSES,
    TransitionOperator,
    apply_transition,
    class_index,
    default_help,
    learn_interaction,
    object_transition,
    transition_operator,
    uniform_interaction,
)
from jaxplace.params import N_MAX, FieldConfig, Params, Temperatures
from jaxplace.planner import (
    Fields,
    Model,
    Observation,
    Plan,
    Scene,
    default_model,
    make_model,
    make_observation,
    make_scene,
    object_help,
    plan,
    plan_batch,
    plan_states,
    plan_with_utility,
    prepare,
    snap_index,
    static_sizes,
)
from jaxplace.relaxed import SoftPlan, soft_plan
from jaxplace.utility import horizon_coefficients, inverse_distance, object_weights, select_target, utility_map

__version__ = "0.1.0"

__all__ = [n for n in dir() if not n.startswith("_")]
