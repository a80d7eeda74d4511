"""``jaxplace evaluate``: the closed-loop comparison of the paper's Table I.

Writes, into ``--out`` (default ``results/``), as one set (``formats.files.write_folder``):

* ``table1.md`` / ``table1.csv``: per approach mean and std of every metric, and a
  paired t-test (t, p) of jaxplace against each other approach per metric;
* ``table1.json``: the same plus every setting and seed used (and which robot
  dynamics ran, ``--dynamics kinematic|mjx``, with its settings);
* ``per_trajectory.csv``: one row per trajectory and approach with every metric (and
  the ``start`` of a recorded trajectory), so anyone can redo the statistics.

Test trajectories are sampled (``--trajectories N``) or recorded: a trajectory file
(``--trajectories FILE``, docs/own-data.md) or subject 1's second week of the MIT
activity data (``--trajectories real``). ``--train FILE`` gives the sequences ``I``
and the Q-learning baseline learn from, ``--interaction FILE`` a 17x17 ``I`` instead
(``evaluation.inputs.data``). ``--params FILE`` sets the planner's parameters from a
parameters file (such as ``jaxplace tune``'s ``params.json``); ``--set`` wins.
``--next-model FILE`` plans with a fitted next-object model (docs/next-object.md;
``table1.json``'s ``next_model`` records its path and digest); it wins over one that
``--params`` names, and every environment must be its home.

Bad input (an environment file with no free cell, objects unreachable from each
other, an unknown class, too few objects for a trajectory of two, a nonsense flag
value, an ``--out`` that cannot be written) prints one line naming the file and
field and exits with status 2 before anything is simulated, leaving nothing behind.

Devices and hosts: the trajectories of each compiled call are sharded over the
local devices (``--devices N``; default all); started as several processes, each
runs its share and process 0 merges them (``evaluation.processes``).
"""

from __future__ import annotations

import contextlib
import os
import sys

from jaxplace.cli import args as cli_args
from jaxplace.evaluation.pipeline import DEFAULT_TRAJECTORIES

DEFAULT_OUT = "results"
#: Most trajectories per compiled batch (``--chunk``).
MAX_CHUNK = 8192


def add_parser(subparsers):
    p = subparsers.add_parser("evaluate", help="closed-loop comparison of the approaches (the paper's Table I)")
    p.add_argument(
        "--trajectories",
        type=cli_args.trajectories,
        default=DEFAULT_TRAJECTORIES,
        metavar="N|real|FILE",
        help=f"test trajectories: how many to sample (default {DEFAULT_TRAJECTORIES}, as in the paper); 'real': "
        "subject 1's second-week activity instances of the MIT activity data replayed (with --envs mitlab1); or a "
        "trajectory file (JSON, or CSV if it ends in .csv) of recorded object uses replayed as recorded "
        "(docs/own-data.md; see --set record_dwell_min/record_dwell_max to clip its dwells)",
    )
    cli_args.add_train(p, "default 'generated', 'mitlab1' with --trajectories real")
    cli_args.add_interaction(p)
    cli_args.add_seed(p, "training data, trajectories and noise")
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
    cli_args.add_out(p, DEFAULT_OUT)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a setting (repeatable), e.g. --set robot_speed=0.8; the keys are those of "
        "jaxplace.sim.settings.SETTINGS (docs/settings.md)",
    )
    cli_args.add_dynamics(p, "")
    cli_args.add_params(p, "--set")
    cli_args.add_next_model(p, "every environment must be its home")
    p.add_argument(
        "--chunk",
        type=cli_args.at_most(MAX_CHUNK),
        default=128,
        help=f"trajectories per compiled batch (default 128, at most {MAX_CHUNK})",
    )
    cli_args.add_devices(p, "the trajectories")
    cli_args.add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """The ``evaluate`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.base import devices
    from jaxplace.evaluation import inputs
    from jaxplace.evaluation.pipeline import evaluate
    from jaxplace.evaluation.processes import evaluate_share
    from jaxplace.evaluation.report import OUTPUT_FILES, output_files
    from jaxplace.formats.files import check_output_dir, output_lock, write_folder

    approaches = inputs.approaches(args.approaches)
    from_file, params_model = ({}, None) if args.params is None else inputs.params_with_model(args.params)
    model_file = params_model if args.next_model is None else inputs.next_model(args.next_model)
    values = {**from_file, **inputs.overrides(args.set)}
    check_output_dir(args.out, OUTPUT_FILES)
    inputs.check_work(args.trajectories, approaches)
    procs = devices.initialize_from_env()
    mesh = devices.mesh_for(args.devices)
    envs, labels = inputs.environments(args.envs)
    protocol = inputs.protocol(values, envs)
    data = inputs.data(args.trajectories, args.train, args.interaction, envs, protocol, args.seed)
    kw = dict(
        protocol=protocol,
        training=data.training,
        interaction=data.interaction,
        dynamics=inputs.dynamics(args.dynamics),
        chunk=args.chunk,
        progress=not args.quiet,
        devices=mesh.size,
        next_model=model_file,
    )
    env_pairs = list(zip(envs, labels))
    # one run writes OUT at a time (process 0 of a multi-process run: it alone writes it)
    with output_lock(args.out) if procs.index == 0 else contextlib.nullcontext():
        if procs.count > 1:
            ev = evaluate_share(env_pairs, data.trajectories, args.seed, approaches, procs, f"{args.out}.shards", **kw)
            if ev is None:
                return 0
        else:
            ev = evaluate(env_pairs, data.trajectories, args.seed, approaches, **kw)
        if args.params is not None:
            ev.record["params_file"] = {"path": args.params, "values": from_file}
            if params_model is not None:
                named = {"path": params_model.path, "sha256": params_model.sha256, "fit": params_model.header["fit"]}
                if args.next_model is not None:
                    named["overridden_by"] = "--next-model"
                ev.record["params_file"]["next_model"] = named
        files = output_files(ev)
        write_folder(args.out, files)
    if not args.quiet:
        print(files["table1.md"])
        print(f"wrote {', '.join(os.path.join(args.out, f) for f in OUTPUT_FILES)}", file=sys.stderr)
    return 0


__all__ = ["DEFAULT_OUT", "MAX_CHUNK", "add_parser", "run"]
