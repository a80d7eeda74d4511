"""The ``jaxplace`` command line: every command's parser, one program name, one error line.

Commands (one module each, ``add_parser(subparsers)`` and ``run(args)``): ``plan``,
``demo``, ``evaluate``, ``sweep``, ``tune``, ``convert-log``, ``convert-plan``,
``convert-map``, ``replay``. The flags several commands share and the argument types
are in ``cli.args``.

Every command keeps what it compiles in JAX's persistent compilation cache
(``cli.cache``: where, the flags ``--no-cache`` and ``--cache-dir`` given before or
after the command name, the environment variables), set up after the arguments are
read and before anything is compiled.

Bad input prints one line ``jaxplace: error: ...`` on stderr and exits with status 2,
without a traceback and without leaving an output file: a command raises
``errors.InputError`` (or ``UsageError``) and ``main`` prints it. The command prints
nothing but its own output: JAX's start-up warnings are silenced before any backend
starts, and MuJoCo and matplotlib are imported only by a command that simulates a
base or draws a figure, inside its ``run``.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import os
import sys

from jaxplace.cli import args as cli_args

PROG = "jaxplace"
EXIT_USAGE = 2
#: The command modules of this package, in the order ``--help`` lists them.
COMMANDS = ("plan", "demo", "evaluate", "convert_log", "sweep", "convert_plan", "convert_map", "tune", "replay")


class UsageError(Exception):
    """A command-line or input error: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one ``UsageError`` line (no usage block)."""

    def error(self, message: str):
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
    """The ``jaxplace`` parser with every command's subparser."""
    parser = Parser(prog=PROG, description="Human-aware placement of service robots (RO-MAN 2020), in JAX.")
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    cli_args.add_cache(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        cli_args.add_cache(importlib.import_module(f"jaxplace.cli.{name}").add_parser(sub), top=False)
    return parser


def error_line(error: BaseException) -> str:
    """The one line a command's error is printed as."""
    return f"{PROG}: error: {' '.join(str(error).split())}"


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


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Called from Python, it sets up JAX's compilation cache for the rest of the process
    (``cli.cache``) unless one is configured for JAX already.
    """
    from jaxplace.base.errors import InputError
    from jaxplace.cli import cache

    _quiet_jax()
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            names = ", ".join(c.replace("_", "-") for c in COMMANDS[:3])
            raise UsageError(f"a command is required ({names}, ...); see '{PROG} --help'")
        try:
            cache.configure(args.no_cache, args.cache_dir, prog=PROG)
        except cache.CacheError as e:
            raise UsageError(str(e)) from None
        return args.func(args)
    except (UsageError, InputError) as e:
        print(error_line(e), file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0
    except MemoryError:
        print(f"{PROG}: error: not enough memory for this input (try fewer or smaller items)", file=sys.stderr)
        return EXIT_USAGE


__all__ = ["COMMANDS", "EXIT_USAGE", "PROG", "Parser", "UsageError", "build_parser", "error_line", "main"]
