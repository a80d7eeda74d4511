"""Checked inputs of an evaluation: environments, approaches and ``--set`` settings.

Every check raises ``errors.InputError`` naming the file (or flag) and the field,
before anything is compiled or simulated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxplace import grid
from jaxplace.errors import InputError
from jaxplace.formats.environment import Environment, load_environment, waypoints_of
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


def overrides(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items as ``{key: value}``, each key a ``settings.SETTINGS``
    key and each value of its kind and range."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or key not in settings_mod.SETTINGS:
            raise InputError(
                f"expected KEY=VALUE with KEY one of {', '.join(settings_mod.SETTINGS)}, got {item!r}", field="--set"
            )
        try:
            out[key] = settings_mod.parse_value(key, text)
        except ValueError as e:
            raise InputError(str(e).partition(": ")[2], field=f"--set {key}") from None
    return out


def params_file(path) -> dict:
    """A parameters file for ``--params`` (``formats.scenario.load_params_file``) as
    ``settings.SETTINGS`` values, each checked against its setting's range
    (``InputError`` naming the file and the key)."""
    from jaxplace.formats.scenario import load_params_file

    values = load_params_file(path)
    for key, value in values.items():
        try:
            settings_mod.check_value(key, value)
        except ValueError as e:
            raise InputError(str(e).partition(": ")[2], file=str(path), field=key) from None
    return values


def protocol(
    values: dict | None = None, envs: list[Environment] | None = None, base: Protocol = Protocol()
) -> Protocol:
    """A checked ``settings.Protocol`` (``InputError`` naming the ``--set`` key)."""
    r = min((e.resolution for e in envs), default=0.25) if envs else 0.25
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
    return [e for e, _ in loaded], [lab for _, lab in loaded]


def interaction_matrix(value, where: str = "--interaction") -> np.ndarray:
    """A user-given ``I`` (17x17, rows summing to 1), checked."""
    from jaxplace.interaction import check_interaction

    try:
        return check_interaction(value)
    except ValueError as e:
        raise InputError(str(e), field=where) from None


__all__ = [
    "approaches",
    "check_env",
    "environments",
    "interaction_matrix",
    "load_envs",
    "overrides",
    "params_file",
    "protocol",
]
