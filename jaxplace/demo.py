"""``jaxplace demo``: one plan on the built-in apartment, drawn like the paper's Fig. 3.

The scene: a person has just used the coffee machine in the kitchen and walks away
from it towards the kitchen door at 1 m/s; the robot waits in the office. The
planner (SPEC defaults) predicts the person's next objects, builds the utility map
and picks where the robot should wait; the robot's path there is the shortest path
on the geodesic field from the target.

The interaction model ``I`` is learned (``learn_interaction``, SPEC 4) from the small
hand-written set of daily routines in ``envs/data/demo_routines.json``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

DEFAULT_OUT = "jaxplace-demo.png"
LAST_OBJECT = "coffee machine"  # the object the person just used
PERSON_CELL = (6, 12)  # 2.1 m from the coffee machine, on the way to the kitchen door
ROBOT_CELL = (26, 8)  # in the office
SPEED = 1.0  # m/s


class DemoResult(NamedTuple):
    """Everything the demo computed (host values), for the summary and the figure."""

    env: object  # environment.Environment
    plan: object  # planner.Plan
    utility: np.ndarray  # [H, W]
    person_cell: tuple[int, int]
    theta: float
    speed: float
    last_object: int
    robot_cell: tuple[int, int]
    trail: np.ndarray  # [L, 2] cells from the last object to the person
    path: np.ndarray  # [L, 2] robot's cells to the target


def demo_model():
    """The interaction model learned from the demo routines, with the default ``h``."""
    from jaxplace.core.interaction import learn_interaction
    from jaxplace.core.planner import make_model
    from jaxplace.envs import read_data_json

    routines = read_data_json("demo_routines.json")
    return make_model(learn_interaction(routines["sequences"], float(routines["alpha"])))


def _path_cells(free, resolution: float, source, start) -> np.ndarray:
    """Shortest path cells from ``start`` to ``source`` (SPEC 2 step rule), trimmed."""
    import jax
    import jax.numpy as jnp

    from jaxplace.core import geodesic

    def path(free, r, source, start, max_len):
        dist = geodesic.geodesic_distance(free, source[None], r)[0]
        return geodesic.shortest_path(dist, free, r, start, max_len)

    h, w = np.shape(free)
    cells, n = jax.jit(path, static_argnums=4)(  # a path visits each cell at most once
        jnp.asarray(free, bool),
        jnp.asarray(resolution, jnp.float32),
        jnp.asarray(source, jnp.int32),
        jnp.asarray(start, jnp.int32),
        h * w,
    )
    return np.asarray(cells)[: int(n) + 1].astype(np.int64)


def compute_demo() -> DemoResult:
    """Plan for the demo scene on the default apartment."""
    import jax

    from jaxplace.core.params import FieldConfig, Params
    from jaxplace.core.planner import make_observation, plan_with_utility, prepare, static_sizes
    from jaxplace.envs import default_environment
    from jaxplace.formats.environment import to_scene

    env = default_environment()
    names = list(env.obj_name)
    last = names.index(LAST_OBJECT)
    # the path the person walked from the coffee machine (a shortest path); heading
    # along its last metre
    trail = _path_cells(env.free, env.resolution, tuple(env.obj_cell[last]), PERSON_CELL)[::-1]
    back = trail[max(0, len(trail) - 1 - int(round(1.0 / env.resolution)))]
    theta = math.atan2(PERSON_CELL[0] - back[0], PERSON_CELL[1] - back[1])

    scene = to_scene(env)
    config = FieldConfig()
    fields = jax.jit(prepare, static_argnames=("max_steps", "snap_cells"))(
        scene, config, **static_sizes(config, env.resolution)
    )
    obs = make_observation(PERSON_CELL, theta, SPEED, last_object=last, robot_cell=ROBOT_CELL)
    plan, utility = jax.jit(plan_with_utility)(Params().as_arrays(), scene, fields, demo_model(), obs)
    plan = jax.tree_util.tree_map(np.asarray, plan)
    target = tuple(int(x) for x in plan.target)
    path = _path_cells(env.free, env.resolution, target, ROBOT_CELL)
    return DemoResult(env, plan, np.asarray(utility), PERSON_CELL, theta, SPEED, last, ROBOT_CELL, trail, path)


def _metres(cell, r: float) -> str:
    """A cell as metres, in the figure's axes (x = col * r, y = row * r)."""
    return f"(x {cell[1] * r:.2f} m, y {cell[0] * r:.2f} m)"


def summary(res: DemoResult, out_path: Path) -> str:
    """The text the demo prints: where the figure is and what the robot decided."""
    from jaxplace.plots import path_length_m, reachable_objects, significant_mask

    env, plan = res.env, res.plan
    r = env.resolution
    names = list(env.obj_name)
    bel = np.asarray(plan.belief, np.float64)
    sig = significant_mask(bel, reachable_objects(env, res.person_cell))
    lines = [
        f"figure written to {os.path.abspath(out_path)}",
        f"environment: {env.name} ({env.shape[0]} x {env.shape[1]} cells at {r:g} m, {env.num_objects} objects)",
        f"person: cell {list(res.person_cell)} {_metres(res.person_cell, r)}, "
        f"heading {math.degrees(res.theta):.0f} deg, {res.speed:g} m/s, just used the {names[res.last_object]}",
        f"robot: cell {list(res.robot_cell)} {_metres(res.robot_cell, r)}",
        "likely next objects (bel^n, top 3):",
    ]
    for n in range(bel.shape[0]):
        top = np.argsort(-bel[n], kind="stable")[:3]
        lines.append(f"  n={n + 1}: " + ", ".join(f"{names[j]}{'*' if sig[n, j] else ''} {bel[n, j]:.3f}" for j in top))
    lines.append("  (* significant: bel > mean + std)")
    lines.append("w(n): " + ", ".join(f"{x:.3f}" for x in np.asarray(plan.w)))
    t = [int(x) for x in plan.target]
    lines.append(f"target: cell {t} {_metres(t, r)}, utility {float(plan.utility_max):.4f}")
    lines.append(f"robot path: {len(res.path) - 1} steps, {path_length_m(res.path, r):.2f} m")
    return "\n".join(lines)


def run_demo(out_path: str | os.PathLike | None = None) -> str:
    """Plan the demo scene, save the figure (PNG) and return the summary text."""
    import matplotlib.pyplot as plt  # picks a non-interactive backend where there is no display

    from jaxplace.formats.files import check_output_file, save_figure
    from jaxplace.plots import plot_plan

    out = check_output_file(DEFAULT_OUT if out_path is None else out_path, parents=True)
    res = compute_demo()
    fig = plot_plan(
        res.env,
        res.plan,
        res.utility,
        res.person_cell,
        res.theta,
        res.robot_cell,
        res.path,
        trail=res.trail,
        last_object=res.last_object,
    )
    try:
        save_figure(fig, out)
    finally:
        plt.close(fig)
    return summary(res, out)


if __name__ == "__main__":
    print(run_demo())
