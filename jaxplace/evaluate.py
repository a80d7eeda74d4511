"""``jaxplace evaluate``: the closed-loop comparison of the paper's Table I.

Defaults reproduce the paper's protocol (IV-A): the 8 built-in homes, ``I`` learned
from 128 training sequences, 540 test trajectories, the six approaches of SPEC 11,
the simulation of SPEC 10 with the settings of ``jaxplace.sim.config``. Writes, into
``--out`` (default ``results/``):

* ``table1.md`` / ``table1.csv``: per approach mean and std of
  ``time_to_assist_s``, ``distance_to_person_m``, ``distance_travelled_m``, and a
  paired t-test (t, p) of jaxplace against each other approach per metric;
* ``table1.json``: the same plus every setting and seed used;
* ``per_trajectory.csv``: one row per trajectory and approach with the three
  metrics, so anyone can redo the statistics.

Everything is written into a temporary folder first and moved into ``--out`` only
when the whole run succeeded: bad input (an environment file with no free cell,
objects unreachable from each other, an unknown class, too few objects for a
trajectory of two, a nonsense flag value) prints one line naming the file and field
and exits with status 2, leaving nothing behind.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

PROG = "jaxplace"
EXIT_USAGE = 2
DEFAULT_TRAJECTORIES = 540
DEFAULT_OUT = "results"
OUTPUT_FILES = ("table1.md", "table1.csv", "table1.json", "per_trajectory.csv")

#: Table I of the paper (means only; the paper reports no spread), for comparison.
PAPER_TABLE1 = {
    "jaxplace": {"time_to_assist_s": 0.63, "distance_to_person_m": 19.83, "distance_travelled_m": 83.90},
    "predictive": {"time_to_assist_s": 3.69, "distance_to_person_m": 8.54, "distance_travelled_m": 172.81},
    "qlearning": {"time_to_assist_s": 5.94, "distance_to_person_m": 6.90, "distance_travelled_m": 151.98},
    "follower": {"time_to_assist_s": 2.61, "distance_to_person_m": 3.23, "distance_travelled_m": 144.16},
}


class _ArgError(Exception):
    pass


class Evaluation(NamedTuple):
    """Everything one evaluation computed (``evaluate``)."""

    summary: dict  # per approach and metric: mean, std, n, t, p
    result: object  # simulate.Result, numpy, metrics [N, A]
    trajectories: object  # people.Trajectories
    record: dict  # every setting and seed (table1.json)
    env_names: list
    envs: list  # environment.Environment
    world: object  # sim.world.World
    model: object  # planner.Model (I learned from the training sequences)
    config: object  # SimConfig
    params: object  # planner Params
    approaches: tuple


# --------------------------------------------------------------------------- arguments


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= v < 2**32:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**32), got {v}")
    return v


def _trajectories(text: str):
    """``--trajectories``: a positive count, or ``real`` (recorded sequences replayed)."""
    if text == "real":
        return "real"
    return _positive_int(text)


INTERACTIONS = ("generated", "mitlab1")


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument(
        "--trajectories",
        type=_trajectories,
        default=DEFAULT_TRAJECTORIES,
        metavar="N|real",
        help=f"number of test trajectories (default {DEFAULT_TRAJECTORIES}, as in the paper), or 'real': "
        "MIT PlaceLab subject 1's second-week activity instances replayed (with --envs mitlab1)",
    )
    p.add_argument(
        "--interaction",
        choices=INTERACTIONS,
        default=None,
        help="prior knowledge: 'generated' (learned from 128 sequences of the routine model; default for "
        "generated trajectories) or 'mitlab1' (learned from subject 1's first week; default with "
        "--trajectories real). Q-learning trains on the same sequences.",
    )
    p.add_argument("--seed", type=_seed, default=0, help="seed of training data, trajectories and noise (default 0)")
    p.add_argument(
        "--approaches",
        default=None,
        metavar="A,B,..",
        help="comma-separated approaches (default: jaxplace,predictive,qlearning,follower,static,oracle)",
    )
    p.add_argument(
        "--envs",
        default=None,
        metavar="DIR|NAMES",
        help="a folder of environment JSON files, or comma-separated built-in names or files (default: home_0..home_7)",
    )
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default {DEFAULT_OUT}/)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a simulation setting of jaxplace.sim.config.SimConfig (repeatable), e.g. --set robot_speed=0.8",
    )
    p.add_argument("--chunk", type=_positive_int, default=128, help="trajectories per compiled batch (default 128)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``evaluate`` on the CLI's subparsers; ``run`` is its command."""
    p = subparsers.add_parser("evaluate", help="closed-loop comparison of the approaches (the paper's Table I)")
    add_arguments(p)
    p.set_defaults(func=run)
    return p


# --------------------------------------------------------------------------- inputs


def _approaches(text: str | None) -> tuple[str, ...]:
    from jaxplace.errors import InputError
    from jaxplace.sim.policies import APPROACHES, POLICIES

    if text is None:
        return APPROACHES
    names = tuple(s.strip() for s in text.split(","))
    if not names or any(not n for n in names):
        raise InputError(f"empty approach name in {text!r}", field="--approaches")
    for n in names:
        if n not in POLICIES:
            raise InputError(f"unknown approach {n!r} (known: {', '.join(POLICIES)})", field="--approaches")
    if len(set(names)) != len(names):
        raise InputError(f"an approach is listed twice in {text!r}", field="--approaches")
    return names


def sim_config(overrides: list[str]):
    """``SimConfig`` with ``--set KEY=VALUE`` overrides, validated (``InputError``)."""
    from jaxplace.errors import InputError
    from jaxplace.sim.config import SimConfig

    base = SimConfig()
    values = base._asdict()
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        field = f"--set {key}" if key else "--set"
        if not sep or key not in values:
            raise InputError(f"expected KEY=VALUE with KEY one of {', '.join(values)}, got {item!r}", field="--set")
        kind = type(getattr(base, key))
        try:
            v = kind(text) if kind is not int else int(text)
        except ValueError:
            raise InputError(
                f"must be {'a whole number' if kind is int else 'a number'}, got {text!r}", field=field
            ) from None
        if kind is float and not math.isfinite(v):
            raise InputError(f"must be finite, got {text!r}", field=field)
        values[key] = v
    cfg = SimConfig(**values)
    checks = [
        ("dt", cfg.dt > 0, "must be > 0"),
        ("f_update", cfg.f_update > 0, "must be > 0"),
        ("robot_speed", cfg.robot_speed > 0, "must be > 0"),
        ("assist_radius", cfg.assist_radius >= 0, "must be >= 0"),
        ("follow_distance", cfg.follow_distance >= 0, "must be >= 0"),
        ("speed_min", cfg.speed_min > 0, "must be > 0"),
        ("speed_max", cfg.speed_max >= cfg.speed_min, "must be >= speed_min"),
        ("speed_std", cfg.speed_std >= 0, "must be >= 0"),
        ("dwell_mean", cfg.dwell_mean > 0, "must be > 0"),
        ("dwell_std", cfg.dwell_std >= 0, "must be >= 0"),
        ("dwell_min", cfg.dwell_min >= cfg.dt, "must be >= dt (a dwell lasts at least one step)"),
        ("dwell_max", cfg.dwell_max >= cfg.dwell_min, "must be >= dwell_min"),
        ("detour_prob", 0 <= cfg.detour_prob <= 1, "must be in [0, 1]"),
        ("heading_noise", cfg.heading_noise >= 0, "must be >= 0"),
        ("min_objects", cfg.min_objects >= 2, "must be >= 2 (a trajectory needs at least two objects)"),
        ("max_objects", cfg.max_objects >= cfg.min_objects, "must be >= min_objects"),
        ("time_margin", cfg.time_margin >= 0, "must be >= 0"),
        ("max_time", cfg.max_time > cfg.time_margin, "must be > time_margin"),
    ]
    for key, ok, msg in checks:
        if not ok:
            raise InputError(f"{msg}, got {getattr(cfg, key)!r}", field=f"--set {key}")
    spu = 1.0 / (cfg.f_update * cfg.dt)
    if abs(spu - round(spu)) > 1e-6:
        raise InputError(f"1 / (f_update * dt) must be a whole number of steps, got {spu:g}", field="--set f_update")
    if cfg.num_steps > 10**6:
        raise InputError(f"max_time / dt = {cfg.num_steps} steps is more than 10**6", field="--set max_time")
    return cfg


def load_envs(spec: str | None):
    """``[(environment, source JSON object, label)]`` from ``--envs``."""
    from jaxplace import envs as builtin
    from jaxplace.environment import parse_environment, read_json
    from jaxplace.errors import InputError, Where

    out = []
    if spec is None:
        names = [n for n in builtin.builtin_names() if n.startswith("home_")]
        if not names:
            raise InputError("no built-in homes (home_*.json) found in jaxplace/envs/data", field="--envs")
        items = names
    else:
        p = Path(spec)
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.suffix == ".json")
            if not files:
                raise InputError("the folder holds no environment file (*.json)", file=str(p), field="--envs")
            items = [str(f) for f in files]
        else:
            items = [s.strip() for s in spec.split(",") if s.strip()]
            if not items:
                raise InputError(f"no environment in {spec!r}", field="--envs")
    for item in items:
        path = Path(item)
        if item.endswith(".json") or path.exists():
            if not path.is_file():
                raise InputError("no such environment file", file=item, field="--envs")
            obj = read_json(path)
            env = parse_environment(obj, Where(file=str(path)), path.parent, name=path.stem)
            out.append((env, obj, str(path)))
        else:
            if item not in builtin.builtin_names():
                raise InputError(
                    f"not a file, and no built-in environment of that name (built-in: {', '.join(builtin.builtin_names())})",
                    file=item,
                    field="--envs",
                )
            env = builtin.load_builtin(item)
            out.append((env, builtin.read_data_json(f"{item}.json"), f"<built-in {item}>"))
    return out


def reachable_from(free, cell):
    """Free cells connected to ``cell`` (bool [H, W]). 4-neighbour flood fill, which
    is the same as SPEC 2's 8 moves without corner cutting."""
    import numpy as np

    h, w = free.shape
    seen = np.zeros_like(free, dtype=bool)
    seen[cell] = bool(free[cell])
    frontier = [cell] if seen[cell] else []
    while frontier:
        nxt = []
        for r, c in frontier:
            for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= rr < h and 0 <= cc < w and free[rr, cc] and not seen[rr, cc]:
                    seen[rr, cc] = True
                    nxt.append((rr, cc))
        frontier = nxt
    return seen


def check_env(env, obj, label: str):
    """What the evaluation needs beyond a valid environment file (``InputError``);
    returns the free cells reachable from the objects."""
    from jaxplace.errors import InputError

    if env.num_objects < 2:
        raise InputError(
            f"{env.num_objects} object(s): a trajectory needs at least 2 objects", file=label, field="objects"
        )
    comp = reachable_from(env.free, tuple(int(x) for x in env.obj_cell[0]))
    for i, (r, c) in enumerate(env.obj_cell):
        if not comp[r, c]:
            raise InputError(
                f"object {i} at [{r}, {c}] cannot be reached from object 0 at "
                f"[{env.obj_cell[0][0]}, {env.obj_cell[0][1]}]",
                file=label,
                field=f"objects[{i}].cell",
            )
    return comp


def load_env_waypoints(env, obj, label: str, comp):
    from jaxplace.errors import InputError
    from jaxplace.sim import people

    try:
        wp = people.load_waypoints(obj, env)
    except ValueError as e:
        raise InputError(str(e), file=label, field="waypoints") from None
    for i, (r, c) in enumerate(wp):
        if not comp[r, c]:
            raise InputError(
                f"waypoint {i} at [{r}, {c}] cannot be reached from the objects", file=label, field=f"waypoints[{i}]"
            )
    return wp


# --------------------------------------------------------------------------- tables


def summarise(metrics: dict, approaches: tuple[str, ...], reference: str) -> dict:
    """Means, stds and paired t-tests from per-trajectory metrics ``{name: [N, A]}``."""
    import numpy as np

    from jaxplace.sim.metrics import METRICS
    from jaxplace.stats import paired_ttest

    ref = approaches.index(reference)
    rows = {}
    for a, name in enumerate(approaches):
        row = {}
        for m in METRICS:
            x = np.asarray(metrics[m][:, a], np.float64)
            ok = np.isfinite(x)
            entry = {
                "mean": float(x[ok].mean()) if ok.any() else None,
                "std": float(x[ok].std(ddof=1)) if ok.sum() > 1 else None,
                "n": int(ok.sum()),
            }
            if a != ref:
                tt = paired_ttest(np.asarray(metrics[m][:, ref]), x)
                entry["t"] = None if math.isnan(tt.t) else (tt.t if math.isfinite(tt.t) else str(tt.t))
                entry["p"] = None if math.isnan(tt.p) else tt.p
                entry["pairs"] = tt.n
                entry["mean_diff"] = None if math.isnan(tt.mean_diff) else tt.mean_diff
            row[m] = entry
        rows[name] = row
    return rows


def _fmt(x, digits=2) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, str):
        return x
    return f"{x:.{digits}f}"


def _fmt_p(p) -> str:
    if p is None:
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def table_markdown(summary: dict, approaches, reference: str, meta: dict) -> str:
    from jaxplace.sim.metrics import BETTER, METRICS
    from jaxplace.sim.policies import LABELS

    head = {
        "time_to_assist_s": "Time until assistance [s]",
        "distance_to_person_m": "Distance to person [m]",
        "distance_travelled_m": "Distance travelled [m]",
    }
    lines = [
        "# Table I (jaxplace evaluate)",
        "",
        f"{meta['trajectories']} trajectories in {meta['environments']} environments, seed {meta['seed']}; "
        "mean ± std over trajectories (time until assistance: over trajectories with at least one call).",
        "",
        "| Approach | " + " | ".join(f"{head[m]} ({BETTER[m]} is better)" for m in METRICS) + " |",
        "|---|" + "---|" * len(METRICS),
    ]
    for name in approaches:
        cells = []
        for m in METRICS:
            e = summary[name][m]
            cells.append(f"{_fmt(e['mean'])} ± {_fmt(e['std'])}")
        lines.append(f"| {LABELS.get(name, name)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Paired t-tests, {LABELS.get(reference, reference)} against each approach (two-sided, alpha = 0.05; "
        "t > 0: the reference has the larger value):",
        "",
        "| Against | " + " | ".join(f"{head[m]}: t, p" for m in METRICS) + " |",
        "|---|" + "---|" * len(METRICS),
    ]
    for name in approaches:
        if name == reference:
            continue
        cells = []
        for m in METRICS:
            e = summary[name][m]
            sig = "" if e["p"] is None or e["p"] >= 0.05 else " *"
            cells.append(f"{_fmt(e['t'])}, {_fmt_p(e['p'])}{sig}")
        lines.append(f"| {LABELS.get(name, name)} | " + " | ".join(cells) + " |")
    lines += ["", "`*`: significant at p < 0.05.", ""]
    return "\n".join(lines)


def paper_comparison_markdown(summary: dict, approaches) -> str:
    """Our means next to the paper's Table I (Markdown)."""
    from jaxplace.sim.metrics import METRICS
    from jaxplace.sim.policies import LABELS

    head = {
        "time_to_assist_s": "time until assistance [s]",
        "distance_to_person_m": "distance to person [m]",
        "distance_travelled_m": "distance travelled [m]",
    }
    lines = [
        "# Table I: jaxplace vs the paper",
        "",
        "Means over trajectories. Paper: its Table I (its own 8 homes, 540 trajectories, no spread reported).",
        "",
        "| Approach | " + " | ".join(f"{head[m]}: ours / paper" for m in METRICS) + " |",
        "|---|" + "---|" * len(METRICS),
    ]
    for name in approaches:
        paper = PAPER_TABLE1.get(name)
        cells = []
        for m in METRICS:
            ours = summary[name][m]["mean"]
            theirs = "–" if paper is None else f"{paper[m]:.2f}"
            cells.append(f"{'n/a' if ours is None else f'{ours:.2f}'} / {theirs}")
        lines.append(f"| {LABELS.get(name, name)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_csv(summary: dict, approaches, reference: str) -> str:
    from jaxplace.sim.metrics import METRICS

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["approach", "metric", "mean", "std", "n", "reference", "t", "p"])
    for name in approaches:
        for m in METRICS:
            e = summary[name][m]
            w.writerow(
                [name, m, _csv(e["mean"]), _csv(e["std"]), e["n"], reference, _csv(e.get("t")), _csv(e.get("p"))]
            )
    return buf.getvalue()


def _csv(x) -> str:
    if x is None:
        return ""
    if isinstance(x, str):
        return x
    return repr(float(x))


def per_trajectory_csv(result, trajectories, approaches, env_names) -> str:
    import numpy as np

    from jaxplace.sim.metrics import METRICS

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trajectory", "environment", "approach", *METRICS, "calls", "objects", "duration_s", "completed"])
    n_obj = (np.asarray(trajectories.objects) >= 0).sum(axis=1)
    m = result.metrics
    for i in range(len(n_obj)):
        env = env_names[int(trajectories.env[i])]
        for a, name in enumerate(approaches):
            vals = [getattr(m, k)[i, a] for k in METRICS]
            w.writerow(
                [
                    i,
                    env,
                    name,
                    *("" if not np.isfinite(v) else repr(float(v)) for v in vals),
                    int(m.calls[i, a]),
                    int(n_obj[i]),
                    repr(float(result.duration_s[i])) if np.isfinite(result.duration_s[i]) else "",
                    int(bool(result.completed[i])),
                ]
            )
    return buf.getvalue()


# --------------------------------------------------------------------------- running


def evaluate(
    envs_spec: str | None = None,
    n_trajectories: int = DEFAULT_TRAJECTORIES,
    seed: int = 0,
    approaches: tuple[str, ...] | None = None,
    *,
    config=None,
    params=None,
    chunk: int = 128,
    progress: bool = False,
    interaction_name: str | None = None,
):
    """Run the evaluation without writing anything (an ``Evaluation``). Raises
    ``InputError`` for bad input.

    ``n_trajectories="real"`` replays MIT PlaceLab subject 1's second week on the one
    environment given (``mitlab1``); ``interaction_name`` picks the sequences the
    planner's ``I`` and the Q-learning baseline learn from (``"generated"``: the
    routine model's training sequences; ``"mitlab1"``: subject 1's first week).
    """
    import jax
    import numpy as np

    import jaxplace
    from jaxplace.errors import InputError
    from jaxplace.interaction import learn_interaction
    from jaxplace.params import N_MAX, FieldConfig, Params
    from jaxplace.planner import make_model
    from jaxplace.sim import people, qlearning
    from jaxplace.sim.config import SimConfig
    from jaxplace.sim.simulate import settings, simulate
    from jaxplace.sim.world import build_world

    t0 = time.perf_counter()
    config = SimConfig() if config is None else config
    params = Params(f_update=config.f_update) if params is None else params  # the planner's rate is the loop's
    field_config = FieldConfig()
    approaches = _approaches(None) if approaches is None else approaches
    reference = "jaxplace" if "jaxplace" in approaches else approaches[0]
    loaded = load_envs(envs_spec)
    comps = [check_env(env, obj, label) for env, obj, label in loaded]
    wps = [load_env_waypoints(env, obj, label, comp) for (env, obj, label), comp in zip(loaded, comps)]
    envs = [e for e, _, _ in loaded]
    labels = [lab for _, _, lab in loaded]

    real = n_trajectories == "real"
    if interaction_name is None:
        interaction_name = "mitlab1" if real else "generated"
    if interaction_name not in INTERACTIONS:
        raise InputError(
            f"unknown interaction model {interaction_name!r} (known: {', '.join(INTERACTIONS)})", field="--interaction"
        )
    if real and len(envs) != 1:
        raise InputError(
            "--trajectories real replays subject 1 on one environment: give --envs mitlab1", field="--envs"
        )
    if interaction_name == "mitlab1":
        from jaxplace import mitlab

        week1, _ = mitlab.split_weeks(mitlab.instances())
        training = [s for s in mitlab.class_sequences(week1) if len(s) >= 2]
        training_source = "MIT PlaceLab subject 1, first week (mitlab.split_weeks)"
    else:
        training = people.training_sequences(seed)
        training_source = f"people.training_sequences({seed}) (stream 'training')"
    interaction = learn_interaction(training)
    model = make_model(interaction)
    t_setup = time.perf_counter()
    try:
        qms = qlearning.learn_all(envs, training, seed, config, wps)
    except ValueError as e:
        raise _as_input_error(e, envs, labels) from None
    world, info = build_world(
        envs,
        wps,
        field_config=field_config,
        q_values=[q.values for q in qms],
        q_log_prior=[q.log_prior for q in qms],
    )
    jax.block_until_ready(world)
    t_world = time.perf_counter()
    try:
        if real:
            from jaxplace import mitlab

            trajectories = mitlab.real_trajectories(envs[0], config, seed)
            n_trajectories = int(trajectories.objects.shape[0])
        else:
            trajectories = people.make_trajectories(envs, n_trajectories, seed, config, waypoints=wps)
    except ValueError as e:
        raise _as_input_error(e, envs, labels) from None
    n_obj = (np.asarray(trajectories.objects) >= 0).sum(axis=1)
    if np.any(n_obj < 2):
        i = int(np.flatnonzero(n_obj < 2)[0])
        raise InputError(
            f"trajectory {i} has fewer than 2 objects", file=labels[int(trajectories.env[i])], field="objects"
        )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_trajectories, desc="simulating", unit="traj", file=sys.stderr)
    t_sim0 = time.perf_counter()
    try:
        result = simulate(
            params,
            config,
            world,
            trajectories,
            approaches,
            model,
            seed=seed,
            chunk=chunk,
            progress=None if bar is None else bar.update,
        )
    finally:
        if bar is not None:
            bar.close()
    t_sim = time.perf_counter()
    from jaxplace.sim.metrics import METRICS

    per = {m: np.asarray(getattr(result.metrics, m)) for m in METRICS}
    summary = summarise(per, approaches, reference)
    sp, static = settings(config)
    record = {
        "command": "jaxplace evaluate",
        "jaxplace_version": jaxplace.__version__,
        "jax_version": jax.__version__,
        "device": str(jax.devices()[0]),
        "seed": seed,
        "seeds": {
            "training_sequences": training_source,
            "trajectories": (
                f"mitlab.real_trajectories(seed={seed}): subject 1, second week"
                if real
                else f"people.make_trajectories(seed={seed}) (stream 'test')"
            ),
            "qlearning_paths": f"people.training_paths(seed={seed}) (stream 'qlearning')",
            "heading_noise": f"jax.random.fold_in(PRNGKey({seed}), trajectory index)",
        },
        "trajectories": int(n_trajectories),
        "environments": [
            {
                "name": e.name,
                "source": lab,
                "shape": list(e.shape),
                "resolution": e.resolution,
                "free_area_m2": float(e.free.sum()) * e.resolution**2,
                "objects": e.num_objects,
                "waypoints": int(len(wp)),
            }
            for e, lab, wp in zip(envs, labels, wps)
        ],
        "approaches": list(approaches),
        "reference": reference,
        "sim_config": config.to_dict(),
        "sim_params": {k: float(v) for k, v in sp._asdict().items()},
        "sim_static": static._asdict(),
        "planner_params": {k: float(v) for k, v in params._asdict().items()},
        "field_config": {k: (None if v is None else float(v)) for k, v in field_config._asdict().items()},
        "n_max": N_MAX,
        "interaction": {
            "name": interaction_name,
            "learned_from": f"{len(training)} sequences: {training_source}",
            "alpha": 1.0,
            "matrix": np.round(interaction, 6).tolist(),
        },
        "qlearning": {
            "kappa": qlearning.KAPPA,
            "smooth": qlearning.SMOOTH,
            "beta": qlearning.BETA,
            "floor": qlearning.FLOOR,
        },
        "counts": {
            "calls": int(np.asarray(result.metrics.calls)[:, 0].sum()),
            "trajectories_with_calls": int((np.asarray(result.metrics.calls)[:, 0] > 0).sum()),
            "completed": int(np.asarray(result.completed).sum()),
            "objects_visited": int(n_obj.sum()),
        },
        "timing_s": {
            "setup": round(t_setup - t0, 3),
            "world": round(t_world - t_setup, 3),
            "trajectories": round(t_sim0 - t_world, 3),
            "simulation": round(t_sim - t_sim0, 3),
            "total": round(t_sim - t0, 3),
        },
        "results": summary,
        "paper_table1": PAPER_TABLE1,
    }
    return Evaluation(
        summary, result, trajectories, record, [e.name for e in envs], envs, world, model, config, params, approaches
    )


def _as_input_error(e: ValueError, envs, labels):
    from jaxplace.errors import InputError

    msg = str(e)
    for env, lab in zip(envs, labels):
        if f"{env.name!r}" in msg:
            return InputError(msg, file=lab, field="objects")
    return InputError(msg)


def write_outputs(out: Path, files: dict[str, str]) -> None:
    """Write every file into a temporary folder beside ``out``, then move them in."""
    from jaxplace.errors import InputError

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", file=str(out), field="--out")
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    except OSError as e:
        raise InputError(f"cannot write: {e.strerror}", file=str(out), field="--out") from None
    try:
        for name, text in files.items():
            (tmp / name).write_text(text)
        out.mkdir(parents=True, exist_ok=True)
        for name in files:
            os.replace(tmp / name, out / name)
    except OSError as e:
        raise InputError(f"cannot write: {e.strerror}", file=str(out), field="--out") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def output_files(ev: Evaluation) -> dict[str, str]:
    """The contents of the four output files of an evaluation."""
    ref = ev.record["reference"]
    meta = {"trajectories": ev.record["trajectories"], "environments": len(ev.env_names), "seed": ev.record["seed"]}
    return {
        "table1.md": table_markdown(ev.summary, ev.approaches, ref, meta),
        "table1.csv": table_csv(ev.summary, ev.approaches, ref),
        "table1.json": json.dumps(_json_safe(ev.record), indent=1, allow_nan=False) + "\n",
        "per_trajectory.csv": per_trajectory_csv(ev.result, ev.trajectories, ev.approaches, ev.env_names),
    }


def run(args) -> int:
    """The ``evaluate`` command: returns the exit status (2 on bad input)."""
    from jaxplace.errors import InputError

    try:
        approaches = _approaches(args.approaches)
        config = sim_config(args.set)
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise InputError("exists and is not a folder", file=str(out), field="--out")
        ev = evaluate(
            args.envs,
            args.trajectories,
            args.seed,
            approaches,
            config=config,
            chunk=args.chunk,
            progress=not args.quiet,
            interaction_name=args.interaction,
        )
        files = output_files(ev)
        write_outputs(out, files)
    except InputError as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_USAGE
    if not args.quiet:
        print(files["table1.md"])
        print(f"wrote {', '.join(str(out / f) for f in OUTPUT_FILES)}", file=sys.stderr)
    return 0


def _json_safe(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else str(x)
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise _ArgError(message)


def main(argv: list[str] | None = None) -> int:
    """``python -m jaxplace.evaluate [flags]``."""
    parser = add_arguments(_Parser(prog=f"{PROG} evaluate", description=__doc__.split("\n\n")[0]))
    try:
        args = parser.parse_args(argv)
    except _ArgError as e:
        print(f"{PROG} evaluate: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
