"""``jaxplace evaluate``: the closed-loop comparison of the paper's Table I.

Writes, into ``--out`` (default ``results/``), as one set (``formats.files.write_folder``):

* ``table1.md`` / ``table1.csv``: per approach mean and std of every metric, and a
  paired t-test (t, p) of jaxplace against each other approach per metric;
* ``table1.json``: the same plus every setting and seed used;
* ``per_trajectory.csv``: one row per trajectory and approach with every metric, so
  anyone can redo the statistics.

``--params FILE`` sets the planner's parameters from a parameters file (the keys of
a scenario's ``params``, such as ``jaxplace tune``'s ``params.json``); ``--set`` wins.

Bad input (an environment file with no free cell, objects unreachable from each
other, an unknown class, too few objects for a trajectory of two, a nonsense flag
value, an ``--out`` that cannot be written) prints one line naming the file and
field and exits with status 2 before anything is simulated, leaving nothing behind.
"""

from __future__ import annotations

import argparse
import os
import sys

from jaxplace.evaluation.pipeline import DEFAULT_TRAJECTORIES, INTERACTIONS

PROG = "jaxplace"
EXIT_USAGE = 2
DEFAULT_OUT = "results"


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= v < 2**32:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**32), got {v}")
    return v


def trajectories(text: str):
    """``--trajectories``: a positive count, or ``real`` (recorded sequences replayed)."""
    if text == "real":
        return "real"
    return positive_int(text)


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument(
        "--trajectories",
        type=trajectories,
        default=DEFAULT_TRAJECTORIES,
        metavar="N|real",
        help=f"number of test trajectories (default {DEFAULT_TRAJECTORIES}, as in the paper), or 'real': "
        "MIT PlaceLab subject 1's second-week activity instances replayed (with --envs mitlab1)",
    )
    p.add_argument(
        "--interaction",
        choices=INTERACTIONS,
        default=None,
        help="prior knowledge: 'generated' (learned from 128 sequences of the routine model; default for "
        "generated trajectories) or 'mitlab1' (learned from subject 1's first week; default with "
        "--trajectories real). Q-learning trains on the same sequences.",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of training data, trajectories and noise (default 0)")
    p.add_argument(
        "--approaches",
        default=None,
        metavar="A,B,..",
        help="comma-separated approaches (default: jaxplace,predictive,qlearning,follower,static,oracle)",
    )
    p.add_argument(
        "--envs",
        default=None,
        metavar="DIR|NAMES",
        help="a folder of environment JSON files, or comma-separated built-in names or files (default: home_0..home_7)",
    )
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default {DEFAULT_OUT}/)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a setting (repeatable), e.g. --set robot_speed=0.8; the keys are those of "
        "jaxplace.sim.settings.SETTINGS (simulation, sampling and planner settings)",
    )
    p.add_argument(
        "--params",
        default=None,
        metavar="FILE",
        help="planner parameters (keys of a scenario's 'params', e.g. jaxplace tune's params.json); --set wins over it",
    )
    p.add_argument("--chunk", type=positive_int, default=128, help="trajectories per compiled batch (default 128)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``evaluate`` on the CLI's subparsers; ``run`` is its command."""
    p = subparsers.add_parser("evaluate", help="closed-loop comparison of the approaches (the paper's Table I)")
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """The ``evaluate`` command: returns the exit status (2 on bad input)."""
    from jaxplace.errors import InputError
    from jaxplace.evaluation import inputs
    from jaxplace.evaluation.pipeline import evaluate
    from jaxplace.evaluation.report import OUTPUT_FILES, output_files
    from jaxplace.formats.files import check_output_dir, write_folder

    try:
        approaches = inputs.approaches(args.approaches)
        from_file = {} if args.params is None else inputs.params_file(args.params)
        values = {**from_file, **inputs.overrides(args.set)}
        check_output_dir(args.out, OUTPUT_FILES)
        envs, labels = inputs.environments(args.envs)
        protocol = inputs.protocol(values, envs)
        ev = evaluate(
            list(zip(envs, labels)),
            args.trajectories,
            args.seed,
            approaches,
            protocol=protocol,
            training=args.interaction,
            chunk=args.chunk,
            progress=not args.quiet,
        )
        if args.params is not None:
            ev.record["params_file"] = {"path": args.params, "values": from_file}
        files = output_files(ev)
        write_folder(args.out, files)
    except InputError as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_USAGE
    if not args.quiet:
        print(files["table1.md"])
        print(f"wrote {', '.join(os.path.join(args.out, f) for f in OUTPUT_FILES)}", file=sys.stderr)
    return 0


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise _ArgError(message)


def main(argv: list[str] | None = None) -> int:
    """``python -m jaxplace.evaluation.cli [flags]``."""
    parser = add_arguments(_Parser(prog=f"{PROG} evaluate", description=__doc__.split("\n\n")[0]))
    try:
        args = parser.parse_args(argv)
    except _ArgError as e:
        print(f"{PROG} evaluate: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
