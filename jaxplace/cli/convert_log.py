"""``jaxplace convert-log``: a time-stamped object-use log becomes a trajectory file.

``jaxplace convert-log LOG.csv --env ENV.json --out TRAJ.json [--gap-min M]
[--split-at TIME]``: the log's uses (``formats.activity_log``: CSV columns
``start,end,object``) cut into trajectories at gaps of more than ``M`` minutes, on
the environment ``ENV`` (a file or a built-in name), written as a trajectory file
(``formats.trajectories``; CSV if ``--out`` ends in ``.csv``, else JSON) that
``jaxplace evaluate --trajectories`` and ``--train`` read. With ``--split-at TIME``
the trajectories that begin before ``TIME`` go to ``OUT``'s stem plus ``.train``,
the others to its stem plus ``.test`` (``--out home.json`` writes
``home.train.json`` and ``home.test.json``).

A log of more lines than ``--max-rows`` (default 1,000,000), or too large for the
memory, is refused before it is parsed.

Bad input (a log with an unparseable time, an end before its start, an object the
environment does not have, an unknown column) prints one line naming the file, the
line and the field, exits with status 2 and writes nothing.
"""

from __future__ import annotations

import sys

from jaxplace.cli.args import non_negative, positive_int


def add_parser(subparsers):
    from jaxplace.formats.activity_log import DEFAULT_GAP_MIN, MAX_ROWS

    p = subparsers.add_parser(
        "convert-log",
        help="turn a time-stamped object-use log (CSV start,end,object) into a trajectory file",
        description="A time-stamped object-use log (CSV with columns start,end,object; ISO times or seconds; "
        "objects by name) becomes a trajectory file for 'jaxplace evaluate --trajectories/--train': uses in order "
        "of their start, a new trajectory after a gap of more than M minutes, consecutive uses of one object "
        "merged, dwell = end - start, stretches of fewer than 2 objects left out (docs/own-data.md).",
    )
    p.add_argument("log", metavar="LOG.csv", help="CSV with columns start,end,object (ISO times or seconds)")
    p.add_argument("--env", required=True, metavar="ENV.json|NAME", help="the environment the objects are named in")
    p.add_argument(
        "--out", required=True, metavar="TRAJ.json", help="trajectory file to write (CSV if it ends in .csv)"
    )
    p.add_argument(
        "--gap-min",
        type=non_negative,
        default=DEFAULT_GAP_MIN,
        metavar="M",
        help=f"a new trajectory begins after a gap of more than M minutes between uses (default {DEFAULT_GAP_MIN:g})",
    )
    p.add_argument(
        "--split-at",
        default=None,
        metavar="TIME",
        help="split at TIME (as the log writes times: ISO or seconds): trajectories beginning before it go to "
        "OUT's stem + '.train', the others to OUT's stem + '.test' (--out home.json writes home.train.json and "
        "home.test.json); nothing is written to OUT itself",
    )
    p.add_argument(
        "--max-rows",
        type=positive_int,
        default=MAX_ROWS,
        metavar="N",
        help=f"refuse a log of more than N lines after its first before parsing it (default {MAX_ROWS:,})",
    )
    p.add_argument("--quiet", action="store_true", help="no summary on stderr")
    p.set_defaults(func=run)
    return p


def _text(path, recorded, envs, source: str) -> str:
    from jaxplace.formats import trajectories as tf

    if str(path).lower().endswith(".csv"):
        return tf.to_csv(recorded, envs)
    return tf.dumps(tf.to_json(recorded, envs, source=source))


def run(args) -> int:
    """The ``convert-log`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.base.errors import InputError, Where
    from jaxplace.evaluation import inputs
    from jaxplace.formats import activity_log
    from jaxplace.formats.files import check_output_file, write_file

    split = args.split_at is not None
    outs = activity_log.split_paths(args.out) if split else (args.out,)
    for o in outs:
        check_output_file(o)
    loaded = inputs.load_envs(args.env)
    if len(loaded) != 1:
        raise InputError(f"give one environment, got {len(loaded)}", field="--env")
    env = loaded[0][0]
    uses, kind, origin = activity_log.load_log(args.log, env, args.max_rows)
    conv = activity_log.convert(uses, kind, origin, args.gap_min)
    if not conv.trajectories:
        raise InputError(
            f"no trajectory of at least 2 objects among {len(uses)} uses (a larger --gap-min joins more uses)",
            file=args.log,
        )
    source = f"jaxplace convert-log {args.log} --gap-min {args.gap_min:g}"
    if split:
        parts = activity_log.split(conv, args.split_at, Where(field="--split-at"))
        for name, part in zip(("before", "at or after"), parts):
            if not part:
                raise InputError(f"no trajectory begins {name} {args.split_at!r}", field="--split-at")
        texts = [_text(o, part, [env], f"{source} --split-at {args.split_at}") for o, part in zip(outs, parts)]
    else:
        parts = [conv.trajectories]
        texts = [_text(args.out, conv.trajectories, [env], source)]
    for o, text in zip(outs, texts):
        write_file(o, text)
    if not args.quiet:
        c = conv.counts
        written = ", ".join(f"{o} ({len(p)} trajectories)" for o, p in zip(outs, parts))
        print(
            f"wrote {written}: {c['uses']} uses, {c['merged_repeats']} repeats merged, "
            f"{c['stretches_dropped_fewer_than_2_objects']} stretches of fewer than 2 objects left out",
            file=sys.stderr,
        )
    return 0


__all__ = ["add_parser", "run"]
