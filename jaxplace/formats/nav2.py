"""Robot maps: the map files of Nav2's ``map_server`` (a YAML file and its image) and
an objects file in metres, to an ``Environment`` and back.

**The map file** (YAML, read by ``formats.yamlio``)::

    image: map.pgm            # the occupancy image, relative to the YAML file's folder
    mode: trinary             # optional: trinary (default), scale or raw
    resolution: 0.05          # metres per pixel
    origin: [-2.0, -1.5, 0.0] # x, y (m) of the lower-left pixel's corner; yaw (rad) must be 0
    negate: 0                 # 0 or 1 (false/true)
    occupied_thresh: 0.65
    free_thresh: 0.25

``image``, ``resolution``, ``origin``, ``negate``, ``occupied_thresh`` and
``free_thresh`` are required and ``mode`` is optional, as for ``map_server``. Any
other key is refused by name: ``map_server`` reads these and ignores the rest, so a
misspelt ``mode`` would read a scale map as a trinary one without a word. A rotated
map (an origin yaw other than 0, beyond ``MAX_YAW``) is refused: the grid's rows and
columns are the map frame's ``-y`` and ``x`` (``base.frame``). The thresholds lie in
``[0, 1]`` with ``free_thresh < occupied_thresh``.

**The image** (PGM ``P5``/``P2``, PNG, or anything else Pillow decodes, 8 or 16 bits
per channel) is read as ``map_server`` (``nav2_map_server/src/map_io.cpp``) reads it:
the shade of a pixel is the mean of its red, green and blue channels (a grey pixel's
three are equal), over the largest channel value; in trinary mode an image with an
alpha channel has the alpha (255 opaque) averaged in as a fourth channel. Then
``p = 1 - shade`` (``shade`` with ``negate``; for an 8-bit grey pixel ``v``:
``p = (255 - v) / 255``) and the cell's value is

* trinary: occupied (100) if ``p > occupied_thresh``, free (0) if
  ``p < free_thresh``, else unknown (-1);
* scale: unknown where the pixel is not opaque, else as trinary but with the values
  between the thresholds scaled to ``rint((p - free_thresh) / (occupied_thresh -
  free_thresh) * 100)``;
* raw: ``round(shade * 255)`` where that is 0..100, else unknown (``negate`` and alpha
  are not used, as in ``map_server``).

**Free cells**: a pixel is free exactly where ``map_server`` gives the value 0. Every
other value, occupied, partly occupied (scale and raw modes) and unknown, is blocked:
the planner never sends the robot, or expects the person, where the map does not
know the floor is free. One case to know: ``map_saver`` writes unknown pixels as grey
205 (``p = 0.196``) and, by default, ``free_thresh: 0.25``, under which
``map_server`` reads them back as free; so does this reader (the conversion counts
them: ``Conversion.unknown_read_free``; a ``free_thresh`` below 0.196 keeps them
blocked).

**The grid**: image row 0 is the top row (largest ``y``), as in the grid, so no row is
flipped on reading: cell ``(row, col)`` is pixel ``(row, col)``, its lower-left
corner at ``origin + (col, H - 1 - row) * resolution`` (``base.frame``). A map finer
than the planner's cells (a 0.05 m map for 0.25 m cells) is brought to the coarser
``resolution`` in blocks of ``k x k`` pixels, ``k = resolution / map resolution`` a
whole number (within ``RATIO_TOLERANCE``): a coarse cell is free only if every pixel
in it is free. The blocks are anchored at the lower-left corner, so the origin stays
and a metric pose lands in the coarse cell that holds its pixel; where the image's
height or width is not a multiple of ``k``, the incomplete blocks of the top rows and
right columns are padded with blocked pixels (the grid grows to ``ceil(H / k) x
ceil(W / k)``; nothing of the map is dropped). The image is at most
``MAX_IMAGE_SIDE`` pixels a side and ``max_pixels`` in all (``floorplan.MAX_IMAGE_PIXELS``
by default; ``convert-map --max-pixels``), the grid at most ``environment.MAX_SIDE``
cells a side, and reading it (``BYTES_PER_PIXEL``) within half the available memory:
all are checked from the image's header, before it is decoded. An objects file of
more than ``max_objects`` objects (``floorplan.DEFAULT_MAX_OBJECTS``; ``--max-objects``)
is refused before the image is read.

**The objects file** (YAML, or JSON if its name ends in ``.json``)::

    name: flat                 # optional: the environment's name (default: the map file's stem)
    objects:
      - {name: bed, class: bed, position: [0.375, 4.125]}   # x, y in the map frame (m)
      - {name: sofa, class: sofa, position: [3.1, 1.2], help: false}
    waypoints:                 # optional detour points (m)
      - [1.0, 2.0]

``class`` and ``position`` are required, ``name`` and ``help`` optional (as in an
environment file). A position outside the map's image is refused; one on a blocked
cell is moved to the nearest free cell (by distance to cell centres) and how far it
moved is recorded (``snapped_m``: 0 for an object on a free cell), unless that is
farther than ``max_snap`` metres, which is refused naming the item
(``objects[3].position``). Waypoints are placed by the same rule.

**Writing** (``nav2_files``, ``write_nav2``): an environment becomes ``map.yaml``,
``map.pgm`` and ``objects.yaml``, as ``map_saver`` writes a trinary map: an 8-bit
``P5`` image, free 254 and blocked 0, ``negate: 0``, ``occupied_thresh: 0.65``,
``free_thresh: 0.25``, the environment's origin and yaw 0; each cell as ``k x k``
pixels for an image ``resolution`` ``k`` times finer than the environment's; objects
and waypoints at their cell centres. Reading the folder back at the environment's
resolution gives the same grid, origin and objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxplace.base.errors import InputError, Where
from jaxplace.base.frame import MapFrame, cell_of, centre_of, index_of
from jaxplace.core.interaction import CLASSES, default_help
from jaxplace.formats import yamlio
from jaxplace.formats.environment import (
    MAX_ORIGIN,
    MAX_RESOLUTION,
    MAX_SIDE,
    MIN_RESOLUTION,
    Environment,
    parse_class,
)
from jaxplace.formats.files import read_bytes, write_folder
from jaxplace.formats.floorplan import (
    DEFAULT_MAX_OBJECTS,
    DEFAULT_MAX_SNAP,
    MAX_IMAGE_PIXELS,
    nearest_free,
    open_lazily,
)
from jaxplace.formats.jsonio import as_bool, as_list, as_str, check_keys, describe, number, read_json, require
from jaxplace.formats.memory import check_count, check_memory

#: Keys of a map file (module doc), the required ones first.
MAP_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
REQUIRED_MAP_KEYS = MAP_KEYS[:-1]
#: The modes of ``map_server``.
MODES = ("trinary", "scale", "raw")
#: Largest origin yaw (rad) read as an unrotated map.
MAX_YAW = 1e-9
#: How close ``resolution / map resolution`` must be to a whole number.
RATIO_TOLERANCE = 1e-6
#: Largest side of a map image (pixels); ``max_pixels`` bounds its area.
MAX_IMAGE_SIDE = 16384
#: Peak memory of reading a map, per pixel of its image (bytes): 8 measured for a grey
#: image (``experiments/converter_memory.py``); doubled for colour and alpha.
BYTES_PER_PIXEL = 16
#: Largest map file and objects file read (bytes).
MAX_MAP_FILE_BYTES = 1024 * 1024
MAX_OBJECTS_BYTES = yamlio.MAX_BYTES
#: Keys of an objects file and of one object.
OBJECTS_FILE_KEYS = ("name", "objects", "waypoints")
OBJECT_KEYS = ("name", "class", "position", "help")
#: What ``nav2_files`` writes: file names, pixel values and thresholds (as ``map_saver``).
MAP_FILE, IMAGE_FILE, OBJECTS_FILE = "map.yaml", "map.pgm", "objects.yaml"
FREE_PIXEL, OCCUPIED_PIXEL, UNKNOWN_PIXEL = 254, 0, 205
WRITE_OCCUPIED_THRESH, WRITE_FREE_THRESH = 0.65, 0.25
#: ``map_server``'s cell values.
FREE, OCCUPIED, UNKNOWN = 0, 100, -1


@dataclass(frozen=True)
class MapInfo:
    """A checked map file (module doc)."""

    file: str  # the YAML file
    image: Path  # the image, resolved against the YAML file's folder
    resolution: float  # metres per pixel
    origin: tuple[float, float]  # x, y (m) of the lower-left pixel's corner
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str  # one of MODES


@dataclass(frozen=True)
class Conversion:
    """A map file and an objects file as an environment (``convert``)."""

    env: Environment
    info: MapInfo
    image_shape: tuple[int, int]  # pixels (rows, columns)
    factor: int  # pixels per cell along each side
    snapped_m: np.ndarray  # float [K]: how far each object moved onto a free cell (m)
    waypoints_snapped_m: np.ndarray  # float [P]
    unknown_read_free: int  # pixels of map_saver's unknown grey (205) that the thresholds read as free


# --------------------------------------------------------------------------- the map file


def _mapping(obj, where: Where) -> dict:
    if not isinstance(obj, dict):
        raise where.error(f"must be a mapping of keys to values, got {describe(obj)}")
    return obj


def parse_map_info(obj, path) -> MapInfo:
    """A map file's parsed YAML, checked (module doc); ``path``: the file."""
    where = Where(file=str(path))
    obj = _mapping(obj, where)
    check_keys(obj, MAP_KEYS, where)
    for key in REQUIRED_MAP_KEYS:
        require(obj, key, where)
    wi = where.at("image")
    image = as_str(obj["image"], wi)
    if not image:
        raise wi.error("is empty")
    if "\0" in image:
        raise wi.error("the path holds a NUL byte")
    resolution = number(obj["resolution"], where.at("resolution"), low=MIN_RESOLUTION, high=MAX_RESOLUTION)
    wo = where.at("origin")
    origin = as_list(obj["origin"], wo)
    if len(origin) != 3:
        raise wo.error(f"must be [x, y, yaw], got {len(origin)} values")
    x, y = (number(v, wo.at(i), low=-MAX_ORIGIN, high=MAX_ORIGIN) for i, v in enumerate(origin[:2]))
    yaw = number(origin[2], wo.at(2))
    if abs(yaw) > MAX_YAW:
        raise wo.at(2).error(f"the map is rotated (yaw {yaw:g} rad); only maps with yaw 0 are supported")
    wn = where.at("negate")
    negate = obj["negate"]
    if negate not in (0, 1) or not isinstance(negate, (int, bool)):
        raise wn.error(f"must be 0 or 1 (or false/true), got {describe(negate)}")
    occupied = number(obj["occupied_thresh"], where.at("occupied_thresh"), low=0.0, high=1.0)
    free = number(obj["free_thresh"], where.at("free_thresh"), low=0.0, high=1.0)
    if free >= occupied:
        raise where.at("free_thresh").error(
            f"must be below occupied_thresh ({occupied:g}), got {free:g}: pixels between the two are unknown"
        )
    mode = "trinary"
    if obj.get("mode") is not None:
        wm = where.at("mode")
        mode = as_str(obj["mode"], wm).lower()
        if mode not in MODES:
            raise wm.error(f"unknown mode {obj['mode']!r} (known: {', '.join(MODES)})")
    full = Path(image) if Path(image).is_absolute() else Path(path).parent / image
    return MapInfo(str(path), full, resolution, (x, y), bool(negate), occupied, free, mode)


def read_map_info(path) -> MapInfo:
    """A map file (module doc), checked; the image is not read."""
    return parse_map_info(yamlio.read_yaml(path, max_bytes=MAX_MAP_FILE_BYTES), path)


def block_factor(map_resolution: float, resolution: float | None, where: Where) -> int:
    """Pixels per cell along a side: ``resolution / map_resolution``, a whole number
    >= 1 (within ``RATIO_TOLERANCE``); 1 for ``resolution=None``."""
    if resolution is None:
        return 1
    ratio = resolution / map_resolution
    k = round(ratio)
    if k < 1 or abs(ratio - k) > RATIO_TOLERANCE:
        raise where.error(
            f"{resolution:g} m is not a whole multiple of the map's {map_resolution:g} m per pixel "
            f"(ratio {ratio:.6g}); give a resolution of k x {map_resolution:g} m, k = 1, 2, ..."
        )
    return k


# --------------------------------------------------------------------------- the image


def _open_image(info: MapInfo, factor: int, max_pixels: int = MAX_IMAGE_PIXELS):
    """The map's image, decoded after its size (from the header) is checked."""
    where = Where(file=info.file, field="image")
    try:
        data = read_bytes(info.image)
    except InputError as e:
        raise where.error(f"{info.image}: {e.message}") from None
    try:
        im = open_lazily(data)
        w, h = im.size
    except Exception as e:  # PIL raises many kinds (UnidentifiedImageError, SyntaxError, ...)
        raise where.error(f"{info.image}: cannot read the image ({type(e).__name__})") from None
    if max(w, h) > MAX_IMAGE_SIDE:
        raise where.error(f"{info.image}: the image has {w} x {h} pixels; at most {MAX_IMAGE_SIDE} a side are read")
    check_count(w * h, max_pixels, f"pixels ({w} x {h}) in {info.image}", "--max-pixels", file=info.file)
    cells = (-(-h // factor), -(-w // factor))
    if max(cells) > MAX_SIDE:
        raise where.error(
            f"{info.image}: {w} x {h} pixels of {info.resolution:g} m make a grid of {cells[0]} x {cells[1]} cells; "
            f"at most {MAX_SIDE} a side are supported (give a coarser resolution)"
        )
    check_memory(w * h * BYTES_PER_PIXEL, f"reading a map image of {w} x {h} pixels",
                 "give a smaller image (a coarser map)", file=info.file, field="--max-pixels")  # fmt: skip
    try:
        im.load()
    except Exception as e:
        raise where.error(f"{info.image}: cannot decode the image ({type(e).__name__})") from None
    return im


def _channels(im, where: Where):
    """``(total, n, top, alpha, grey)``: the sum of the red, green and blue channels
    (int [H, W]; a grey pixel counts three times), ``n = 3`` channels, the largest
    channel value, the alpha channel (or None) and the grey 8-bit channel of a grey
    image (or None)."""
    mode = im.mode
    if mode in ("I", "I;16", "I;16B", "I;16L", "I;16N"):
        g = np.asarray(im).astype(np.int64)
        if g.size and (g.min() < 0 or g.max() > 65535):
            raise where.error("pixel values beyond 16 bits: save the map as an 8- or 16-bit image")
        return 3 * g, 3, 65535, None, None
    if mode == "1":
        im = im.convert("L")
    elif mode not in ("L", "LA", "RGB", "RGBA"):
        try:
            im = im.convert("RGBA" if im.has_transparency_data else "RGB")
        except Exception as e:
            raise where.error(f"cannot read an image of mode {mode} ({type(e).__name__})") from None
    a = np.asarray(im)
    if a.ndim == 2:
        return 3 * a.astype(np.int32), 3, 255, None, a
    if a.shape[-1] == 2:  # grey and alpha
        return 3 * a[..., 0].astype(np.int32), 3, 255, a[..., 1], None
    total = a[..., :3].astype(np.int32).sum(-1)
    return total, 3, 255, (a[..., 3] if a.shape[-1] == 4 else None), None


def cell_values(info: MapInfo, total, n: int, top: int, alpha) -> np.ndarray:
    """``map_server``'s value of each pixel (module doc): int8 [H, W] of -1 (unknown),
    0 (free), 100 (occupied) and, in scale and raw modes, 1..99. ``total``: the sum of
    the ``n`` colour channels of each pixel, ``top``: the largest channel value,
    ``alpha``: the alpha channel or None. Computed once per possible ``total`` (a
    look-up table), so a large image costs a few bytes per pixel."""
    with_alpha = info.mode == "trinary" and alpha is not None
    m = n + 1 if with_alpha else n
    sums = np.arange(m * top + 1, dtype=np.float64)
    shade = (sums / m) / top
    if info.mode == "raw":
        v = np.floor(shade * 255 + 0.5)
        table = np.where(v <= OCCUPIED, v, UNKNOWN)
    else:
        occ = shade if info.negate else 1.0 - shade
        between = UNKNOWN
        if info.mode == "scale":
            between = np.rint((occ - info.free_thresh) / (info.occupied_thresh - info.free_thresh) * 100.0)
        table = np.where(
            info.occupied_thresh < occ, OCCUPIED, np.where(occ < info.free_thresh, FREE, between)
        )
    table = table.astype(np.int8)
    values = table[total + alpha.astype(total.dtype) if with_alpha else total]
    if info.mode == "scale" and alpha is not None:
        values[alpha != 255] = UNKNOWN
    return values


def read_occupancy(info: MapInfo, factor: int = 1, max_pixels: int = MAX_IMAGE_PIXELS) -> tuple[np.ndarray, int]:
    """The map's cell values (``cell_values``, rows as in the image: the top first)
    and how many pixels of map_saver's unknown grey (205, a grey image's) read as
    free. ``factor``: the block factor the grid will use (its size is checked before
    the image is decoded, as is ``max_pixels``)."""
    im = _open_image(info, factor, max_pixels)
    total, n, top, alpha, grey = _channels(im, Where(file=info.file, field="image"))
    values = cell_values(info, total, n, top, alpha)
    unknown_free = 0
    if grey is not None:
        unknown_free = int(np.count_nonzero((grey == UNKNOWN_PIXEL) & (values == FREE)))
    return values, unknown_free


def downsample(free: np.ndarray, factor: int) -> np.ndarray:
    """Cells of ``factor x factor`` pixels, free only if every pixel is (module doc):
    blocks anchored at the lower-left corner, the incomplete blocks of the top rows
    and right columns padded with blocked pixels. Bool ``[ceil(H / k), ceil(W / k)]``."""
    if factor == 1:
        return free.copy()
    h, w = free.shape
    hc, wc = -(-h // factor), -(-w // factor)
    padded = np.zeros((hc * factor, wc * factor), bool)
    padded[:h, :w] = free[::-1]  # the bottom row first, so that the padding lands on top
    return padded.reshape(hc, factor, wc, factor).all(axis=(1, 3))[::-1].copy()


# --------------------------------------------------------------------------- the objects file


def _place(xy, where: Where, frame: MapFrame, free: np.ndarray, extent: tuple[float, float], max_snap: float):
    """The cell of a metric position (module doc: outside the map refused, a blocked
    cell's object moved to the nearest free cell within ``max_snap`` metres) and how
    far it moved (m)."""
    if not isinstance(xy, list) or len(xy) != 2:
        raise where.error(f"must be [x, y] in metres, got {describe(xy)}")
    x, y = (number(v, where) for v in xy)
    x0, y0 = frame.origin_x, frame.origin_y
    if not (x0 <= x < x0 + extent[0] and y0 <= y < y0 + extent[1]):
        raise where.error(
            f"({x:g}, {y:g}) m lies outside the map (x in [{x0:g}, {x0 + extent[0]:g}), "
            f"y in [{y0:g}, {y0 + extent[1]:g}))"
        )
    row_f, col_f = cell_of(frame, x, y)
    ri, ci = index_of(frame, x, y)  # a cell holds its lower and left edges, as map_server's world-to-map
    r = min(max(int(ri), 0), free.shape[0] - 1)
    c = min(max(int(ci), 0), free.shape[1] - 1)
    if free[r, c]:
        return (r, c), 0.0
    reach = max_snap / frame.resolution + 1.0
    r0, r1 = max(int(math.floor(row_f - reach)), 0), min(int(math.ceil(row_f + reach)) + 1, free.shape[0])
    c0, c1 = max(int(math.floor(col_f - reach)), 0), min(int(math.ceil(col_f + reach)) + 1, free.shape[1])
    window = free[r0:r1, c0:c1]
    if window.any():
        cell, d = nearest_free(window, np.array([[row_f - r0, col_f - c0]]))
        moved = float(d[0]) * frame.resolution
        if moved <= max_snap + 1e-9:
            return (int(cell[0, 0]) + r0, int(cell[0, 1]) + c0), moved
    raise where.error(
        f"({x:g}, {y:g}) m lies on a blocked cell [{r}, {c}] and no free cell is within the largest snap "
        f"of {max_snap:g} m (--max-snap)"
    )


class Placed(NamedTuple):
    """An objects file's content on the grid (``place_objects``)."""

    cells: np.ndarray  # int32 [K, 2]
    classes: np.ndarray  # int32 [K]
    names: tuple[str, ...]
    helps: np.ndarray | None  # bool [K], or None: every object's class default
    snapped_m: np.ndarray  # float [K]
    waypoints: np.ndarray | None  # int32 [P, 2]
    waypoints_snapped_m: np.ndarray  # float [P]
    name: str | None  # the environment's, if the file gives one


NO_OBJECTS = Placed(np.zeros((0, 2), np.int32), np.zeros(0, np.int32), (), None, np.zeros(0), None, np.zeros(0), None)


def place_objects(
    obj, path, frame: MapFrame, free: np.ndarray, extent: tuple[float, float], max_snap: float
) -> Placed:
    """An objects file's parsed content placed on the grid (module doc). ``extent``:
    the map image's width and height (m)."""
    where = Where(file=str(path))
    obj = _mapping(obj, where)
    check_keys(obj, OBJECTS_FILE_KEYS, where)
    wo = where.at("objects")
    items = as_list(require(obj, "objects", where), wo)
    cells, classes, names, helps, snapped = [], [], [], [], []
    for i, o in enumerate(items):
        wi = wo.at(i)
        o = _mapping(o, wi)
        check_keys(o, OBJECT_KEYS, wi)
        classes.append(parse_class(require(o, "class", wi), wi.at("class")))
        cell, moved = _place(require(o, "position", wi), wi.at("position"), frame, free, extent, max_snap)
        names.append(as_str(o.get("name", ""), wi.at("name")))
        helps.append(None if o.get("help") is None else as_bool(o["help"], wi.at("help")))
        cells.append(cell)
        snapped.append(moved)
    obj_help = None
    if any(h is not None for h in helps):
        by_class = default_help()
        obj_help = np.array([by_class[c] if h is None else h for c, h in zip(classes, helps)], bool)
    waypoints, wsnapped = None, []
    if obj.get("waypoints") is not None:
        ww = where.at("waypoints")
        placed = [
            _place(p, ww.at(i), frame, free, extent, max_snap)
            for i, p in enumerate(as_list(obj["waypoints"], ww, nonempty=True))
        ]
        waypoints = np.array([c for c, _ in placed], np.int32).reshape(-1, 2)
        wsnapped = [d for _, d in placed]
    name = None if obj.get("name") is None else as_str(obj["name"], where.at("name"))
    return Placed(
        np.array(cells, np.int32).reshape(-1, 2),
        np.array(classes, np.int32),
        tuple(names),
        obj_help,
        np.array(snapped, np.float64),
        waypoints,
        np.array(wsnapped, np.float64),
        name,
    )


def check_object_count(obj, path, max_objects: int) -> None:
    """Refuse an objects file's parsed content of more than ``max_objects`` objects
    (``--max-objects``), before any is placed."""
    if isinstance(obj, dict) and isinstance(obj.get("objects"), list):
        check_count(len(obj["objects"]), max_objects, "objects", "--max-objects", file=str(path))


def read_objects_file(path) -> object:
    """An objects file's parsed content: JSON if its name ends in ``.json``, else YAML."""
    if str(path).lower().endswith(".json"):
        return read_json(path)
    return yamlio.read_yaml(path, max_bytes=MAX_OBJECTS_BYTES)


# --------------------------------------------------------------------------- convert


def convert(
    map_yaml,
    objects_path=None,
    *,
    resolution: float | None = None,
    max_snap: float = DEFAULT_MAX_SNAP,
    name: str | None = None,
    max_pixels: int = MAX_IMAGE_PIXELS,
    max_objects: int = DEFAULT_MAX_OBJECTS,
) -> Conversion:
    """A map file and (optionally) an objects file as an environment (module doc).
    ``resolution``: the grid's metres per cell, a whole multiple of the map's
    (default: the map's own); ``max_snap``: how far (m) an object or waypoint on a
    blocked cell may move to the nearest free cell; ``name``: default the objects
    file's, else the map file's stem; ``max_pixels``, ``max_objects``: the limits
    checked before the image is decoded (module doc). Raises ``InputError`` naming
    the file and field."""
    info = read_map_info(map_yaml)
    objects = None
    if objects_path is not None:
        objects = read_objects_file(objects_path)
        check_object_count(objects, objects_path, max_objects)
    if resolution is not None and not (MIN_RESOLUTION <= resolution <= MAX_RESOLUTION):
        raise InputError(
            f"must be within [{MIN_RESOLUTION:g}, {MAX_RESOLUTION:g}] m, got {resolution:g}", field="resolution"
        )
    factor = block_factor(info.resolution, resolution, Where(file=info.file, field="resolution"))
    values, unknown_free = read_occupancy(info, factor, max_pixels)
    free = downsample(values == FREE, factor)
    if not free.any():
        raise InputError("the map has no free cell", file=info.file, field="image")
    res = info.resolution if resolution is None else float(resolution)
    frame = MapFrame(res, free.shape[0], *info.origin)
    extent = (values.shape[1] * info.resolution, values.shape[0] * info.resolution)
    placed = NO_OBJECTS
    if objects_path is not None:
        placed = place_objects(objects, objects_path, frame, free, extent, max_snap)
    env = Environment(
        free=free,
        resolution=res,
        obj_cell=placed.cells,
        obj_class=placed.classes,
        name=name or placed.name or Path(map_yaml).stem,
        obj_name=placed.names,
        obj_help=placed.helps,
        waypoints=placed.waypoints,
        origin=info.origin,
    )
    return Conversion(env, info, values.shape, factor, placed.snapped_m, placed.waypoints_snapped_m, unknown_free)


def load_nav2_environment(
    map_yaml,
    objects_path=None,
    *,
    resolution: float | None = None,
    max_snap: float = DEFAULT_MAX_SNAP,
    name: str | None = None,
) -> Environment:
    """``convert(...).env``: a map file and an objects file -> ``Environment``, its
    ``origin`` the map's."""
    return convert(map_yaml, objects_path, resolution=resolution, max_snap=max_snap, name=name).env


def environment_json(conv: Conversion) -> dict:
    """The environment file's JSON: the grid, origin and objects, each object's
    ``snapped_m``, and metadata saying where it came from (the map file's name, no
    machine path, and the map's metres per pixel)."""
    obj = conv.env.to_json()
    for o, d in zip(obj["objects"], conv.snapped_m):
        o["snapped_m"] = round(float(d), 4)
    k = conv.factor
    obj["source"] = (
        f"converted by jaxplace convert-map from {Path(conv.info.file).name} "
        f"({conv.image_shape[1]} x {conv.image_shape[0]} pixels, {k} x {k} per cell)"
    )
    obj["metres_per_pixel"] = conv.info.resolution
    return obj


# --------------------------------------------------------------------------- writing


def _metres(v: float) -> float:
    return round(float(v), 9)


def nav2_files(env: Environment, *, resolution: float | None = None) -> dict[str, str | bytes]:
    """An environment as a Nav2 map folder (module doc): ``{MAP_FILE: YAML text,
    IMAGE_FILE: PGM bytes, OBJECTS_FILE: YAML text}``. ``resolution``: the image's
    metres per pixel, the environment's divided by a whole number (default: the
    environment's). ``InputError`` if the image would be larger than the reader reads."""
    res = float(env.resolution) if resolution is None else float(resolution)
    ratio = float(env.resolution) / res
    k = round(ratio)
    if k < 1 or abs(ratio - k) > RATIO_TOLERANCE:
        raise InputError(
            f"the image's {res:g} m per pixel must divide the environment's {env.resolution:g} m cells "
            f"a whole number of times (ratio {ratio:.6g})",
            field="--resolution",
        )
    h, w = env.shape[0] * k, env.shape[1] * k
    if max(h, w) > MAX_IMAGE_SIDE or h * w > MAX_IMAGE_PIXELS:
        raise InputError(
            f"a {env.shape[0]} x {env.shape[1]} grid at {k} x {k} pixels per cell is a {w} x {h} image; "
            f"at most {MAX_IMAGE_SIDE} a side and {MAX_IMAGE_PIXELS} pixels are read back",
            field="--resolution",
        )
    pixels = np.where(env.free, FREE_PIXEL, OCCUPIED_PIXEL).astype(np.uint8)
    pixels = np.repeat(np.repeat(pixels, k, axis=0), k, axis=1)
    pgm = f"P5\n{w} {h}\n255\n".encode("ascii") + pixels.tobytes()
    meta = {
        "image": IMAGE_FILE,
        "mode": "trinary",
        "resolution": _metres(res),
        "origin": [_metres(env.origin[0]), _metres(env.origin[1]), 0.0],
        "negate": 0,
        "occupied_thresh": WRITE_OCCUPIED_THRESH,
        "free_thresh": WRITE_FREE_THRESH,
    }
    frame = env.frame
    objects = []
    names = env.obj_name or ("",) * env.num_objects
    for i, ((r, c), cls, nm) in enumerate(zip(env.obj_cell, env.obj_class, names)):
        x, y = centre_of(frame, int(r), int(c))
        o = {"name": nm} if nm else {}
        o.update({"class": CLASSES[int(cls)], "position": [_metres(x), _metres(y)]})
        if env.obj_help is not None:
            o["help"] = bool(env.obj_help[i])
        objects.append(o)
    doc = {"name": env.name, "objects": objects}
    if env.waypoints is not None:
        doc["waypoints"] = [[_metres(v) for v in centre_of(frame, int(r), int(c))] for r, c in env.waypoints]
    header = (
        f"# The objects of {env.name} in the map frame of {MAP_FILE} (x, y in metres: cell centres);\n"
        "# read by jaxplace convert-map --objects.\n"
    )
    return {MAP_FILE: yamlio.dumps(meta), IMAGE_FILE: pgm, OBJECTS_FILE: header + yamlio.dumps(doc)}


def write_nav2(env: Environment, out, *, resolution: float | None = None) -> None:
    """``nav2_files`` committed as the whole content of folder ``out``
    (``files.write_folder``: all three files or none)."""
    write_folder(out, nav2_files(env, resolution=resolution))


__all__ = [
    "FREE",
    "FREE_PIXEL",
    "IMAGE_FILE",
    "MAP_FILE",
    "MAP_KEYS",
    "BYTES_PER_PIXEL",
    "MAX_IMAGE_SIDE",
    "MAX_YAW",
    "check_object_count",
    "MODES",
    "OBJECTS_FILE",
    "OBJECT_KEYS",
    "OCCUPIED",
    "OCCUPIED_PIXEL",
    "RATIO_TOLERANCE",
    "UNKNOWN",
    "UNKNOWN_PIXEL",
    "NO_OBJECTS",
    "Conversion",
    "MapInfo",
    "Placed",
    "block_factor",
    "cell_values",
    "convert",
    "downsample",
    "environment_json",
    "load_nav2_environment",
    "nav2_files",
    "parse_map_info",
    "place_objects",
    "read_map_info",
    "read_objects_file",
    "read_occupancy",
    "write_nav2",
]
