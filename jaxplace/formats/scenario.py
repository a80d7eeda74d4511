"""Scenario files: an environment plus one observation of the person, and planning them.

A scenario is the environment format of ``jaxplace.environment`` (``resolution``,
``map`` rows or ``map_file``, ``objects``, optional ``name``) plus::

    "human": {"cell": [r, c], "theta": 0.0, "speed": 0.5,      # required
              "last_object": 2}        # or "last_class": "cup"; optional (unknown)
    "robot": {"cell": [r, c]}                                   # optional
    "interaction_model": {"classes": [17 class names, any order],
                          "matrix": [[17 numbers] x 17]}        # rows sum to 1
    "help": {"cup": false, "table": true}                       # optional, per class
    "params": {"eps_a": 0.1, "lookahead": 0.0, "n_max": 3}      # any Params or
                                                                # FieldConfig field

A file holds one scenario object or ``{"scenarios": [...]}``. A parameters file
(``load_params_file``: a JSON object with the keys of ``params``, such as ``jaxplace
tune``'s ``params.json``) sets what every scenario starts from; a scenario's own
``params`` win over it. Every bad input raises
``InputError`` naming the file, the scenario index and the field. A person or robot
cell on a blocked cell is not an input error: it is snapped (SPEC 5) and may make
the scenario invalid, which ``plan_scenarios`` reports with a reason.

``plan_scenarios`` plans any list of scenarios in one batch: maps of different sizes
and object counts are padded together, fields are computed by one vmapped
``prepare``, and the planner runs once per distinct ``n_max``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import jax
import numpy as np

from jaxplace.errors import InputError, Where
from jaxplace.formats.environment import Environment, parse_cell, parse_class, parse_environment, stack_scenes
from jaxplace.formats.jsonio import as_dict, check_keys, describe, number, read_json, require
from jaxplace.interaction import CLASS_INDEX, CLASSES, NUM_CLASSES, check_interaction, default_help, uniform_interaction
from jaxplace.padding import MAP_BUCKET, OBJECT_BUCKET, batch_size, pad_axis, round_up
from jaxplace.params import FIELD_NAMES, N_MAX, PARAM_NAMES, FieldConfig, Params
from jaxplace.planner import (
    NOTHING_REACHABLE,
    PERSON_NOT_SNAPPED,
    ROBOT_NOT_SNAPPED,
    Fields,
    Model,
    Observation,
    Plan,
    Scene,
    plan,
    prepare,
    static_sizes,
)

#: Keys a scenario adds to the environment format.
SCENARIO_KEYS = ("human", "robot", "interaction_model", "help", "params")
HUMAN_KEYS = ("cell", "theta", "speed", "last_object", "last_class")
ROBOT_KEYS = ("cell",)
MODEL_KEYS = ("classes", "matrix")
ROW_SUM_ATOL = 1e-4  # as interaction.check_interaction

#: Keys of a scenario's ``params`` (and of a parameters file).
PARAMS_KEYS = PARAM_NAMES + FIELD_NAMES + ("n_max",)

#: Allowed range of each override: (lower bound, lower bound inclusive, upper bound or None).
PARAM_BOUNDS: dict[str, tuple[float, bool, float | None]] = {
    "eps_a": (0.0, False, None),
    "eps_t": (0.0, False, None),
    "alpha_a": (0.0, True, None),
    "alpha_t": (0.0, True, None),
    "away_angle": (0.0, True, math.pi),
    "f_update": (0.0, False, None),
    "min_speed": (0.0, False, None),
    "sig_k": (0.0, True, None),
    "lookahead": (0.0, True, None),
    "snap_radius": (0.0, True, None),
    "eps_d": (0.0, False, None),
}


@dataclass(frozen=True)
class Scenario:
    """One parsed scenario (host values; class indices in ``CLASSES`` order)."""

    env: Environment
    person_cell: tuple[int, int]
    theta: float
    speed: float
    last_object: int = -1  # index into env's objects; -1 unknown
    last_class: int = -1  # class index; -1 unknown
    robot_cell: tuple[int, int] | None = None
    interaction: np.ndarray = field(default_factory=uniform_interaction)  # float64 [17, 17]
    help: np.ndarray = field(default_factory=default_help)  # bool [17]
    params: Params = Params()
    config: FieldConfig = FieldConfig()
    n_max: int = N_MAX


# --------------------------------------------------------------------------- parsing


def _bounded(x, where: Where, low: float, inclusive: bool, high: float | None) -> float:
    return number(x, where, low=low, low_open=not inclusive, high=high)


def parse_interaction_model(obj, where: Where) -> np.ndarray:
    """``{"classes": [...], "matrix": [[...]]}`` -> ``I`` in ``CLASSES`` order (float64)."""
    obj = as_dict(obj, where)
    check_keys(obj, MODEL_KEYS, where)
    wc = where.at("classes")
    names = require(obj, "classes", where)
    if not isinstance(names, list):
        raise wc.error("must be a list of class names")
    if len(names) != NUM_CLASSES:
        raise wc.error(f"must list all {NUM_CLASSES} classes, got {len(names)}")
    user_index = [parse_class(n, wc.at(i)) for i, n in enumerate(names)]
    seen: dict[int, int] = {}
    for i, c in enumerate(user_index):
        if c in seen:
            raise wc.at(i).error(f"duplicate class {CLASSES[c]!r} (also at index {seen[c]})")
        seen[c] = i

    wm = where.at("matrix")
    rows = require(obj, "matrix", where)
    if not isinstance(rows, list) or len(rows) != NUM_CLASSES:
        got = f"{len(rows)} rows" if isinstance(rows, list) else describe(rows)
        raise wm.error(f"must be {NUM_CLASSES}x{NUM_CLASSES} (a list of {NUM_CLASSES} rows), got {got}")
    m = np.zeros((NUM_CLASSES, NUM_CLASSES), np.float64)
    for i, row in enumerate(rows):
        wr = wm.at(i)
        if not isinstance(row, list) or len(row) != NUM_CLASSES:
            got = f"{len(row)} entries" if isinstance(row, list) else describe(row)
            raise wr.error(f"must be {NUM_CLASSES}x{NUM_CLASSES}: row {i} must have {NUM_CLASSES} numbers, got {got}")
        for j, v in enumerate(row):
            m[i, j] = _bounded(v, wr.at(j), 0.0, True, None)
        s = m[i].sum()
        if abs(s - 1.0) > ROW_SUM_ATOL:
            raise wr.error(f"row {i} ({names[i]}) sums to {s:.6g}, not 1")
    # Reorder: jaxplace row/column k is the user's row/column of class CLASSES[k].
    perm = np.array([seen[k] for k in range(NUM_CLASSES)])
    try:
        return check_interaction(m[np.ix_(perm, perm)], atol=ROW_SUM_ATOL)
    except ValueError as e:  # already checked above; kept as a guard
        raise wm.error(str(e)) from None


def parse_help(obj, where: Where) -> np.ndarray:
    """``{"class": bool}`` overrides on top of the default ``h``."""
    obj = as_dict(obj, where)
    h = default_help()
    for name, flag in obj.items():
        wi = where.at(str(name))
        if name not in CLASS_INDEX:
            raise wi.error(f"unknown class {name!r} (known: {', '.join(CLASSES)})")
        if not isinstance(flag, bool):
            raise wi.error(f"must be true or false, got {describe(flag)}")
        h[CLASS_INDEX[name]] = flag
    return h


def parse_params(obj, where: Where, base: dict | None = None) -> tuple[Params, FieldConfig, int]:
    """Overrides of ``Params`` and ``FieldConfig`` fields, and ``n_max``, over
    ``base`` (checked overrides, e.g. ``load_params_file``'s; the defaults if None)."""
    obj = as_dict(obj, where)
    check_keys(obj, PARAMS_KEYS, where)
    values = dict(base or {})
    for key, value in obj.items():
        values[key] = _param_value(key, value, where.at(key))
    return params_from(values)


def _param_value(key: str, value, where: Where):
    if key == "n_max":
        return number(value, where, integer=True, low=1)
    if key == "eps_d" and value is None:
        return None
    return _bounded(value, where, *PARAM_BOUNDS[key])


def params_from(values: dict) -> tuple[Params, FieldConfig, int]:
    """``Params``, ``FieldConfig`` and ``n_max`` from checked ``{key: value}`` overrides."""
    p, c = Params()._asdict(), FieldConfig()._asdict()
    n_max = N_MAX
    for key, v in values.items():
        if key == "n_max":
            n_max = int(v)
        else:
            (p if key in PARAM_NAMES else c)[key] = v
    return Params(**p), FieldConfig(**c), n_max


def load_params_file(path) -> dict:
    """A parameters file (``jaxplace tune``'s ``params.json``, for ``--params``): a JSON
    object with keys of a scenario's ``params``, each value checked. Returns the
    overrides ``{key: value}``; ``InputError`` naming the file and the key otherwise."""
    where = Where(file=str(path))
    obj = as_dict(read_json(Path(path)), where)
    check_keys(obj, PARAMS_KEYS, where)
    return {key: _param_value(key, value, where.at(key)) for key, value in obj.items()}


def parse_scenario(obj, where: Where, base_dir: Path | None = None, params: dict | None = None) -> Scenario:
    """One scenario from its JSON object (see module doc). Raises ``InputError``.
    ``params``: checked overrides under the scenario's own ``params`` (which win)."""
    obj = as_dict(obj, where)
    env = parse_environment(obj, where, base_dir, name=f"scenario {where.scenario}", extra_keys=SCENARIO_KEYS)

    wh = where.at("human")
    human = as_dict(require(obj, "human", where), wh)
    check_keys(human, HUMAN_KEYS, wh)
    cell = parse_cell(require(human, "cell", wh), wh.at("cell"), env.shape)
    theta = number(require(human, "theta", wh), wh.at("theta"))
    speed = _bounded(require(human, "speed", wh), wh.at("speed"), 0.0, True, None)
    last_object = last_class = -1
    if human.get("last_object") is not None and human.get("last_class") is not None:
        raise wh.at("last_class").error("give either 'last_object' or 'last_class', not both")
    if human.get("last_object") is not None:
        wo = wh.at("last_object")
        last_object = number(human["last_object"], wo, integer=True)
        if not 0 <= last_object < env.num_objects:
            raise wo.error(f"object index {last_object} out of range (the scenario has {env.num_objects} objects)")
    if human.get("last_class") is not None:
        last_class = parse_class(human["last_class"], wh.at("last_class"))

    robot_cell = None
    if obj.get("robot") is not None:
        wr = where.at("robot")
        robot = as_dict(obj["robot"], wr)
        check_keys(robot, ROBOT_KEYS, wr)
        robot_cell = parse_cell(require(robot, "cell", wr), wr.at("cell"), env.shape)

    interaction = uniform_interaction()
    if obj.get("interaction_model") is not None:
        interaction = parse_interaction_model(obj["interaction_model"], where.at("interaction_model"))
    help_ = parse_help(obj["help"], where.at("help")) if obj.get("help") is not None else default_help()
    params_, config, n_max = params_from(params or {})
    if obj.get("params") is not None:
        params_, config, n_max = parse_params(obj["params"], where.at("params"), params)
    return Scenario(
        env=env,
        person_cell=cell,
        theta=theta,
        speed=speed,
        last_object=last_object,
        last_class=last_class,
        robot_cell=robot_cell,
        interaction=interaction,
        help=help_,
        params=params_,
        config=config,
        n_max=n_max,
    )


def parse_scenarios(
    obj, file: str | None = None, base_dir: Path | None = None, params: dict | None = None
) -> list[Scenario]:
    """A file's JSON: one scenario object, or ``{"scenarios": [...]}`` (``params``: as
    ``parse_scenario``)."""
    top = Where(file=file)
    if not isinstance(obj, dict):
        raise top.error('must be a scenario object or {"scenarios": [...]}')
    if "scenarios" in obj:
        check_keys(obj, ("scenarios",), top)
        items = obj["scenarios"]
        if not isinstance(items, list) or not items:
            raise top.at("scenarios").error("must be a non-empty list of scenario objects")
    else:
        items = [obj]
    return [parse_scenario(s, Where(file=file, scenario=i), base_dir, params) for i, s in enumerate(items)]


def load_scenarios(path, params: dict | None = None) -> list[Scenario]:
    """Parse a scenario file; ``map_file`` paths are relative to it. ``params``:
    overrides every scenario starts from (``load_params_file``; a scenario's own
    ``params`` win)."""
    path = Path(path)
    return parse_scenarios(read_json(path), str(path), path.parent, params)


# --------------------------------------------------------------------------- batching


def _stack_params(scenarios: list[Scenario]) -> Params:
    return Params(*(np.array([getattr(s.params, f) for s in scenarios], np.float32) for f in PARAM_NAMES))


def _stack_config(scenarios: list[Scenario]) -> FieldConfig:
    # eps_d = None means one cell: resolved per scenario so every leaf is a float.
    eps_d = [s.env.resolution if s.config.eps_d is None else s.config.eps_d for s in scenarios]
    return FieldConfig(
        lookahead=np.array([s.config.lookahead for s in scenarios], np.float32),
        snap_radius=np.array([s.config.snap_radius for s in scenarios], np.float32),
        eps_d=np.array(eps_d, np.float32),
    )


def _stack_model(scenarios: list[Scenario]) -> Model:
    return Model(
        np.stack([s.interaction for s in scenarios]).astype(np.float32),
        np.stack([np.asarray(s.help, bool) for s in scenarios]),
    )


def _stack_observation(scenarios: list[Scenario]) -> Observation:
    return Observation(
        np.array([s.person_cell for s in scenarios], np.int32).reshape(-1, 2),
        np.array([s.theta for s in scenarios], np.float32),
        np.array([s.speed for s in scenarios], np.float32),
        np.array([s.last_object for s in scenarios], np.int32),
        np.array([s.last_class for s in scenarios], np.int32),
        np.array([(-1, -1) if s.robot_cell is None else s.robot_cell for s in scenarios], np.int32).reshape(-1, 2),
    )


def _static_bounds(scenarios: list[Scenario]) -> dict:
    """``prepare``'s static bounds covering every scenario (larger bounds change nothing)."""
    sizes = [static_sizes(s.config, [s.env.resolution]) for s in scenarios]
    return {k: max(sz[k] for sz in sizes) for k in ("max_steps", "snap_cells")}


@partial(jax.jit, static_argnames=("max_steps", "snap_cells"))
def prepare_batch(scene: Scene, config: FieldConfig, *, max_steps: int, snap_cells: int) -> Fields:
    """``prepare`` vmapped over scenes and their (array-valued) ``FieldConfig``."""
    return jax.vmap(lambda s, c: prepare(s, c, max_steps=max_steps, snap_cells=snap_cells))(scene, config)


@partial(jax.jit, static_argnames=("n_max",))
def _plan_group(params: Params, scene: Scene, fields: Fields, model: Model, obs: Observation, *, n_max: int) -> Plan:
    # = planner.plan_batch; vmapped here over the five pytrees only, so the call does
    # not depend on plan's optional trailing arguments.
    return jax.vmap(partial(plan, n_max=n_max))(params, scene, fields, model, obs)


def _reason(s: Scenario, status: int) -> str:
    r, c = s.person_cell
    if status == PERSON_NOT_SNAPPED:
        return f"person cell [{r}, {c}] is blocked and no free cell lies within snap_radius {s.config.snap_radius:g} m"
    if status == ROBOT_NOT_SNAPPED:
        rr, rc = s.robot_cell
        return f"robot cell [{rr}, {rc}] is blocked and no free cell lies within snap_radius {s.config.snap_radius:g} m"
    if status == NOTHING_REACHABLE:
        return "no object is reachable from the person's cell"
    return "invalid observation"


def _pad_scene(scene: Scene) -> Scene:
    """A stacked host ``Scene`` padded to bucketed map and object sizes (blocked
    cells, invalid objects: no result changes)."""
    _, h, w = scene.free.shape
    k = scene.obj_class.shape[1]
    hh, ww, kk = round_up(h, MAP_BUCKET), round_up(w, MAP_BUCKET), round_up(k, OBJECT_BUCKET)
    return Scene(
        pad_axis(pad_axis(scene.free, 1, hh, False), 2, ww, False),
        scene.resolution,
        pad_axis(scene.obj_cell, 1, kk, 0),
        pad_axis(scene.obj_class, 1, kk, 0),
        pad_axis(scene.obj_valid, 1, kk, False),
        pad_axis(scene.obj_help, 1, kk, -1),
    )


def _take(x, rows: np.ndarray):
    return x[rows]


def plan_scenarios(scenarios: list[Scenario]) -> list[dict]:
    """Plan every scenario in one padded batch; results in input order.

    Each result: ``valid``, ``belief`` (``n_max`` lists of the scenario's own ``K``
    objects), ``w`` (``n_max``), ``target`` ``[row, col]``, ``utility_max``; an invalid
    scenario has ``null`` for these and a ``reason``. The fields of all scenarios are
    computed in one call; the planner runs once per distinct ``n_max``.
    """
    if not scenarios:
        return []
    padded = list(scenarios) + [scenarios[0]] * (batch_size(len(scenarios)) - len(scenarios))
    scene = _pad_scene(stack_scenes([s.env for s in padded]))
    fields = prepare_batch(scene, _stack_config(padded), **_static_bounds(scenarios))
    batch = (_stack_params(padded), scene, fields, _stack_model(padded), _stack_observation(padded))

    results: list[dict | None] = [None] * len(scenarios)
    n_maxes = np.array([s.n_max for s in scenarios])
    groups = np.unique(n_maxes).tolist()
    for n_max in groups:
        idx = np.flatnonzero(n_maxes == n_max)
        if len(groups) == 1:
            args = batch
        else:
            rows = np.concatenate([idx, np.full(batch_size(idx.size) - idx.size, idx[0])])
            args = jax.tree.map(partial(_take, rows=rows), batch)
        plans = jax.device_get(_plan_group(*args, n_max=n_max))
        for row, i in enumerate(idx.tolist()):
            results[i] = _result(scenarios[i], plans, row)
    return results


def _result(s: Scenario, plans: Plan, row: int) -> dict:
    if not bool(plans.valid[row]):
        return {
            "valid": False,
            "belief": None,
            "w": None,
            "target": None,
            "utility_max": None,
            "reason": _reason(s, int(plans.status[row])),
        }
    k = s.env.num_objects
    return {
        "valid": True,
        "belief": np.asarray(plans.belief[row, :, :k], np.float64).tolist(),
        "w": np.asarray(plans.w[row], np.float64).tolist(),
        "target": [int(v) for v in plans.target[row]],
        "utility_max": float(plans.utility_max[row]),
    }


def plan_file(path) -> dict:
    """``{"results": [...]}`` for a scenario file (what ``jaxplace plan`` writes)."""
    return {"results": plan_scenarios(load_scenarios(path))}


__all__ = [
    "InputError",
    "Scenario",
    "load_params_file",
    "load_scenarios",
    "parse_interaction_model",
    "parse_params",
    "parse_scenario",
    "parse_scenarios",
    "params_from",
    "plan_file",
    "plan_scenarios",
    "prepare_batch",
]
