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

A file holds one scenario object or ``{"scenarios": [...]}``. Every bad input raises
``InputError`` naming the file, the scenario index and the field. A person or robot
cell on a blocked cell is not an input error: it is snapped (SPEC 5) and may make
the scenario invalid, which ``plan_scenarios`` reports with a reason.

``plan_scenarios`` plans any list of scenarios in one batch: maps of different sizes
and object counts are padded together, fields are computed by one vmapped
``prepare``, and the planner runs once per distinct ``n_max``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Int

from jaxplace.environment import (
    Environment,
    parse_cell,
    parse_class,
    parse_environment,
    require,
    stack_scenes,
)
from jaxplace.errors import InputError, Where
from jaxplace.interaction import CLASS_INDEX, CLASSES, NUM_CLASSES, check_interaction, default_help, uniform_interaction
from jaxplace.params import FIELD_NAMES, N_MAX, PARAM_NAMES, FieldConfig, Params
from jaxplace.planner import Fields, Model, Observation, Plan, Scene, plan, prepare, static_sizes

SCENARIO_KEYS = (
    "name",
    "resolution",
    "map",
    "map_file",
    "objects",
    "human",
    "robot",
    "interaction_model",
    "help",
    "params",
)
OBJECT_KEYS = ("class", "cell", "name")
HUMAN_KEYS = ("cell", "theta", "speed", "last_object", "last_class")
ROBOT_KEYS = ("cell",)
MODEL_KEYS = ("classes", "matrix")
ROW_SUM_ATOL = 1e-4  # as interaction.check_interaction

#: Allowed range of each override: (lower bound, lower bound inclusive, upper bound or None).
PARAM_BOUNDS: dict[str, tuple[float, bool, float | None]] = {
    "eps_a": (0.0, False, None),
    "eps_t": (0.0, False, None),
    "alpha_a": (0.0, True, None),
    "alpha_t": (0.0, True, None),
    "away_angle": (0.0, True, math.pi),
    "f_update": (0.0, False, None),
    "min_speed": (0.0, False, None),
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


def _check_keys(obj: dict, allowed: tuple[str, ...], where: Where) -> None:
    for key in obj:
        if key not in allowed:
            raise where.at(str(key)).error(f"unknown key (allowed: {', '.join(allowed)})")


def _dict(x, where: Where) -> dict:
    if not isinstance(x, dict):
        raise where.error(f"must be a JSON object, got {json.dumps(x)[:60]}")
    return x


def _finite(x, where: Where) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise where.error(f"must be a number, got {json.dumps(x)[:60]}")
    x = float(x)
    if not math.isfinite(x):
        raise where.error(f"must be a finite number, got {x}")
    return x


def _bounded(x, where: Where, low: float, inclusive: bool, high: float | None) -> float:
    v = _finite(x, where)
    if v < low or (v == low and not inclusive):
        raise where.error(f"must be {'>=' if inclusive else '>'} {low:g}, got {v:g}")
    if high is not None and v > high:
        raise where.error(f"must be <= {high:g}, got {v:g}")
    return v


def _integer(x, where: Where) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x != int(x):
        raise where.error(f"must be an integer, got {json.dumps(x)[:60]}")
    return int(x)


def parse_interaction_model(obj, where: Where) -> np.ndarray:
    """``{"classes": [...], "matrix": [[...]]}`` -> ``I`` in ``CLASSES`` order (float64)."""
    obj = _dict(obj, where)
    _check_keys(obj, MODEL_KEYS, where)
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
        got = f"{len(rows)} rows" if isinstance(rows, list) else json.dumps(rows)[:60]
        raise wm.error(f"must be {NUM_CLASSES}x{NUM_CLASSES} (a list of {NUM_CLASSES} rows), got {got}")
    m = np.zeros((NUM_CLASSES, NUM_CLASSES), np.float64)
    for i, row in enumerate(rows):
        wr = wm.at(i)
        if not isinstance(row, list) or len(row) != NUM_CLASSES:
            got = f"{len(row)} entries" if isinstance(row, list) else json.dumps(row)[:60]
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
    obj = _dict(obj, where)
    h = default_help()
    for name, flag in obj.items():
        wi = where.at(str(name))
        if name not in CLASS_INDEX:
            raise wi.error(f"unknown class {name!r} (known: {', '.join(CLASSES)})")
        if not isinstance(flag, bool):
            raise wi.error(f"must be true or false, got {json.dumps(flag)[:60]}")
        h[CLASS_INDEX[name]] = flag
    return h


def parse_params(obj, where: Where) -> tuple[Params, FieldConfig, int]:
    """Overrides of ``Params`` and ``FieldConfig`` fields, and ``n_max``."""
    obj = _dict(obj, where)
    allowed = PARAM_NAMES + FIELD_NAMES + ("n_max",)
    _check_keys(obj, allowed, where)
    p, c = Params()._asdict(), FieldConfig()._asdict()
    n_max = N_MAX
    for key, value in obj.items():
        wk = where.at(key)
        if key == "n_max":
            n_max = _integer(value, wk)
            if n_max < 1:
                raise wk.error(f"must be >= 1, got {n_max}")
        elif key == "eps_d" and value is None:
            c[key] = None
        else:
            v = _bounded(value, wk, *PARAM_BOUNDS[key])
            (p if key in PARAM_NAMES else c)[key] = v
    return Params(**p), FieldConfig(**c), n_max


def parse_scenario(obj, where: Where, base_dir: Path | None = None) -> Scenario:
    """One scenario from its JSON object (see module doc). Raises ``InputError``."""
    obj = _dict(obj, where)
    _check_keys(obj, SCENARIO_KEYS, where)
    if "map" in obj and "map_file" in obj:
        raise where.at("map_file").error("give either 'map' or 'map_file', not both")
    objects = obj.get("objects")
    if isinstance(objects, list):
        for i, o in enumerate(objects):
            if isinstance(o, dict):
                _check_keys(o, OBJECT_KEYS, where.at("objects").at(i))
    env = parse_environment(obj, where, base_dir, name=f"scenario {where.scenario}")

    wh = where.at("human")
    human = _dict(require(obj, "human", where), wh)
    _check_keys(human, HUMAN_KEYS, wh)
    cell = parse_cell(require(human, "cell", wh), wh.at("cell"), env.shape)
    theta = _finite(require(human, "theta", wh), wh.at("theta"))
    speed = _bounded(require(human, "speed", wh), wh.at("speed"), 0.0, True, None)
    last_object = last_class = -1
    if human.get("last_object") is not None and human.get("last_class") is not None:
        raise wh.at("last_class").error("give either 'last_object' or 'last_class', not both")
    if human.get("last_object") is not None:
        wo = wh.at("last_object")
        last_object = _integer(human["last_object"], wo)
        if not 0 <= last_object < env.num_objects:
            raise wo.error(f"object index {last_object} out of range (the scenario has {env.num_objects} objects)")
    if human.get("last_class") is not None:
        last_class = parse_class(human["last_class"], wh.at("last_class"))

    robot_cell = None
    if obj.get("robot") is not None:
        wr = where.at("robot")
        robot = _dict(obj["robot"], wr)
        _check_keys(robot, ROBOT_KEYS, wr)
        robot_cell = parse_cell(require(robot, "cell", wr), wr.at("cell"), env.shape)

    interaction = uniform_interaction()
    if obj.get("interaction_model") is not None:
        interaction = parse_interaction_model(obj["interaction_model"], where.at("interaction_model"))
    help_ = parse_help(obj["help"], where.at("help")) if obj.get("help") is not None else default_help()
    params, config, n_max = Params(), FieldConfig(), N_MAX
    if obj.get("params") is not None:
        params, config, n_max = parse_params(obj["params"], where.at("params"))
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
        params=params,
        config=config,
        n_max=n_max,
    )


def parse_scenarios(obj, file: str | None = None, base_dir: Path | None = None) -> list[Scenario]:
    """A file's JSON: one scenario object, or ``{"scenarios": [...]}``."""
    top = Where(file=file)
    if not isinstance(obj, dict):
        raise top.error('must be a scenario object or {"scenarios": [...]}')
    if "scenarios" in obj:
        _check_keys(obj, ("scenarios",), top)
        items = obj["scenarios"]
        if not isinstance(items, list) or not items:
            raise top.at("scenarios").error("must be a non-empty list of scenario objects")
    else:
        items = [obj]
    return [parse_scenario(s, Where(file=file, scenario=i), base_dir) for i, s in enumerate(items)]


def read_scenario_json(path: Path) -> object:
    """A scenario file's JSON. Unlike ``environment.read_json``, the literals ``NaN``
    and ``Infinity`` (and overflowing numbers such as ``1e999``) are read as
    non-finite floats, so that the field check that rejects them can name the
    scenario and the field."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", file=str(path)) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text file", file=str(path)) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", file=str(path)) from None
    except RecursionError:
        raise InputError("JSON nested too deeply", file=str(path)) from None


def load_scenarios(path) -> list[Scenario]:
    """Parse a scenario file; ``map_file`` paths are relative to it."""
    path = Path(path)
    return parse_scenarios(read_scenario_json(path), str(path), path.parent)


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


def _diagnose(scene: Scene, fields: Fields, obs: Observation) -> Bool[Array, "3"]:
    """(person snaps, robot snaps or is absent, an object is reachable) for one scenario."""
    h, w = fields.snap.shape

    def snapped(cell: Int[Array, "2"]) -> Int[Array, ""]:
        return fields.snap[jnp.clip(cell[0], 0, h - 1), jnp.clip(cell[1], 0, w - 1)]

    p = snapped(obs.cell)
    person_ok = p >= 0
    pc = jnp.maximum(p, 0)
    reach = scene.obj_valid & jnp.isfinite(fields.dist[:, pc // w, pc % w])
    robot_ok = (obs.robot_cell[0] < 0) | (snapped(obs.robot_cell) >= 0)
    return jnp.stack([person_ok, robot_ok, person_ok & reach.any()])


@partial(jax.jit, static_argnames=("n_max",))
def _plan_group(
    params: Params, scene: Scene, fields: Fields, model: Model, obs: Observation, *, n_max: int
) -> tuple[Plan, Array]:
    # = planner.plan_batch; vmapped here over the five pytrees only, so the call does
    # not depend on plan's optional trailing arguments.
    plans = jax.vmap(partial(plan, n_max=n_max))(params, scene, fields, model, obs)
    return plans, jax.vmap(_diagnose)(scene, fields, obs)


def _reason(s: Scenario, diag: np.ndarray) -> str:
    person_ok, robot_ok, reachable = (bool(x) for x in diag)
    r, c = s.person_cell
    if not person_ok:
        return f"person cell [{r}, {c}] is blocked and no free cell lies within snap_radius {s.config.snap_radius:g} m"
    if not robot_ok:
        rr, rc = s.robot_cell
        return f"robot cell [{rr}, {rc}] is blocked and no free cell lies within snap_radius {s.config.snap_radius:g} m"
    if not reachable:
        return "no object is reachable from the person's cell"
    return "invalid observation"


#: Padded sizes are rounded up (map sides to a multiple of 8 cells, object counts to a
#: multiple of 4, batches to a power of two up to 16, then to a multiple of 16), so
#: that repeated calls with similar inputs reuse one compilation. Padding is blocked
#: cells, invalid objects and repeated scenarios: it changes no result.
MAP_BUCKET, OBJECT_BUCKET, BATCH_BUCKET = 8, 4, 16


def _round_up(n: int, m: int) -> int:
    return -(-n // m) * m


def _batch_size(n: int) -> int:
    return 1 << (n - 1).bit_length() if n <= BATCH_BUCKET else _round_up(n, BATCH_BUCKET)


def _pad_scene(scene: Scene) -> Scene:
    """A stacked host ``Scene`` padded to bucketed map and object sizes."""
    _, h, w = scene.free.shape
    k = scene.obj_class.shape[1]
    dh, dw, dk = _round_up(h, MAP_BUCKET) - h, _round_up(w, MAP_BUCKET) - w, _round_up(k, OBJECT_BUCKET) - k
    return Scene(
        np.pad(scene.free, ((0, 0), (0, dh), (0, dw))),
        scene.resolution,
        np.pad(scene.obj_cell, ((0, 0), (0, dk), (0, 0))),
        np.pad(scene.obj_class, ((0, 0), (0, dk))),
        np.pad(scene.obj_valid, ((0, 0), (0, dk))),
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
    padded = list(scenarios) + [scenarios[0]] * (_batch_size(len(scenarios)) - len(scenarios))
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
            rows = np.concatenate([idx, np.full(_batch_size(idx.size) - idx.size, idx[0])])
            args = jax.tree.map(partial(_take, rows=rows), batch)
        plans, diag = jax.device_get(_plan_group(*args, n_max=n_max))
        for row, i in enumerate(idx.tolist()):
            results[i] = _result(scenarios[i], plans, diag, row)
    return results


def _result(s: Scenario, plans: Plan, diag: np.ndarray, row: int) -> dict:
    if not bool(plans.valid[row]):
        return {
            "valid": False,
            "belief": None,
            "w": None,
            "target": None,
            "utility_max": None,
            "reason": _reason(s, diag[row]),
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
    "load_scenarios",
    "parse_interaction_model",
    "parse_params",
    "parse_scenario",
    "parse_scenarios",
    "plan_file",
    "plan_scenarios",
    "prepare_batch",
]
