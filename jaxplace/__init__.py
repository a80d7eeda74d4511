"""jaxplace: human-aware placement of service robots, in JAX.

The public face of the planner core (grid, distance fields, interaction model,
belief, utility, planner, and the relaxed planner of SPEC 12): everything a user of the planner needs is re-exported
here. The file formats (``jaxplace.formats``), datasets (``jaxplace.datasets``,
``jaxplace.envs``), the closed-loop simulation (``jaxplace.sim``), the evaluation
(``jaxplace.evaluation``), the command line and the figures (``jaxplace.plots``)
live in their own packages and are imported only when used; so is the online
planner for a robot, ``jaxplace.Planner`` (``jaxplace.robot.online``).
"""

from jaxplace.base.grid import NEIGHBOURS, allowed_moves, components
from jaxplace.core.belief import (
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
from jaxplace.core.candidates import Candidates, Pruning, prune
from jaxplace.core.geodesic import (
    DEFAULT_RELAXATION,
    Relaxation,
    geodesic_distance,
    heading_field,
    shortest_path,
    step_field,
)
from jaxplace.core.interaction import (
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
from jaxplace.core.params import N_MAX, FieldConfig, Params, Temperatures
from jaxplace.core.planner import (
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
from jaxplace.core.relaxed import SoftPlan, soft_plan
from jaxplace.core.utility import horizon_coefficients, inverse_distance, object_weights, select_target, utility_map

__version__ = "0.1.0"

__all__ = [n for n in dir() if not n.startswith("_")] + ["Planner"]


def __getattr__(name: str):
    """``jaxplace.Planner``, imported when first named (it stands on the file formats)."""
    if name == "Planner":
        from jaxplace.robot.online import Planner

        return Planner
    raise AttributeError(f"module 'jaxplace' has no attribute {name!r}")


def _short_paths() -> None:
    """``jaxplace.<name>`` for every module of ``base`` and ``core``: the short import
    paths (``from jaxplace.planner import plan``, ``import jaxplace.geodesic``) name
    the very module objects of ``jaxplace.core.planner`` and ``jaxplace.core.geodesic``."""
    import importlib
    import sys

    for layer, names in (
        ("base", ("errors", "grid", "padding", "devices", "entry")),
        ("core", ("geodesic", "raster", "interaction", "params", "belief", "utility", "candidates", "planner", "relaxed")),
    ):
        for name in names:
            module = importlib.import_module(f"jaxplace.{layer}.{name}")
            sys.modules.setdefault(f"jaxplace.{name}", module)
            globals().setdefault(name, module)


_short_paths()
