"""``jaxplace sweep CONFIG --out DIR``: the closed-loop evaluation over a grid of
settings, batched and resumable (``evaluation.sweep``, whose doc describes the config
and the outputs); the plots are ``plots.sweep.plot_sweep``'s."""

from __future__ import annotations

import sys

from jaxplace.cli import args as cli_args
from jaxplace.evaluation.sweep import DEFAULT_CHUNK


def add_parser(subparsers):
    p = subparsers.add_parser(
        "sweep", help="the evaluation over a grid of settings, batched and resumable (results.csv, plots)"
    )
    p.add_argument("config", metavar="CONFIG", help="sweep config (YAML or JSON): grid, trajectories, seed, envs, ...")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (rerun the same command to resume)")
    p.add_argument(
        "--chunk",
        type=cli_args.positive_int,
        default=DEFAULT_CHUNK,
        help=f"(combination, trajectory) pairs per compiled call (default {DEFAULT_CHUNK}); lower it to use less "
        "memory (the rows are the same for any value: metrics are finished on the host)",
    )
    cli_args.add_devices(p, "the trajectories")
    cli_args.add_quiet(p)
    p.set_defaults(func=run)
    return p


def _figures(table, out):
    """The sweep's plots (matplotlib is imported only when they are drawn)."""
    from jaxplace.plots.sweep import plot_sweep

    return plot_sweep(table, out)


def run(args) -> int:
    """The ``sweep`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.evaluation.sweep import load_config, run_sweep
    from jaxplace.formats.files import output_lock

    cfg = load_config(args.config)
    with output_lock(args.out):  # two sweeps into one folder would mix their rows
        sw = run_sweep(cfg, args.out, chunk=args.chunk, progress=not args.quiet, figures=_figures, devices=args.devices)
    if not args.quiet:
        print(
            f"{sw.simulated} combination(s) simulated, {sw.skipped} already done; wrote {', '.join(sw.files)}",
            file=sys.stderr,
        )
    return 0


__all__ = ["add_parser", "run"]
