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
``InputError`` naming the file, the scenario index and the field, before anything is
computed. Each number has a range (``params.RANGES``; ``lookahead`` and
``snap_radius`` at most the map's diagonal, ``n_max`` at most ``params.MAX_N_MAX``,
``theta`` within ``MAX_THETA``, ``speed`` at most ``MAX_SPEED``). A person or robot
cell on a blocked cell is not an input error: it is snapped (SPEC 5) and may make
the scenario invalid, which ``plan_scenarios`` reports with a reason.

``plan_scenarios`` plans any list of scenarios in batches: the fields of each
distinct map, resolution, object cells and field settings are computed once
(scenarios that share a map share them), scenarios are planned in chunks whose
memory stays under ``CHUNK_BYTES`` and a quarter of the device's free memory
(``memory.device_free_bytes``), and a map whose fields alone do not fit that memory
is refused before anything is computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import jax
import numpy as np

from jaxplace.devices import padded_size, shard
from jaxplace.errors import InputError, Where
from jaxplace.formats.environment import Environment, padded_arrays, parse_cell, parse_class, parse_environment
from jaxplace.formats.jsonio import as_dict, check_keys, describe, number, read_json, require
from jaxplace.formats.memory import device_free_bytes, gib
from jaxplace.interaction import CLASS_INDEX, CLASSES, NUM_CLASSES, check_interaction, default_help, uniform_interaction
from jaxplace.padding import MAP_BUCKET, OBJECT_BUCKET, batch_size, round_up
from jaxplace.params import FIELD_NAMES, MAX_N_MAX, N_MAX, PARAM_NAMES, RANGES, FieldConfig, Params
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

#: Allowed range of each override: (lower bound, lower bound inclusive, upper bound).
PARAM_BOUNDS: dict[str, tuple[float, bool, float | None]] = {k: (lo, not op, hi) for k, (lo, op, hi) in RANGES.items()}
#: Largest ``|theta|`` accepted (rad): float32 still resolves a milliradian there.
MAX_THETA = 1e4
#: Fastest person accepted (m/s).
MAX_SPEED = 100.0
#: Memory one batch of ``plan_scenarios`` may take (bytes): fields and intermediates.
CHUNK_BYTES = 512 * 1024**2
#: Most scenes prepared, and most scenarios planned, in one compiled call.
MAX_PREPARE_CHUNK, MAX_PLAN_CHUNK = 256, 1024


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
    file: str | None = None  # where it was read (for errors found while planning)
    index: int | None = None  # its index in that file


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
        return number(value, where, integer=True, low=1, high=MAX_N_MAX)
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


def _check_map_lengths(params: dict, config: FieldConfig, env: Environment, where: Where) -> None:
    """``lookahead`` and ``snap_radius``, where the file gives them, at most the map's diagonal."""
    h, w = env.shape
    diagonal = env.resolution * math.hypot(h, w)
    for key in ("lookahead", "snap_radius"):
        if key in params and getattr(config, key) > diagonal:
            raise where.at(key).error(
                f"must be at most the map's diagonal, {diagonal:.6g} m ({h} x {w} cells of {env.resolution:g} m), "
                f"got {getattr(config, key):g}"
            )


def load_params_file(path) -> dict:
    """A parameters file (``jaxplace tune``'s ``params.json``, for ``--params``): a JSON
    object with keys of a scenario's ``params``, each value checked. Returns the
    overrides ``{key: value}``; ``InputError`` naming the file and the key otherwise."""
    where = Where(file=str(path))
    obj = as_dict(read_json(Path(path)), where)
    check_keys(obj, PARAMS_KEYS, where)
    return {key: _param_value(key, value, where.at(key)) for key, value in obj.items()}


def parse_scenario(
    obj, where: Where, base_dir: Path | None = None, params: dict | None = None, *, allow_outside: bool = False
) -> Scenario:
    """One scenario from its JSON object (see module doc). Raises ``InputError``.
    ``params``: checked overrides under the scenario's own ``params`` (which win);
    ``allow_outside``: read a ``map_file`` outside the file's folder."""
    obj = as_dict(obj, where)
    env = parse_environment(
        obj,
        where,
        base_dir,
        name=f"scenario {where.scenario}",
        extra_keys=SCENARIO_KEYS,
        allow_outside=allow_outside,
    )

    wh = where.at("human")
    human = as_dict(require(obj, "human", where), wh)
    check_keys(human, HUMAN_KEYS, wh)
    cell = parse_cell(require(human, "cell", wh), wh.at("cell"), env.shape)
    theta = number(require(human, "theta", wh), wh.at("theta"), low=-MAX_THETA, high=MAX_THETA)
    speed = _bounded(require(human, "speed", wh), wh.at("speed"), 0.0, True, MAX_SPEED)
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
        _check_map_lengths(obj["params"], config, env, where.at("params"))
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
        file=where.file,
        index=where.scenario,
    )


def parse_scenarios(
    obj,
    file: str | None = None,
    base_dir: Path | None = None,
    params: dict | None = None,
    *,
    allow_outside: bool = False,
) -> list[Scenario]:
    """A file's JSON: one scenario object, or ``{"scenarios": [...]}`` (``params``,
    ``allow_outside``: as ``parse_scenario``)."""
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
    return [
        parse_scenario(s, Where(file=file, scenario=i), base_dir, params, allow_outside=allow_outside)
        for i, s in enumerate(items)
    ]


def load_scenarios(path, params: dict | None = None, *, allow_outside: bool = False) -> list[Scenario]:
    """Parse a scenario file; ``map_file`` paths are relative to it and must stay in
    its folder unless ``allow_outside``. ``params``: overrides every scenario starts
    from (``load_params_file``; a scenario's own ``params`` win)."""
    path = Path(path)
    return parse_scenarios(read_json(path), str(path), path.parent, params, allow_outside=allow_outside)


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


def _static_bounds(scenarios: list[Scenario], shape: tuple[int, int]) -> dict:
    """``prepare``'s static bounds covering every scenario (larger bounds change
    nothing), capped by what a grid of ``shape`` can use (``static_sizes``)."""
    sizes = [static_sizes(s.config, [s.env.resolution], shape) for s in scenarios]
    return {k: max(sz[k] for sz in sizes) for k in ("max_steps", "snap_cells")}


@partial(jax.jit, static_argnames=("max_steps", "snap_cells"))
def prepare_batch(scene: Scene, config: FieldConfig, *, max_steps: int, snap_cells: int) -> Fields:
    """``prepare`` vmapped over scenes and their (array-valued) ``FieldConfig``."""
    return jax.vmap(lambda s, c: prepare(s, c, max_steps=max_steps, snap_cells=snap_cells))(scene, config)


@partial(jax.jit, static_argnames=("n_max",))
def _plan_indexed(
    params: Params,
    scenes: Scene,
    fields: Fields,
    obj_class,
    obj_help,
    model: Model,
    obs: Observation,
    which,
    *,
    n_max: int,
) -> Plan:
    """``planner.plan`` for a batch of scenarios that share prepared scenes: scenario
    ``b`` uses scene and fields ``which[b]`` with its own object classes and help
    flags (the fields depend on neither), parameters, model and observation."""

    def one(p, i, cls, helps, m, o):
        scene = jax.tree.map(lambda x: x[i], scenes)._replace(obj_class=cls, obj_help=helps)
        return plan(p, scene, jax.tree.map(lambda x: x[i], fields), m, o, n_max=n_max)

    return jax.vmap(one)(params, which, obj_class, obj_help, model, obs)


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


def _bucket(env: Environment) -> tuple[int, int, int]:
    """The padded ``(H, W, K)`` an environment is planned at (``padding`` buckets)."""
    h, w = env.shape
    return round_up(h, MAP_BUCKET), round_up(w, MAP_BUCKET), round_up(max(env.num_objects, 1), OBJECT_BUCKET)


def field_bytes(h: int, w: int, k: int) -> int:
    """Bytes of one scene's ``Fields``: three float32 ``[K, H, W]`` fields and two
    int32 ``[H, W]`` maps."""
    return 12 * k * h * w + 8 * h * w


#: Peak memory of preparing one scene, and of planning one scenario, in units of its
#: ``field_bytes`` (the distance transform's state and the heading walk's carry; the
#: gathered fields and the utility map). Measured: a 1024 x 1024 map with 64 objects
#: (0.76 GiB of fields) peaks at 12.8 GiB on the CPU (``experiments/plan_large_map.py``),
#: 16.8 times its fields.
PREPARE_FACTOR, PLAN_FACTOR = 17, 2


def _field_key(s: Scenario) -> tuple:
    """What a scenario's fields depend on: map, resolution, object cells and field
    settings (not classes, help flags, parameters or the observation)."""
    c = s.config
    eps_d = s.env.resolution if c.eps_d is None else c.eps_d
    f32 = np.float32
    return (
        s.env.shape,
        np.packbits(s.env.free).tobytes(),
        float(f32(s.env.resolution)),
        np.asarray(s.env.obj_cell, np.int32).tobytes(),
        float(f32(c.lookahead)),
        float(f32(c.snap_radius)),
        float(f32(eps_d)),
    )


def _chunks(items: list, size: int) -> list[list]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def _padded(rows: list, size: int) -> list:
    return rows + [rows[0]] * (size - len(rows))


def _check_memory(scenarios: list[Scenario], shape: tuple[int, int, int], budget: int) -> None:
    """Refuse a map whose fields alone would not fit the device's memory."""
    need = PREPARE_FACTOR * field_bytes(*shape)
    free = device_free_bytes()
    if free is not None and need > free:
        s = scenarios[0]
        h, w, k = shape
        raise InputError(
            f"planning this map needs about {gib(need)} of memory ({k} objects x {h} x {w} cells), "
            f"more than the {gib(free)} available",
            file=s.file,
            scenario=s.index,
            field="map",
        )


def chunk_budget(mesh=None) -> int:
    """Bytes one batch of ``plan_scenarios`` may take: ``CHUNK_BYTES`` or a quarter of
    the free memory of a device of ``mesh``, whichever is less, on each device."""
    import jax

    devs = list(mesh.devices.flat) if mesh is not None else jax.devices()[:1]
    free = device_free_bytes(devs[0])
    per = CHUNK_BYTES if free is None else max(1, min(CHUNK_BYTES, free // 4))
    return per * len(devs)


def plan_scenarios(
    scenarios: list[Scenario], *, chunk_bytes: int | None = None, mesh=None, progress=None
) -> list[dict]:
    """Plan every scenario; results in input order.

    Each result: ``valid``, ``belief`` (``n_max`` lists of the scenario's own ``K``
    objects), ``w`` (``n_max``), ``target`` ``[row, col]``, ``utility_max``; an invalid
    scenario has ``null`` for these and a ``reason``. Scenarios are grouped by padded
    map size; within a group the fields of each distinct map, resolution, object
    cells and field settings are computed once, in chunks of at most
    ``MAX_PREPARE_CHUNK`` scenes, and the scenarios using them are planned in chunks of
    at most ``MAX_PLAN_CHUNK``, each chunk sized to take at most ``chunk_bytes``
    (default ``chunk_budget(mesh)``, from the device's free memory). So memory is flat
    in the number of scenarios that share a map. ``progress(done, total)`` is called
    with the number of scenarios planned after each chunk of a map size whose
    scenarios do not fit one batch. ``InputError`` for a
    map too large for the machine's memory and for a result that is not finite.

    ``mesh`` (``devices.local_mesh``; None: one device): every batch, of scenes and of
    scenarios, is padded to a multiple of its device count and sharded over it along
    the batch axis (the fields a scenario needs are gathered by the compiled program).
    """
    if not scenarios:
        return []
    chunk_bytes = chunk_budget(mesh) if chunk_bytes is None else chunk_bytes
    results: list[dict | None] = [None] * len(scenarios)
    planned = 0  # scenarios planned so far, every group's, for ``progress``

    def report(n: int, show: bool) -> None:
        nonlocal planned
        planned += n
        if show:
            progress(planned, len(scenarios))

    groups: dict[tuple, dict[tuple, list[int]]] = {}
    for i, s in enumerate(scenarios):
        groups.setdefault(_bucket(s.env), {}).setdefault(_field_key(s), []).append(i)
    for shape, by_key in groups.items():
        members = list(by_key.values())  # per distinct fields: its scenarios
        _check_memory([scenarios[m[0]] for m in members], shape, chunk_bytes)
        per = field_bytes(*shape)
        prep_chunk = max(1, min(MAX_PREPARE_CHUNK, chunk_bytes // (PREPARE_FACTOR * per)))
        plan_chunk = max(1, min(MAX_PLAN_CHUNK, chunk_bytes // (PLAN_FACTOR * per)))
        chunked = len(members) > prep_chunk or sum(map(len, members)) > plan_chunk
        for part in _chunks(members, prep_chunk):
            prep_size = prep_chunk if len(members) > prep_chunk else None
            _plan_part(
                scenarios,
                part,
                shape,
                prep_size,
                plan_chunk,
                results,
                mesh,
                partial(report, show=chunked) if progress else None,
            )
    return results


def _sized(n: int, mesh) -> int:
    """A batch of ``n`` padded to a multiple of ``mesh``'s device count."""
    return n if mesh is None else padded_size(n, mesh)


def _placed(tree, mesh):
    """``tree`` sharded over ``mesh`` along its leading axis (as is without a mesh)."""
    return tree if mesh is None or mesh.size == 1 else shard(tree, mesh)


def _plan_part(
    scenarios, part: list[list[int]], shape, prep_size: int | None, plan_chunk: int, results, mesh=None, report=None
) -> None:
    """Prepare the distinct scenes of ``part`` (one list of scenario indices each) and
    plan all their scenarios into ``results``."""
    h, w, k = shape
    firsts = [scenarios[m[0]] for m in part]
    size = _sized(prep_size or batch_size(len(firsts)), mesh)
    unique = _padded(firsts, size)
    scenes = Scene(*(np.stack(x) for x in zip(*(padded_arrays(s.env, (h, w), k) for s in unique))))
    scenes, config = _placed((scenes, _stack_config(unique)), mesh)
    fields = prepare_batch(scenes, config, **_static_bounds(firsts, (h, w)))
    which = {i: u for u, m in enumerate(part) for i in m}
    rows = sorted(which)
    by_n_max: dict[int, list[int]] = {}
    for i in rows:
        by_n_max.setdefault(scenarios[i].n_max, []).append(i)
    for n_max, idx in by_n_max.items():
        many = len(idx) > plan_chunk
        for chunk in _chunks(idx, plan_chunk):
            batch = _padded(chunk, _sized(plan_chunk if many else batch_size(len(chunk)), mesh))
            group = [scenarios[i] for i in batch]
            arrays = [padded_arrays(s.env, (h, w), k) for s in group]
            per_scenario = _placed(
                (
                    _stack_params(group),
                    np.stack([a[3] for a in arrays]),
                    np.stack([a[5] for a in arrays]),
                    _stack_model(group),
                    _stack_observation(group),
                    np.array([which[i] for i in batch], np.int32),
                ),
                mesh,
            )
            params, obj_class, obj_help, model, obs, index = per_scenario
            plans = jax.device_get(
                _plan_indexed(params, scenes, fields, obj_class, obj_help, model, obs, index, n_max=n_max)
            )
            for row, i in enumerate(chunk):
                results[i] = _result(scenarios[i], plans, row)
            if report is not None:
                report(len(chunk))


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
    belief = np.asarray(plans.belief[row, :, :k], np.float64)
    w = np.asarray(plans.w[row], np.float64)
    umax = float(plans.utility_max[row])
    if not (np.isfinite(belief).all() and np.isfinite(w).all() and math.isfinite(umax)):
        raise InputError(
            "the plan is not finite (NaN or infinite belief, w or utility): the parameters take float32 out of range",
            file=s.file,
            scenario=s.index,
            field="params",
        )
    return {
        "valid": True,
        "belief": belief.tolist(),
        "w": w.tolist(),
        "target": [int(v) for v in plans.target[row]],
        "utility_max": umax,
    }


def plan_file(path, *, allow_outside: bool = False) -> dict:
    """``{"results": [...]}`` for a scenario file (what ``jaxplace plan`` writes)."""
    return {"results": plan_scenarios(load_scenarios(path, allow_outside=allow_outside))}


__all__ = [
    "InputError",
    "CHUNK_BYTES",
    "chunk_budget",
    "Scenario",
    "field_bytes",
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
