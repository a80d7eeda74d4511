"""``jaxplace convert-map``: a robot's map (Nav2 ``map_server`` files) to an
environment file, and an environment file to a robot's map.

    jaxplace convert-map MAP.yaml --out ENV.json [--objects FILE] [--resolution M]
                         [--max-snap METRES] [--name NAME] [--quiet]
    jaxplace convert-map ENV.json --out DIR [--resolution M] [--quiet]

The direction follows the input's suffix. A map file (``.yaml``, ``.yml``) and its
image, with the objects of ``--objects`` (YAML, or JSON for ``.json``; positions in
metres in the map frame), become an environment file whose ``origin`` is the map's
(``formats.nav2``: free cells are the pixels ``map_server`` reads as free, everything
else is blocked; ``--resolution`` brings the map to coarser cells, a whole multiple
of its own, free only where every pixel is). An object on a blocked cell moves to the
nearest free cell, recorded per object as ``snapped_m``; one farther than
``--max-snap`` (default 0.5 m) is refused. An environment file (``.json``) becomes the
folder ``DIR`` holding ``map.yaml``, ``map.pgm`` and ``objects.yaml``, as Nav2's
``map_saver`` writes a trinary map; ``--resolution`` there is the image's metres per
pixel (each cell written as k x k pixels).

Work sized first: the objects of ``--objects`` (``--max-objects``, default 1,000), the
image's pixels from its header (``--max-pixels``, default 64 M; 16,384 a side), its
grid (4,096 cells a side) and the memory of reading it are checked before it is
decoded.

Bad input: one line on stderr, exit status 2, nothing written (``--out`` is checked
before anything is read; the folder is committed as one set).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from jaxplace.cli import PROG
from jaxplace.cli import args as cli_args
from jaxplace.cli.args import number

MAP_SUFFIXES = (".yaml", ".yml")


def add_parser(subparsers):
    from jaxplace.formats.environment import MAX_RESOLUTION, MIN_RESOLUTION
    from jaxplace.formats.floorplan import DEFAULT_MAX_SNAP

    p = subparsers.add_parser(
        "convert-map",
        help="convert a robot's map (Nav2 map_server YAML + image) to an environment, or an environment to one",
        description="MAP.yaml (a Nav2 map_server map file and its image) with the objects of --objects becomes the "
        "environment file --out ENV.json; ENV.json becomes the Nav2 map folder --out DIR (map.yaml, map.pgm, "
        "objects.yaml). The direction follows the input's suffix (docs/robot.md).",
    )
    p.add_argument("input", metavar="MAP.yaml|ENV.json", help="a Nav2 map file (.yaml, .yml) or an environment file")
    p.add_argument("--out", required=True, metavar="ENV.json|DIR", help="the environment file, or the map folder")
    p.add_argument(
        "--objects",
        metavar="FILE",
        help="the objects (and optional waypoints) in metres in the map frame: YAML, or JSON if it ends in .json "
        "(map to environment only)",
    )
    p.add_argument(
        "--resolution",
        type=number(MIN_RESOLUTION, MAX_RESOLUTION),
        default=None,
        metavar="M",
        help="metres per cell of the environment, a whole multiple of the map's (default: the map's own); "
        "writing a map: metres per pixel of its image, the environment's divided by a whole number "
        "(default: the environment's)",
    )
    p.add_argument(
        "--max-snap",
        type=number(0.0, 1e3),
        default=None,
        metavar="METRES",
        help="refuse if an object on a blocked cell would move farther than this to a free cell "
        f"(default {DEFAULT_MAX_SNAP}; map to environment only)",
    )
    p.add_argument(
        "--name",
        help="the environment's name (default: the objects file's name, else the map file's stem; map to environment only)",
    )
    cli_args.add_max_pixels(p, "the map's image (map to environment)")
    cli_args.add_max_objects(p, "objects of --objects")
    p.add_argument("--quiet", action="store_true", help="no report on stderr")
    p.set_defaults(func=run)
    return p


def _only_from_map(args) -> None:
    from jaxplace.base.errors import InputError

    for flag, value in (("--objects", args.objects), ("--max-snap", args.max_snap), ("--name", args.name)):
        if value is not None:
            raise InputError(
                f"applies to reading a map file (MAP.yaml), not to writing one from {args.input}", field=flag
            )


def _from_map(args) -> int:
    from jaxplace.base.errors import Where
    from jaxplace.formats import nav2
    from jaxplace.formats.environment import parse_environment
    from jaxplace.formats.files import check_output_file, write_file
    from jaxplace.formats.floorplan import DEFAULT_MAX_SNAP

    check_output_file(args.out)
    max_snap = DEFAULT_MAX_SNAP if args.max_snap is None else args.max_snap
    conv = nav2.convert(args.input, args.objects, resolution=args.resolution, max_snap=max_snap, name=args.name,
                        max_pixels=args.max_pixels, max_objects=args.max_objects)  # fmt: skip
    obj = nav2.environment_json(conv)
    parse_environment(json.loads(json.dumps(obj)), Where(file=args.out))  # what is written loads back
    write_file(args.out, json.dumps(obj, indent=1) + "\n")
    if not args.quiet:
        env, k = conv.env, conv.factor
        moved = f", moved at most {conv.snapped_m.max():.2f} m" if env.num_objects else ""
        print(
            f"{PROG} convert-map: wrote {args.out}: {env.shape[0]} x {env.shape[1]} cells of {env.resolution:g} m "
            f"({k} x {k} pixels of {conv.info.resolution:g} m each), {int(env.free.sum())} free, origin "
            f"({env.origin[0]:g}, {env.origin[1]:g}) m; {env.num_objects} objects{moved}",
            file=sys.stderr,
        )
        if conv.unknown_read_free:
            print(
                f"  note: {conv.unknown_read_free} pixels of grey 205 (map_saver's unknown) read as free under "
                f"free_thresh {conv.info.free_thresh:g}, as map_server reads them; a free_thresh below 0.196 "
                "keeps them blocked",
                file=sys.stderr,
            )
    return 0


def _to_map(args) -> int:
    from jaxplace.formats import nav2
    from jaxplace.formats.environment import load_environment
    from jaxplace.formats.files import check_output_dir, write_folder

    _only_from_map(args)
    names = [nav2.MAP_FILE, nav2.IMAGE_FILE, nav2.OBJECTS_FILE]
    check_output_dir(args.out, names)
    env = load_environment(args.input)
    files = nav2.nav2_files(env, resolution=args.resolution)
    write_folder(args.out, files)
    if not args.quiet:
        res = env.resolution if args.resolution is None else args.resolution
        k = round(env.resolution / res)
        print(
            f"{PROG} convert-map: wrote {args.out}: {', '.join(names)} ({env.shape[1] * k} x {env.shape[0] * k} "
            f"pixels of {res:g} m, origin ({env.origin[0]:g}, {env.origin[1]:g}) m); {env.num_objects} objects",
            file=sys.stderr,
        )
    return 0


def run(args) -> int:
    """The ``convert-map`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.base.errors import InputError

    suffix = Path(args.input).suffix.lower()
    if suffix in MAP_SUFFIXES:
        return _from_map(args)
    if suffix == ".json":
        return _to_map(args)
    raise InputError(
        "give a Nav2 map file (.yaml, .yml) to read, or an environment file (.json) to write as a map",
        file=args.input,
    )


__all__ = ["MAP_SUFFIXES", "add_parser", "run"]
