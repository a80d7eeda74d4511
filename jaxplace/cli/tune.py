"""``jaxplace tune``: fit the planner's likelihood and weighting parameters by gradient.

Writes, into ``--out`` (default ``tuned/``), as one set (``formats.files.write_folder``):

* ``params.json``: the tuned parameters under the keys of a scenario file's
  ``params`` (``jaxplace plan --params`` and ``jaxplace evaluate --params`` read it);
* ``history.csv``: step, training and validation objective (the wall time per step is
  in ``report.json``);
* ``loss.png``: the loss curves;
* ``report.json``: every setting and seed, the splits, the objectives and the exact
  closed-loop metrics (validation split; Table I on the held-out data, with paired
  t-tests of tuned jaxplace against default jaxplace and every other approach).

Bad input (an unknown objective, too few environments or trajectories for a split, a
nonsense flag value, an ``--out`` that cannot be written) prints one line naming the
file or flag and exits with status 2 before anything is computed, leaving nothing
behind. The pipeline is ``evaluation.tune.tune``.

After each validation step the fit's state is written atomically to
``OUT.checkpoint.npz`` (``evaluation.tune.checkpoint``), which is removed once the
outputs are written. A killed run started again with ``--resume`` recomputes the data
(the same from the seed) and continues the fit from its checkpoint, to the
``params.json`` and ``history.csv`` of a run never stopped; a checkpoint of other
settings is refused, and a command without ``--resume`` is refused while one exists.
"""

from __future__ import annotations

import math
import os
import sys

from jaxplace.cli import PROG, UsageError
from jaxplace.cli import args as cli_args
from jaxplace.cli.args import non_negative, positive, positive_int, trajectories
from jaxplace.evaluation.tune import (
    DEFAULT_STEPS,
    DEFAULT_TEST_TRAJECTORIES,
    DEFAULT_TRAJECTORIES,
    GENERATED_HOMES,
    NEXT_METHODS,
    OBJECTIVES,
)

DEFAULT_OUT = "tuned"


def add_parser(subparsers):
    p = subparsers.add_parser("tune", help="fit the planner's parameters by gradient (relaxed planner, optax)")
    p.add_argument(
        "--objective",
        default="assistance",
        metavar="|".join(OBJECTIVES),
        help="what to minimise: 'assistance' (a differentiable surrogate of the time until assistance plus "
        "--travel-weight times the distance travelled; default) or 'prediction' (negative log-likelihood of "
        "the next objects)",
    )
    p.add_argument(
        "--envs",
        default=None,
        metavar="DIR|NAMES",
        help="environments to tune on, split by environment into training and validation (the last third, at "
        "least one, validates; a folder of environment files, or comma-separated names or files); default: "
        "--homes homes generated for tuning (envs.generator, never the built-in ones)",
    )
    p.add_argument(
        "--homes",
        type=positive_int,
        default=GENERATED_HOMES,
        metavar="N",
        help=f"homes generated for tuning when no --envs are given (default {GENERATED_HOMES})",
    )
    p.add_argument(
        "--test-envs",
        default=None,
        metavar="DIR|NAMES",
        help="held-out homes for the exact Table I (default: the built-in homes not tuned on)",
    )
    p.add_argument(
        "--trajectories",
        type=trajectories,
        default=DEFAULT_TRAJECTORIES,
        metavar="N|real|FILE",
        help=f"trajectories sampled over the tuning environments (default {DEFAULT_TRAJECTORIES}); or 'real': "
        "subject 1's first week of the MIT activity data replayed on mitlab1 (split by day into training and "
        "validation), tested on its second week; or a trajectory file recorded in the --envs (docs/own-data.md): split by environment, or in time for one environment (the last third validates)",
    )
    p.add_argument(
        "--test-trajectories",
        type=trajectories,
        default=DEFAULT_TEST_TRAJECTORIES,
        metavar="N|FILE",
        help=f"trajectories sampled on the held-out homes (default {DEFAULT_TEST_TRAJECTORIES}); or a trajectory "
        "file recorded there (without --test-envs: on the tuning environments, as --trajectories real tests on "
        "the second week)",
    )
    cli_args.add_train(p, "as for jaxplace evaluate; default 'generated', 'mitlab1' with --trajectories real")
    cli_args.add_interaction(p)
    p.add_argument(
        "--steps", type=positive_int, default=DEFAULT_STEPS, help=f"optimiser steps at most (default {DEFAULT_STEPS})"
    )
    cli_args.add_seed(p, "the homes, trajectories and noise")
    p.add_argument("--learning-rate", type=positive, default=0.05, help="peak learning rate of Adam (default 0.05)")
    p.add_argument(
        "--travel-weight",
        type=non_negative,
        default=0.01,
        metavar="S_PER_M",
        help="assistance objective: seconds added per metre travelled (default 0.01)",
    )
    p.add_argument(
        "--next",
        choices=NEXT_METHODS,
        default="none",
        help="the object-level next-object model (docs/next-object.md): none (SPEC's class-level T, the default), "
        "counted (the training days' transitions, backing off to T), predicted (the counted model fitted by "
        "gradient on the training days' next objects, drawn towards it, early-stopped on the validation days'), "
        "decision (its residual fitted with the eight parameters on the assistance objective, drawn towards "
        "the counted one) or best (all four fitted, the best on the validation days kept; no checkpoint); "
        "needs --trajectories real",
    )
    p.add_argument(
        "--next-strength", type=positive, default=5.0, help="pseudo-count of the counted model's backoff (default 5)"
    )
    p.add_argument(
        "--next-penalty",
        type=non_negative,
        default=0.01,
        help="predicted, decision: weight of the mean squared logit distance to the counted model (default 0.01)",
    )
    p.add_argument(
        "--train-days",
        type=positive_int,
        default=None,
        metavar="N",
        help="--trajectories real: train on only the last N of the first week's 5 training days (the "
        "validation days stay the same); default: all",
    )
    cli_args.add_dynamics(p, " of the exact closed-loop checks and Table I (the surrogate's soft robot is the same for both)")
    cli_args.add_devices(p, "the training and validation data (data-parallel gradients)")
    cli_args.add_out(p, DEFAULT_OUT)
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run from its checkpoint (OUT.checkpoint.npz, written after each validation "
        "step), to the result of a run never stopped; without one, start from the beginning",
    )
    cli_args.add_quiet(p)
    p.set_defaults(func=run)
    return p


def config_of(args):
    """The ``TuneConfig`` of parsed arguments."""
    from jaxplace.evaluation.surrogate import AssistanceSettings
    from jaxplace.evaluation.tune import TuneConfig

    base = TuneConfig()
    return base._replace(
        objective=args.objective,
        envs=args.envs,
        test_envs=args.test_envs,
        trajectories=args.trajectories,
        homes=args.homes,
        test_trajectories=args.test_trajectories,
        train=args.train,
        interaction=args.interaction,
        devices=args.devices,
        dynamics=args.dynamics,
        seed=args.seed,
        fit=base.fit._replace(steps=args.steps, learning_rate=args.learning_rate),
        surrogate=AssistanceSettings(travel_weight=args.travel_weight),
        next=args.next,
        next_strength=args.next_strength,
        next_penalty=args.next_penalty,
        train_days=args.train_days,
    )


def run(args) -> int:
    """The ``tune`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.evaluation.tune import OUTPUT_FILES
    from jaxplace.formats.files import check_output_dir, output_lock

    check_output_dir(args.out, OUTPUT_FILES)
    config = config_of(args)
    if args.resume and config.next == "best":
        raise UsageError("--next best fits four times and keeps no checkpoint: it cannot --resume")
    with output_lock(args.out):  # one run writes OUT and its checkpoint at a time
        return _run(args, config)


def _run(args, config) -> int:
    from jaxplace.base.errors import InputError
    from jaxplace.evaluation.tune import OUTPUT_FILES, checkpoint, output_files, tune
    from jaxplace.formats.files import check_output_file, read_bytes, write_file, write_folder
    from jaxplace.plots.tuning import loss_png

    bars = []
    ckpt_path = checkpoint.path_for(args.out)
    print_ = checkpoint.fingerprint(config)
    resume = None
    if os.path.lexists(ckpt_path):
        if not args.resume:
            raise InputError(
                "the checkpoint of an earlier run that did not finish: --resume continues it (delete it to start again)",
                file=ckpt_path,
            )
        resume = checkpoint.from_bytes(read_bytes(ckpt_path), print_, ckpt_path)
    else:
        check_output_file(ckpt_path)
    log = progress = None
    if not args.quiet:

        def log(msg):
            while bars:  # the fit is over
                bars.pop().close()
            print(f"{PROG} tune: {msg}", file=sys.stderr)

        from tqdm import tqdm

        def progress(step, train, val):
            if not bars:  # made at the first step, after the setup's messages
                done = 0 if resume is None else resume.step  # a resumed fit starts after its checkpoint
                bars.append(tqdm(total=config.fit.steps, initial=done, desc="tuning", unit="step", file=sys.stderr))
            bars[0].update(1)
            post = {"train": f"{train:.4f}"}
            if math.isfinite(val):
                post["validation"] = f"{val:.4f}"
            bars[0].set_postfix(post, refresh=False)

    def save(state):
        write_file(ckpt_path, checkpoint.to_bytes(state, print_))

    try:
        res = tune(config, progress=progress, log=log, resume=resume, checkpoint=save)
    finally:
        for b in bars:
            b.close()
    files = output_files(res, loss_png(res.fit.history, res.fit.best_step))
    write_folder(args.out, files, OUTPUT_FILES)
    if os.path.lexists(ckpt_path):
        os.remove(ckpt_path)  # the outputs are whole: the run is over
    if not args.quiet:
        print(res.table_markdown)
        print("tuned parameters: " + ", ".join(f"{k}={v:.4g}" for k, v in res.values.items()))
        print(f"wrote {', '.join(os.path.join(args.out, f) for f in files)}", file=sys.stderr)
    return 0


__all__ = ["DEFAULT_OUT", "add_parser", "config_of", "run"]
