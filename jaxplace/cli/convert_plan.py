"""``jaxplace convert-plan``: a floor-plan image and its sensor tables -> an environment file.

    jaxplace convert-plan IMAGE --sensors CSV --classes CSV --scale M_PER_PX --out ENV.json
                          [--overlay PNG] [--max-snap METRES] [--resolution M] [--name NAME]
                          [--min-wall-thickness PX] [--dark-threshold LEVEL]
                          [--doorways CSV] [--extra-walls CSV] [--quiet]

The converter of ``formats.floorplan`` behind a command. ``--sensors``: pixel positions
``sensor_id,x,y[,note]``; ``--classes``: ``sensor_id,room,object,class,reason`` (an
empty class drops the sensor). Every object is placed on the nearest free cell of the
home; how far it moved is written per object as ``snapped_m``, and the conversion is
refused (exit 2, naming the object and the distance) when one would move farther than
``--max-snap`` (default 0.5 m): a sensor in a room the converter sealed, or a wall
read where there is none. Door frames and door-swing arcs drawn across doorways
would seal the rooms: ``--min-wall-thickness PX`` makes dark strokes thinner than PX
pixels not walls (frames and arcs are lines, walls are thick; the default, 1, keeps
every stroke, since some plans draw their walls as 1-2 px lines: the MIT activity
data's plan does), ``--dark-threshold`` keeps grey lighter than a level out of the walls,
and doorways can be given as data (``--doorways``: ``x0,y0,x1,y1`` pixel rectangles
that are never wall); gaps in outer walls are closed with ``--extra-walls``
(``x0,y0,x1,y1`` segments). Enclosed
rooms that no doorway joins to the home are reported on stderr and in the file
(``sealed_rooms``), never dropped without a word. ``--overlay`` writes the figure to
check the conversion by eye.

Work sized first: the sensor tables' lines (``--max-objects``, default 1,000), the
image's pixels from its header (``--max-pixels``, default 64 M), its grid (4,096
cells a side) and the memory of converting it are checked before anything is decoded.

Bad input: one line on stderr, exit status 2, nothing written (``--out`` and
``--overlay`` are checked before anything is read).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from jaxplace.cli import PROG
from jaxplace.cli import args as cli_args
from jaxplace.cli.args import number as _number


def add_parser(subparsers):
    from jaxplace.formats.environment import MAX_RESOLUTION, MIN_RESOLUTION
    from jaxplace.formats.floorplan import DEFAULT_MAX_SNAP

    p = subparsers.add_parser("convert-plan", help="convert a floor-plan image and sensor tables to an environment")
    p.add_argument("image", metavar="IMAGE", help="the floor plan (PNG, JPEG, ...)")
    p.add_argument("--sensors", required=True, metavar="CSV", help="pixel positions: sensor_id,x,y[,note]")
    p.add_argument("--classes", required=True, metavar="CSV", help="sensor_id,room,object,class,reason")
    p.add_argument("--scale", required=True, type=_number(1e-6, 1e3), metavar="M_PER_PX", help="metres per pixel")
    p.add_argument("--out", required=True, metavar="ENV.json", help="the environment file to write")
    p.add_argument("--overlay", metavar="PNG", help="also write a figure of the grid over the plan")
    p.add_argument(
        "--max-snap",
        type=_number(0.0, 1e3),
        default=DEFAULT_MAX_SNAP,
        metavar="METRES",
        help=f"refuse if an object moves farther than this from its sensor (default {DEFAULT_MAX_SNAP})",
    )
    p.add_argument(
        "--resolution",
        type=_number(MIN_RESOLUTION, MAX_RESOLUTION),
        default=0.25,
        metavar="M",
        help="metres per grid cell (default 0.25)",
    )
    p.add_argument("--name", help="the environment's name (default: the stem of --out)")
    p.add_argument(
        "--min-wall-thickness",
        type=_number(1, 64, integer=True),
        default=1,
        metavar="PX",
        help="dark strokes thinner than this are not walls, e.g. 3 for door frames and arcs (default 1: every stroke)",
    )
    p.add_argument(
        "--dark-threshold",
        type=_number(1, 255, integer=True),
        default=170,
        metavar="LEVEL",
        help="only grey pixels darker than this can be walls (default 170; lower it for light door frames)",
    )
    p.add_argument("--doorways", metavar="CSV", help="x0,y0,x1,y1 pixel rectangles that are never wall")
    p.add_argument("--extra-walls", metavar="CSV", help="x0,y0,x1,y1 pixel segments drawn in as walls")
    cli_args.add_max_pixels(p, "the plan image")
    cli_args.add_max_objects(p, "sensor rows (lines after the header of --sensors and --classes)")
    p.add_argument("--quiet", action="store_true", help="no report on stderr")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """The ``convert-plan`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.base.errors import InputError, Where
    from jaxplace.formats import floorplan
    from jaxplace.formats.environment import parse_environment
    from jaxplace.formats.files import check_output_file, save_figure, write_file
    from jaxplace.formats.floorplan import environment_json, read_boxes, too_far

    out = check_output_file(args.out)
    if args.overlay is not None:
        overlay = check_output_file(args.overlay, parents=True)
        if overlay.absolute() == out.absolute():
            raise InputError("--overlay and --out name the same file", file=args.overlay, field="--overlay")
    doorways = read_boxes(args.doorways, "--doorways") if args.doorways else []
    extra = read_boxes(args.extra_walls, "--extra-walls") if args.extra_walls else []
    conv = floorplan.convert_plan(
        args.image,
        args.sensors,
        args.classes,
        args.scale,
        args.resolution,
        name=args.name or Path(args.out).stem or "plan",
        dark_threshold=args.dark_threshold,
        min_wall_thickness_px=args.min_wall_thickness,
        doorways_px=doorways,
        extra_walls_px=extra,
        max_pixels=args.max_pixels,
        max_objects=args.max_objects,
    )
    refusal = too_far(conv, args.max_snap)
    if refusal:
        raise InputError(refusal, file=args.image, field="--max-snap")
    obj = environment_json(conv, name=conv.env.name, image=args.image, metres_per_pixel=args.scale)
    parse_environment(json.loads(json.dumps(obj)), Where(file=args.out))  # what is written loads back
    if args.overlay is not None:
        import matplotlib.pyplot as plt

        from jaxplace.plots.floorplan import overlay_figure

        fig = overlay_figure(floorplan.read_image(args.image, args.max_pixels), conv)
        save_figure(fig, args.overlay)
        plt.close(fig)
    write_file(args.out, json.dumps(obj, indent=1) + "\n")
    if not args.quiet:
        env = conv.env
        moved = f", moved at most {conv.shift_m.max():.2f} m" if env.num_objects else ""
        print(
            f"{PROG} convert-plan: wrote {args.out}: {env.shape[0]} x {env.shape[1]} cells of {env.resolution:g} m, "
            f"{int(env.free.sum())} free; {env.num_objects} objects{moved}; {len(conv.dropped)} sensor(s) dropped; "
            f"{len(conv.sealed)} sealed room(s)",
            file=sys.stderr,
        )
        for room in conv.sealed:
            print(f"  {room.describe()}", file=sys.stderr)
    return 0


__all__ = ["add_parser", "run"]
