"""``jaxplace sweep CONFIG --out DIR``: the closed-loop evaluation over a grid of settings,
batched, resumable.

**The config** (YAML, read with a safe loader, or JSON; ``load_config``)::

    grid:                    # every combination of these values is run
      robot_speed: [0.5, 1.0]
      n_max: [2, 4]
    set: {max_time: 300}     # settings fixed for the whole sweep (optional)
    trajectories: 64         # test trajectories per combination (default 540)
    seed: 0                  # training data, trajectories and noise (default 0)
    envs: home_0,home_3      # built-in names or files (comma-separated or a list), or a folder
    approaches: [jaxplace, follower]   # default: every approach
    dynamics: kinematic      # a backend of sim.dynamics.BACKENDS (default kinematic)
    interaction: generated   # training data of I (optional, as ``evaluate --interaction``)

Grid and ``set`` keys are those of ``sim.settings.SETTINGS``. Relative paths in
``envs`` are read from the config file's folder.

**How it runs.** Each key has a kind (``kind``): *dynamic* keys (the leaves of the
planner's ``Params`` and of ``SimParams``) are vmapped over inside one compiled closed
loop (``simulate_grid``: ``loop.simulate_worlds`` under ``jax.vmap`` over the settings,
the trajectories shared by every combination); *static* keys (``SimStatic``, and
``f_update`` which sets the loop's steps per update), *fields* keys (baked into the
world's fields) and *sampling* keys (which change the sampled trajectories) are
grouped outside: one group per combination of their values, each with its own
``pipeline.setup`` (environments, training, world, trajectories) and one compiled
program, whose motion loops are sized for the largest speeds of the group
(``driver.fitted_static``). A compiled call steps at most ``chunk`` (combination,
trajectory) pairs; the layout of a group's calls depends only on the config and
``chunk``, so a resumed sweep computes exactly what an uninterrupted one does.

**Outputs** (``DIR``):

* ``sweep.json``: the config and its fingerprint, written first;
* ``results.csv``: one row per combination and approach (the swept settings, in grid
  order, ``approach``, ``<metric>_mean``, ``<metric>_std`` and ``<metric>_n`` for every
  metric of ``sim.metrics.METRICS``, and ``n``, the trajectories simulated), the rows of
  a combination appended in one write and fsynced as soon as it finishes. Means and
  standard deviations (``ddof = 1``) are over the trajectories where the metric is
  defined (time until assistance: those with a call);
* at the end, ``results.json`` (every setting of every combination, the seeds, the
  rows) and ``<metric>.png``: each metric against each swept setting (the figures
  are drawn by the caller's ``figures``, e.g. ``plots.sweep.plot_sweep``).

Rerunning the same command resumes: finished combinations are skipped, and a row
left half written by a kill (or a combination with only some of its rows) is
discarded and recomputed. A different config (or different environment files) into a
folder that holds another sweep is refused, as is a folder holding anything else.
Bad input is an ``InputError`` naming the config file and the key, raised before
anything is written.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.base import devices as devices_mod
from jaxplace.base.errors import InputError, Where
from jaxplace.core.params import FieldConfig, Params
from jaxplace.evaluation import inputs
from jaxplace.evaluation.pipeline import DEFAULT_TRAJECTORIES, INTERACTIONS
from jaxplace.formats import jsonio
from jaxplace.formats.files import check_output_dir, read_text, write_file
from jaxplace.sim import policies as policies_mod
from jaxplace.sim import settings as settings_mod
from jaxplace.sim.driver import (
    check_trajectories,
    fitted_static,
    trajectory_arrays,
    trajectory_keys,
    with_host_metrics,
)
from jaxplace.sim.loop import simulate_worlds
from jaxplace.sim.metrics import METRICS
from jaxplace.sim.settings import SETTINGS, SimParams

#: Keys of a sweep config.
CONFIG_KEYS = ("grid", "set", "trajectories", "seed", "envs", "approaches", "dynamics", "interaction")
#: Largest config file read (bytes).
MAX_CONFIG_BYTES = 1024 * 1024
#: Most combinations of one sweep.
MAX_COMBINATIONS = 100_000
#: (combination, trajectory) pairs per compiled call by default.
DEFAULT_CHUNK = 512
STATE_FILE = "sweep.json"
RESULTS_CSV = "results.csv"
RESULTS_JSON = "results.json"
FORMAT = 1  # version of the folder's layout (in the fingerprint)


# --------------------------------------------------------------------------- kinds


def kind(key: str) -> str:
    """How a setting is swept: ``"dynamic"`` (vmapped inside one program), or
    ``"static"``, ``"fields"``, ``"sampling"`` (grouped outside, module doc). A key of
    a group this module does not know is grouped outside too."""
    if key in SimParams._fields or (key in Params._fields and key != "f_update"):
        return "dynamic"
    if key == "f_update":
        return "static"  # it sets the loop's static steps per update
    if key in FieldConfig._fields:
        return "fields"
    group = SETTINGS[key].group
    return group if group in ("static", "sampling") else "static"


# --------------------------------------------------------------------------- the config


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
        }


def _yaml_loader():
    import yaml

    class Loader(yaml.SafeLoader):
        """PyYAML's safe loader, reading ``1e-3`` as a float as YAML 1.2 does."""

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return yaml, Loader


def read_config(path) -> object:
    """The parsed content of a config file: JSON for ``*.json``, else YAML (safe loader)."""
    name = str(path)
    text = read_text(path, max_bytes=MAX_CONFIG_BYTES)
    if name.lower().endswith(".json"):
        return jsonio.loads(text, name)
    yaml, loader = _yaml_loader()
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        what = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(f"invalid YAML{at}: {what}", file=name) from None
    except RecursionError:
        raise InputError("YAML nested too deeply", file=name) from None


def _value(key: str, x, where: Where):
    """One value of setting ``key``: of its kind and within its range."""
    if key == "eps_d" and x is None:
        return None
    s = SETTINGS[key]
    v = jsonio.number(x, where, integer=s.kind is int)
    try:
        settings_mod.check_value(key, v)
    except ValueError as e:
        raise where.error(str(e).partition(": ")[2]) from None
    return int(v) if s.kind is int else float(v)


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
    seed = jsonio.number(obj.get("seed", 0), where.at("seed"), low=0, high=2**32 - 1, integer=True)
    approaches = _approaches(obj.get("approaches"), where.at("approaches"))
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
                msg = f"{msg} (in the combination {_describe_combo(combo)})"
            raise InputError(msg, file=name, field=field) from None
    cfg = Config(name, grid, fixed, traj, seed, envs, labels, approaches, dynamics, interaction, "")
    return cfg._replace(fingerprint=_fingerprint(cfg.to_dict(), envs))


def _describe_combo(combo: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in combo.items())


# --------------------------------------------------------------------------- the grid program


def _grid_program(params, sim, model, world, trajs, *, static, policies, dynamics):
    def one(p, s):
        return simulate_worlds(p, s, model, world, trajs, None, static=static, policies=policies, dynamics=dynamics)

    return jax.vmap(one)(params, sim)


#: Every combination of a block in one compiled call: ``(params [G], sim [G], model,
#: world [E, ...], trajectories [E, B, ...])`` -> ``loop.Result [G, E, B, A]``; the
#: trajectories are shared by every combination; ``static``, ``policies`` and
#: ``dynamics`` are static (as ``loop.simulate_worlds``).
simulate_grid = jax.jit(_grid_program, static_argnames=("static", "policies", "dynamics"))


def stack(trees):
    """Pytrees of scalars stacked leaf by leaf into one pytree of ``[G]`` arrays."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


class Layout(NamedTuple):
    """How a group's combinations and trajectories are cut into compiled calls."""

    per_call: int  # combinations per call (the last call padded by repeating one)
    per_env: int  # trajectories of each environment per call
    trajectory_calls: int  # calls per block of combinations


def layout(n_combinations: int, group_sizes: Sequence[int], chunk: int) -> Layout:
    """At most ``chunk`` (combination, trajectory) pairs per call, as few calls and as
    little padding as possible: every trajectory in one call and as many combinations
    as fit, or one combination and its trajectories in chunks (as ``driver.simulate``)."""
    n_env, largest = len(group_sizes), max(group_sizes)
    chunk = max(1, int(chunk))
    if n_env * largest <= chunk:
        fit = min(n_combinations, chunk // (n_env * largest))
        blocks = math.ceil(n_combinations / fit)
        return Layout(math.ceil(n_combinations / blocks), largest, 1)
    calls = math.ceil(largest / max(1, chunk // n_env))
    return Layout(1, math.ceil(largest / calls), calls)


def _unfitted(static):
    """``static`` without the motion loops' bounds (which ``driver.fitted_static`` sets)."""
    bounds = settings_mod.loop_bounds(static.dt, 1.0, 1.0, 1.0, 1.0)
    return static._replace(**{k: 0 for k in bounds})


def run_group(
    protocols: Sequence,
    world,
    trajectories,
    approaches: Sequence[str],
    model,
    *,
    seed: int,
    dynamics,
    chunk: int = DEFAULT_CHUNK,
    skip: Callable[[int], bool] | None = None,
    devices: int | None = None,
):
    """Simulate every protocol of one group (they differ only in dynamic settings) on
    the same trajectories. Yields ``(indices, metrics)`` per block of combinations as
    it finishes: ``metrics[name]`` is ``[len(indices), N, A]`` (numpy, ``METRICS``
    order of ``approaches``). Blocks whose every index ``skip`` says is done are not
    simulated. Each call's trajectories are sharded over ``devices`` local devices
    (default all; ``jaxplace.base.devices``): the results do not depend on it."""
    base = protocols[0]
    for p in protocols:  # the motion loops' bounds are refitted to the whole group below
        if _unfitted(p.static) != _unfitted(base.static) or p.fields != base.fields or p.sampling != base.sampling:
            raise ValueError("run_group: the protocols of a group may differ only in dynamic settings")
    params = stack([p.planner.as_arrays() for p in protocols])
    sim = stack([p.sim.as_arrays() for p in protocols])
    static = fitted_static(base._replace(sim=sim), world, trajectories)
    pol = policies_mod.lookup(approaches)
    n_env = int(world.free.shape[0])
    check_trajectories(trajectories, n_env, static.dt)
    env = np.asarray(trajectories.env)
    n = int(env.shape[0])
    keys = trajectory_keys(seed, n)
    present = np.unique(env)
    groups = [np.flatnonzero(env == e) for e in present]
    sub = world if len(present) == n_env else jax.tree_util.tree_map(lambda x: x[jnp.asarray(present)], world)
    mesh = devices_mod.local_mesh(devices)
    lay = layout(len(protocols), [len(g) for g in groups], chunk)
    lay = lay._replace(per_env=devices_mod.padded_size(lay.per_env, mesh))
    if mesh.size > 1:
        params, sim, model, sub = devices_mod.replicate((params, sim, model, sub), mesh)
    calls = []  # per call: its trajectories on the device [E, per_env, ...] and the real ones of each env
    for c in range(lay.trajectory_calls):
        parts = [g[c * lay.per_env : (c + 1) * lay.per_env] for g in groups]
        idx = np.stack([np.concatenate([p, np.full(lay.per_env - len(p), g[0])]) for p, g in zip(parts, groups)])
        trajs = trajectory_arrays(trajectories, idx.reshape(-1), keys)
        trajs = jax.tree_util.tree_map(lambda x, s=idx.shape: x.reshape(s + x.shape[1:]), trajs)
        if mesh.size > 1:
            trajs = devices_mod.shard(trajs, mesh, axis=1)
        calls.append((trajs, parts))

    def launch(block):  # dispatch a block's calls (asynchronous: nothing waits for the device here)
        take = jnp.asarray(block + [block[-1]] * (lay.per_call - len(block)))
        p_blk = jax.tree_util.tree_map(lambda x: x[take], params)
        s_blk = jax.tree_util.tree_map(lambda x: x[take], sim)
        run = lambda trajs: simulate_grid(  # noqa: E731
            p_blk, s_blk, model, sub, trajs, static=static, policies=pol, dynamics=dynamics
        )
        return block, [run(trajs) for trajs, _ in calls]

    def collect(block, results):
        out = {}
        for res, (_, parts) in zip(results, calls):
            res = with_host_metrics(jax.tree_util.tree_map(np.asarray, res), static.dt)
            if np.any(res.short):
                raise RuntimeError(
                    "a motion loop ran out of iterations: SimStatic's bounds are too small for these inputs"
                )
            for m in METRICS:
                x = getattr(res.metrics, m)  # [per_call, E, per_env, A]
                if m not in out:
                    out[m] = np.empty((len(block), n) + x.shape[3:], x.dtype)
                for e, p in enumerate(parts):
                    if len(p):
                        out[m][:, p] = x[: len(block), e, : len(p)]
        return block, out

    todo = [list(range(i, min(i + lay.per_call, len(protocols)))) for i in range(0, len(protocols), lay.per_call)]
    todo = [b for b in todo if skip is None or not all(skip(i) for i in b)]
    pending = None
    for block in todo:  # one block in flight while the previous one is written
        job = launch(block)
        if pending is not None:
            yield collect(*pending)
        pending = job
    if pending is not None:
        yield collect(*pending)


# --------------------------------------------------------------------------- rows


def csv_header(keys: Sequence[str]) -> list[str]:
    """The columns of ``results.csv``."""
    cols = list(keys) + ["approach"]
    for m in METRICS:
        cols += [f"{m}_mean", f"{m}_std", f"{m}_n"]
    return cols + ["n"]


def format_value(v) -> str:
    """A setting's value as written in the CSV (and matched on resume)."""
    if v is None:
        return ""
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def _num(x) -> str:
    return "" if x is None else repr(float(x))


def summary_rows(combo: dict, approaches: Sequence[str], metrics: dict) -> list[list[str]]:
    """The CSV rows of one combination from its per-trajectory metrics ``{m: [N, A]}``."""
    rows = []
    head = [format_value(v) for v in combo.values()]
    for a, name in enumerate(approaches):
        row = head + [name]
        for m in METRICS:
            x = np.asarray(metrics[m][:, a], np.float64)
            ok = np.isfinite(x)
            mean = float(x[ok].mean()) if ok.any() else None
            std = float(x[ok].std(ddof=1)) if ok.sum() > 1 else None
            row += [_num(mean), _num(std), str(int(ok.sum()))]
        rows.append(row + [str(len(metrics[METRICS[0]]))])
    return rows


def _csv_text(rows) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


class Resume(NamedTuple):
    """What a folder holds of this sweep (``check_out``)."""

    exists: bool  # the folder holds this sweep's sweep.json
    done: frozenset  # indices of finished combinations
    keep: int | None  # bytes of results.csv to keep (None: no results.csv yet)


def _out_error(out, message: str) -> InputError:
    return InputError(message, file=str(out), field="--out")


def output_names() -> tuple[str, ...]:
    """Every file a sweep writes into its folder."""
    return (STATE_FILE, RESULTS_CSV, RESULTS_JSON) + tuple(f"{m}.png" for m in METRICS)


def _is_temporary(name: str) -> bool:
    """A temporary of ``formats.files.write_file`` left by a killed run."""
    return name.startswith(".") and ".tmp." in name and name[1:].split(".tmp.")[0] in output_names()


def check_out(cfg: Config, out) -> Resume:
    """Whether the sweep can run into ``out`` (nothing is written): absent, empty, or
    holding this very sweep (then what is done). ``InputError`` naming ``--out``."""
    p = check_output_dir(out)
    if not p.exists():
        return Resume(False, frozenset(), None)
    names = [n for n in os.listdir(p) if not _is_temporary(n)]
    other = sorted(set(names) - set(output_names()))
    if other:
        raise _out_error(
            out, f"the folder holds files a sweep does not write (e.g. {other[0]!r}); give a new or empty folder"
        )
    if not names:
        return Resume(False, frozenset(), None)
    if STATE_FILE not in names:
        raise _out_error(out, f"the folder holds sweep outputs but no {STATE_FILE}: it cannot be resumed")
    try:
        state = jsonio.read_json(p / STATE_FILE)
        theirs = state["fingerprint"]
    except (InputError, KeyError, TypeError):
        raise _out_error(out, f"{STATE_FILE} is not a sweep's record; give a new folder") from None
    if theirs != cfg.fingerprint:
        raise _out_error(
            out,
            f"the folder holds another sweep's results (config fingerprint {str(theirs)[:12]}, "
            f"{cfg.file} has {cfg.fingerprint[:12]}); give a new folder",
        )
    if RESULTS_CSV not in names:
        return Resume(True, frozenset(), None)
    done, keep = _finished(cfg, p / RESULTS_CSV, out)
    return Resume(True, done, keep)


def _finished(cfg: Config, path: Path, out) -> tuple[frozenset, int]:
    """The finished combinations of a ``results.csv`` and how many of its bytes to
    keep: every complete line up to the last combination with all its rows (a kill
    can leave a half-written line, or some rows of a combination, at the end)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise _out_error(out, f"cannot read {RESULTS_CSV}: {e.strerror}") from None
    header = csv_header(cfg.keys)
    index = {tuple(format_value(v) for v in c.values()): i for i, c in enumerate(combinations(cfg.grid))}
    lines = data.split(b"\n")[:-1]  # the part after the last newline is a torn line
    if not lines:
        return frozenset(), 0
    try:
        rows = list(csv.reader(line.decode() for line in lines))
    except (UnicodeDecodeError, csv.Error):
        raise _out_error(out, f"{RESULTS_CSV} is not a sweep's table; give a new folder") from None
    if rows[0] != header:
        raise _out_error(out, f"{RESULTS_CSV} has other columns than this sweep writes; give a new folder")
    done, keep, offset = set(), len(lines[0]) + 1, len(lines[0]) + 1
    current, seen = None, []
    for line, row in zip(lines[1:], rows[1:]):
        offset += len(line) + 1
        combo = index.get(tuple(row[: len(cfg.keys)]))
        if len(row) != len(header) or combo is None or combo in done:
            raise _out_error(out, f"{RESULTS_CSV} holds a row this sweep does not write: {line[:60]!r}")
        if combo != current:
            if current is not None:  # only the last combination may be incomplete
                raise _out_error(out, f"{RESULTS_CSV}: the rows of a combination are incomplete before its end")
            current, seen = combo, []
        seen.append(row[len(cfg.keys)])
        if seen == list(cfg.approaches):
            done.add(combo)
            keep, current = offset, None
        elif seen != list(cfg.approaches)[: len(seen)]:
            raise _out_error(out, f"{RESULTS_CSV}: the rows of a combination are out of order")
    return frozenset(done), keep


# --------------------------------------------------------------------------- running


class Table(NamedTuple):
    """``results.csv`` as arrays (``read_results``)."""

    keys: tuple  # the swept settings
    approaches: tuple
    values: dict  # setting -> list of its value per combination (None: eps_d's default)
    mean: dict  # metric -> [C, A] (NaN: undefined)
    std: dict  # metric -> [C, A]
    count: dict  # metric -> [C, A] trajectories where it is defined
    n: np.ndarray  # [C] trajectories simulated


def read_results(out, cfg: Config | None = None) -> Table:
    """``DIR/results.csv`` as a ``Table`` (its combinations in the file's order)."""
    path = Path(out) / RESULTS_CSV
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    a_col = header.index("approach")
    keys = tuple(header[:a_col])
    approaches = list(dict.fromkeys(r[a_col] for r in body)) if cfg is None else list(cfg.approaches)
    combos = list(dict.fromkeys(tuple(r[:a_col]) for r in body))
    ci = {c: i for i, c in enumerate(combos)}
    ai = {a: i for i, a in enumerate(approaches)}
    shape = (len(combos), len(approaches))
    mean = {m: np.full(shape, np.nan) for m in METRICS}
    std = {m: np.full(shape, np.nan) for m in METRICS}
    count = {m: np.zeros(shape, np.int64) for m in METRICS}
    n = np.zeros(len(combos), np.int64)
    col = {c: i for i, c in enumerate(header)}
    for r in body:
        i, a = ci[tuple(r[:a_col])], ai[r[a_col]]
        for m in METRICS:
            mean[m][i, a] = float(r[col[f"{m}_mean"]]) if r[col[f"{m}_mean"]] else np.nan
            std[m][i, a] = float(r[col[f"{m}_std"]]) if r[col[f"{m}_std"]] else np.nan
            count[m][i, a] = int(r[col[f"{m}_n"]])
        n[i] = int(r[col["n"]])

    def parse(key, text):
        if text == "":
            return None
        return int(text) if key in SETTINGS and SETTINGS[key].kind is int else float(text)

    values = {k: [parse(k, c[j]) for c in combos] for j, k in enumerate(keys)}
    return Table(keys, tuple(approaches), values, mean, std, count, n)


class Sweep(NamedTuple):
    """What ``run_sweep`` did."""

    record: dict  # results.json
    table: Table
    simulated: int  # combinations simulated by this call
    skipped: int  # combinations found finished
    files: list  # every file written at the end


def _append(path: Path, text: str) -> None:
    with open(path, "a", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def _start(cfg: Config, out, resume: Resume) -> Path:
    """Create the folder's ``sweep.json`` and ``results.csv`` header, or cut a torn end."""
    p = Path(out)
    try:
        p.mkdir(parents=True, exist_ok=True)
        for name in os.listdir(p):
            if _is_temporary(name):
                (p / name).unlink(missing_ok=True)
    except OSError as e:
        raise _out_error(out, f"cannot write: {e.strerror}") from None
    if not resume.exists:
        state = {"command": "jaxplace sweep", "fingerprint": cfg.fingerprint, "config": cfg.to_dict()}
        write_file(p / STATE_FILE, json.dumps(state, indent=1) + "\n")
    csv_path = p / RESULTS_CSV
    if resume.keep is None:
        write_file(csv_path, _csv_text([csv_header(cfg.keys)]))
    elif resume.keep != csv_path.stat().st_size:
        with open(csv_path, "r+b") as f:
            f.truncate(resume.keep)
            f.flush()
            os.fsync(f.fileno())
    return csv_path


def run_sweep(
    cfg: Config,
    out,
    *,
    chunk: int = DEFAULT_CHUNK,
    progress: bool = False,
    figures: Callable[[Table, Path], list] | None = None,
    devices: int | None = None,
) -> Sweep:
    """Run (or resume) the sweep ``cfg`` into ``out`` (module doc). ``figures(table,
    out)`` draws the plots and returns their paths (default: none); ``devices``: local
    devices each call's trajectories are sharded over (default all)."""
    import time

    import jaxplace
    from jaxplace.evaluation.pipeline import setup, training_data
    from jaxplace.evaluation.report import json_safe
    from jaxplace.sim.dynamics import BACKENDS

    resume = check_out(cfg, out)
    mesh = devices_mod.mesh_for(devices)
    if cfg.dynamics not in BACKENDS:
        raise InputError(f"unknown dynamics backend {cfg.dynamics!r}", file=cfg.file, field="dynamics")
    dynamics = BACKENDS[cfg.dynamics]
    csv_path = None  # the folder is written only once the first combination is done
    combos = combinations(cfg.grid)
    resolution = min(e.resolution for e in cfg.envs)
    protocols = [settings_mod.protocol({**cfg.fixed, **c}, resolution=resolution) for c in combos]
    groups: dict[tuple, list[int]] = {}  # the outside-grouped values -> their combinations
    for i, c in enumerate(combos):
        groups.setdefault(tuple((k, v) for k, v in c.items() if kind(k) != "dynamic"), []).append(i)
    done = set(resume.done)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(combos), initial=len(done), desc="sweep", unit="comb", file=sys.stderr)
    simulated, t0 = 0, time.perf_counter()
    try:
        for g, (key, members) in enumerate(groups.items()):
            if all(i in done for i in members):
                continue
            if bar is not None:
                bar.set_postfix_str(f"group {g + 1}/{len(groups)}" + (f" {_describe_combo(dict(key))}" if key else ""))
            su = setup(
                list(zip(cfg.envs, cfg.labels)),
                cfg.trajectories,
                cfg.seed,
                protocol=protocols[members[0]],
                training=cfg.interaction,
            )
            blocks = run_group(
                [protocols[i] for i in members],
                su.world,
                su.trajectories,
                cfg.approaches,
                su.model,
                seed=cfg.seed,
                dynamics=dynamics,
                chunk=chunk,
                skip=lambda j, members=members: members[j] in done,
                devices=mesh.size,
            )
            for block, metrics in blocks:
                for j, local in enumerate(block):
                    i = members[local]
                    if i in done:
                        continue
                    rows = summary_rows(combos[i], cfg.approaches, {m: v[j] for m, v in metrics.items()})
                    if csv_path is None:
                        csv_path = _start(cfg, out, resume)
                    _append(csv_path, _csv_text(rows))
                    done.add(i)
                    simulated += 1
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    if csv_path is None:
        csv_path = _start(cfg, out, resume)
    table = read_results(out, cfg)
    training = cfg.interaction or ("mitlab1" if cfg.trajectories == "real" else "generated")
    record = {
        "command": "jaxplace sweep",
        "config_file": cfg.file,
        "fingerprint": cfg.fingerprint,
        "jaxplace_version": jaxplace.__version__,
        "jax_version": jax.__version__,
        "device": str(jax.devices()[0]),
        "devices": devices_mod.describe(mesh),
        "config": cfg.to_dict(),
        "kinds": {k: kind(k) for k in cfg.grid},
        "seed": cfg.seed,
        "seeds": {
            "training_sequences": training_data(training, cfg.seed)[1],
            "trajectories": f"pipeline.setup(trajectories={cfg.trajectories!r}, seed={cfg.seed}) for each group of "
            "static, fields and sampling settings: sampling.make_trajectories (stream 'test') or the replay",
            "qlearning_paths": f"sampling.training_paths(seed={cfg.seed}) (stream 'qlearning')",
            "heading_noise": f"jax.random.fold_in(PRNGKey({cfg.seed}), trajectory index)",
        },
        "environments": [
            {
                "name": e.name,
                "source": lab,
                "shape": list(e.shape),
                "resolution": e.resolution,
                "objects": e.num_objects,
            }
            for e, lab in zip(cfg.envs, cfg.labels)
        ],
        "approaches": list(cfg.approaches),
        "dynamics": cfg.dynamics,
        "metrics": list(METRICS),
        "combinations": [
            {"index": i, "swept": c, "settings": p.to_dict()} for i, (c, p) in enumerate(zip(combos, protocols))
        ],
        "results": _record_rows(table),
        "this_run": {
            "simulated": simulated,
            "skipped": len(resume.done),
            "seconds": round(time.perf_counter() - t0, 3),
        },
    }
    path = Path(out)
    write_file(path / RESULTS_JSON, json.dumps(json_safe(record), indent=1, allow_nan=False) + "\n")
    files = [str(path / RESULTS_CSV), str(path / RESULTS_JSON)]
    if figures is not None:
        files += [str(f) for f in figures(table, path)]
    return Sweep(record, table, simulated, len(resume.done), files)


def _record_rows(table: Table) -> list[dict]:
    out = []
    for i in range(len(table.n)):
        for a, name in enumerate(table.approaches):
            row = {k: table.values[k][i] for k in table.keys}
            row["approach"] = name
            for m in METRICS:
                mean, std = table.mean[m][i, a], table.std[m][i, a]
                row[f"{m}_mean"] = None if np.isnan(mean) else float(mean)
                row[f"{m}_std"] = None if np.isnan(std) else float(std)
                row[f"{m}_n"] = int(table.count[m][i, a])
            row["n"] = int(table.n[i])
            out.append(row)
    return out


__all__ = [
    "CONFIG_KEYS",
    "DEFAULT_CHUNK",
    "RESULTS_CSV",
    "RESULTS_JSON",
    "STATE_FILE",
    "Config",
    "Layout",
    "Resume",
    "Sweep",
    "Table",
    "check_out",
    "combinations",
    "csv_header",
    "format_value",
    "kind",
    "layout",
    "load_config",
    "read_config",
    "read_results",
    "run_group",
    "run_sweep",
    "simulate_grid",
    "stack",
    "summary_rows",
]
