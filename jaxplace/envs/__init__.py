"""Built-in environments shipped with the package (``jaxplace/envs/data/*.json``).

Every JSON file in ``data/`` that holds an environment (a ``"map"`` or
``"map_file"`` key) is a built-in environment named by its file stem; other JSON
files there (for example ``demo_routines.json``) are data, not environments.
Files are read through ``importlib.resources``, so this works from an installed
package as well as from a checkout.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

from jaxplace.base.errors import InputError, Where
from jaxplace.formats.environment import Environment, parse_environment

DEFAULT = "apartment"


def _data_dir():
    return resources.files("jaxplace.envs").joinpath("data")


def data_file(name: str):
    """A ``Traversable`` for a file in the package's ``envs/data`` folder."""
    return _data_dir().joinpath(name)


def read_data_json(name: str) -> object:
    """The JSON content of ``envs/data/<name>``."""
    return json.loads(data_file(name).read_text(encoding="utf-8"))


@cache
def builtin_names() -> tuple[str, ...]:
    """Names (file stems) of the built-in environments, sorted."""
    names = []
    for f in _data_dir().iterdir():
        if not f.name.endswith(".json"):
            continue
        obj = json.loads(f.read_text(encoding="utf-8"))
        if isinstance(obj, dict) and ("map" in obj or "map_file" in obj):
            names.append(f.name[: -len(".json")])
    return tuple(sorted(names))


def load_builtin(name: str) -> Environment:
    """A built-in environment by name; ``InputError`` listing the known names if unknown."""
    names = builtin_names()
    if name not in names:
        raise InputError(f"unknown built-in environment {name!r} (available: {', '.join(names)})")
    obj = read_data_json(f"{name}.json")
    where = Where(file=f"<built-in {name}>")
    if isinstance(obj, dict) and isinstance(obj.get("map_file"), str):  # a map file beside the JSON
        with resources.as_file(data_file(obj["map_file"])) as map_path:
            return parse_environment(dict(obj, map_file=str(map_path)), where, map_path.parent, name=name)
    return parse_environment(obj, where, None, name=name)


def default_environment() -> Environment:
    """The default apartment used by ``jaxplace demo`` and the quickstart notebook."""
    return load_builtin(DEFAULT)


__all__ = ["DEFAULT", "builtin_names", "data_file", "default_environment", "load_builtin", "read_data_json"]
