"""Scenario files: an environment plus one observation of the person (parsing and checking).

A scenario is the environment format of ``formats.environment`` (``resolution``,
``map`` rows or ``map_file``, ``objects``, optional ``name``) plus::

    "human": {"cell": [r, c], "theta": 0.0, "speed": 0.5,      # required
              "last_object": 2}        # or "last_class": "cup"; optional (unknown)
    "robot": {"cell": [r, c]}                                   # optional
    "interaction_model": {"classes": [17 class names, any order],
                          "matrix": [[17 numbers] x 17]}        # rows sum to 1
    "help": {"cup": false, "table": true}                       # optional, per class
    "params": {"eps_a": 0.1, "lookahead": 0.0, "n_max": 3}      # any Params or
                                                                # FieldConfig field
    "next_model": "next_model.json"    # optional: a fitted next-object model file
                                       # (formats.next_model), relative to this file
                                       # and inside its folder, or the model inline

A file holds one scenario object or ``{"scenarios": [...]}``. A parameters file
(``load_params_file``: a JSON object with the keys of ``params``, such as ``jaxplace
tune``'s ``params.json``) sets what every scenario starts from; a scenario's own
``params`` win over it. Every bad input raises
``InputError`` naming the file, the scenario index and the field, before anything is
computed. Each number has a range (``base.settings.SETTINGS``; ``lookahead`` and
``snap_radius`` also at most the map's diagonal,
``theta`` within ``MAX_THETA``, ``speed`` at most ``MAX_SPEED``). A person or robot
cell on a blocked cell is not an input error: it is snapped (SPEC 5) and may make
the scenario invalid, which the planner reports with a reason (``evaluation.planning.plan_scenarios``).

A scenario's ``next_model`` must be the model of its own environment (its objects, by
name and class, in order: ``formats.next_model.for_environment``); a file named by
several scenarios is read once. ``with_next_model`` gives a model to every scenario
that has none of its own (``jaxplace plan --next-model``), refusing it, in one line,
for every scenario whose environment is not its home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from jaxplace.base import settings as declared
from jaxplace.base.errors import InputError, Where
from jaxplace.core.interaction import (
    CLASS_INDEX,
    CLASSES,
    NUM_CLASSES,
    check_interaction,
    default_help,
    uniform_interaction,
)
from jaxplace.core.params import N_MAX, PARAM_NAMES, FieldConfig, Params
from jaxplace.formats import next_model as next_model_mod
from jaxplace.formats.environment import Environment, local_path, parse_cell, parse_class, parse_environment
from jaxplace.formats.jsonio import as_dict, as_str, check_keys, describe, number, read_json, require, setting
from jaxplace.formats.next_model import ModelFile

#: Keys a scenario adds to the environment format.
SCENARIO_KEYS = ("human", "robot", "interaction_model", "help", "params", "next_model")
HUMAN_KEYS = ("cell", "theta", "speed", "last_object", "last_class")
ROBOT_KEYS = ("cell",)
MODEL_KEYS = ("classes", "matrix")
ROW_SUM_ATOL = 1e-4  # as interaction.check_interaction

#: Keys of a scenario's ``params`` (and of a parameters file).
PARAMS_KEYS = declared.PARAMS_KEYS

#: Largest ``|theta|`` accepted (rad): float32 still resolves a milliradian there.
MAX_THETA = 1e4
#: Fastest person accepted (m/s).
MAX_SPEED = 100.0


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
    next_model: ModelFile | None = None  # the next-object model of its environment; None: SPEC's T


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
    return setting(key, value, where)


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
    overrides ``{key: value}``; ``InputError`` naming the file and the key otherwise.
    Its ``next_model`` key (``params_next_model``) is not a setting and is left out."""
    return load_params_with_model(path)[0]


def load_params_with_model(path) -> tuple[dict, Path | None]:
    """``load_params_file``'s overrides and the path of the next-object model file its
    ``next_model`` key names (relative to the parameters file's folder), or ``None``."""
    where = Where(file=str(path))
    obj = as_dict(read_json(Path(path)), where)
    check_keys(obj, PARAMS_KEYS + ("next_model",), where)
    model = None
    if "next_model" in obj:
        name = as_str(obj["next_model"], where.at("next_model"))
        if not name:
            raise where.at("next_model").error("must name a file")
        model = Path(path).parent / name
    return {key: _param_value(key, value, where.at(key)) for key, value in obj.items() if key != "next_model"}, model


def parse_scenario(
    obj,
    where: Where,
    base_dir: Path | None = None,
    params: dict | None = None,
    *,
    allow_outside: bool = False,
    models: dict | None = None,
) -> Scenario:
    """One scenario from its JSON object (see module doc). Raises ``InputError``.
    ``params``: checked overrides under the scenario's own ``params`` (which win);
    ``allow_outside``: read a ``map_file`` or a ``next_model`` file outside the file's
    folder; ``models``: model files already read, by path (filled here)."""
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
    nxt = None
    if obj.get("next_model") is not None:
        nxt = _scenario_model(obj["next_model"], where.at("next_model"), env, base_dir, allow_outside, models)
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
        next_model=nxt,
    )


def _scenario_model(x, where: Where, env: Environment, base_dir, allow_outside: bool, models) -> ModelFile:
    """A scenario's ``next_model``: a file (relative to the scenario file's folder) or
    the model inline, checked against the scenario's environment."""
    if isinstance(x, str):
        if not x:
            raise where.error("must name a file")
        path = local_path(x, where, base_dir, allow_outside, "next-object model files")
        key = str(path)
        f = (models or {}).get(key)
        if f is None:
            f = next_model_mod.read(path)
            if models is not None:
                models[key] = f
        label = f"{x}: "
    elif isinstance(x, dict):
        f = next_model_mod.parse_inline(x, where, f"{where.file} scenario {where.scenario} (inline)")
        label = ""
    else:
        raise where.error(f"must be a model file's path or a model object, got {describe(x)}")
    bad = next_model_mod.mismatch(f.header, env)
    if bad is not None:
        field, reason = bad
        w = where if field is None or label else where.at(field)
        head = label if field is None or not label else f"{label}{field} "
        raise w.error(f"{head}{reason} {next_model_mod.BELONGS}")
    return f


def with_next_model(scenarios: list[Scenario], f: ModelFile | None, flag: str = "--next-model") -> list[Scenario]:
    """``scenarios`` with model ``f`` where they have none of their own (a scenario's
    own ``next_model`` wins); ``InputError`` in one line naming every scenario, of
    those it is given to, whose environment is not the model's home."""
    if f is None:
        return list(scenarios)
    given = [s for s in scenarios if s.next_model is None]
    bad = [(s, next_model_mod.mismatch(f.header, s.env)) for s in given]
    bad = [(s, b) for s, b in bad if b is not None]
    if bad:
        s, (field, reason) = bad[0]
        which = ", ".join(str(b.index) for b, _ in bad[:10]) + (", ..." if len(bad) > 10 else "")
        first = reason if field is None else f"{field} {reason}"
        raise InputError(
            f"not the model of {len(bad)} of the {len(given)} scenarios it is given to (scenarios {which} of "
            f"{s.file}); scenario {s.index}: {first} {next_model_mod.BELONGS}",
            file=f.source,
            field=flag,
        )
    return [s if s.next_model is not None else replace(s, next_model=f) for s in scenarios]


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
    models: dict = {}
    return [
        parse_scenario(s, Where(file=file, scenario=i), base_dir, params, allow_outside=allow_outside, models=models)
        for i, s in enumerate(items)
    ]


def load_scenarios(path, params: dict | None = None, *, allow_outside: bool = False) -> list[Scenario]:
    """Parse a scenario file; ``map_file`` paths are relative to it and must stay in
    its folder unless ``allow_outside``. ``params``: overrides every scenario starts
    from (``load_params_file``; a scenario's own ``params`` win)."""
    path = Path(path)
    return parse_scenarios(read_json(path), str(path), path.parent, params, allow_outside=allow_outside)


__all__ = [
    "InputError",
    "Scenario",
    "load_params_file",
    "load_params_with_model",
    "load_scenarios",
    "parse_interaction_model",
    "parse_params",
    "parse_scenario",
    "parse_scenarios",
    "params_from",
    "with_next_model",
]
