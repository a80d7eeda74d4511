"""``jaxplace tune``: fit the planner's likelihood and weighting parameters by gradient.

Writes, into ``--out`` (default ``tuned/``), as one set (``formats.files.write_folder``):

* ``params.json``: the tuned parameters under the keys of a scenario file's
  ``params`` (``jaxplace plan --params`` and ``jaxplace evaluate --params`` read it);
* ``history.csv``: step, training and validation objective, seconds;
* ``loss.png``: the loss curves;
* ``report.json``: every setting and seed, the splits, the objectives and the exact
  closed-loop metrics (validation split; Table I on the held-out data, with paired
  t-tests of tuned jaxplace against default jaxplace and every other approach).

Bad input (an unknown objective, too few environments or trajectories for a split, a
nonsense flag value, an ``--out`` that cannot be written) prints one line naming the
file or flag and exits with status 2 before anything is computed, leaving nothing
behind. The pipeline is ``evaluation.tune.tune``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from jaxplace.evaluation.cli import non_negative, positive, positive_int, seed, trajectories
from jaxplace.evaluation.tune import (
    DEFAULT_STEPS,
    DEFAULT_TEST_TRAJECTORIES,
    DEFAULT_TRAJECTORIES,
    GENERATED_HOMES,
    OBJECTIVES,
)

PROG = "jaxplace"
EXIT_USAGE = 2
DEFAULT_OUT = "tuned"


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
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
        "MIT PlaceLab subject 1's first week replayed on mitlab1 (split by day into training and "
        "validation), tested on its second week; or a trajectory file recorded in the --envs (README 'Your own "
        "data'): split by environment, or in time for one environment (the last third validates)",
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
    p.add_argument(
        "--train",
        default=None,
        metavar="FILE|generated|mitlab1",
        help="the sequences the interaction model I and the Q-learning baseline learn from (as for jaxplace "
        "evaluate; default 'generated', 'mitlab1' with --trajectories real)",
    )
    p.add_argument(
        "--interaction",
        default=None,
        metavar="FILE|generated|mitlab1",
        help="the interaction model I: a 17x17 matrix file as in scenario files, or a name as --train",
    )
    p.add_argument(
        "--steps", type=positive_int, default=DEFAULT_STEPS, help=f"optimiser steps at most (default {DEFAULT_STEPS})"
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the homes, trajectories and noise (default 0)")
    p.add_argument("--learning-rate", type=positive, default=0.05, help="peak learning rate of Adam (default 0.05)")
    p.add_argument(
        "--travel-weight",
        type=non_negative,
        default=0.01,
        metavar="S_PER_M",
        help="assistance objective: seconds added per metre travelled (default 0.01)",
    )
    p.add_argument(
        "--dynamics",
        default="kinematic",
        metavar="NAME",
        help="robot motion of the exact closed-loop checks and Table I: 'kinematic' (default) or 'mjx' (simulated "
        "bases, as for jaxplace evaluate); the surrogate's soft robot is the same for both",
    )
    p.add_argument(
        "--devices",
        type=positive_int,
        default=None,
        metavar="N",
        help="local devices to shard the training and validation data over (data-parallel gradients; default: all)",
    )
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default {DEFAULT_OUT}/)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def add_parser(subparsers, render_loss) -> argparse.ArgumentParser:
    """Register ``tune`` on the CLI's subparsers. ``render_loss(history, best_step)``
    returns ``loss.png``'s bytes (the figures live in the edge layer)."""
    p = subparsers.add_parser("tune", help="fit the planner's parameters by gradient (relaxed planner, optax)")
    add_arguments(p)
    p.set_defaults(func=lambda args: run(args, render_loss))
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
    )


def run(args, render_loss) -> int:
    """The ``tune`` command: returns the exit status (2 on bad input)."""
    from jaxplace.errors import InputError
    from jaxplace.evaluation.tune import OUTPUT_FILES, output_files, tune
    from jaxplace.formats.files import check_output_dir, write_folder

    bars = []
    try:
        check_output_dir(args.out, OUTPUT_FILES)
        config = config_of(args)
        log = progress = None
        if not args.quiet:

            def log(msg):
                while bars:  # the fit is over
                    bars.pop().close()
                print(f"{PROG} tune: {msg}", file=sys.stderr)

            from tqdm import tqdm

            def progress(step, train, val):
                if not bars:  # made at the first step, after the setup's messages
                    bars.append(tqdm(total=config.fit.steps, desc="tuning", unit="step", file=sys.stderr))
                bars[0].update(1)
                post = {"train": f"{train:.4f}"}
                if math.isfinite(val):
                    post["validation"] = f"{val:.4f}"
                bars[0].set_postfix(post, refresh=False)

        try:
            res = tune(config, progress=progress, log=log)
        finally:
            for b in bars:
                b.close()
        files = output_files(res, render_loss(res.fit.history, res.fit.best_step))
        write_folder(args.out, files)
    except InputError as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_USAGE
    if not args.quiet:
        print(res.table_markdown)
        print("tuned parameters: " + ", ".join(f"{k}={v:.4g}" for k, v in res.values.items()))
        print(f"wrote {', '.join(os.path.join(args.out, f) for f in OUTPUT_FILES)}", file=sys.stderr)
    return 0


__all__ = ["add_arguments", "add_parser", "config_of", "run"]
