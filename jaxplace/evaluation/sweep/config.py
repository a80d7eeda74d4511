"""A sweep's config: reading and checking it (``load_config``), its combinations and
how each setting is swept (``kind``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import NamedTuple

from jaxplace.base.errors import InputError, Where
from jaxplace.base.settings import MAX_TRAJECTORIES
from jaxplace.evaluation import inputs
from jaxplace.evaluation.pipeline import DEFAULT_TRAJECTORIES, INTERACTIONS
from jaxplace.formats import jsonio, yamlio
from jaxplace.formats.files import read_text
from jaxplace.sim import settings as settings_mod
from jaxplace.sim.metrics import METRICS
from jaxplace.sim.settings import SETTINGS

#: Keys of a sweep config.
CONFIG_KEYS = ("grid", "set", "trajectories", "seed", "envs", "approaches", "dynamics", "interaction", "next_model")


#: Largest config file read (bytes).
MAX_CONFIG_BYTES = 1024 * 1024


#: Most combinations of one sweep.
MAX_COMBINATIONS = 100_000


#: Most simulations of one sweep: ``trajectories`` x combinations of the grid, each
#: run for every approach; the bound of ``evaluate --trajectories``
#: (``base.settings.MAX_TRAJECTORIES``). A larger sweep is refused before any work;
#: split it into sweeps of fewer trajectories or fewer values.
MAX_SIMULATIONS = MAX_TRAJECTORIES


#: The files a sweep writes into its folder (besides one ``<metric>.png`` per metric).
STATE_FILE = "sweep.json"
RESULTS_CSV = "results.csv"
RESULTS_JSON = "results.json"
FORMAT = 1  # version of the folder's layout (in the fingerprint)


def kind(key: str) -> str:
    """How a setting is swept: its declared kind (``base.settings``). ``"dynamic"``
    keys are vmapped inside one program; ``"static"``, ``"fields"`` and ``"host"``
    keys are grouped outside (module doc of ``evaluation.sweep``)."""
    return SETTINGS[key].kind


class Config(NamedTuple):
    """A checked sweep config (``load_config``)."""

    file: str
    grid: dict  # key -> tuple of values, in the file's order
    fixed: dict  # the ``set`` settings
    trajectories: int | str
    seed: int
    envs: list  # formats.environment.Environment
    labels: list  # where each came from
    approaches: tuple
    dynamics: str
    interaction: str | None
    fingerprint: str
    next_model: object = None  # formats.next_model.ModelFile every combination plans with; None: SPEC's T

    @property
    def keys(self) -> tuple[str, ...]:
        """The swept settings, in the order of the grid (the CSV's columns)."""
        return tuple(self.grid)

    def to_dict(self) -> dict:
        """The config as recorded (``sweep.json``, ``results.json``)."""
        return {
            "grid": {k: list(v) for k, v in self.grid.items()},
            "set": dict(self.fixed),
            "trajectories": self.trajectories,
            "seed": self.seed,
            "envs": [e.name for e in self.envs],
            "approaches": list(self.approaches),
            "dynamics": self.dynamics,
            "interaction": self.interaction,
            # only with a model, so that a config without one keeps its fingerprint
            **({} if self.next_model is None else {"next_model": {"path": self.next_model.path, "sha256": self.next_model.sha256}}),
        }


def read_config(path) -> object:
    """The parsed content of a config file: JSON for ``*.json``, else YAML
    (``formats.yamlio``)."""
    name = str(path)
    text = read_text(path, max_bytes=MAX_CONFIG_BYTES)
    if name.lower().endswith(".json"):
        return jsonio.loads(text, name)
    return yamlio.loads(text, name)


def _value(key: str, x, where: Where):
    """One value of setting ``key``: of its type and within its range."""
    return jsonio.setting(key, x, where)


def _grid(obj, where: Where) -> dict:
    if not isinstance(obj, dict):
        raise where.error(f"must be a mapping of settings to lists of values, got {jsonio.describe(obj)}")
    if not obj:
        raise where.error("is empty: give at least one setting and its values")
    out = {}
    for key, values in obj.items():
        w = where.at(str(key))
        if key not in SETTINGS:
            raise w.error(f"unknown setting (known: {', '.join(SETTINGS)})")
        if not isinstance(values, list):
            raise w.error(f"must be a list of values, got {jsonio.describe(values)}")
        if not values:
            raise w.error("must list at least one value")
        vals = tuple(_value(key, x, w.at(i)) for i, x in enumerate(values))
        for i, v in enumerate(vals):
            if vals.index(v) != i:
                raise w.at(i).error(f"value {v!r} is listed twice")
        out[key] = vals
    return out


def _fixed(obj, where: Where, grid: dict) -> dict:
    if obj is None:
        return {}
    if not isinstance(obj, dict):
        raise where.error(f"must be a mapping of settings to values, got {jsonio.describe(obj)}")
    out = {}
    for key, x in obj.items():
        w = where.at(str(key))
        if key not in SETTINGS:
            raise w.error(f"unknown setting (known: {', '.join(SETTINGS)})")
        if key in grid:
            raise w.error("is also swept in 'grid'")
        out[key] = _value(key, x, w)
    return out


def _envs_spec(obj, where: Where, base: Path) -> str | None:
    """``envs`` as an ``--envs`` spec, relative paths resolved against ``base``."""
    if obj is None:
        return None
    if isinstance(obj, str):
        items = [s.strip() for s in obj.split(",")]
    elif isinstance(obj, list) and all(isinstance(s, str) for s in obj):
        items = [s.strip() for s in obj]
    else:
        raise where.error(
            f"must be a folder, or built-in names or files (a string or a list), got {jsonio.describe(obj)}"
        )
    if not items or any(not s for s in items):
        raise where.error(f"empty environment name in {jsonio.describe(obj)}")
    from jaxplace import envs as builtin

    def resolve(item: str) -> str:
        p = Path(item)
        if p.is_absolute() or (item in builtin.builtin_names() and not (base / p).exists()):
            return item
        return str(base / p)

    resolved = [resolve(s) for s in items]
    if any("," in s for s in resolved):
        raise where.error("an environment path holds a comma")
    return ",".join(resolved)


def _approaches(obj, where: Where) -> tuple[str, ...]:
    if obj is None:
        return inputs.approaches(None)
    if isinstance(obj, list) and all(isinstance(s, str) for s in obj):
        text = ",".join(obj)
    elif isinstance(obj, str):
        text = obj
    else:
        raise where.error(f"must be a list of approach names, got {jsonio.describe(obj)}")
    try:
        return inputs.approaches(text)
    except InputError as e:
        raise where.error(e.message) from None


def _dynamics(obj, where: Where) -> str:
    from jaxplace.sim.dynamics import BACKENDS

    name = "kinematic" if obj is None else obj
    if not isinstance(name, str) or name not in BACKENDS:
        raise where.error(f"unknown dynamics backend {jsonio.describe(name)} (known: {', '.join(BACKENDS)})")
    return name


def combinations(grid: dict) -> list[dict]:
    """Every combination of a grid, the outside-grouped keys varying slowest (so the
    combinations of a group are contiguous), each key otherwise in grid order."""
    keys = list(grid)
    order = [k for k in keys if kind(k) != "dynamic"] + [k for k in keys if kind(k) == "dynamic"]
    out = []
    for values in itertools.product(*(grid[k] for k in order)):
        d = dict(zip(order, values))
        out.append({k: d[k] for k in keys})
    return out


def _fingerprint(config: dict, envs) -> str:
    content = {
        "format": FORMAT,
        "config": config,
        "metrics": list(METRICS),
        "environments": [e.to_json() for e in envs],
    }
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def load_config(path) -> Config:
    """Read and check a sweep config (module doc): every key, every value of the grid,
    every combination's settings together (``settings.protocol``), the environments,
    approaches and dynamics backend. ``InputError`` naming the file and key otherwise."""
    name = str(path)
    where = Where(file=name)
    obj = read_config(path)
    if not isinstance(obj, dict):
        raise where.error(
            f"must be a mapping with a 'grid' (and {', '.join(CONFIG_KEYS[1:])}), got {jsonio.describe(obj)}"
        )
    for key in obj:
        if key not in CONFIG_KEYS:
            raise where.at(str(key)).error(f"unknown key (allowed: {', '.join(CONFIG_KEYS)})")
    if "grid" not in obj:
        raise where.at("grid").error("missing required key")
    grid = _grid(obj["grid"], where.at("grid"))
    fixed = _fixed(obj.get("set"), where.at("set"), grid)
    n_comb = math.prod(len(v) for v in grid.values())
    if n_comb > MAX_COMBINATIONS:
        raise where.at("grid").error(f"{n_comb} combinations; at most {MAX_COMBINATIONS}")
    traj = obj.get("trajectories", DEFAULT_TRAJECTORIES)
    if traj != "real":
        traj = jsonio.number(traj, where.at("trajectories"), low=1, high=10**7, integer=True)
        if traj * n_comb > MAX_SIMULATIONS:
            raise where.at("trajectories").error(
                f"{traj:,} trajectories x {n_comb:,} combinations = {traj * n_comb:,} simulations; at most "
                f"{MAX_SIMULATIONS:,} per sweep (sweep.config.MAX_SIMULATIONS): lower 'trajectories' or the "
                "number of values in 'grid', or split the sweep"
            )
    seed = jsonio.number(obj.get("seed", 0), where.at("seed"), low=0, high=2**32 - 1, integer=True)
    approaches = _approaches(obj.get("approaches"), where.at("approaches"))
    try:
        inputs.check_work(traj, approaches)
    except InputError as e:
        raise where.at("trajectories").error(e.message) from None
    dynamics = _dynamics(obj.get("dynamics"), where.at("dynamics"))
    interaction = obj.get("interaction")
    if interaction is not None and interaction not in INTERACTIONS:
        raise where.at("interaction").error(
            f"unknown interaction model {jsonio.describe(interaction)} (known: {', '.join(INTERACTIONS)})"
        )
    spec = _envs_spec(obj.get("envs"), where.at("envs"), Path(name).parent)
    try:
        envs, labels = inputs.environments(spec)
    except InputError as e:
        if e.field == "--envs":  # a problem of the spec itself: name the config's key
            what = e.message if e.file is None else f"{e.file}: {e.message}"
            raise where.at("envs").error(what) from None
        raise
    next_file = _next_model(obj.get("next_model"), where.at("next_model"), Path(name).parent, envs)
    if traj == "real" and len(envs) != 1:
        raise where.at("trajectories").error("'real' replays subject 1 of the MIT activity data on one environment: envs: mitlab1")
    resolution = min(e.resolution for e in envs)
    for combo in combinations(grid):
        try:
            settings_mod.protocol({**fixed, **combo}, resolution=resolution)
        except ValueError as e:
            key, _, msg = str(e).partition(": ")
            section = "grid" if key in grid else "set" if key in fixed else None
            field = f"{section}.{key}" if section else key
            if len(grid) > 1 or section != "grid":
                msg = f"{msg} (in the combination {describe_combo(combo)})"
            raise InputError(msg, file=name, field=field) from None
    cfg = Config(name, grid, fixed, traj, seed, envs, labels, approaches, dynamics, interaction, "", next_file)
    return cfg._replace(fingerprint=_fingerprint(cfg.to_dict(), envs))


def _next_model(obj, where: Where, base: Path, envs):
    """``next_model``: a next-object model file (relative to the config's folder) that
    must be the model of every environment of ``envs`` (``inputs.check_next_model``)."""
    if obj is None:
        return None
    if not isinstance(obj, str) or not obj:
        raise where.error(f"must name a next-object model file, got {jsonio.describe(obj)}")
    path = Path(obj) if Path(obj).is_absolute() else base / obj
    try:
        f = inputs.next_model(str(path), flag=where.field)
    except InputError as e:
        if e.field == where.field:  # no such file: name the config's key
            raise where.error(f"{obj!r}: {e.message}") from None
        raise
    try:
        inputs.check_next_model(f, envs)
    except InputError as e:
        field = "" if e.field is None else f"{e.field} "
        raise where.error(f"{obj!r}: {field}{e.message}") from None
    return f


def describe_combo(combo: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in combo.items())


__all__ = ["CONFIG_KEYS", "RESULTS_CSV", "RESULTS_JSON", "STATE_FILE", "MAX_COMBINATIONS", "MAX_CONFIG_BYTES", "MAX_SIMULATIONS", "Config", "combinations", "describe_combo", "kind", "load_config", "read_config"]
