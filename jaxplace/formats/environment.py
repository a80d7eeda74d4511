"""Environment files: a map, its resolution and its objects, and the arrays the
planner takes.

File format (JSON; every key is described in docs/own-data.md)::

    {
      "name": "apartment",               # optional (default: the file's stem)
      "resolution": 0.25,                # metres per cell, > 0
      "map": ["#####", "#...#", ...],    # rows: '#' blocked, '.' free
      # or "map_file": "plan.map"        # a text file of '#'/'.' rows or a MovingAI
      #                                    .map, inside the JSON file's folder
      "objects": [{"class": "bed", "cell": [row, col], "name": "bed 1",
                   "help": true}, ...],  # "name", "help" optional (help: the class
                                         #  default of SPEC 3 unless given)
      "waypoints": [[row, col], ...],    # optional detour cells (free)
      "origin": [x, y],                  # optional: metres of the map's lower-left
                                         #  corner in the robot's map frame
                                         #  (base.frame; default [0, 0])
      "rooms": [...], "doors": [...], "description": "...", ...   # metadata, kept
    }

Metadata keys (``METADATA_KEYS``: written by jaxplace's generator and converters,
and by the sibling tools that share the format) are kept as they are and not used;
any other key is an error naming it. ``snapped_m`` (how far a converter moved an
object onto a free cell, m) is checked and not used.

Everything here is host-side numpy; ``to_scene`` / ``stack_scenes`` turn
environments into the padded device arrays the planner takes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxplace.base import grid
from jaxplace.base.errors import InputError, Where
from jaxplace.base.frame import MapFrame
from jaxplace.base.padding import pad_axis, pad_grid
from jaxplace.core.interaction import CLASS_INDEX, CLASSES, default_help
from jaxplace.formats.files import read_text
from jaxplace.formats.jsonio import as_bool, as_dict, as_list, as_str, check_keys, describe, number, read_json, require

MOVINGAI_PASSABLE = set(".GS")
#: Largest map side accepted (cells); the integer path lengths of the distance
#: transform hold grids of up to 4096 x 4096.
MAX_SIDE = 4096
#: Accepted resolutions (metres per cell): from a millimetre grid to a kilometre grid.
MIN_RESOLUTION, MAX_RESOLUTION = 1e-3, 1e3
#: Keys of an environment file the loader uses.
ENVIRONMENT_KEYS = ("name", "resolution", "map", "map_file", "objects", "waypoints", "origin")
#: Largest magnitude of an origin coordinate (m): far beyond any building, and where
#: float32 still resolves a millimetre cell.
MAX_ORIGIN = 1e4
#: Keys kept as metadata (not used by the loader).
METADATA_KEYS = (
    "description",
    "source",
    "metres_per_pixel",
    "sensor_ids",
    "dropped_sensors",
    "sealed_rooms",
    "rooms",
    "doors",
)
#: Keys of an object.
OBJECT_KEYS = ("class", "cell", "name", "help", "snapped_m")
#: Detour waypoints made for an environment that lists none.
NUM_WAYPOINTS = 16


@dataclass(frozen=True)
class Environment:
    """One map with objects (host arrays)."""

    free: np.ndarray  # bool [H, W]
    resolution: float  # m per cell
    obj_cell: np.ndarray  # int32 [K, 2]
    obj_class: np.ndarray  # int32 [K]
    name: str = "environment"
    obj_name: tuple[str, ...] = field(default=())
    obj_help: np.ndarray | None = None  # bool [K]: help per object; None: the class default (SPEC 3)
    waypoints: np.ndarray | None = None  # int32 [P, 2] detour cells; None: ``default_waypoints``
    metadata: dict = field(default_factory=dict)  # METADATA_KEYS found in the file
    origin: tuple[float, float] = (0.0, 0.0)  # metres of the lower-left corner in the map frame

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.free.shape)

    @property
    def frame(self) -> MapFrame:
        """Where the grid lies in the robot's metric map frame (``base.frame``)."""
        return MapFrame(float(self.resolution), int(self.free.shape[0]), float(self.origin[0]), float(self.origin[1]))

    @property
    def num_objects(self) -> int:
        return int(self.obj_class.shape[0])

    def help_flags(self, help_by_class: np.ndarray | None = None) -> np.ndarray:
        """``h`` of each object: its own flag where the file gives one, else its
        class's in ``help_by_class`` (default SPEC 3). Bool [K]."""
        by_class = default_help() if help_by_class is None else np.asarray(help_by_class, bool)
        flags = by_class[self.obj_class] if self.num_objects else np.zeros(0, bool)
        return flags if self.obj_help is None else np.asarray(self.obj_help, bool)

    def object_index(self, ref, where: Where) -> int:
        """An object by index or by name (``InputError`` naming ``where`` otherwise)."""
        if isinstance(ref, str):
            hits = [i for i, n in enumerate(self.obj_name) if n == ref]
            if not hits:
                raise where.error(f"no object named {ref!r} in environment {self.name!r}")
            if len(hits) > 1:
                raise where.error(f"{len(hits)} objects are named {ref!r} in environment {self.name!r}; use an index")
            return hits[0]
        i = number(ref, where, integer=True)
        if not 0 <= i < self.num_objects:
            raise where.error(f"object index {i} out of range (environment {self.name!r} has {self.num_objects})")
        return i

    def to_json(self) -> dict:
        objects = []
        names = self.obj_name or ("",) * self.num_objects
        for k, ((r, q), c, n) in enumerate(zip(self.obj_cell, self.obj_class, names)):
            o = {"class": CLASSES[int(c)], "cell": [int(r), int(q)]}
            if n:
                o["name"] = n
            if self.obj_help is not None:
                o["help"] = bool(self.obj_help[k])
            objects.append(o)
        out = {
            "name": self.name,
            "resolution": self.resolution,
            "map": ["".join("." if f else "#" for f in row) for row in self.free],
            "objects": objects,
        }
        if self.waypoints is not None:
            out["waypoints"] = np.asarray(self.waypoints).tolist()
        if tuple(self.origin) != (0.0, 0.0):
            out["origin"] = [float(self.origin[0]), float(self.origin[1])]
        out.update(self.metadata)
        return out


# --------------------------------------------------------------------------- parsing


def parse_rows(rows, where: Where, *, quote: bool = True) -> np.ndarray:
    """Map rows of '#' (blocked) and '.' (free) -> bool [H, W]. ``quote``: name a bad
    character in the error (False for a map read from another file: an error message
    never shows the contents of a file other than the one the user gave)."""
    if not isinstance(rows, list) or not rows:
        raise where.error("must be a non-empty list of strings")
    if len(rows) > MAX_SIDE:
        raise where.error(f"{len(rows)} rows; at most {MAX_SIDE} are supported")
    width = None
    for i, row in enumerate(rows):
        w = where.at(i)
        if not isinstance(row, str):
            raise w.error(f"must be a string, got {describe(row)}")
        if width is None:
            width = len(row)
            if width > MAX_SIDE:
                raise w.error(f"{width} cells; rows of at most {MAX_SIDE} are supported")
        if len(row) != width:
            raise w.error(f"ragged map: row {i} has {len(row)} cells, row 0 has {width}")
        bad = set(row) - {"#", "."}
        if bad:
            if not quote:
                col = min(row.index(c) for c in bad)
                raise w.error(f"column {col}: a character other than '#' (blocked) or '.' (free)")
            raise w.error(f"unknown map character {sorted(bad)[0]!r} (use '#' blocked, '.' free)")
    if width == 0:
        raise where.error("rows are empty")
    cells = np.frombuffer("".join(rows).encode("ascii"), np.uint8)  # only '#' and '.' by now
    return (cells == ord(".")).reshape(len(rows), width)


def load_map_file(path: Path, where: Where) -> np.ndarray:
    """A text map: '#'/'.' rows, or a MovingAI ``.map`` (``type``/``height``/``width``/``map``)."""
    try:
        text = read_text(path, max_bytes=64 * 1024 * 1024)
    except InputError as e:
        raise where.error(f"map file {str(path)!r}: {e.message}") from None
    lines = text.splitlines()
    if lines and lines[0].startswith("type"):
        try:
            start = lines.index("map") + 1
            header = dict(ln.split(maxsplit=1) for ln in lines[1 : start - 1])
            h, w = int(header["height"]), int(header["width"])
        except (ValueError, KeyError):
            raise where.error(f"malformed MovingAI header in {str(path)!r}") from None
        if not (0 < h <= MAX_SIDE and 0 < w <= MAX_SIDE):
            raise where.error(f"{str(path)!r}: a {h} x {w} map; sides of 1 to {MAX_SIDE} cells are supported")
        rows = lines[start : start + h]
        if len(rows) != h or any(len(r) != w for r in rows):
            raise where.error(f"{str(path)!r}: expected {h} rows of {w} cells")
        cells = np.frombuffer("".join(rows).encode("latin-1", "replace"), np.uint8).reshape(h, w)
        return np.isin(cells, np.frombuffer("".join(sorted(MOVINGAI_PASSABLE)).encode(), np.uint8))
    return parse_rows([ln for ln in lines if ln.strip()], where, quote=False)


def _map_path(text: str, where: Where, base_dir: Path | None, allow_outside: bool) -> Path:
    """``map_file`` resolved against the JSON file's folder (``local_path``)."""
    return local_path(text, where, base_dir, allow_outside, "map files")


def local_path(text: str, where: Where, base_dir: Path | None, allow_outside: bool, what: str) -> Path:
    """A path named in an input file, resolved against that file's folder; it must stay
    inside that folder (no absolute path, ``..`` or symlink out of it) unless
    ``allow_outside``. ``what``: what such files are, for the error ("map files")."""
    if "\0" in text:
        raise where.error("the path holds a NUL byte")
    p = Path(text)
    if base_dir is None:
        return p
    full = p if p.is_absolute() else base_dir / p
    if not allow_outside:
        root = base_dir.resolve()
        real = full.resolve()
        if p.is_absolute() or (real != root and root not in real.parents):
            raise where.error(
                f"{text!r} lies outside the folder of the file ({str(base_dir)!r}); "
                f"{what} are read from the input file's folder only"
            )
    return full


def parse_cell(x, where: Where, shape: tuple[int, int]) -> tuple[int, int]:
    if not isinstance(x, list) or len(x) != 2:
        raise where.error(f"must be [row, col], got {describe(x)}")
    r, c = (number(v, where, integer=True) for v in x)
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise where.error(f"cell [{r}, {c}] is outside the map ({shape[0]} rows x {shape[1]} cols)")
    return r, c


def parse_class(x, where: Where) -> int:
    if not isinstance(x, str):
        raise where.error(f"must be a class name, got {describe(x)}")
    if x not in CLASS_INDEX:
        raise where.error(f"unknown class {x!r} (known: {', '.join(CLASSES)})")
    return CLASS_INDEX[x]


def parse_environment(
    obj: dict,
    where: Where,
    base_dir: Path | None = None,
    *,
    name: str | None = None,
    extra_keys: tuple[str, ...] = (),
    allow_outside: bool = False,
) -> Environment:
    """An environment from its JSON object (module doc). Raises ``InputError``.

    ``extra_keys``: further top-level keys the caller handles (scenario files add
    ``human``, ``robot``, ...); ``allow_outside``: read a ``map_file`` outside the
    file's folder."""
    obj = as_dict(obj, where)
    check_keys(obj, ENVIRONMENT_KEYS + METADATA_KEYS + tuple(extra_keys), where)
    resolution = number(
        require(obj, "resolution", where), where.at("resolution"), low=MIN_RESOLUTION, high=MAX_RESOLUTION
    )
    if "map" in obj and "map_file" in obj:
        raise where.at("map_file").error("give either 'map' or 'map_file', not both")
    if "map" in obj:
        free = parse_rows(obj["map"], where.at("map"))
    elif "map_file" in obj:
        wm = where.at("map_file")
        free = load_map_file(_map_path(as_str(obj["map_file"], wm), wm, base_dir, allow_outside), wm)
    else:
        raise where.at("map").error("missing required key (give 'map' rows or 'map_file')")
    if not free.any():
        raise where.at("map").error("the map has no free cell")
    wo = where.at("objects")
    objs = as_list(require(obj, "objects", where), wo)
    cells, classes, names, helps = [], [], [], []
    for i, o in enumerate(objs):
        wi = wo.at(i)
        o = as_dict(o, wi)
        check_keys(o, OBJECT_KEYS, wi)
        cls = parse_class(require(o, "class", wi), wi.at("class"))
        cell = parse_cell(require(o, "cell", wi), wi.at("cell"), free.shape)
        if not free[cell]:
            raise wi.at("cell").error(f"object on a blocked cell [{cell[0]}, {cell[1]}]")
        names.append(as_str(o.get("name", ""), wi.at("name")))
        helps.append(None if o.get("help") is None else as_bool(o["help"], wi.at("help")))
        if "snapped_m" in o:
            number(o["snapped_m"], wi.at("snapped_m"), low=0.0)
        cells.append(cell)
        classes.append(cls)
    obj_class = np.array(classes, np.int32)
    obj_help = None
    if any(h is not None for h in helps):
        by_class = default_help()
        obj_help = np.array([by_class[c] if h is None else h for c, h in zip(classes, helps)], bool)
    waypoints = None
    if obj.get("waypoints") is not None:
        ww = where.at("waypoints")
        waypoints = np.array(
            [parse_cell(c, ww.at(i), free.shape) for i, c in enumerate(as_list(obj["waypoints"], ww, nonempty=True))],
            np.int32,
        ).reshape(-1, 2)
        for i, (r, c) in enumerate(waypoints):
            if not free[r, c]:
                raise ww.at(i).error(f"waypoint on a blocked cell [{r}, {c}]")
    nm = as_str(obj.get("name", name or "environment"), where.at("name"))
    origin = (0.0, 0.0)
    if obj.get("origin") is not None:
        wg = where.at("origin")
        xy = as_list(obj["origin"], wg)
        if len(xy) != 2:
            raise wg.error(f"must be [x, y] in metres, got {len(xy)} values")
        origin = tuple(number(v, wg.at(i), low=-MAX_ORIGIN, high=MAX_ORIGIN) for i, v in enumerate(xy))
    return Environment(
        free=free,
        resolution=resolution,
        obj_cell=np.array(cells, np.int32).reshape(-1, 2),
        obj_class=obj_class,
        name=nm,
        obj_name=tuple(names),
        obj_help=obj_help,
        waypoints=waypoints,
        metadata={k: obj[k] for k in METADATA_KEYS if k in obj},
        origin=origin,
    )


def load_environment(path, *, allow_outside: bool = False) -> Environment:
    """An environment file (module doc); its name defaults to the file's stem."""
    path = Path(path)
    obj = read_json(path)
    return parse_environment(obj, Where(file=str(path)), path.parent, name=path.stem, allow_outside=allow_outside)


# --------------------------------------------------------------------------- derived


def main_component(env: Environment) -> np.ndarray:
    """Free cells connected to object 0 (the largest component if there is no
    object). Bool [H, W]."""
    if env.num_objects:
        return grid.component_of(env.free, env.obj_cell[0])
    return grid.largest_component(env.free)


def default_waypoints(env: Environment, n: int = NUM_WAYPOINTS) -> np.ndarray:
    """``n`` detour waypoints, deterministic in the environment: free cells reachable
    from the objects, preferring cells 2 cells or more from any obstacle (5 x 5 free;
    else 3 x 3; else any: the first kind with at least ``n`` cells), spread out by
    farthest-point sampling (Euclidean, from the candidate nearest the candidates'
    centroid; ties by row-major order). Int32 [n, 2]; cells repeat if there are fewer
    candidates than ``n``."""
    from scipy import ndimage

    comp = main_component(env)
    cand = comp
    for size in (5, 3):
        c = comp & ndimage.binary_erosion(env.free, structure=np.ones((size, size), bool), border_value=0)
        if c.sum() >= n:
            cand = c
            break
    pts = np.argwhere(cand).astype(np.float64)  # row-major order
    first = int(np.argmin(((pts - pts.mean(0)) ** 2).sum(1)))
    chosen = [first]
    d2 = ((pts - pts[first]) ** 2).sum(1)
    while len(chosen) < min(n, len(pts)):
        k = int(np.argmax(d2))
        chosen.append(k)
        d2 = np.minimum(d2, ((pts - pts[k]) ** 2).sum(1))
    idx = np.array([chosen[i % len(chosen)] for i in range(n)])
    return pts[idx].astype(np.int32).reshape(n, 2)


def waypoints_of(env: Environment) -> np.ndarray:
    """The environment's detour waypoints: its own, else ``default_waypoints``."""
    return default_waypoints(env) if env.waypoints is None else np.asarray(env.waypoints, np.int32)


# --------------------------------------------------------------------------- to arrays


def padded_arrays(env: Environment, shape: tuple[int, int] | None = None, num_objects: int | None = None):
    """Host arrays padded to ``shape`` (blocked padding) and ``num_objects`` (invalid):
    ``free, resolution, obj_cell, obj_class, obj_valid, obj_help`` (``obj_help``: -1
    where the class default applies, else 0 or 1)."""
    k = env.num_objects if num_objects is None else num_objects
    free = pad_grid(env.free, shape or env.shape)
    helps = np.full(env.num_objects, -1, np.int32) if env.obj_help is None else np.asarray(env.obj_help, np.int32)
    return (
        free,
        np.float32(env.resolution),
        pad_axis(env.obj_cell.astype(np.int32).reshape(-1, 2), 0, k, 0),
        pad_axis(env.obj_class.astype(np.int32), 0, k, 0),
        pad_axis(np.ones(env.num_objects, bool), 0, k, False),
        pad_axis(helps, 0, k, -1),
    )


def to_scene(env: Environment, shape=None, num_objects=None):
    """A planner ``Scene`` (device arrays) for one environment."""
    from jaxplace.core.planner import make_scene

    return make_scene(*padded_arrays(env, shape, num_objects))


def stack_scenes(envs: list[Environment]):
    """One batched ``Scene`` (leading axis B, host arrays) for environments of any sizes."""
    from jaxplace.core.planner import Scene

    h = max(e.shape[0] for e in envs)
    w = max(e.shape[1] for e in envs)
    k = max(max(e.num_objects for e in envs), 1)
    parts = [padded_arrays(e, (h, w), k) for e in envs]
    return Scene(*(np.stack(x) for x in zip(*parts)))


__all__ = [
    "ENVIRONMENT_KEYS",
    "Environment",
    "MAX_RESOLUTION",
    "MAX_SIDE",
    "MIN_RESOLUTION",
    "METADATA_KEYS",
    "OBJECT_KEYS",
    "default_waypoints",
    "load_environment",
    "load_map_file",
    "local_path",
    "main_component",
    "padded_arrays",
    "parse_cell",
    "parse_class",
    "parse_environment",
    "parse_rows",
    "stack_scenes",
    "to_scene",
    "waypoints_of",
]
