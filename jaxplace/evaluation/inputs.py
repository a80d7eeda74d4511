"""Checked inputs of an evaluation: environments, approaches, ``--set`` settings,
and the data: test trajectories, training sequences and the interaction model.

Every check raises ``errors.InputError`` naming the file (or flag) and the field,
before anything is compiled or simulated.

``data(trajectories, train, interaction, envs, protocol, seed)`` resolves
``--trajectories N|real|FILE``, ``--train FILE|NAME`` and ``--interaction
FILE|NAME`` into what ``pipeline.setup`` takes (``Data``); any command that
evaluates (``evaluate``, tuning) resolves its data through it:

* ``--trajectories``: a count to sample; ``real``: the MIT activity data, subject 1's
  second week (``datasets.mitlab.trajectory_file``, dwells clipped to ``[dwell_min,
  dwell_max]``), read by the same parser as a user's file; or a trajectory file
  (``formats.trajectories``);
* ``--train``: the sequences ``I`` and the Q-learning baseline learn from: a
  trajectory file (its objects' classes, ``formats.trajectories.class_sequences``)
  or a name of ``INTERACTIONS`` (default ``mitlab1`` with ``real`` trajectories,
  else ``generated``);
* ``--interaction``: a file holding a 17x17 ``I`` (the ``interaction_model`` object
  of scenario files, ``formats.scenario.parse_interaction_model``) used instead of
  learning it, or a name of ``INTERACTIONS`` (the same as ``--train NAME``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxplace.base import grid
from jaxplace.base.errors import InputError, Where
from jaxplace.formats import next_model as next_model_mod
from jaxplace.formats.environment import Environment, load_environment, waypoints_of
from jaxplace.formats.next_model import ModelFile
from jaxplace.formats.trajectories import Recorded, check_start
from jaxplace.sim import settings as settings_mod
from jaxplace.sim.policies import APPROACHES, POLICIES
from jaxplace.sim.settings import Protocol


def approaches(text: str | None) -> tuple[str, ...]:
    """``--approaches A,B,..`` (default: every built-in approach, Table I order)."""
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


def dynamics(name: str | None):
    """``--dynamics NAME``: a robot dynamics backend of ``sim.dynamics.BACKENDS``
    (default ``kinematic``), loaded (``mjx`` imports MuJoCo only here)."""
    from jaxplace.sim.dynamics import BACKENDS

    name = "kinematic" if name is None else name.strip()
    if name not in BACKENDS:
        raise InputError(f"unknown dynamics {name!r} (known: {', '.join(BACKENDS)})", field="--dynamics")
    try:
        return BACKENDS[name]
    except ImportError as e:
        raise InputError(f"the {name!r} dynamics cannot be loaded: {e}", field="--dynamics") from None


def overrides(items: list[str], keys=None) -> dict:
    """``--set KEY=VALUE`` items as ``{key: value}``, each key one of ``keys``
    (default: the closed loop's ``settings.SETTINGS``) and each value of its kind and
    range (``base.settings``)."""
    keys = tuple(settings_mod.SETTINGS) if keys is None else tuple(keys)
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or key not in keys:
            raise InputError(f"expected KEY=VALUE with KEY one of {', '.join(keys)}, got {item!r}", field="--set")
        try:
            out[key] = settings_mod.parse_value(key, text)
        except ValueError as e:
            raise InputError(str(e).partition(": ")[2], field=f"--set {key}") from None
    return out


def params_file(path) -> dict:
    """A parameters file for ``--params`` (``formats.scenario.load_params_file``: every
    key a setting of a scenario's ``params``, every value within its range) as
    ``{key: value}``; ``InputError`` naming the file and the key otherwise."""
    from jaxplace.formats.scenario import load_params_file

    return load_params_file(path)


#: A next-object model as used (``formats.next_model.ModelFile``).
NextModelFile = ModelFile


def params_with_model(path) -> tuple[dict, ModelFile | None]:
    """``params_file``'s values and the next-object model its ``next_model`` key names
    (``jaxplace tune --next``), read and checked; ``None`` without one."""
    from jaxplace.formats.scenario import load_params_with_model

    values, model_path = load_params_with_model(path)
    return values, None if model_path is None else next_model_mod.read(model_path)


def next_model(spec, flag: str = "--next-model") -> ModelFile | None:
    """A next-object model (docs/next-object.md) as a ``ModelFile``: the path of a
    model file (``--next-model FILE``), a ``ModelFile`` (``formats.next_model.read``)
    or a ``NextObject`` built in Python (its home's ``K`` objects); ``None`` for none."""
    from jaxplace.core.next_object import NextObject

    if spec is None or isinstance(spec, ModelFile):
        return spec
    if isinstance(spec, NextObject):
        return next_model_mod.given(spec)
    if isinstance(spec, (str, Path)):
        return next_model_mod.read(_path(spec, flag, "not a next-object model file"))
    raise InputError(
        f"must be a model file's path, a formats.next_model.ModelFile or a NextObject, got {type(spec).__name__}",
        field=flag,
    )


def check_next_model(f: ModelFile, envs: Sequence[Environment]) -> None:
    """``InputError`` naming every environment of a run that is not the model's home
    (``formats.next_model.check_homes``)."""
    next_model_mod.check_homes(f, list(envs), Where(file=f.source))


def next_model_for(f: ModelFile, envs: list[Environment], num_objects: int):
    """The model of ``f`` for the environments of a run (padded to the world's
    objects), which must each be the model's home (``check_next_model``)."""
    from jaxplace.core.next_object import pad

    check_next_model(f, envs)
    return pad(f.model, num_objects)


def protocol(
    values: dict | None = None, envs: list[Environment] | None = None, base: Protocol = Protocol()
) -> Protocol:
    """A checked ``settings.Protocol`` (``InputError`` naming the ``--set`` key)."""
    r = min((e.resolution for e in envs), default=0.25) if envs else 0.25
    for key in ("lookahead", "snap_radius"):
        if envs and (values or {}).get(key) is not None:
            e = min(envs, key=lambda e: e.resolution * math.hypot(*e.shape))
            diagonal = e.resolution * math.hypot(*e.shape)
            if values[key] > diagonal:
                raise InputError(
                    f"must be at most the diagonal of the smallest map ({e.name!r}: {diagonal:.6g} m), "
                    f"got {values[key]:g}",
                    field=f"--set {key}",
                )
    try:
        return settings_mod.protocol(values, resolution=r, base=base)
    except ValueError as e:
        key, _, msg = str(e).partition(": ")
        raise InputError(msg, field=f"--set {key}") from None


def load_envs(spec: str | None) -> list[tuple[Environment, str]]:
    """``[(environment, label)]`` from ``--envs``: a folder of environment files,
    comma-separated built-in names or files, or (default) the built-in homes."""
    from jaxplace import envs as builtin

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
    out = []
    for item in items:
        path = Path(item)
        if item.endswith(".json") or path.exists():
            if not path.exists():
                raise InputError("no such environment file", file=item, field="--envs")
            out.append((load_environment(path), str(path)))
        else:
            if item not in builtin.builtin_names():
                raise InputError(
                    f"not a file, and no built-in environment of that name (built-in: {', '.join(builtin.builtin_names())})",
                    file=item,
                    field="--envs",
                )
            out.append((builtin.load_builtin(item), f"<built-in {item}>"))
    names = [e.name for e, _ in out]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise InputError(f"two environments are named {n!r}; names must be unique", file=out[i][1], field="name")
    return out


def check_env(env: Environment, label: str) -> None:
    """What the evaluation needs beyond a valid environment file: at least 2
    objects, all mutually reachable, and every waypoint reachable from them."""
    if env.num_objects < 2:
        raise InputError(
            f"{env.num_objects} object(s): a trajectory needs at least 2 objects", file=label, field="objects"
        )
    comp = grid.component_of(env.free, env.obj_cell[0])
    r0, c0 = (int(x) for x in env.obj_cell[0])
    for i, (r, c) in enumerate(env.obj_cell):
        if not comp[r, c]:
            raise InputError(
                f"object {i} at [{r}, {c}] cannot be reached from object 0 at [{r0}, {c0}]",
                file=label,
                field=f"objects[{i}].cell",
            )
    for i, (r, c) in enumerate(waypoints_of(env)):
        if not comp[r, c]:
            raise InputError(
                f"waypoint {i} at [{r}, {c}] cannot be reached from the objects", file=label, field=f"waypoints[{i}]"
            )


def environments(spec) -> tuple[list[Environment], list[str]]:
    """Environments and labels from ``--envs`` or a list of ``Environment``s, checked."""
    if spec is None or isinstance(spec, str):
        loaded = load_envs(spec)
    else:
        loaded = [(e, f"<environment {e.name}>") if isinstance(e, Environment) else tuple(e) for e in spec]
        if not loaded:
            raise InputError("no environment given", field="--envs")
    for env, label in loaded:
        check_env(env, label)
    check_tables(loaded)
    return [e for e, _ in loaded], [lab for _, lab in loaded]


#: Most free cells of one environment: the closed loop keeps the distances between
#: every pair of free cells (float32), 16 GiB at this size.
MAX_FREE_CELLS = 65_536


def check_tables(loaded: Sequence[tuple[Environment, str]]) -> None:
    """Refuse, before anything is allocated, environments whose distance tables (all
    pairs of free cells, each environment padded to the largest: ``sim.world``) exceed
    ``MAX_FREE_CELLS`` or half the free memory; the error names the largest map."""
    from jaxplace.formats.memory import available_bytes, gib

    counts = [int(np.count_nonzero(e.free)) for e, _ in loaded]
    i = int(np.argmax(counts))
    f, label = counts[i], loaded[i][1]
    if f > MAX_FREE_CELLS:
        raise InputError(
            f"{f:,} free cells: at most {MAX_FREE_CELLS:,} (the closed loop keeps the distance between every "
            "pair of free cells); use a coarser resolution or a smaller map",
            file=label,
            field="map",
        )
    need, free = len(loaded) * f * f * 4, available_bytes()
    if free is not None and need > free // 2:
        raise InputError(
            f"{len(loaded)} environment(s) of up to {f:,} free cells need about {gib(need)} of distance tables "
            f"(every pair of free cells), more than half of the {gib(free)} available; use coarser or fewer maps",
            file=label,
            field="map",
        )


def interaction_matrix(value, where: str = "--interaction") -> np.ndarray:
    """A user-given ``I`` (17x17, rows summing to 1), checked."""
    from jaxplace.core.interaction import check_interaction

    try:
        return check_interaction(value)
    except ValueError as e:
        raise InputError(str(e), field=where) from None


# --------------------------------------------------------------------------- data

#: Named sources of training sequences (``--train``, ``--interaction``).
INTERACTIONS = ("generated", "mitlab1")


class Recordings(NamedTuple):
    """Recorded test trajectories and where they came from."""

    trajectories: tuple  # formats.trajectories.Recorded
    source: str  # a description (a file, a dataset)
    training: str = "generated"  # the training sequences that go with them by default


class Training(NamedTuple):
    """The class sequences ``I`` and the Q-learning baseline learn from."""

    sequences: list  # lists of class names
    source: str  # a description
    name: str  # "generated", "mitlab1", "training file" or "sequences" (given by the caller)


class Interaction(NamedTuple):
    """A given interaction model ``I`` (instead of learning it)."""

    matrix: np.ndarray  # float64 [17, 17]
    source: str  # "given" (by the caller) or "matrix file PATH"


class Data(NamedTuple):
    """What ``pipeline.setup`` takes besides the environments and settings."""

    trajectories: int | Recordings  # how many to sample, or recorded ones
    training: Training
    interaction: Interaction | None  # None: learned from ``training``


def _path(spec, flag: str, what: str) -> Path:
    p = Path(spec)
    try:
        is_file, is_dir = p.is_file(), p.is_dir()
    except (OSError, ValueError) as e:  # a name too long, a NUL byte
        raise InputError(f"{what}: {getattr(e, 'strerror', None) or e}", file=str(spec)[:80], field=flag) from None
    if not is_file:
        raise InputError(f"{what}: {'it is a folder' if is_dir else 'no such file'}", file=str(spec)[:80], field=flag)
    return p


def recordings(spec, envs: Sequence[Environment], protocol: Protocol) -> Recordings:
    """``--trajectories real|FILE`` (module doc) as ``Recordings`` on ``envs``; a
    ``Recordings`` or a list of ``Recorded`` is returned checked against ``envs``."""
    from jaxplace.formats.trajectories import load_trajectories, parse_trajectories

    if isinstance(spec, Recordings):
        check_recorded(spec.trajectories, envs, spec.source)
        return spec
    if not isinstance(spec, (str, Path)):
        rec = tuple(spec)
        check_recorded(rec, envs, "<recorded trajectories>")
        return Recordings(rec, f"{len(rec)} recorded trajectories given by the caller")
    if spec == "real":
        from jaxplace.datasets import mitlab

        s = protocol.sampling
        label = mitlab.TRAJECTORY_LABEL.format(week=2)
        try:
            rec = parse_trajectories(mitlab.trajectory_file(None, 2, s.dwell_min, s.dwell_max), envs, Where(file=label))
        except InputError as e:
            if not (e.field or "").endswith(".environment"):
                raise
            raise InputError(
                f"{e.message}; --trajectories real replays subject 1 on the built-in mitlab1: give --envs mitlab1",
                file=e.file,
                field=e.field,
            ) from None
        return Recordings(
            tuple(rec),
            f"MIT activity recognition data (Munguia Tapia, Intille and Larson, Pervasive 2004), subject 1, "
            f"second week (datasets.mitlab.trajectory_file, dwells clipped to "
            f"[dwell_min, dwell_max] = [{s.dwell_min:g}, {s.dwell_max:g}] s)",
            "mitlab1",
        )
    path = _path(spec, "--trajectories", "not a count, 'real' or a trajectory file")
    return Recordings(tuple(load_trajectories(path, envs)), f"trajectory file {str(path)!r}")


def check_recorded(recorded, envs: Sequence[Environment], label: str) -> None:
    """Recorded trajectories given in Python: environment and object indices in range,
    at least 2 objects, one finite dwell >= 0 per object."""
    for i, r in enumerate(recorded):
        where = f"trajectories[{i}]"
        if not isinstance(r, Recorded):
            raise InputError(
                f"must be a formats.trajectories.Recorded, got {type(r).__name__}", file=label, field=where
            )
        if not 0 <= r.env < len(envs):
            raise InputError(f"environment index {r.env} out of range ({len(envs)} given)", file=label, field=where)
        k = envs[r.env].num_objects
        if len(r.objects) < 2 or len(r.dwell) != len(r.objects):
            raise InputError("needs at least 2 objects and one dwell per object", file=label, field=where)
        if any(not 0 <= o < k for o in r.objects):
            raise InputError(f"an object index is out of range (environment has {k})", file=label, field=where)
        if not all(np.isfinite(d) and d >= 0 for d in r.dwell):
            raise InputError("every dwell must be finite and >= 0", file=label, field=where)
        if r.start is not None:
            check_start(r.start, Where(file=label, field=f"{where}.start"))


def training(spec, envs: Sequence[Environment], seed: int, flag: str = "--train") -> Training:
    """``--train FILE|NAME`` (module doc) as ``Training``; class sequences (lists of
    class names) are taken as given."""
    from jaxplace.formats.trajectories import class_sequences, load_trajectories

    if isinstance(spec, Training):
        return spec
    if spec is None or spec in INTERACTIONS:
        return named_training(spec or "generated", seed)
    if not isinstance(spec, (str, Path)):
        return Training([list(s) for s in spec], "given by the caller", "sequences")
    path = _path(spec, flag, f"not a training file or one of {', '.join(INTERACTIONS)}")
    seqs = class_sequences(load_trajectories(path, envs), envs)
    return Training(seqs, f"the classes of trajectory file {str(path)!r}", "training file")


def named_training(name: str, seed: int) -> Training:
    """The training sequences of a name of ``INTERACTIONS``."""
    if name == "mitlab1":
        from jaxplace.datasets import mitlab

        return Training(mitlab.training_sequences(), "MIT activity recognition data (Munguia Tapia, Intille and Larson, "
                        "Pervasive 2004), subject 1, first week (datasets.mitlab)", "mitlab1")
    if name == "generated":
        from jaxplace.sim.routines import training_sequences

        return Training(
            training_sequences(seed), f"routines.training_sequences({seed}) (stream 'training')", "generated"
        )
    raise InputError(f"unknown training sequences {name!r} (known: {', '.join(INTERACTIONS)})", field="--train")


def interaction_file(path) -> np.ndarray:
    """A file holding ``I`` as the ``interaction_model`` object of scenario files
    (``{"classes": [17 names], "matrix": [17 rows of 17]}``), checked."""
    from jaxplace.formats.jsonio import read_json
    from jaxplace.formats.scenario import parse_interaction_model

    return parse_interaction_model(read_json(path), Where(file=str(path)))


def data(
    trajectories,
    train=None,
    interaction=None,
    envs: Sequence[Environment] = (),
    protocol: Protocol = Protocol(),
    seed: int = 0,
) -> Data:
    """``--trajectories``, ``--train`` and ``--interaction`` (module doc) resolved and
    checked against ``envs``. ``trajectories``: a count, ``"real"``, a path, a
    ``Recordings`` or a list of ``Recorded``; ``train``: a path, a name, a
    ``Training`` or class sequences; ``interaction``: a path, a name, an
    ``Interaction`` or a 17x17 matrix."""
    if isinstance(trajectories, (int, np.integer)) and not isinstance(trajectories, bool):
        if trajectories < 1:
            raise InputError(f"must be at least 1, got {trajectories}", field="--trajectories")
        trajs = int(trajectories)
    else:
        trajs = recordings(trajectories, envs, protocol)
    given = None
    if isinstance(interaction, Interaction):
        given = interaction
    elif isinstance(interaction, str) and interaction in INTERACTIONS:
        if train is not None:
            raise InputError(
                f"{interaction!r} names training sequences, as --train does: give one of them", field="--interaction"
            )
        train = interaction
    elif isinstance(interaction, (str, Path)):
        path = _path(interaction, "--interaction", f"not an interaction file or one of {', '.join(INTERACTIONS)}")
        given = Interaction(interaction_file(path), f"matrix file {str(path)!r}")
    elif interaction is not None:
        given = Interaction(interaction_matrix(interaction), "given")
    if train is None and isinstance(trajs, Recordings):
        train = trajs.training
    return Data(trajs, training(train, envs, seed), given)


#: Host memory an evaluation keeps per trajectory and approach (metrics, the CSV row),
#: and per trajectory (its padded arrays, sampling), in bytes: a generous estimate.
BYTES_PER_RESULT, BYTES_PER_TRAJECTORY = 1024, 1024


def check_work(trajectories, approaches_: tuple[str, ...]) -> None:
    """Refuse (``InputError`` naming ``--trajectories``) a number of trajectories whose
    results would not fit the machine's memory, before anything is allocated."""
    from jaxplace.formats.memory import available_bytes, gib

    if not isinstance(trajectories, int):
        return
    need = trajectories * (BYTES_PER_TRAJECTORY + BYTES_PER_RESULT * len(approaches_))
    free = available_bytes()
    if free is not None and need > free // 2:
        raise InputError(
            f"{trajectories:,} trajectories x {len(approaches_)} approaches need about {gib(need)} of memory, "
            f"more than half of the {gib(free)} available; give fewer",
            field="--trajectories",
        )


__all__ = [
    "MAX_FREE_CELLS",
    "Data",
    "INTERACTIONS",
    "Interaction",
    "Recordings",
    "Training",
    "approaches",
    "check_env",
    "check_tables",
    "check_recorded",
    "check_work",
    "data",
    "environments",
    "interaction_file",
    "interaction_matrix",
    "load_envs",
    "named_training",
    "overrides",
    "params_file",
    "params_with_model",
    "check_next_model",
    "next_model",
    "next_model_for",
    "NextModelFile",
    "protocol",
    "recordings",
    "training",
]
