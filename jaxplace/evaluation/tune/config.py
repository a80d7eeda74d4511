"""What a tuning run is given (``TuneConfig``, checked by ``check_config``) and its
splits of the data (``env_splits``, ``order_splits``, ``week_splits``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxplace.base.errors import InputError
from jaxplace.core.params import Temperatures
from jaxplace.evaluation.surrogate import OBJECTIVES, AssistanceSettings
from jaxplace.evaluation.tune.fit import FitSettings
from jaxplace.sim.policies import APPROACHES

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

#: Bounds of a tuning run, checked before any work (``check_work``): optimiser steps,
#: generated homes, and the memory of a generated home's tables (its all-pairs
#: distances between free cells: at most ``generator.AREA_RANGE[1]`` m^2 of floor).
MAX_STEPS = 100_000
MAX_HOMES = 10_000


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
    next: str = "none"  # the object-level next-object model (NEXT_METHODS): none (SPEC's T), counted, predicted, decision, best
    next_strength: float = 5.0  # pseudo-count of the counted model's backoff to SPEC's class-level rows
    next_penalty: float = 0.01  # predicted, decision: weight of the mean squared logit distance to the counted model
    train_days: int | None = None  # real: the last N of the first week's training days (validation unchanged); None: all


class Split(NamedTuple):
    """The trajectories of one split and where they come from."""

    name: str
    envs: tuple[str, ...]
    env_index: tuple[int, ...]  # in its setup's world
    trajectories: object  # sim.sampling.Trajectories
    description: str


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

    from jaxplace.envs.generator import CORE_CLASSES, NUM_HOMES, RARE_CLASSES, TOTAL_OBJECTS, generate_homes

    s = GENERATOR_SEED + int(seed)
    per = TOTAL_OBJECTS / NUM_HOMES
    # as many objects per home as the built-in ones have, and enough for every class
    # to appear (each home has the core classes, the rare ones once over all homes)
    least = homes * len(CORE_CLASSES) + len(RARE_CLASSES)
    made = generate_homes(s, homes, max(int(round(per * homes)), 13 * homes, least))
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


def week_splits(su, seed: int, train_days: int | None = None) -> tuple[Split, Split]:
    """Subject 1's first week replayed on the real home, split by day: the first
    ``TRAIN_DAYS`` of the days train, the others validate; ``train_days``: train on
    only the last ``train_days`` of the training days (the ones right before the
    validation days, which stay the same), to see what fewer days give."""
    from jaxplace.datasets import mitlab
    from jaxplace.sim import sampling

    sp = su.protocol.sampling
    recorded = mitlab.recorded_trajectories(su.envs[0], sp.dwell_min, sp.dwell_max, week=1)
    days = sorted({r.start[:10] for r in recorded})
    n_train = max(1, min(len(days) - 1, int(round(TRAIN_DAYS * len(days)))))
    first = 0
    if train_days is not None:
        if not 1 <= int(train_days) <= n_train:
            raise InputError(f"{train_days} training days: between 1 and {n_train} (the first week's)", field="--train-days")
        first = n_train - int(train_days)
    out = []
    for name, chosen in (("train", days[first:n_train]), ("validation", days[n_train:])):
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


def home_bytes() -> int:
    """Memory of the tables of one generated home (bytes): its all-pairs distances, float32."""
    from jaxplace.envs import generator

    cells = generator.AREA_RANGE[1] / generator.RESOLUTION**2
    return int(cells * cells * 4)


def check_work(config: TuneConfig) -> None:
    """Refuse (``InputError`` naming the flag, with the figure and the limit) a run
    whose size would take days or more memory than the machine has, before anything
    is generated or allocated."""
    from jaxplace.base.settings import MAX_TRAJECTORIES
    from jaxplace.evaluation import inputs
    from jaxplace.formats.memory import available_bytes, gib

    if config.fit.steps > MAX_STEPS:
        raise InputError(f"{config.fit.steps:,} optimiser steps: at most {MAX_STEPS:,}", field="--steps")
    if config.envs is None and config.trajectories != "real":
        if config.homes > MAX_HOMES:
            raise InputError(f"{config.homes:,} generated homes: at most {MAX_HOMES:,}", field="--homes")
        need, free = config.homes * home_bytes(), available_bytes()
        if free is not None and need > free // 2:
            raise InputError(
                f"{config.homes:,} generated homes need about {gib(need)} of distance tables, more than half "
                f"of the {gib(free)} available; give fewer",
                field="--homes",
            )
    for flag, n in (("--trajectories", config.trajectories), ("--test-trajectories", config.test_trajectories)):
        if isinstance(n, int) and n > MAX_TRAJECTORIES:
            raise InputError(f"{n:,} trajectories: at most {MAX_TRAJECTORIES:,}", field=flag)
        try:
            inputs.check_work(n, tuple(config.approaches))
        except InputError as e:
            raise InputError(e.message, field=flag) from None


#: How ``tune`` fits the object-level next-object model (docs/next-object.md):
#: ``none`` keeps SPEC's class-level ``T``; ``counted`` counts the training split's
#: transitions (backoff to SPEC's rows) and tunes the eight parameters with it;
#: ``predicted`` fits the counted model's terms by gradient on the log-likelihood of
#: the training split's next objects (``tune.predict``) and then tunes the eight
#: parameters with it; ``decision`` fits its residual jointly with them on the
#: assistance objective, from the counted model and drawn towards it; ``best`` fits
#: the four and keeps the one with the lowest exact objective on the validation days.
NEXT_METHODS = ("none", "counted", "predicted", "decision", "best")


def check_config(config: TuneConfig):
    """The tuning and held-out environments, checked (``InputError`` before any work)."""
    from jaxplace import envs as builtin
    from jaxplace.evaluation import inputs

    check_work(config)
    if config.next not in NEXT_METHODS:
        raise InputError(f"unknown method {config.next!r} (known: {', '.join(NEXT_METHODS)})", field="--next")
    if config.next != "none" and config.trajectories != "real":
        raise InputError(
            "an object-level model belongs to its home: it is fitted and tested on one home's own days, "
            "--trajectories real (the MIT home's first and second week)",
            field="--next",
        )
    if config.train_days is not None and config.trajectories != "real":
        raise InputError("training days are the MIT home's (--trajectories real)", field="--train-days")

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


__all__ = ["DEFAULT_STEPS", "DEFAULT_TEST_TRAJECTORIES", "DEFAULT_TRAJECTORIES", "GENERATED_HOMES", "GENERATOR_SEED", "NEXT_METHODS", "TRAIN_DAYS", "MAX_STEPS", "MAX_HOMES", "Split", "TuneConfig", "check_config", "check_work", "home_bytes", "env_splits", "generated_homes", "order_splits", "subset", "week_splits"]
