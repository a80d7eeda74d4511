"""``jaxplace evaluate``: the closed-loop comparison of the paper's Table I.

Writes, into ``--out`` (default ``results/``), as one set (``formats.files.write_folder``):

* ``table1.md`` / ``table1.csv``: per approach mean and std of every metric, and a
  paired t-test (t, p) of jaxplace against each other approach per metric;
* ``table1.json``: the same plus every setting and seed used (and which robot
  dynamics ran, ``--dynamics kinematic|mjx``, with its settings);
* ``per_trajectory.csv``: one row per trajectory and approach with every metric (and
  the ``start`` of a recorded trajectory), so anyone can redo the statistics.

Test trajectories are sampled (``--trajectories N``) or recorded: a trajectory file
(``--trajectories FILE``, README "Your own data") or MIT PlaceLab subject 1's second
week (``--trajectories real``). ``--train FILE`` gives the sequences ``I`` and the
Q-learning baseline learn from, ``--interaction FILE`` a 17x17 ``I`` instead
(``evaluation.inputs.data``).

``--params FILE`` sets the planner's parameters from a parameters file (the keys of
a scenario's ``params``, such as ``jaxplace tune``'s ``params.json``); ``--set`` wins.

Bad input (an environment file with no free cell, objects unreachable from each
other, an unknown class, too few objects for a trajectory of two, a nonsense flag
value, an ``--out`` that cannot be written) prints one line naming the file and
field and exits with status 2 before anything is simulated, leaving nothing behind.

Devices and hosts: the trajectories of each compiled call are sharded over the
local devices (``--devices N``; default all). Started as several processes (the
environment of ``jaxplace.devices.initialize_from_env``: ``JAX_COORDINATOR_ADDRESS``,
``JAX_NUM_PROCESSES``, ``JAX_PROCESS_ID``, or a SLURM allocation), every process
builds the same setup, runs its contiguous share of the trajectories and writes its
results to ``OUT.shards/part-I-of-N.npz``; process 0 waits for every part
(``JAXPLACE_MERGE_TIMEOUT`` seconds, default 3600), merges them in order and writes
the same outputs as a run of one process, then removes the parts.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from jaxplace.evaluation.pipeline import DEFAULT_TRAJECTORIES

PROG = "jaxplace"
EXIT_USAGE = 2
DEFAULT_OUT = "results"
#: Most trajectories one evaluation simulates (and, below that, what fits the memory).
MAX_TRAJECTORIES = 10_000_000
#: Most trajectories per compiled batch (``--chunk``).
MAX_CHUNK = 8192


def positive_int(text: str, high: int | None = None) -> int:
    if len(text.strip()) > 20:
        raise argparse.ArgumentTypeError(f"must be a whole number of at most 20 digits, got {text[:20]!r}...")
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    if high is not None and v > high:
        raise argparse.ArgumentTypeError(f"must be at most {high:,}, got {v:,}")
    return v


def chunk(text: str) -> int:
    """``--chunk``: trajectories per compiled batch, 1 to ``MAX_CHUNK``."""
    return positive_int(text, MAX_CHUNK)


def seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= v < 2**32:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**32), got {v}")
    return v


def non_negative(text: str) -> float:
    """A finite number >= 0 (``--gap-min``, ``--travel-weight`` and the like)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def positive(text: str) -> float:
    """A finite number > 0."""
    v = non_negative(text)
    if v == 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def trajectories(text: str):
    """``--trajectories``: a positive count (text that is a whole number), ``real`` or
    a trajectory file (any other text; ``./60`` for a file named like a number)."""
    stripped = text.strip()
    if stripped.lstrip("+-").isdigit():
        return positive_int(text, MAX_TRAJECTORIES)
    return text


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument(
        "--trajectories",
        type=trajectories,
        default=DEFAULT_TRAJECTORIES,
        metavar="N|real|FILE",
        help=f"test trajectories: how many to sample (default {DEFAULT_TRAJECTORIES}, as in the paper); 'real': "
        "MIT PlaceLab subject 1's second-week activity instances replayed (with --envs mitlab1); or a trajectory "
        "file (JSON, or CSV if it ends in .csv) of recorded object uses replayed as recorded (README 'Your own "
        "data'; see --set record_dwell_min/record_dwell_max to clip its dwells)",
    )
    p.add_argument(
        "--train",
        default=None,
        metavar="FILE|generated|mitlab1",
        help="the sequences the interaction model I and the Q-learning baseline learn from: a trajectory file "
        "(the classes of its objects), 'generated' (128 sequences of the routine model; the default) or 'mitlab1' "
        "(subject 1's first week; the default with --trajectories real)",
    )
    p.add_argument(
        "--interaction",
        default=None,
        metavar="FILE|generated|mitlab1",
        help="the interaction model I: a JSON file holding a 17x17 matrix as in scenario files "
        '({"classes": [...], "matrix": [[...]]}), used instead of learning I (Q-learning still learns from '
        "--train); or a name, the same as --train NAME",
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
        "--dynamics",
        default="kinematic",
        metavar="NAME",
        help="robot motion: 'kinematic' (default: along the grid path at top speed, stops and turns instantly) or "
        "'mjx' (a simulated mobile base stepped by MuJoCo MJX, with acceleration and yaw-rate limits; its settings "
        "are the base_* keys of --set)",
    )
    p.add_argument(
        "--params",
        default=None,
        metavar="FILE",
        help="planner parameters (keys of a scenario's 'params', e.g. jaxplace tune's params.json); --set wins over it",
    )
    p.add_argument(
        "--chunk", type=chunk, default=128, help=f"trajectories per compiled batch (default 128, at most {MAX_CHUNK})"
    )
    p.add_argument(
        "--devices", type=positive_int, default=None, help="local devices to shard the trajectories over (default: all)"
    )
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
    from jaxplace import devices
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
        inputs.check_work(args.trajectories, approaches)
        procs = devices.initialize_from_env()
        try:
            mesh = devices.local_mesh(args.devices)
        except ValueError as e:
            raise InputError(str(e), field="--devices") from None
        envs, labels = inputs.environments(args.envs)
        protocol = inputs.protocol(values, envs)
        data = inputs.data(args.trajectories, args.train, args.interaction, envs, protocol, args.seed)
        dynamics = inputs.dynamics(args.dynamics)
        kw = dict(protocol=protocol, training=data.training, interaction=data.interaction, dynamics=dynamics)
        if procs.count > 1:
            ev = _run_processes(args, procs, mesh, list(zip(envs, labels)), data.trajectories, approaches, kw)
            if ev is None:
                return 0
        else:
            ev = evaluate(
                list(zip(envs, labels)),
                data.trajectories,
                args.seed,
                approaches,
                chunk=args.chunk,
                progress=not args.quiet,
                devices=mesh.size,
                **kw,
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


def _run_processes(args, procs, mesh, envs, trajectories, approaches, kw):
    """This process's share of a multi-process run (module doc); process 0 returns
    the merged ``Evaluation``, the others None."""
    import io
    import shutil
    import time
    from pathlib import Path

    import jax
    import numpy as np

    from jaxplace import devices
    from jaxplace.errors import InputError
    from jaxplace.evaluation.pipeline import evaluation, run_loop, setup
    from jaxplace.formats.files import write_file

    t0 = time.perf_counter()
    kw = dict(kw)
    dynamics = kw.pop("dynamics")
    su = setup(envs, trajectories, args.seed, **kw)
    n = len(su.trajectories.env)
    part = devices.process_slice(n, procs)
    result = run_loop(
        su,
        approaches,
        args.seed,
        dynamics=dynamics,
        chunk=args.chunk,
        progress=not args.quiet,
        devices=mesh.size,
        part=part,
    )
    leaves, treedef = jax.tree_util.tree_flatten(result)
    shards = Path(f"{args.out}.shards")
    shards.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, *leaves)
    name = f"part-{procs.index:04d}-of-{procs.count:04d}.npz"
    write_file(shards / name, buf.getvalue())
    if procs.index != 0:
        if not args.quiet:
            print(f"process {procs.index} wrote {shards / name}", file=sys.stderr)
        return None
    timeout = float(os.environ.get("JAXPLACE_MERGE_TIMEOUT", "3600"))
    names = [f"part-{i:04d}-of-{procs.count:04d}.npz" for i in range(procs.count)]
    deadline = time.monotonic() + timeout
    while not all((shards / m).exists() for m in names):
        if time.monotonic() > deadline:
            missing = [m for m in names if not (shards / m).exists()]
            raise InputError(
                f"no result from {len(missing)} process(es) after {timeout:g} s", file=str(shards / missing[0])
            )
        time.sleep(0.2)
    parts = []
    for m in names:
        with np.load(shards / m) as z:
            parts.append([z[f"arr_{k}"] for k in range(len(leaves))])
    merged = jax.tree_util.tree_unflatten(treedef, [np.concatenate(xs) for xs in zip(*parts)])
    shutil.rmtree(shards, ignore_errors=True)
    timing = {"simulation_and_merge": round(time.perf_counter() - t0, 3)}
    return evaluation(
        su,
        merged,
        approaches,
        args.seed,
        dynamics=dynamics,
        devices=devices.describe(mesh),
        processes=procs.count,
        timing_s=timing,
    )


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
