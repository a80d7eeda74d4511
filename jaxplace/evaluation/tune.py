"""Tuning the planner's likelihood and weighting parameters by gradient (``jaxplace tune``).

The planner's parameters act on the closed loop only through discrete decisions
(which cell is the target), so the exact metrics are step functions of them (see
``sim.loop``). Tuning differentiates one of the objectives of ``surrogate`` instead
(``prediction``: NLL of the next objects; ``assistance``: a soft robot driven by the
relaxed planner of SPEC 12), batched over every planner update of many trajectories,
and checks every result with the exact closed loop (``exact_metrics``).

* **Parameters** (``TUNED``: the likelihood's exponents and regularisers, the
  moving-away angle, the speed floor, the significance multiplier ``sig_k`` of
  ``w(n)`` and the utility's ``eps_d``) are kept in their valid ranges by
  reparametrisation (``encode`` / ``decode``): ``exp`` for the positive scales,
  ``softplus`` for the exponents and ``sig_k``, ``pi * sigmoid`` for the angle.
  Nothing is clipped.
* **Optimiser** (``fit``): optax Adam with a warm-up-cosine schedule and gradient
  clipping, early stopping on the validation objective.
* **Splits** (``tune``): by environment (generated homes, or the given ones) for
  training and validation, and held-out homes (default: the 8 built-in ones) for the
  exact Table I; for the real home (``--trajectories real``, the MIT activity data) subject 1's
  first week, split by day into training and validation, and its second week for
  the exact Table I.
* **Baseline** (``random_values``): the box random search draws from, at equal cost
  (``experiments/tune_compare.py``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxplace.base.errors import InputError
from jaxplace.core.params import Params, Temperatures
from jaxplace.core.planner import Model
from jaxplace.core.utility import inverse_distance
from jaxplace.evaluation.surrogate import OBJECTIVES, AssistanceSettings
from jaxplace.sim.driver import simulate
from jaxplace.sim.dynamics import KINEMATIC, Dynamics
from jaxplace.sim.policies import APPROACHES
from jaxplace.sim.settings import Protocol
from jaxplace.sim.world import World

#: The tuned parameters, by the key of a scenario file's ``params``, and how each is
#: kept in its range: "exp" (> 0), "softplus" (>= 0), "angle" ((0, pi)).
TUNED: dict[str, str] = {
    "alpha_a": "softplus",
    "alpha_t": "softplus",
    "eps_a": "exp",
    "eps_t": "exp",
    "away_angle": "angle",
    "min_speed": "exp",
    "sig_k": "softplus",
    "eps_d": "exp",
}


# --------------------------------------------------------------------------- parameters


def default_values(resolution: float = 0.25) -> dict[str, float]:
    """SPEC's values of the tuned parameters (``eps_d``: one cell)."""
    p = Params()
    out = {k: float(getattr(p, k)) for k in TUNED if k != "eps_d"}
    out["eps_d"] = float(resolution)
    return {k: out[k] for k in TUNED}


def _softplus_inv(x: float) -> float:
    return x + math.log(-math.expm1(-x)) if x < 20 else x


def encode(values: dict[str, float]) -> dict[str, Array]:
    """Unconstrained coordinates ``z`` of a setting (the inverse of ``decode``)."""
    out = {}
    for k, how in TUNED.items():
        v = float(values[k])
        if how == "exp":
            z = math.log(v)
        elif how == "softplus":
            z = _softplus_inv(max(v, 1e-6))
        else:
            q = min(max(v / math.pi, 1e-6), 1 - 1e-6)
            z = math.log(q / (1 - q))
        out[k] = jnp.asarray(z, jnp.float32)
    return out


def decode(z: dict[str, Array]) -> dict[str, Array]:
    """A setting from unconstrained coordinates: every value in its valid range."""
    out = {}
    for k, how in TUNED.items():
        if how == "exp":
            out[k] = jnp.exp(z[k])
        elif how == "softplus":
            out[k] = jax.nn.softplus(z[k])
        else:
            out[k] = jnp.pi * jax.nn.sigmoid(z[k])
    return out


def host_values(values: dict) -> dict[str, float]:
    """A setting as plain floats (JSON)."""
    return {k: float(np.asarray(values[k])) for k in TUNED}


#: The box random search draws from (``random_values``): (low, high, "lin" or "log").
RANDOM_BOX: dict[str, tuple[float, float, str]] = {
    "alpha_a": (0.0, 3.0, "lin"),
    "alpha_t": (0.0, 3.0, "lin"),
    "eps_a": (0.01, 1.0, "log"),
    "eps_t": (0.01, 2.0, "log"),
    "away_angle": (0.3, 3.1, "lin"),
    "min_speed": (0.05, 1.0, "log"),
    "sig_k": (0.0, 3.0, "lin"),
    "eps_d": (0.1, 20.0, "log"),
}


def random_values(rng: np.random.Generator) -> dict[str, float]:
    """A random setting from ``RANDOM_BOX`` (uniform, or log-uniform for scales)."""
    out = {}
    for k, (lo, hi, how) in RANDOM_BOX.items():
        out[k] = (
            float(rng.uniform(lo, hi)) if how == "lin" else float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        )
    return out


# --------------------------------------------------------------------------- exact model


def world_with_eps_d(world: World, eps_d) -> World:
    """``world`` with the utility's inverse distances for ``eps_d`` (as ``build_world``
    with ``FieldConfig(eps_d=eps_d)`` computes them)."""
    inv = jax.vmap(inverse_distance, in_axes=(0, None))(world.fields.dist, jnp.asarray(eps_d, jnp.float32))
    return world._replace(fields=world.fields._replace(inv_dist=inv))


def protocol_with(protocol: Protocol, values: dict) -> Protocol:
    """``protocol`` with a setting of the tuned parameters (host floats)."""
    v = host_values(values)
    planner = protocol.planner._replace(**{k: v[k] for k in TUNED if k in Params._fields})
    return protocol._replace(planner=planner, fields=protocol.fields._replace(eps_d=v["eps_d"]))


def exact_metrics(
    values: dict,
    protocol: Protocol,
    world: World,
    model: Model,
    trajectories,
    seed: int,
    approaches: Sequence[str] = ("jaxplace",),
    chunk: int = 128,
    dynamics: Dynamics = KINEMATIC,
):
    """The exact closed loop (``sim.driver.simulate``) with a setting of the tuned
    parameters: a ``Result`` of numpy arrays, metrics ``[N, A]``. ``dynamics``: a
    backend of ``sim.dynamics.BACKENDS``."""
    p = protocol_with(protocol, values)
    w = world_with_eps_d(world, p.fields.eps_d)
    return simulate(p, w, trajectories, tuple(approaches), model, seed=seed, chunk=chunk, dynamics=dynamics)


def mean_metrics(result, a: int = 0) -> dict[str, float]:
    """Table I's means of approach ``a`` (time until assistance over trajectories with calls)."""
    m = result.metrics
    tta = np.asarray(m.time_to_assist_s)[:, a]
    return {
        "time_to_assist_s": float(np.nanmean(tta)) if np.isfinite(tta).any() else float("nan"),
        "distance_to_person_m": float(np.nanmean(np.asarray(m.distance_to_person_m)[:, a])),
        "distance_travelled_m": float(np.mean(np.asarray(m.distance_travelled_m)[:, a])),
        "calls": int(np.asarray(m.calls)[:, a].sum()),
    }


# --------------------------------------------------------------------------- fitting


class FitSettings(NamedTuple):
    """Settings of ``fit`` (host)."""

    steps: int = 150
    learning_rate: float = 0.05
    warmup: int = 10  # steps of linear warm-up
    clip: float = 1.0  # global gradient norm
    eval_every: int = 5  # steps between validation evaluations
    patience: int = 6  # validation evaluations without improvement before stopping


class History(NamedTuple):
    step: list
    train: list  # training objective at each step
    validation: list  # validation objective (NaN between evaluations)
    seconds: list  # wall time since the start of fitting


class Fit(NamedTuple):
    best: dict  # unconstrained coordinates of the best validation setting
    best_step: int
    history: History
    stopped_early: bool
    seconds: float
    compile_seconds: float


def fit(
    loss: Callable,
    train: object,
    validation: object,
    z0: dict,
    settings: FitSettings = FitSettings(),
    progress: Callable[[int, float, float], None] | None = None,
) -> Fit:
    """Minimise ``loss(z, train)`` with optax Adam (warm-up-cosine schedule, gradient
    clipping), evaluating ``loss(z, validation)`` every ``eval_every`` steps and
    stopping after ``patience`` evaluations without improvement; returns the best
    validation setting. ``train``/``validation``: pytrees passed to the compiled
    ``loss`` as arguments. ``progress(step, train, validation)`` is called after each
    step (validation NaN between evaluations)."""
    import optax

    schedule = optax.warmup_cosine_decay_schedule(
        0.0, settings.learning_rate, max(settings.warmup, 1), max(settings.steps, settings.warmup + 1)
    )
    opt = optax.chain(optax.clip_by_global_norm(settings.clip), optax.adam(schedule))

    @jax.jit
    def step_fn(z, state, args):
        value, g = jax.value_and_grad(loss)(z, args)
        with jax.numpy_dtype_promotion("standard"):  # optax mixes its int32 step count with floats
            upd, state = opt.update(g, state, z)
            z = optax.apply_updates(z, upd)
        return z, state, value

    val = jax.jit(loss)
    t0 = time.perf_counter()
    state = opt.init(z0)
    z = z0
    best_val = float(val(z0, validation))
    best, best_step = z0, 0
    hist = History([0], [float("nan")], [best_val], [time.perf_counter() - t0])
    compile_s = 0.0
    bad = 0
    stopped = False
    for step in range(1, settings.steps + 1):
        z, state, value = step_fn(z, state, train)
        hist.train[-1] = float(value)  # the loss at the previous row's setting
        if step == 1:
            compile_s = time.perf_counter() - t0
        v = float("nan")
        if step % settings.eval_every == 0 or step == settings.steps:
            v = float(val(z, validation))
            if v < best_val - 1e-6:
                best_val, best, best_step, bad = v, z, step, 0
            else:
                bad += 1
        hist.step.append(step)
        hist.train.append(float("nan"))
        hist.validation.append(v)
        hist.seconds.append(time.perf_counter() - t0)
        if progress is not None:
            progress(step, float(value), v)
        if bad >= settings.patience:
            stopped = True
            break
    hist.train[-1] = float(val(z, train))
    return Fit(best, best_step, hist, stopped, time.perf_counter() - t0, compile_s)


# --------------------------------------------------------------------------- the pipeline

#: Defaults of ``jaxplace tune`` (sized so that it finishes within 10 minutes on a 2-core CPU).
DEFAULT_TRAJECTORIES = 96  # over the tuning environments (training and validation)
DEFAULT_TEST_TRAJECTORIES = 128  # on the held-out homes
DEFAULT_STEPS = 100
#: Homes generated for tuning when no ``--envs`` are given: ``envs.generator`` with
#: seed ``GENERATOR_SEED + seed`` (the built-in homes are seed 0). The last third of
#: the tuning homes (at least one) validate.
GENERATED_HOMES = 6
GENERATOR_SEED = 1000
#: Share of the real home's first-week days used for training (the rest validate).
TRAIN_DAYS = 5 / 7
TUNED_NAME = "jaxplace_tuned"
TUNED_LABEL = "jaxplace, tuned parameters"


class TuneConfig(NamedTuple):
    """Everything ``tune`` needs (host values)."""

    objective: str = "assistance"
    envs: object = None  # tuning environments: an --envs spec or a list; None: generated homes
    test_envs: object = None  # held-out homes; None: the built-in homes not tuned on
    trajectories: int | str = DEFAULT_TRAJECTORIES  # count, "real", or a recorded-trajectory file
    homes: int = GENERATED_HOMES  # homes generated for tuning when envs is None
    test_trajectories: int | str = DEFAULT_TEST_TRAJECTORIES  # count on the held-out homes, or a trajectory file
    train: object = None  # the sequences I and Q-learning learn from (evaluation.inputs.training); None: default
    interaction: object = None  # a given I (evaluation.inputs.data); None: learned from ``train``
    seed: int = 0
    fit: FitSettings = FitSettings(steps=DEFAULT_STEPS, patience=5)
    temps: Temperatures = Temperatures()
    surrogate: AssistanceSettings = AssistanceSettings()
    dims: int = 8  # embedding dimensions of the soft robot
    lanes: int | None = None  # streams per environment (surrogate.build_streams); None: 1 on CPUs, 16 else
    approaches: tuple = APPROACHES  # compared on the held-out data
    chunk: int = 128
    devices: int | None = None  # local devices the training and validation lanes are sharded over; None: all
    dynamics: str = "kinematic"  # robot dynamics of the exact closed-loop checks (sim.dynamics.BACKENDS)


class Split(NamedTuple):
    """The trajectories of one split and where they come from."""

    name: str
    envs: tuple[str, ...]
    env_index: tuple[int, ...]  # in its setup's world
    trajectories: object  # sim.sampling.Trajectories
    description: str


class TuneResult(NamedTuple):
    values: dict  # tuned setting (host floats, TUNED keys)
    defaults: dict
    fit: Fit
    record: dict  # report.json
    table_markdown: str  # the exact Table I on the held-out data


def subset(trajectories, index) -> object:
    """The trajectories ``index`` of a ``sampling.Trajectories`` (same seed)."""
    index = np.asarray(index, np.int64)
    fields = ("env", "objects", "dwell", "speed", "waypoint", "robot_start")
    return trajectories._replace(**{f: np.asarray(getattr(trajectories, f))[index] for f in fields})


def generated_homes(seed: int, homes: int = GENERATED_HOMES) -> list:
    """The homes tuned on by default, ``[(environment, label)]``: generated with
    ``GENERATOR_SEED + seed``, named ``tune<seed>_<i>`` (never the built-in homes,
    which are the generator's seed 0)."""
    from dataclasses import replace

    from jaxplace.envs.generator import NUM_HOMES, TOTAL_OBJECTS, generate_homes

    s = GENERATOR_SEED + int(seed)
    per = TOTAL_OBJECTS / NUM_HOMES
    made = generate_homes(s, homes, max(int(round(per * homes)), 13 * homes))
    return [
        (replace(h, name=f"tune{s}_{i}"), f"<generated: envs.generator seed {s}, home {i}>") for i, h in enumerate(made)
    ]


def env_splits(su) -> tuple[Split, Split]:
    """Training and validation by environment of a ``pipeline.Setup``: the last third
    of the environments (at least one) validate, the others train."""
    names = [e.name for e in su.envs]
    n = len(names)
    n_val = max(1, n // 3)
    val_env = list(range(n - n_val, n))
    train_env = list(range(n - n_val))
    env = np.asarray(su.trajectories.env)
    out = []
    for name, idx in (("train", train_env), ("validation", val_env)):
        rows = np.flatnonzero(np.isin(env, idx))
        if rows.size == 0:
            raise InputError(
                f"the {name} split ({', '.join(names[i] for i in idx)}) has no trajectory: give at least as many "
                f"trajectories as environments ({n})",
                field="--trajectories",
            )
        out.append(
            Split(
                name,
                tuple(names[i] for i in idx),
                tuple(idx),
                subset(su.trajectories, rows),
                f"{rows.size} trajectories of {su.trajectory_source}",
            )
        )
    return out[0], out[1]


def order_splits(su) -> tuple[Split, Split]:
    """Recorded trajectories of one environment, split in time: by ``start`` where every
    trajectory has one (else in file order), the last third (at least one) validates."""
    n = int(np.asarray(su.trajectories.env).shape[0])
    if n < 2:
        raise InputError(f"{n} trajectory: tuning needs at least 2 (one split would be empty)", field="--trajectories")
    starts = tuple(su.starts) if su.starts else (None,) * n
    order = np.argsort(starts, kind="stable") if all(x is not None for x in starts) else np.arange(n)
    how = "by start time" if all(x is not None for x in starts) else "in file order"
    n_val = max(1, n // 3)
    env = np.asarray(su.trajectories.env)
    out = []
    for name, rows in (("train", np.sort(order[: n - n_val])), ("validation", np.sort(order[n - n_val :]))):
        idx = tuple(int(e) for e in np.unique(env[rows]))
        desc = f"{rows.size} of the {n} trajectories of {su.trajectory_source} ({name} split {how})"
        out.append(Split(name, tuple(su.envs[i].name for i in idx), idx, subset(su.trajectories, rows), desc))
    return out[0], out[1]


def week_splits(su, seed: int) -> tuple[Split, Split]:
    """Subject 1's first week replayed on the real home, split by day."""
    from jaxplace.datasets import mitlab
    from jaxplace.sim import sampling

    sp = su.protocol.sampling
    recorded = mitlab.recorded_trajectories(su.envs[0], sp.dwell_min, sp.dwell_max, week=1)
    days = sorted({r.start[:10] for r in recorded})
    n_train = max(1, min(len(days) - 1, int(round(TRAIN_DAYS * len(days)))))
    out = []
    for name, chosen in (("train", days[:n_train]), ("validation", days[n_train:])):
        recs = [r for r in recorded if r.start[:10] in chosen]
        if not recs:
            raise InputError(f"the {name} split of the first week is empty", field="--trajectories")
        trajs = sampling.replay(recs, su.envs, seed, sp, su.protocol.max_time, tables=su.tables)
        desc = (
            f"{len(recs)} recorded trajectories of the MIT activity recognition data (Munguia Tapia, Intille and "
            f"Larson, Pervasive 2004), subject 1, first week, days {chosen[0]}..{chosen[-1]} "
            f"(datasets.mitlab.recorded_trajectories(week=1)), replayed with seed {seed}"
        )
        out.append(Split(name, (su.envs[0].name,), (0,), trajs, desc))
    return out[0], out[1]


def _summary(result, names) -> dict:
    from jaxplace.evaluation.report import summarise
    from jaxplace.sim.metrics import METRICS

    per = {m: np.asarray(getattr(result.metrics, m)) for m in METRICS}
    return summarise(per, tuple(names), names[0])


def _objective_record(o) -> dict:
    return {k: float(np.asarray(v)) for k, v in o._asdict().items()}


def _check_config(config: TuneConfig):
    """The tuning and held-out environments, checked (``InputError`` before any work)."""
    from jaxplace import envs as builtin
    from jaxplace.evaluation import inputs

    if config.objective not in OBJECTIVES:
        raise InputError(
            f"unknown objective {config.objective!r} (known: {', '.join(OBJECTIVES)})", field="--objective"
        )
    spec = config.trajectories
    if spec == "real":
        if config.test_envs is not None:
            raise InputError("--trajectories real is tested on the same home's second week", field="--test-envs")
        envs, labels = inputs.environments("mitlab1" if config.envs is None else config.envs)
        return list(zip(envs, labels)), None
    if config.envs is None:
        if config.homes < 2:
            raise InputError(
                f"{config.homes} home: tuning needs at least 2 (one split would be empty)", field="--homes"
            )
        env_list = generated_homes(config.seed, config.homes)
    else:
        env_list = list(zip(*inputs.environments(config.envs)))
    recorded = not isinstance(spec, int)
    if recorded and config.envs is None:
        raise InputError(
            "recorded trajectories walk in given environments: give --envs with the file's environments",
            file=str(spec),
            field="--envs",
        )
    if not recorded and len(env_list) < 2:
        raise InputError(
            f"{len(env_list)} environment: tuning needs at least 2 (training and validation are split by "
            "environment; one split would be empty), or recorded trajectories (--trajectories FILE)",
            field="--envs",
        )
    if not recorded and int(spec) < len(env_list):
        raise InputError(
            f"{spec} trajectories for {len(env_list)} environments: a split would be empty", field="--trajectories"
        )
    if config.test_envs is None and not isinstance(config.test_trajectories, int):
        return env_list, env_list  # recorded test trajectories on the tuning homes
    if config.test_envs is None:
        used = {e.name for e, _ in env_list}
        held = [n for n in builtin.builtin_names() if n.startswith("home_") and n not in used]
        if not held:
            raise InputError("every built-in home is tuned on: give held-out homes", field="--test-envs")
        test_spec = ",".join(held)
    else:
        test_spec = config.test_envs
    test_envs, test_labels = inputs.environments(test_spec)
    clash = sorted({e.name for e in test_envs} & {e.name for e, _ in env_list})
    if clash and isinstance(config.test_trajectories, int):
        raise InputError(f"held-out homes are also tuned on: {', '.join(clash)}", field="--test-envs")
    return env_list, list(zip(test_envs, test_labels))


def tune(
    config: TuneConfig = TuneConfig(),
    *,
    progress: Callable[[int, float, float], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> TuneResult:
    """Tune, check with the exact closed loop, and report (nothing written). Raises
    ``InputError`` for bad input before anything is compiled. ``progress(step, train,
    validation)`` after each optimiser step; ``log(message)`` at each stage."""
    from jaxplace import __version__
    from jaxplace.base import devices
    from jaxplace.evaluation import inputs, pipeline
    from jaxplace.evaluation.report import table_markdown
    from jaxplace.evaluation.surrogate import (
        build_streams,
        candidate_count,
        exact_prediction_jit,
        inputs_of,
        objective,
        objective_jit,
    )

    say = log or (lambda msg: None)
    t0 = time.perf_counter()
    timing = {}
    env_list, test_list = _check_config(config)
    dynamics = inputs.dynamics(config.dynamics)
    try:
        mesh = devices.local_mesh(config.devices)
    except ValueError as e:
        raise InputError(str(e), field="--devices") from None
    seed = int(config.seed)
    real = config.trajectories == "real"
    # ---- environments, splits, worlds
    say("setting up the tuning environments")
    data = dict(training=config.train, interaction=config.interaction)
    su = pipeline.setup(env_list, config.trajectories, seed, **data)
    protocol = su.protocol
    if real:
        train, val = week_splits(su, seed)
    elif not isinstance(config.trajectories, int) and len(su.envs) == 1:
        train, val = order_splits(su)
    else:
        train, val = env_splits(su)
    if real:
        su_test = su
    else:
        say("setting up the held-out data")
        su_test = pipeline.setup(test_list, config.test_trajectories, seed, **data)
    test_trajs = su_test.trajectories
    timing["setup"] = round(time.perf_counter() - t0, 3)
    # ---- streams
    t1 = time.perf_counter()
    say("simulating the person along every trajectory")
    n_cand = candidate_count(su.world, su.model, range(len(su.envs)))
    lanes = config.lanes or (1 if jax.default_backend() == "cpu" else 16)
    ss = {
        sp.name: build_streams(
            protocol,
            su.world,
            su.model,
            sp.trajectories,
            seed,
            sp.env_index,
            num_candidates=n_cand,
            dims=config.dims,
            lanes=lanes,
            lane_multiple=mesh.size,
        )
        for sp in (train, val)
    }
    inp = {k: inputs_of(v, su.model, config.temps, config.surrogate, protocol.planner) for k, v in ss.items()}
    if mesh.size > 1:  # data parallel: each device plans its lanes, the mean over lanes is reduced across them
        inp = {
            k: v._replace(data=devices.shard(v.data, mesh), stream=devices.shard(v.stream, mesh))
            for k, v in inp.items()
        }
    timing["streams"] = round(time.perf_counter() - t1, 3)
    n_max = protocol.static.n_max
    kind = config.objective

    def loss(z, i):
        return objective(decode(z), i, kind=kind, n_max=n_max).loss

    # ---- fit
    say(f"tuning ({kind}, at most {config.fit.steps} steps)")
    defaults = default_values(float(su.envs[0].resolution))
    result = fit(loss, inp["train"], inp["validation"], encode(defaults), config.fit, progress)
    tuned = host_values(decode(result.best))
    timing["fit"] = round(result.seconds, 3)
    # ---- both objectives at both settings (and the exact planner's belief)
    objectives = {}
    for name, vals in (("default", defaults), ("tuned", tuned)):
        jv = {k: jnp.asarray(v, jnp.float32) for k, v in vals.items()}
        objectives[name] = {}
        for split in ("train", "validation"):
            o = _objective_record(objective_jit(jv, inp[split], kind="assistance", n_max=n_max))
            nll, top1, top3 = exact_prediction_jit(jv, inp[split], n_max=n_max)
            o["exact_belief"] = {"nll": float(nll), "top1": float(top1), "top3": float(top3)}
            objectives[name][split] = o
    # ---- exact closed loop
    t2 = time.perf_counter()
    say("exact closed loop on the validation split")
    exact_val = {}
    for name, vals in (("default", defaults), ("tuned", tuned)):
        r = exact_metrics(
            vals, protocol, su.world, su.model, val.trajectories, seed, chunk=config.chunk, dynamics=dynamics
        )
        exact_val[name] = mean_metrics(r)
    say("exact closed loop on the held-out data (Table I)")
    approaches = tuple(config.approaches)
    args = (su_test.protocol, su_test.world, su_test.model, test_trajs, seed)
    base_res = exact_metrics(defaults, *args, approaches, config.chunk, dynamics)
    tuned_res = exact_metrics(tuned, *args, ("jaxplace",), config.chunk, dynamics)
    merged = jax.tree_util.tree_map(
        lambda a, b: np.concatenate([b, a], axis=1) if np.ndim(a) == 2 else a, base_res, tuned_res
    )
    names = (TUNED_NAME, *approaches)
    summary = _summary(merged, names)
    timing["exact"] = round(time.perf_counter() - t2, 3)
    timing["total"] = round(time.perf_counter() - t0, 3)
    n_test = int(np.asarray(test_trajs.env).shape[0])
    meta = {"trajectories": n_test, "environments": len(su_test.envs), "seed": seed}
    md = (
        table_markdown(summary, names, TUNED_NAME, meta)
        .replace("# Table I (jaxplace evaluate)", "# Table I on held-out data (jaxplace tune)")
        .replace(f"| {TUNED_NAME} |", f"| {TUNED_LABEL} |")
        .replace(f"{TUNED_NAME} against each approach", f"{TUNED_LABEL} against each approach")
        .replace("| jaxplace (ours, paper's approach) |", "| jaxplace, SPEC parameters |")
    )
    moved = {
        k: {"default": defaults[k], "tuned": tuned[k], "ratio": tuned[k] / defaults[k] if defaults[k] else None}
        for k in TUNED
    }
    gen = f"envs.generator seed {GENERATOR_SEED + seed}"
    record = {
        "command": "jaxplace tune",
        "jaxplace_version": __version__,
        "jax_version": jax.__version__,
        "device": str(jax.devices()[0]),
        "objective": kind,
        "seed": seed,
        "seeds": {
            "tuning_environments": gen if config.envs is None and not real else "given (--envs)",
            "training_sequences": su.training_source,
            "interaction": su.interaction_given or f"learned from {su.interaction_source}",
            "tuning_trajectories": [train.description, val.description],
            "test_trajectories": su_test.trajectory_source,
            "heading_noise": f"jax.random.fold_in(PRNGKey({seed}), trajectory index within each split)",
        },
        "splits": {
            sp.name: {
                "environments": list(sp.envs),
                "trajectories": int(np.asarray(sp.trajectories.env).shape[0]),
                "calls": int(ss[sp.name].calls.sum()),
                "planner_updates": int(np.asarray(ss[sp.name].stream.active).sum()),
                "description": sp.description,
            }
            for sp in (train, val)
        },
        "test": {
            "environments": [e.name for e in su_test.envs],
            "trajectories": n_test,
            "description": su_test.trajectory_source,
        },
        "tuned_parameters": dict(TUNED),
        "defaults": defaults,
        "params": tuned,
        "moved": moved,
        "fit": {
            **config.fit._asdict(),
            "best_step": result.best_step,
            "steps_run": result.history.step[-1],
            "stopped_early": result.stopped_early,
            "seconds": round(result.seconds, 3),
            "first_step_seconds": round(result.compile_seconds, 3),
            "optimizer": "optax.chain(clip_by_global_norm(clip), "
            "adam(warmup_cosine_decay_schedule(0, learning_rate, warmup, steps)))",
        },
        "temperatures": config.temps._asdict(),
        "surrogate_settings": config.surrogate._asdict(),
        "embedding": {n: [e._asdict() for e in v.embedding] for n, v in ss.items()},
        "candidates_padded": n_cand,
        "lanes": lanes,
        "devices": devices.describe(mesh),
        "dynamics": config.dynamics,
        "settings": protocol.to_dict(),
        "objectives": objectives,
        "exact": {"validation": exact_val, "test": {"approaches": list(names), "summary": summary}},
        "timing_s": timing,
    }
    return TuneResult(tuned, defaults, result, record, md)


def params_json(values: dict) -> str:
    """``params.json``: the tuned parameters under the keys of a scenario's ``params``."""
    import json

    return json.dumps({k: float(values[k]) for k in TUNED}, indent=1, allow_nan=False) + "\n"


def history_csv(h: History) -> str:
    """``history.csv``: step, training and validation objective, seconds since the start."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["step", "train", "validation", "seconds"])
    for step, tr, va, sec in zip(h.step, h.train, h.validation, h.seconds):
        w.writerow([step] + ["" if not math.isfinite(x) else repr(float(x)) for x in (tr, va)] + [f"{sec:.3f}"])
    return buf.getvalue()


#: The files ``jaxplace tune`` writes.
OUTPUT_FILES = ("params.json", "history.csv", "loss.png", "report.json")


def output_files(res: TuneResult, loss_png: bytes) -> dict[str, str | bytes]:
    """The contents of every file ``jaxplace tune`` writes (``loss_png``: the figure)."""
    import json

    from jaxplace.evaluation.report import json_safe

    report = json_safe({**res.record, "table1_markdown": res.table_markdown})
    return {
        "params.json": params_json(res.values),
        "history.csv": history_csv(res.fit.history),
        "loss.png": loss_png,
        "report.json": json.dumps(report, indent=1, allow_nan=False) + "\n",
    }


__all__ = [
    "DEFAULT_STEPS",
    "DEFAULT_TEST_TRAJECTORIES",
    "DEFAULT_TRAJECTORIES",
    "OBJECTIVES",
    "OUTPUT_FILES",
    "RANDOM_BOX",
    "TUNED",
    "TUNED_NAME",
    "Fit",
    "FitSettings",
    "History",
    "Split",
    "TuneConfig",
    "TuneResult",
    "decode",
    "default_values",
    "encode",
    "env_splits",
    "exact_metrics",
    "fit",
    "generated_homes",
    "history_csv",
    "host_values",
    "mean_metrics",
    "output_files",
    "params_json",
    "protocol_with",
    "random_values",
    "order_splits",
    "subset",
    "tune",
    "week_splits",
    "world_with_eps_d",
]
