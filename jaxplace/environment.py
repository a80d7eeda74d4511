"""Environments: a map, its resolution and its objects, as files and as arrays.

File format (JSON), shared by environment files and scenario files::

    {
      "name": "apartment",               # optional
      "resolution": 0.25,                # metres per cell, > 0
      "map": ["#####", "#...#", ...],    # rows: '#' blocked, '.' free
      # or "map_file": "plan.map"        # relative to the JSON file; a text file of
      #                                    '#'/'.' rows, or a MovingAI .map
      "objects": [{"class": "bed", "cell": [row, col], "name": "bed 1"}, ...]
    }

Everything here is host-side numpy; ``to_scene`` / ``stack_scenes`` turn
environments into the padded device arrays the planner takes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxplace.errors import InputError, Where
from jaxplace.interaction import CLASS_INDEX, CLASSES

MOVINGAI_PASSABLE = set(".GS")
MOVINGAI_BLOCKED = set("@OTW")


@dataclass(frozen=True)
class Environment:
    """One map with objects (host arrays)."""

    free: np.ndarray  # bool [H, W]
    resolution: float  # m per cell
    obj_cell: np.ndarray  # int32 [K, 2]
    obj_class: np.ndarray  # int32 [K]
    name: str = "environment"
    obj_name: tuple[str, ...] = field(default=())

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.free.shape)

    @property
    def num_objects(self) -> int:
        return int(self.obj_class.shape[0])

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "resolution": self.resolution,
            "map": ["".join("." if f else "#" for f in row) for row in self.free],
            "objects": [
                {"class": CLASSES[int(c)], "cell": [int(r), int(q)], **({"name": n} if n else {})}
                for (r, q), c, n in zip(self.obj_cell, self.obj_class, self.obj_name or [""] * self.num_objects)
            ],
        }


# --------------------------------------------------------------------------- parsing


def _number(x, where: Where, *, positive: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise where.error(f"must be a number, got {json.dumps(x)}")
    x = float(x)
    if not math.isfinite(x):
        raise where.error(f"must be finite, got {x}")
    if positive and x <= 0:
        raise where.error(f"must be > 0, got {x}")
    return x


def parse_rows(rows, where: Where) -> np.ndarray:
    """Map rows of '#' (blocked) and '.' (free) -> bool [H, W]."""
    if not isinstance(rows, list) or not rows:
        raise where.error("must be a non-empty list of strings")
    width = None
    out = []
    for i, row in enumerate(rows):
        w = where.at(i)
        if not isinstance(row, str):
            raise w.error(f"must be a string, got {json.dumps(row)}")
        if width is None:
            width = len(row)
        if len(row) != width:
            raise w.error(f"ragged map: row {i} has {len(row)} cells, row 0 has {width}")
        bad = set(row) - {"#", "."}
        if bad:
            raise w.error(f"unknown map character {sorted(bad)[0]!r} (use '#' blocked, '.' free)")
        out.append([c == "." for c in row])
    if width == 0:
        raise where.error("rows are empty")
    return np.array(out, dtype=bool)


def load_map_file(path: Path, where: Where) -> np.ndarray:
    """A text map: '#'/'.' rows, or a MovingAI ``.map`` (``type``/``height``/``width``/``map``)."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise where.error(f"cannot read map file {str(path)!r}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise where.error(f"map file {str(path)!r} is not a text file") from None
    lines = text.splitlines()
    if lines and lines[0].startswith("type"):
        try:
            start = lines.index("map") + 1
            header = dict(ln.split(maxsplit=1) for ln in lines[1 : start - 1])
            h, w = int(header["height"]), int(header["width"])
        except (ValueError, KeyError):
            raise where.error(f"malformed MovingAI header in {str(path)!r}") from None
        rows = lines[start : start + h]
        if len(rows) != h or any(len(r) != w for r in rows):
            raise where.error(f"{str(path)!r}: expected {h} rows of {w} cells")
        return np.array([[c in MOVINGAI_PASSABLE for c in r] for r in rows], dtype=bool)
    return parse_rows([ln for ln in lines if ln.strip()], where)


def parse_cell(x, where: Where, shape: tuple[int, int]) -> tuple[int, int]:
    if not isinstance(x, list) or len(x) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in x):
        raise where.error(f"must be [row, col], got {json.dumps(x)}")
    if any(not math.isfinite(v) or v != int(v) for v in x):
        raise where.error(f"must be integers, got {json.dumps(x)}")
    r, c = int(x[0]), int(x[1])
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise where.error(f"cell [{r}, {c}] is outside the map ({shape[0]} rows x {shape[1]} cols)")
    return r, c


def parse_class(x, where: Where) -> int:
    if not isinstance(x, str):
        raise where.error(f"must be a class name, got {json.dumps(x)}")
    if x not in CLASS_INDEX:
        raise where.error(f"unknown class {x!r} (known: {', '.join(CLASSES)})")
    return CLASS_INDEX[x]


def require(obj: dict, key: str, where: Where):
    if not isinstance(obj, dict):
        raise where.error("must be a JSON object")
    if key not in obj:
        raise where.at(key).error("missing required key")
    return obj[key]


def parse_environment(obj: dict, where: Where, base_dir: Path | None = None, *, name: str | None = None) -> Environment:
    """An environment from its JSON object (see module doc). Raises ``InputError``."""
    if not isinstance(obj, dict):
        raise where.error("must be a JSON object")
    resolution = _number(require(obj, "resolution", where), where.at("resolution"), positive=True)
    if "map" in obj:
        free = parse_rows(obj["map"], where.at("map"))
    elif "map_file" in obj:
        mf = obj["map_file"]
        if not isinstance(mf, str):
            raise where.at("map_file").error("must be a path string")
        p = Path(mf)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        free = load_map_file(p, where.at("map_file"))
    else:
        raise where.at("map").error("missing required key (give 'map' rows or 'map_file')")
    if not free.any():
        raise where.at("map").error("the map has no free cell")
    objs = require(obj, "objects", where)
    wo = where.at("objects")
    if not isinstance(objs, list):
        raise wo.error("must be a list of objects")
    cells, classes, names = [], [], []
    for i, o in enumerate(objs):
        wi = wo.at(i)
        cls = parse_class(require(o, "class", wi), wi.at("class"))
        cell = parse_cell(require(o, "cell", wi), wi.at("cell"), free.shape)
        if not free[cell]:
            raise wi.at("cell").error(f"object on a blocked cell [{cell[0]}, {cell[1]}]")
        nm = o.get("name", "")
        if not isinstance(nm, str):
            raise wi.at("name").error("must be a string")
        cells.append(cell)
        classes.append(cls)
        names.append(nm)
    nm = obj.get("name", name or "environment")
    if not isinstance(nm, str):
        raise where.at("name").error("must be a string")
    return Environment(
        free=free,
        resolution=resolution,
        obj_cell=np.array(cells, np.int32).reshape(-1, 2),
        obj_class=np.array(classes, np.int32),
        name=nm,
        obj_name=tuple(names),
    )


def read_json(path: Path) -> object:
    """JSON from a file, with an ``InputError`` naming the file and line on failure."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", file=str(path)) from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise InputError(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", file=str(path)) from None
    except ValueError as e:
        raise InputError(str(e), file=str(path)) from None


def _reject_constant(name: str):
    raise ValueError(f"non-finite number {name} is not allowed")


def load_environment(path) -> Environment:
    path = Path(path)
    obj = read_json(path)
    return parse_environment(obj, Where(file=str(path)), path.parent, name=path.stem)


# --------------------------------------------------------------------------- to arrays


def padded_arrays(env: Environment, shape: tuple[int, int] | None = None, num_objects: int | None = None):
    """Host arrays padded to ``shape`` (blocked padding) and ``num_objects`` (invalid)."""
    h, w = shape or env.shape
    k = env.num_objects if num_objects is None else num_objects
    if h < env.shape[0] or w < env.shape[1] or k < env.num_objects:
        raise ValueError("padded_arrays: padding smaller than the environment")
    free = np.zeros((h, w), bool)
    free[: env.shape[0], : env.shape[1]] = env.free
    cell = np.zeros((k, 2), np.int32)
    cls = np.zeros(k, np.int32)
    valid = np.zeros(k, bool)
    cell[: env.num_objects] = env.obj_cell
    cls[: env.num_objects] = env.obj_class
    valid[: env.num_objects] = True
    return free, np.float32(env.resolution), cell, cls, valid


def to_scene(env: Environment, shape=None, num_objects=None):
    """A planner ``Scene`` (device arrays) for one environment."""
    from jaxplace.planner import make_scene

    return make_scene(*padded_arrays(env, shape, num_objects))


def stack_scenes(envs: list[Environment]):
    """One batched ``Scene`` (leading axis B) for environments of any sizes."""
    from jaxplace.planner import Scene

    h = max(e.shape[0] for e in envs)
    w = max(e.shape[1] for e in envs)
    k = max(max(e.num_objects for e in envs), 1)
    parts = [padded_arrays(e, (h, w), k) for e in envs]
    return Scene(*(np.stack(x) for x in zip(*parts)))
