"""Floor-plan image + sensor table -> a jaxplace environment.

Everything plan-specific is data; this module is the same for every plan:

- **Walls** are the dark grey pixels of the image: ``max(R, G, B) < dark_threshold``
  and ``max - min < max_chroma`` (so coloured sensor dots and labels are not walls).
  Connected dark blobs whose bounding box is smaller than ``min_wall_extent_px`` in
  both directions (letters of room names, specks) are removed. Light grey furniture
  outlines are not walls: the person walks up to the furniture. Coloured marks drawn
  over a wall (sensor dots, their labels) would cut it: coloured pixels inside a
  binary closing of the dark pixels (``bridge_px`` square) count as wall. Optional extra wall
  segments (``extra_walls_px``: ``[[x0, y0, x1, y1], ...]`` pixels) are drawn in, e.g.
  to close an exterior gap.
- **Doors.** Plans draw door frames across doorways and door-swing arcs into the
  rooms; counted as walls they seal every room. Strokes thinner than
  ``min_wall_thickness_px`` (a binary opening of the dark pixels with a disk of that
  diameter: walls are thick, frames and arcs are lines) are not walls, and doorways
  can be given as data (``doorways_px``: ``[[x0, y0, x1, y1], ...]`` pixel rectangles
  that are never wall). A lighter grey for frames than for walls is handled by
  ``dark_threshold`` (only darker pixels can be walls).
- **Scale**: ``metres_per_pixel`` is stated by the caller (for subject 1 it is chosen
  from door widths; see ``envs/data/mitlab/scale.json``). The wall mask is resampled
  to cells of ``resolution`` metres: ``px = resolution / metres_per_pixel`` pixels per
  cell side; a cell is blocked when at least ``min_wall_pixels`` wall pixels fall in it.
  A doorway of 0.8 m or more is >= 3 cells wide at 0.25 m, so at least one cell of it
  stays open.
- **Outside the home**: free cells 4-connected to the map border are blocked (flood
  fill from the border), and so is every free region other than the largest one (the
  home), so every free cell is reachable from every other. Enclosed regions other than
  the home of at least ``min_room_m2`` are *sealed rooms*: they are reported
  (``Conversion.sealed``, with the sensors inside them), not silently dropped; a
  sensor in one is snapped into the home, typically far, which ``jaxplace
  convert-plan`` refuses (``--max-snap``).
- **Objects** sit at the sensor positions (pixel table ``sensor_id,x,y[,note]``, lines
  starting with ``#`` are comments) and are moved to the nearest free cell of the home
  (by Euclidean distance from the sensor to the cell centre): a person stands there
  to use it. Classes come from a mapping table ``sensor_id,room,object,class,reason``;
  an empty class drops the sensor (the reason is kept and reported). How far each
  object moved is ``Conversion.shift_m`` (the environment file's ``snapped_m``).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from jaxplace.base import grid
from jaxplace.base.errors import InputError
from jaxplace.core.interaction import CLASS_INDEX, CLASSES
from jaxplace.formats.environment import MAX_SIDE, Environment
from jaxplace.formats.files import read_bytes
from jaxplace.formats.memory import check_count, check_memory
from jaxplace.formats.tables import read_rows


class Sensor(NamedTuple):
    """One row of the pixel table joined with its class-map row."""

    sensor_id: str
    x: float  # px, column
    y: float  # px, row
    room: str
    object: str
    cls: str  # "" = dropped
    reason: str


class SealedRoom(NamedTuple):
    """An enclosed free region other than the home: no doorway joins it to the home."""

    cells: int  # free cells
    area_m2: float
    rows: tuple[int, int]  # first and last row (cells)
    cols: tuple[int, int]  # first and last column (cells)
    sensors: tuple[str, ...]  # kept sensors whose position lies in it

    def describe(self) -> str:
        where = f"rows {self.rows[0]}-{self.rows[1]}, cols {self.cols[0]}-{self.cols[1]}"
        held = f"holding sensor(s) {', '.join(self.sensors)}" if self.sensors else "holding no sensor"
        return f"sealed room at {where} ({self.area_m2:.1f} m2, {self.cells} cells), {held}"


class Conversion(NamedTuple):
    """The result of ``convert_plan``: the environment and what happened on the way."""

    env: Environment
    sensor_ids: tuple[str, ...]  # per environment object
    dropped: tuple[Sensor, ...]  # sensors with no class counterpart
    shift_m: np.ndarray  # float [K]: m from each sensor to the centre of its object cell
    wall_px: np.ndarray  # bool [Hpx, Wpx]: the wall mask used
    px_per_cell: float
    sensors: tuple[Sensor, ...]  # the kept sensors, per object
    sealed: tuple[SealedRoom, ...] = ()  # enclosed regions left out of the home
    sealed_mask: np.ndarray | None = None  # bool [h, w]: their cells


# --------------------------------------------------------------------------- tables


def _need(row: dict, key: str, lineno: int, path: Path) -> str:
    if row.get(key, "") == "":
        raise InputError(f"line {lineno}: missing {key!r}", file=str(path))
    return row[key]


def read_sensor_table(sensors_px_csv, class_map_csv, max_objects: int | None = None) -> list[Sensor]:
    """Join the pixel table and the class map on ``sensor_id`` (both must list the
    same sensors; a class must be one of the 17 or empty). ``max_objects``: refuse
    tables of more lines after the header before parsing them (``--max-objects``)."""
    px_path, map_path = Path(sensors_px_csv), Path(class_map_csv)
    px_rows = read_rows(px_path, max_objects, "sensor rows", "--max-objects")
    classes = {}
    for lineno, row in read_rows(map_path, max_objects, "sensor rows", "--max-objects"):
        sid = _need(row, "sensor_id", lineno, map_path)
        cls = row.get("class", "")
        if cls and cls not in CLASS_INDEX:
            raise InputError(f"line {lineno}: unknown class {cls!r} (known: {', '.join(CLASSES)})", file=str(map_path))
        if sid in classes:
            raise InputError(f"line {lineno}: sensor {sid} listed twice", file=str(map_path))
        classes[sid] = (row.get("room", ""), row.get("object", ""), cls, row.get("reason", ""))
    out, seen = [], set()
    for lineno, row in px_rows:
        sid = _need(row, "sensor_id", lineno, px_path)
        try:
            x, y = float(_need(row, "x", lineno, px_path)), float(_need(row, "y", lineno, px_path))
        except ValueError:
            raise InputError(f"line {lineno}: x and y must be numbers", file=str(px_path)) from None
        if sid in seen:
            raise InputError(f"line {lineno}: sensor {sid} listed twice", file=str(px_path))
        if sid not in classes:
            raise InputError(f"line {lineno}: sensor {sid} is not in the class map {map_path.name}", file=str(px_path))
        seen.add(sid)
        out.append(Sensor(sid, x, y, *classes[sid]))
    missing = sorted(set(classes) - seen)
    if missing:
        raise InputError(f"sensors without a pixel position: {', '.join(missing)}", file=str(px_path))
    return out


# --------------------------------------------------------------------------- image -> grid


#: Largest image read by default (pixels; ``--max-pixels``).
MAX_IMAGE_PIXELS = 64 * 1024 * 1024
#: Most objects (sensor rows, objects of a robot map's objects file) a converter reads
#: by default (``--max-objects``): the planner keeps three fields per object.
DEFAULT_MAX_OBJECTS = 1000
#: Peak memory of converting a plan, per pixel of its image (bytes): 96 measured
#: (``experiments/converter_memory.py``), rounded up.
BYTES_PER_PIXEL = 128


def open_lazily(data: bytes):
    """A PIL image of ``data`` with only its header read: its size known, nothing
    decoded. PIL's own decompression-bomb refusal is off while it opens: every caller
    checks the size against its own limits (``--max-pixels``, the memory) first."""
    from PIL import Image

    limit = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None
    try:
        return Image.open(io.BytesIO(data))
    finally:
        Image.MAX_IMAGE_PIXELS = limit


def open_image(path, max_pixels: int = MAX_IMAGE_PIXELS):
    """The plan image with only its header read (``open_lazily``): a regular file
    (``files.read_bytes``) of at most ``max_pixels`` pixels (``--max-pixels``)."""
    data = read_bytes(path)
    try:
        im = open_lazily(data)
        w, h = im.size
    except Exception as e:  # PIL raises many kinds (OSError, SyntaxError, ...)
        raise InputError(f"cannot read the plan image ({type(e).__name__})", file=str(path)) from None
    check_count(w * h, max_pixels, f"pixels ({w} x {h}) in the plan image", "--max-pixels", file=str(path))
    return im


def decode_image(im, path) -> np.ndarray:
    """RGB pixels of an opened image, uint8 [H, W, 3] (alpha composited on white)."""
    try:
        im.load()
        rgba = np.asarray(im.convert("RGBA"), dtype=np.float64)
    except Exception as e:  # PIL raises many kinds (OSError, SyntaxError, DecompressionBombError, ...)
        raise InputError(f"cannot read the plan image ({type(e).__name__})", file=str(path)) from None
    a = rgba[..., 3:] / 255.0
    return np.round(rgba[..., :3] * a + 255.0 * (1.0 - a)).astype(np.uint8)


def read_image(path, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """RGB pixels, uint8 [H, W, 3] (alpha composited on white): ``open_image``, its
    size checked from the header, then decoded."""
    return decode_image(open_image(path, max_pixels), path)


def disk(diameter: int) -> np.ndarray:
    """A digital disk ``diameter`` pixels across: the pixel centres within
    ``(diameter - 1) / 2`` of the middle (3: a plus; 5: a 5 x 5 disk). Bool [d, d]."""
    d = int(diameter)
    c = (d - 1) / 2.0
    y, x = np.mgrid[:d, :d]
    return (y - c) ** 2 + (x - c) ** 2 <= c**2 + 1e-9


def wall_mask(
    rgb: np.ndarray,
    dark_threshold: int = 170,
    max_chroma: int = 40,
    min_wall_extent_px: int = 15,
    bridge_px: int = 15,
    min_wall_thickness_px: int = 1,
) -> np.ndarray:
    """Dark grey pixels in strokes at least ``min_wall_thickness_px`` thick (1: any)
    and in blobs at least ``min_wall_extent_px`` long, plus dark or coloured pixels
    inside a binary closing (``bridge_px`` square) of those. Bool [H, W]."""
    c = rgb.astype(np.int32)
    hi, lo = c.max(axis=-1), c.min(axis=-1)
    dark = (hi < dark_threshold) & (hi - lo < max_chroma)
    if min_wall_thickness_px > 1:  # door frames, door arcs, hatching: thin strokes are not walls
        dark = ndimage.binary_opening(dark, structure=disk(min_wall_thickness_px))
    labels, _ = ndimage.label(dark, structure=np.ones((3, 3), bool))
    keep = np.zeros(labels.max() + 1, bool)
    for i, sl in enumerate(ndimage.find_objects(labels)):
        if sl is not None:
            keep[i + 1] = max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start) >= min_wall_extent_px
    walls = keep[labels]
    # marks drawn over a wall (sensor dots, labels) cut it: dark or coloured pixels
    # inside a binary closing of the long walls are wall too
    bridge = ndimage.binary_closing(walls, structure=np.ones((bridge_px, bridge_px), bool))
    return walls | (bridge & (dark | (hi - lo >= max_chroma)))


def draw_segments(mask: np.ndarray, segments_px) -> np.ndarray:
    """``mask`` with straight wall segments ``[x0, y0, x1, y1]`` (pixels) drawn in."""
    out = mask.copy()
    for x0, y0, x1, y1 in segments_px:
        n = int(math.ceil(max(abs(x1 - x0), abs(y1 - y0)))) + 1
        xs = np.clip(np.round(np.linspace(x0, x1, n)).astype(int), 0, mask.shape[1] - 1)
        ys = np.clip(np.round(np.linspace(y0, y1, n)).astype(int), 0, mask.shape[0] - 1)
        out[ys, xs] = True
    return out


def resample(walls: np.ndarray, px_per_cell: float, min_wall_pixels: int = 3) -> np.ndarray:
    """Blocked cells: at least ``min_wall_pixels`` wall pixels inside. Bool [h, w]
    with ``h = ceil(H / px_per_cell)``; pixel ``(y, x)`` lies in cell
    ``(floor(y / px_per_cell), floor(x / px_per_cell))``."""
    h = int(math.ceil(walls.shape[0] / px_per_cell))
    w = int(math.ceil(walls.shape[1] / px_per_cell))
    ys, xs = np.nonzero(walls)
    counts = np.zeros((h, w), np.int64)
    np.add.at(counts, ((ys / px_per_cell).astype(int), (xs / px_per_cell).astype(int)), 1)
    return counts >= min_wall_pixels


def clear_rects(mask: np.ndarray, rects_px) -> np.ndarray:
    """``mask`` with pixel rectangles ``[x0, y0, x1, y1]`` (inclusive) set to False:
    doorways given as data are never wall."""
    out = mask.copy()
    for x0, y0, x1, y1 in rects_px:
        xa, xb = sorted((int(round(x0)), int(round(x1))))
        ya, yb = sorted((int(round(y0)), int(round(y1))))
        out[max(ya, 0) : max(yb + 1, 0), max(xa, 0) : max(xb + 1, 0)] = False
    return out


def enclosed(free: np.ndarray) -> np.ndarray:
    """Free cells not connected to the map border (``grid`` components). Bool [h, w]."""
    lab = grid.components_host(free)
    border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    return free & ~np.isin(lab, border[border >= 0])


def home_region(free: np.ndarray) -> np.ndarray:
    """Free cells of the home: outside (connected to the border) removed, then the
    largest remaining component kept (``grid`` components). Bool [h, w]."""
    inside = enclosed(free)
    if not inside.any():
        raise InputError("the plan has no enclosed free space (are the outer walls closed?)")
    return grid.largest_component(inside)


def sealed_rooms(
    inside: np.ndarray, home: np.ndarray, resolution: float, min_room_m2: float, sensor_cells: dict[str, tuple]
) -> tuple[tuple[SealedRoom, ...], np.ndarray]:
    """The enclosed regions other than the home of at least ``min_room_m2``, and their
    cells; ``sensor_cells``: sensor id -> (row, col) of its position."""
    rest = inside & ~home
    lab = grid.components_host(rest)
    rooms, mask = [], np.zeros_like(rest)
    for k in range(int(lab.max()) + 1 if rest.any() else 0):
        region = lab == k
        n = int(region.sum())
        if n == 0 or n * resolution**2 < min_room_m2:
            continue
        rr, cc = np.nonzero(region)
        held = tuple(sid for sid, (r, c) in sensor_cells.items() if region[r, c])
        rooms.append(
            SealedRoom(n, n * resolution**2, (int(rr.min()), int(rr.max())), (int(cc.min()), int(cc.max())), held)
        )
        mask |= region
    return tuple(rooms), mask


#: Most bytes of point-to-cell distances ``nearest_free`` holds at once.
NEAREST_CHUNK_BYTES = 64 * 1024 * 1024


def nearest_free(
    free: np.ndarray, points_cells: np.ndarray, chunk_bytes: int = NEAREST_CHUNK_BYTES
) -> tuple[np.ndarray, np.ndarray]:
    """For points ``[K, 2]`` (row, col in cell units, continuous), the nearest free cell
    by distance to cell centres (ties: the first in row-major order): cells int32
    [K, 2] and distances float [K] (cells). The points go in chunks whose distances
    take at most ``chunk_bytes``, so many objects on a large map fit in memory."""
    fr, fc = np.nonzero(free)
    centres = np.stack([fr + 0.5, fc + 0.5], axis=1)
    pts = np.asarray(points_cells, np.float64).reshape(-1, 2)
    step = max(1, int(chunk_bytes) // max(1, 24 * len(fr)))
    j = np.zeros(len(pts), np.int64)
    dist = np.zeros(len(pts))
    for a in range(0, len(pts), step):
        d = np.linalg.norm(pts[a : a + step, None, :] - centres[None, :, :], axis=-1)
        j[a : a + step] = np.argmin(d, axis=1)
        dist[a : a + step] = d[np.arange(len(d)), j[a : a + step]]
    return np.stack([fr[j], fc[j]], axis=1).astype(np.int32), dist


# --------------------------------------------------------------------------- convert


def convert_plan(
    image_path,
    sensors_px_csv,
    class_map_csv,
    metres_per_pixel: float,
    resolution: float = 0.25,
    *,
    name: str = "plan",
    dark_threshold: int = 170,
    max_chroma: int = 40,
    min_wall_extent_px: int = 15,
    min_wall_pixels: int = 3,
    bridge_px: int = 15,
    extra_walls_px=(),
    min_wall_thickness_px: int = 1,
    doorways_px=(),
    min_room_m2: float = 1.0,
    max_pixels: int = MAX_IMAGE_PIXELS,
    max_objects: int = DEFAULT_MAX_OBJECTS,
) -> Conversion:
    """Convert one plan (module doc); returns the environment and a report. Before
    anything is decoded: at most ``max_objects`` sensor rows, an image of at most
    ``max_pixels`` pixels (from its header) whose grid fits ``MAX_SIDE`` cells a side
    and whose conversion (``BYTES_PER_PIXEL``) fits half the available memory."""
    if not (math.isfinite(metres_per_pixel) and math.isfinite(resolution) and metres_per_pixel > 0 and resolution > 0):
        raise InputError(f"scale must be > 0 (metres_per_pixel={metres_per_pixel}, resolution={resolution})")
    sensors = read_sensor_table(sensors_px_csv, class_map_csv, max_objects)
    im = open_image(image_path, max_pixels)
    w, h = im.size
    px = resolution / metres_per_pixel
    cells = (int(math.ceil(h / px)), int(math.ceil(w / px)))
    if max(cells) > MAX_SIDE:
        raise InputError(
            f"at {metres_per_pixel:g} m per pixel and {resolution:g} m per cell the grid would be "
            f"{cells[0]} x {cells[1]} cells; at most {MAX_SIDE} a side are supported",
            file=str(image_path),
        )
    check_memory(w * h * BYTES_PER_PIXEL, f"converting a plan of {w} x {h} pixels",
                 "give a smaller image (fewer pixels per metre)", file=str(image_path), field="--max-pixels")  # fmt: skip
    rgb = decode_image(im, image_path)
    walls = wall_mask(rgb, dark_threshold, max_chroma, min_wall_extent_px, bridge_px, min_wall_thickness_px)
    walls = clear_rects(draw_segments(walls, extra_walls_px), doorways_px)
    inside = enclosed(~resample(walls, px, min_wall_pixels))
    if not inside.any():
        raise InputError("the plan has no enclosed free space (are the outer walls closed?)", file=str(image_path))
    free = grid.largest_component(inside)
    kept = [s for s in sensors if s.cls]
    dropped = tuple(s for s in sensors if not s.cls)
    for s in kept:
        if not (0 <= s.x < rgb.shape[1] and 0 <= s.y < rgb.shape[0]):
            raise InputError(
                f"sensor {s.sensor_id} at ({s.x}, {s.y}) px is outside the image", file=str(sensors_px_csv)
            )
    pts = np.array([[s.y / px, s.x / px] for s in kept], np.float64).reshape(-1, 2)
    cells, dist = nearest_free(free, pts) if kept else (np.zeros((0, 2), np.int32), np.zeros(0))
    env = Environment(
        free=free,
        resolution=float(resolution),
        obj_cell=cells,
        obj_class=np.array([CLASS_INDEX[s.cls] for s in kept], np.int32),
        name=name,
        obj_name=tuple(f"{s.object} {s.sensor_id} ({s.room})" for s in kept),
    )
    at = {s.sensor_id: (min(int(s.y / px), free.shape[0] - 1), min(int(s.x / px), free.shape[1] - 1)) for s in kept}
    sealed, sealed_mask = sealed_rooms(inside, free, float(resolution), min_room_m2, at)
    return Conversion(
        env=env,
        sensor_ids=tuple(s.sensor_id for s in kept),
        dropped=dropped,
        shift_m=dist * resolution,
        wall_px=walls,
        px_per_cell=px,
        sensors=tuple(kept),
        sealed=sealed,
        sealed_mask=sealed_mask,
    )


def convert(image_path, sensors_px_csv, class_map_csv, scale: float, resolution: float = 0.25, **kw) -> Environment:
    """``convert_plan(...).env``: floor plan + sensor table -> ``Environment``.
    ``scale`` is metres per pixel."""
    return convert_plan(image_path, sensors_px_csv, class_map_csv, scale, resolution, **kw).env


#: How far an object may move from its sensor to the nearest free cell by default (m).
DEFAULT_MAX_SNAP = 0.5


def read_boxes(path, field: str) -> list[list[float]]:
    """Rows ``x0,y0,x1,y1`` (pixels) of a CSV table (``formats.tables``)."""

    out = []
    for lineno, row in read_rows(Path(path)):
        try:
            values = [float(row.get(k, "")) for k in ("x0", "y0", "x1", "y1")]
        except ValueError:
            raise InputError(f"line {lineno}: x0, y0, x1, y1 must be numbers", file=str(path), field=field) from None
        if not all(math.isfinite(v) and abs(v) <= 1e6 for v in values):
            raise InputError(f"line {lineno}: coordinates must be finite pixels", file=str(path), field=field)
        out.append(values)
    return out


def environment_json(conv, *, name: str, image: str, metres_per_pixel: float) -> dict:
    """The environment file's JSON: the map and objects, each object's ``snapped_m``,
    and metadata saying where it came from (no machine path: the image's file name)."""
    obj = conv.env.to_json()
    for o, d in zip(obj["objects"], conv.shift_m):
        o["snapped_m"] = round(float(d), 4)
    obj["source"] = f"converted by jaxplace convert-plan from {Path(image).name}"
    obj["metres_per_pixel"] = metres_per_pixel
    obj["sensor_ids"] = list(conv.sensor_ids)
    obj["dropped_sensors"] = [f"{s.sensor_id} {s.object} ({s.room}): {s.reason}" for s in conv.dropped]
    obj["sealed_rooms"] = [r.describe() for r in conv.sealed]
    return obj


def too_far(conv, max_snap: float) -> str | None:
    """Why the conversion is refused (the object moved farthest beyond ``max_snap``), or None."""
    far = [i for i, d in enumerate(conv.shift_m) if d > max_snap + 1e-9]
    if not far:
        return None
    i = max(far, key=lambda j: conv.shift_m[j])
    s = conv.sensors[i]
    room = next((r for r in conv.sealed if s.sensor_id in r.sensors), None)
    why = f"; its sensor lies in a {room.describe()}" if room else ""
    more = f"; {len(far) - 1} more object(s) move farther than that" if len(far) > 1 else ""
    hint = (
        " (a doorway drawn closed by a door frame or arc? see --min-wall-thickness, --dark-threshold, --doorways)"
        if room
        else ""
    )
    return (
        f"object {i} ({s.object}, sensor {s.sensor_id}, {s.room or 'no room'}) would move {conv.shift_m[i]:.2f} m "
        f"from its sensor to the nearest free cell of the home, more than --max-snap {max_snap:g} m{why}{more}{hint}"
    )


__all__ = [
    "BYTES_PER_PIXEL",
    "DEFAULT_MAX_OBJECTS",
    "DEFAULT_MAX_SNAP",
    "MAX_IMAGE_PIXELS",
    "NEAREST_CHUNK_BYTES",
    "decode_image",
    "environment_json",
    "open_image",
    "open_lazily",
    "read_boxes",
    "too_far",
    "Conversion",
    "SealedRoom",
    "Sensor",
    "clear_rects",
    "convert",
    "convert_plan",
    "disk",
    "draw_segments",
    "enclosed",
    "home_region",
    "nearest_free",
    "read_image",
    "read_sensor_table",
    "resample",
    "sealed_rooms",
    "wall_mask",
]
