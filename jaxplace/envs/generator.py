"""Seeded generator of the 8 built-in apartments (paper IV-A).

The paper evaluates in 8 simulated homes of 100 to 150 m^2 at 0.25 m with 110
objects of the 17 classes, built in the V-REP editor; those homes were not
published, so jaxplace ships apartments drawn by this generator instead
(``jaxplace/envs/data/home_0.json`` .. ``home_7.json``, written by
``write_homes("jaxplace/envs/data")``).

One apartment:

1. A rectangular floor plan with an interior (inside the 1-cell outer wall) of
   100 to 150 m^2 (the *area* reported and tested), aspect ratio 1 to 1.4.
2. Rooms by binary space partitioning: the largest room is split across its longer
   side (split between 35 % and 65 %, no room side under 2 m, aspect <= 2.6) by a
   1-cell (0.25 m) wall until there are 6 or 7 rooms. Each split wall gets one
   doorway of 3 or 4 cells (0.75 or 1.0 m) where both sides are room floor, so by
   induction over the split tree all rooms are connected.
3. Room kinds by size: the largest is the living room, then kitchen and bedroom
   (in random order), office, a second bedroom (7 rooms only), hall, and the
   smallest is the bathroom.
4. Objects: each object comes with a piece of furniture (blocked cells) of a
   plausible footprint (a bed 1.5 x 2 m, a sofa 2 x 0.75 m, a fridge 0.75 x 0.75 m,
   ...) against a room wall (tables: free-standing), in a room of a kind that fits
   its class (a bed in a bedroom, a microwave in the kitchen, a laptop on a desk in
   the office, ...). The object's cell, where a person stands to use it, is the
   free cell in front of the middle of the furniture. Furniture keeps 2 free cells
   from other furniture and from doorways; object cells are 2 cells apart or more.
   A piece is only accepted if afterwards all free space is still one connected
   component, and the free space eroded by a 3 x 3 cell square (where a 0.75 m wide
   body fits) is connected too and touches every object cell: every object can be
   reached through passages at least 3 cells wide.
5. Classes: every home has an object of each activity; across the 8 homes there are
   exactly 110 objects covering all 17 classes (12 core classes in every home plus
   14 extras, the 5 rarer classes among them).

Everything is drawn from ``np.random.default_rng(seed)``: the same seed gives the
same apartments. Each home also stores 16 waypoint cells for detours (see
``jaxplace.formats.environment.default_waypoints``) under the JSON key ``"waypoints"``
and its rooms and doorways (``"rooms"``, ``"doors"``), which the environment loader
keeps as metadata.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from jaxplace.base import grid
from jaxplace.core.interaction import ACTIVITY_OF, CLASS_INDEX, CLASSES
from jaxplace.formats.environment import Environment, default_waypoints

RESOLUTION = 0.25  # m per cell
AREA_RANGE = (100.0, 150.0)  # m^2, interior inside the outer wall
MIN_ROOM_SIDE = 8  # cells (2 m)
MAX_ROOM_ASPECT = 2.6
DOOR_WIDTHS = (3, 4)  # cells (0.75 m, 1.0 m)
CLEARANCE = 2  # cells kept free between furniture, and around doorways
NUM_WAYPOINTS = 16
NUM_HOMES = 8
TOTAL_OBJECTS = 110

#: Classes every home has (all 4 activities).
CORE_CLASSES = (
    "bed",
    "wardrobe",
    "sofa",
    "refrigerator",
    "microwave",
    "coffee machine",
    "cup",
    "table",
    "chair",
    "laptop",
    "toilet",
    "washbasin",
)
#: Extras that must appear at least once over the homes (the classes not in the core).
RARE_CLASSES = ("bathtub", "bottle", "workbench", "whiteboard", "cupboard")
#: Further extras are drawn from these.
EXTRA_POOL = RARE_CLASSES + ("cup", "chair", "table", "wardrobe", "bed", "laptop")


class Furniture(NamedTuple):
    width: float  # m, along the wall (long side for free-standing pieces)
    depth: float  # m, away from the wall
    free_standing: bool  # True: in the open room (tables), else against a wall
    rooms: tuple[str, ...]  # room kinds where it goes, in order of preference


#: Furniture per class: footprint and the rooms it belongs in.
FURNITURE: dict[str, Furniture] = {
    "bed": Furniture(1.5, 2.0, False, ("bedroom",)),
    "wardrobe": Furniture(1.5, 0.5, False, ("bedroom", "hall")),
    "sofa": Furniture(2.0, 0.75, False, ("living room",)),
    "bottle": Furniture(0.5, 0.5, False, ("kitchen", "living room")),
    "cup": Furniture(0.5, 0.5, False, ("kitchen", "living room", "office")),
    "microwave": Furniture(0.5, 0.5, False, ("kitchen",)),
    "workbench": Furniture(1.5, 0.75, False, ("kitchen", "office")),
    "refrigerator": Furniture(0.75, 0.75, False, ("kitchen",)),
    "coffee machine": Furniture(0.5, 0.5, False, ("kitchen", "office")),
    "chair": Furniture(0.5, 0.5, False, ("office", "living room", "kitchen", "bedroom")),
    "table": Furniture(1.5, 1.0, True, ("living room", "kitchen", "office")),
    "laptop": Furniture(1.25, 0.75, False, ("office", "bedroom", "living room")),
    "whiteboard": Furniture(1.5, 0.25, False, ("office",)),
    "cupboard": Furniture(1.0, 0.5, False, ("kitchen", "office", "hall", "bedroom")),
    "toilet": Furniture(0.5, 0.75, False, ("bathroom",)),
    "washbasin": Furniture(0.75, 0.5, False, ("bathroom",)),
    "bathtub": Furniture(1.75, 0.75, False, ("bathroom",)),
}


class Room(NamedTuple):
    kind: str
    r0: int  # interior cells [r0, r1) x [c0, c1), full-grid coordinates
    c0: int
    r1: int
    c1: int

    @property
    def cells(self) -> int:
        return (self.r1 - self.r0) * (self.c1 - self.c0)


class Door(NamedTuple):
    axis: int  # 0: the wall is a row (door spans columns), 1: the wall is a column
    line: int  # the wall's row (axis 0) or column (axis 1)
    start: int  # first door cell along the wall
    width: int  # cells

    def cells(self) -> list[tuple[int, int]]:
        along = range(self.start, self.start + self.width)
        return [(self.line, a) if self.axis == 0 else (a, self.line) for a in along]


class Home(NamedTuple):
    """One generated apartment: the environment plus what the generator knows."""

    env: Environment
    waypoints: np.ndarray  # int32 [NUM_WAYPOINTS, 2]
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    area_m2: float  # interior inside the outer wall


class _Split(NamedTuple):
    axis: int
    line: int
    lo: int  # span of the wall along its line, [lo, hi)
    hi: int


# --------------------------------------------------------------------------- floor plan


def _outline(rng: np.random.Generator) -> tuple[int, int]:
    """Interior rows x cols with an area in AREA_RANGE (a 2 m^2 margin at each end)."""
    lo, hi = AREA_RANGE
    area = rng.uniform(lo + 2.0, hi - 2.0)
    aspect = rng.uniform(1.0, 1.4)
    cells = area / RESOLUTION**2
    rows = int(round(math.sqrt(cells / aspect)))
    cols = int(round(cells / rows))
    if rng.random() < 0.5:
        rows, cols = cols, rows
    return rows, cols


def _split_rooms(rng: np.random.Generator, rows: int, cols: int, n_rooms: int):
    """BSP of the interior into rectangles; None if the draw fails the size rules."""
    rects = [(1, 1, 1 + rows, 1 + cols)]
    splits: list[_Split] = []
    while len(rects) < n_rooms:
        i = max(range(len(rects)), key=lambda k: (rects[k][2] - rects[k][0]) * (rects[k][3] - rects[k][1]))
        r0, c0, r1, c1 = rects[i]
        h, w = r1 - r0, c1 - c0
        axis = 0 if h > w or (h == w and rng.random() < 0.5) else 1  # 0: horizontal wall
        length = h if axis == 0 else w
        lo = max(MIN_ROOM_SIDE, int(math.ceil(0.35 * length)))
        hi = min(length - 1 - MIN_ROOM_SIDE, int(math.floor(0.65 * length)))
        if hi < lo:
            return None
        cut = int(rng.integers(lo, hi + 1))
        if axis == 0:
            line = r0 + cut
            a, b = (r0, c0, line, c1), (line + 1, c0, r1, c1)
            splits.append(_Split(0, line, c0, c1))
        else:
            line = c0 + cut
            a, b = (r0, c0, r1, line), (r0, line + 1, r1, c1)
            splits.append(_Split(1, line, r0, r1))
        rects[i : i + 1] = [a, b]
    for r0, c0, r1, c1 in rects:
        h, w = r1 - r0, c1 - c0
        if min(h, w) < MIN_ROOM_SIDE or max(h, w) > MAX_ROOM_ASPECT * min(h, w):
            return None
    return rects, splits


def _room_kinds(rng: np.random.Generator, n_rooms: int) -> list[str]:
    """Kinds by decreasing room size."""
    middle = ["kitchen", "bedroom"]
    rng.shuffle(middle)
    kinds = ["living room", *middle, "office"]
    if n_rooms == 7:
        kinds.append("bedroom")
    return [*kinds, "hall", "bathroom"]


def _carve_doors(rng: np.random.Generator, free: np.ndarray, splits: list[_Split]) -> list[Door] | None:
    doors = []
    for s in splits:
        width = int(rng.choice(DOOR_WIDTHS))
        ok = []
        for start in range(s.lo + 1, s.hi - width):
            # the door, plus one cell at each end, must have room floor on both sides
            span = range(start - 1, start + width + 1)
            if s.axis == 0:
                sides = [free[s.line - 1, a] and free[s.line + 1, a] for a in span]
            else:
                sides = [free[a, s.line - 1] and free[a, s.line + 1] for a in span]
            if all(sides):
                ok.append(start)
        if not ok:
            return None
        door = Door(s.axis, s.line, int(rng.choice(ok)), width)
        doors.append(door)
    for d in doors:
        for cell in d.cells():
            free[cell] = True
    return doors


# --------------------------------------------------------------------------- furniture


def wide_space(free: np.ndarray) -> np.ndarray:
    """Free cells whose 3 x 3 neighbourhood is free (a 0.75 m body fits there)."""
    return ndimage.binary_erosion(free, structure=np.ones((3, 3), bool), border_value=0)


def wide_reach_ok(free: np.ndarray, obj_cells: list[tuple[int, int]]) -> bool:
    """The wide space is one component and touches (8-neighbourhood) every object cell."""
    wide = wide_space(free)
    if not grid.is_connected(wide):
        return False
    near = ndimage.binary_dilation(wide, structure=np.ones((3, 3), bool))
    return all(near[c] for c in obj_cells)


def _candidates(room: Room, fw: int, fd: int, free_standing: bool):
    """Placements (block r0, c0, r1, c1, front cell) of a fw x fd piece in the room."""
    out = []
    if free_standing:
        m = CLEARANCE + 1
        for hh, ww, fronts in ((fd, fw, "ns"), (fw, fd, "we")):
            for r in range(room.r0 + m, room.r1 - m - hh + 1):
                for c in range(room.c0 + m, room.c1 - m - ww + 1):
                    for f in fronts:
                        if f == "n":
                            front = (r - 1, c + ww // 2)
                        elif f == "s":
                            front = (r + hh, c + ww // 2)
                        elif f == "w":
                            front = (r + hh // 2, c - 1)
                        else:
                            front = (r + hh // 2, c + ww)
                        out.append((r, c, r + hh, c + ww, front))
        return out
    # against the north, south, west or east wall of the room
    for c in range(room.c0, room.c1 - fw + 1):
        out.append((room.r0, c, room.r0 + fd, c + fw, (room.r0 + fd, c + fw // 2)))
        out.append((room.r1 - fd, c, room.r1, c + fw, (room.r1 - fd - 1, c + fw // 2)))
    for r in range(room.r0, room.r1 - fw + 1):
        out.append((r, room.c0, r + fw, room.c0 + fd, (r + fw // 2, room.c0 + fd)))
        out.append((r, room.c1 - fd, r + fw, room.c1, (r + fw // 2, room.c1 - fd - 1)))
    return out


def _place(
    rng: np.random.Generator,
    free: np.ndarray,
    furniture: np.ndarray,
    reserved: np.ndarray,
    obj_cells: list[tuple[int, int]],
    room: Room,
    cls: str,
):
    """Put ``cls``'s furniture in ``room``; returns the object cell or None."""
    spec = FURNITURE[cls]
    fw = max(1, int(round(spec.width / RESOLUTION)))
    fd = max(1, int(round(spec.depth / RESOLUTION)))
    cands = _candidates(room, fw, fd, spec.free_standing)
    order = rng.permutation(len(cands))
    h, w = free.shape
    for k in order[:200]:
        r0, c0, r1, c1, front = cands[int(k)]
        if not free[front] or reserved[front]:
            continue
        if any(max(abs(front[0] - a), abs(front[1] - b)) < 2 for a, b in obj_cells):
            continue
        block = np.s_[r0:r1, c0:c1]
        if not free[block].all() or reserved[block].any():
            continue
        g0, g1 = max(r0 - CLEARANCE, 0), min(r1 + CLEARANCE, h)
        h0, h1 = max(c0 - CLEARANCE, 0), min(c1 + CLEARANCE, w)
        if furniture[g0:g1, h0:h1].any():
            continue
        # the front cell and the cells next to it stay clear of any furniture
        trial = free.copy()
        trial[block] = False
        if not grid.is_connected(trial) or not wide_reach_ok(trial, [*obj_cells, front]):
            continue
        free[block] = False
        furniture[block] = True
        return front
    return None


# --------------------------------------------------------------------------- homes


def home_classes(rng: np.random.Generator, n_homes: int = NUM_HOMES, total: int = TOTAL_OBJECTS) -> list[list[str]]:
    """Object classes per home: the core in each, plus extras (every rare class once,
    the rest drawn from ``EXTRA_POOL``) dealt round-robin, ``total`` objects in all."""
    n_extra = total - n_homes * len(CORE_CLASSES)
    if n_extra < len(RARE_CLASSES):
        raise ValueError(f"home_classes: {total} objects cannot cover all {len(CLASSES)} classes in {n_homes} homes")
    extra = list(RARE_CLASSES) + [str(x) for x in rng.choice(EXTRA_POOL, n_extra - len(RARE_CLASSES))]
    rng.shuffle(extra)
    homes = [list(CORE_CLASSES) for _ in range(n_homes)]
    for i, cls in enumerate(extra):
        homes[i % n_homes].append(cls)
    return homes


def _try_home(rng: np.random.Generator, classes: list[str], name: str) -> Home | None:
    rows, cols = _outline(rng)
    n_rooms = int(rng.choice((6, 7)))
    bsp = _split_rooms(rng, rows, cols, n_rooms)
    if bsp is None:
        return None
    rects, splits = bsp
    free = np.zeros((rows + 2, cols + 2), bool)
    for r0, c0, r1, c1 in rects:
        free[r0:r1, c0:c1] = True
    doors = _carve_doors(rng, free, splits)
    if doors is None or not grid.is_connected(free):
        return None
    by_size = sorted(range(len(rects)), key=lambda k: -((rects[k][2] - rects[k][0]) * (rects[k][3] - rects[k][1])))
    kinds = _room_kinds(rng, len(rects))
    rooms = [None] * len(rects)
    for kind, k in zip(kinds, by_size):
        rooms[k] = Room(kind, *rects[k])
    reserved = np.zeros_like(free)
    for d in doors:
        for r, c in d.cells():
            reserved[max(r - CLEARANCE, 0) : r + CLEARANCE + 1, max(c - CLEARANCE, 0) : c + CLEARANCE + 1] = True
    furniture = np.zeros_like(free)
    # big pieces first; the rest in random order
    order = sorted(classes, key=lambda c: -FURNITURE[c].width * FURNITURE[c].depth)
    cells, placed, names = [], [], []
    counts: dict[str, int] = {}
    for cls in order:
        front = None
        for kind in FURNITURE[cls].rooms:
            options = [r for r in rooms if r.kind == kind]
            for i in rng.permutation(len(options)):
                room = options[int(i)]
                front = _place(rng, free, furniture, reserved, cells, room, cls)
                if front is not None:
                    break
            if front is not None:
                break
        if front is None:
            return None
        counts[cls] = counts.get(cls, 0) + 1
        cells.append(front)
        placed.append(CLASS_INDEX[cls])
        names.append(f"{cls} {counts[cls]} ({room.kind})")
    env = Environment(
        free=free,
        resolution=RESOLUTION,
        obj_cell=np.array(cells, np.int32).reshape(-1, 2),
        obj_class=np.array(placed, np.int32),
        name=name,
        obj_name=tuple(names),
    )
    return Home(
        env=env,
        waypoints=default_waypoints(env, NUM_WAYPOINTS),
        rooms=tuple(rooms),
        doors=tuple(doors),
        area_m2=rows * cols * RESOLUTION**2,
    )


def generate_home(rng: np.random.Generator, classes: list[str], name: str = "home", max_attempts: int = 500) -> Home:
    """One apartment with one object of each entry of ``classes`` (drawn from ``rng``)."""
    for _ in range(max_attempts):
        home = _try_home(rng, classes, name)
        if home is not None:
            return home
    raise RuntimeError(f"generate_home: no valid apartment for {name!r} in {max_attempts} attempts")


def generate_home_details(seed: int = 0, n_homes: int = NUM_HOMES, total_objects: int = TOTAL_OBJECTS) -> list[Home]:
    """The apartments with their waypoints, rooms and doorways."""
    rng = np.random.default_rng(seed)
    per_home = home_classes(rng, n_homes, total_objects)
    return [generate_home(rng, classes, f"home_{i}") for i, classes in enumerate(per_home)]


def generate_homes(seed: int = 0, n_homes: int = NUM_HOMES, total_objects: int = TOTAL_OBJECTS) -> list[Environment]:
    """The built-in apartments (``seed = 0``) as environments."""
    return [h.env for h in generate_home_details(seed, n_homes, total_objects)]


def home_json(home: Home, seed: int) -> dict:
    """The environment JSON of a home, plus its waypoints, rooms and doorways."""
    env = home.env
    counts = {a: 0 for a in dict.fromkeys(ACTIVITY_OF.values())}
    for c in env.obj_class:
        counts[ACTIVITY_OF[CLASSES[int(c)]]] += 1
    kinds = ", ".join(r.kind for r in home.rooms)
    obj = env.to_json()
    obj["description"] = (
        f"Generated apartment ({home.area_m2:.2f} m^2 inside the outer wall, "
        f"{env.shape[0]} x {env.shape[1]} cells of {env.resolution} m; rooms: {kinds}; "
        f"{env.num_objects} objects). Made by `envs.generator.write_homes` with seed {seed}."
    )
    obj["waypoints"] = home.waypoints.tolist()
    obj["rooms"] = [{"kind": r.kind, "cells": [r.r0, r.c0, r.r1, r.c1]} for r in home.rooms]
    obj["doors"] = [[list(c) for c in d.cells()] for d in home.doors]
    order = ["name", "description", "resolution", "map", "objects", "waypoints", "rooms", "doors"]
    return {k: obj[k] for k in order}


def write_homes(out_dir, seed: int = 0) -> list[Path]:
    """Write ``home_0.json`` .. ``home_7.json`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, home in enumerate(generate_home_details(seed)):
        p = out / f"home_{i}.json"
        p.write_text(_dumps(home_json(home, seed)) + "\n")
        paths.append(p)
    return paths


def _dumps(obj: dict) -> str:
    """JSON with one map row per line and each object / cell on one line."""
    lines = ["{"]
    items = list(obj.items())
    for n, (k, v) in enumerate(items):
        comma = "," if n < len(items) - 1 else ""
        if isinstance(v, list) and v:
            inner = [f"    {json.dumps(x)}" for x in v]
            lines.append(f"  {json.dumps(k)}: [\n" + ",\n".join(inner) + f"\n  ]{comma}")
        else:
            lines.append(f"  {json.dumps(k)}: {json.dumps(v)}{comma}")
    lines.append("}")
    return "\n".join(lines)
