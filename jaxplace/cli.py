"""The ``jaxplace`` command line.

``jaxplace plan FILE [--out OUT] [--params FILE] [--devices N] [--allow-outside-maps]``:
plan every scenario of a scenario file (see ``jaxplace.formats.scenario``) in batches,
sharded over the local devices; JSON ``{"results": [...], "devices": [...]}`` to OUT or
stdout; ``map_file`` paths must stay inside FILE's folder unless
``--allow-outside-maps``. ``jaxplace demo [--out PNG]``: the built-in demo figure. ``jaxplace evaluate``:
the closed-loop comparison of the paper's Table I (``jaxplace.evaluation``).
``jaxplace convert-log``: an object-use log as a trajectory file.
``jaxplace sweep CONFIG --out DIR``: that comparison over a grid of settings, batched
and resumable (``jaxplace.evaluation.sweep``).
``jaxplace convert-plan``: a floor-plan image to an environment file
(``jaxplace.convert_plan``).
``jaxplace tune``: fit the planner's parameters by gradient (``evaluation.tune``).

Bad input prints one line ``jaxplace: error: ...`` on stderr and exits with status
2, without a traceback and without leaving an output file. The command prints
nothing but its own output: JAX's start-up warnings are silenced before any backend
starts, the planner is imported only after the arguments are parsed, and ``plan``
never imports matplotlib or MuJoCo.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import sys

PROG = "jaxplace"
EXIT_USAGE = 2


class UsageError(Exception):
    """A command-line or input error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage block
        raise UsageError(message)


class _Version(argparse.Action):
    """``--version``, read from the package when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from jaxplace import __version__

        print(f"{PROG} {__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    from jaxplace.evaluation.cli import positive_int

    parser = _Parser(prog=PROG, description="Human-aware placement of service robots (RO-MAN 2020), in JAX.")
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("plan", help="plan every scenario of a scenario file (JSON) in one batch")
    p.add_argument("file", metavar="FILE", help='scenario file: one scenario or {"scenarios": [...]}')
    p.add_argument("--out", metavar="OUT", help="write the results here instead of stdout")
    p.add_argument(
        "--allow-outside-maps",
        action="store_true",
        help="read map_file paths outside the scenario file's folder (absolute, '..', symlinks)",
    )
    p.add_argument(
        "--params",
        metavar="FILE",
        help="planner parameters every scenario starts from (keys of a scenario's 'params', e.g. jaxplace "
        "tune's params.json); a scenario's own 'params' win",
    )
    p.add_argument(
        "--devices",
        type=positive_int,
        default=None,
        metavar="N",
        help="local devices to shard the scenarios over (default: all)",
    )
    p.add_argument(
        "--quiet", action="store_true", help="no progress bar (shown when the scenarios are planned in chunks)"
    )
    d = sub.add_parser("demo", help="plan on the built-in apartment and write a figure like the paper's Fig. 3")
    d.add_argument("--out", metavar="PNG", help="where to write the figure")
    from jaxplace.evaluation.cli import add_parser as add_evaluate
    from jaxplace.evaluation.tune_cli import add_parser as add_tune

    add_evaluate(sub)  # it sets its own ``func``
    from jaxplace.evaluation.convert_log import add_parser as add_convert_log

    add_convert_log(sub)
    from jaxplace.evaluation.sweep import add_parser as add_sweep

    add_sweep(sub, figures=_sweep_figures)
    from jaxplace.convert_plan import add_parser as add_convert_plan

    add_convert_plan(sub)  # it sets its own ``func``
    add_tune(sub, _loss_png)
    return parser


def _sweep_figures(table, out):
    """``jaxplace sweep``'s plots (matplotlib is imported only when they are drawn)."""
    from jaxplace.plots.sweep import plot_sweep

    return plot_sweep(table, out)


def _loss_png(history, best_step) -> bytes:
    """``jaxplace tune``'s loss.png (matplotlib is imported only here, when asked)."""
    from jaxplace.plots.tuning import loss_png

    return loss_png(history, best_step)


def _quiet_jax() -> None:
    """Keep JAX's start-up chatter off the terminal (before any backend starts).

    Without an accelerator plugin JAX would probe for GPUs and may warn that it
    found none; pinning the CPU backend then changes nothing but the noise. A user's
    own ``JAX_PLATFORMS`` is left alone. ``jaxplace/__init__`` imports jax, so jax
    may already be loaded here (its backends start only on first use): the setting
    then goes through ``jax.config``.
    """
    if "JAX_PLATFORMS" not in os.environ and not _has_accelerator_plugin():
        os.environ["JAX_PLATFORMS"] = "cpu"
        if "jax" in sys.modules:
            sys.modules["jax"].config.update("jax_platforms", "cpu")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # XLA's C++ warnings
    for name in ("jax._src.xla_bridge", "jax._src.compiler", "absl"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _has_accelerator_plugin() -> bool:
    from importlib.metadata import entry_points

    if importlib.util.find_spec("jax_plugins") is not None or importlib.util.find_spec("libtpu") is not None:
        return True
    return bool(entry_points(group="jax_plugins"))


def format_results(results: list[dict], devices: list[str] | None = None) -> str:
    """``{"results": [...], "devices": [...]}`` with one scenario per line (strict JSON:
    no NaN); ``devices``: the devices the plans ran on (left out if None)."""
    tail = "" if devices is None else ',\n "devices": ' + json.dumps(devices)
    if not results:
        return '{"results": []' + tail + "}\n"
    lines = ",\n".join("  " + json.dumps(r, allow_nan=False) for r in results)
    return '{"results": [\n' + lines + "\n]" + tail + "}\n"


def cmd_plan(args) -> int:
    from jaxplace.errors import InputError
    from jaxplace.formats.files import check_output_file, write_file
    from jaxplace.formats.scenario import load_params_file, load_scenarios, plan_scenarios

    try:
        if args.out is not None:
            check_output_file(args.out)
        from jaxplace import devices

        try:
            mesh = devices.local_mesh(args.devices)
        except ValueError as e:
            raise InputError(str(e), field="--devices") from None
        params = None if args.params is None else load_params_file(args.params)
        scenarios = load_scenarios(args.file, params, allow_outside=args.allow_outside_maps)
        bars = []

        def progress(done: int, total: int) -> None:
            """A bar once the work turns out to be chunked (a first chunk done, more to come)."""
            if not bars and done < total and not args.quiet:
                from tqdm import tqdm

                bars.append(tqdm(total=total, desc="planning", unit="scenario", file=sys.stderr))
            if bars:
                bars[0].update(done - bars[0].n)

        try:
            results = plan_scenarios(scenarios, mesh=mesh, progress=progress)
        finally:
            for b in bars:
                b.close()
        text = format_results(results, devices.describe(mesh))
        if args.out is not None:
            write_file(args.out, text)
    except InputError as e:
        raise UsageError(str(e)) from None
    if args.out is None:
        sys.stdout.write(text)
        sys.stdout.flush()
    return 0


def cmd_demo(args) -> int:
    from jaxplace.demo import run_demo
    from jaxplace.errors import InputError

    try:
        summary = run_demo(args.out) if args.out else run_demo()
    except InputError as e:
        raise UsageError(str(e)) from None
    if summary:
        print(summary)
    return 0


COMMANDS = {"plan": cmd_plan, "demo": cmd_demo}


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    _quiet_jax()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            raise UsageError(f"a command is required ({', '.join(COMMANDS)}, ...); see '{PROG} --help'")
        command = getattr(args, "func", None) or COMMANDS[args.command]
        return command(args)
    except UsageError as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0
    except MemoryError:
        print(f"{PROG}: error: not enough memory for this input (try fewer or smaller items)", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
