"""The argument types and the flags several commands share.

Every type raises ``argparse.ArgumentTypeError`` with the reason; the parser turns
it into the one error line of ``jaxplace.cli`` (``--flag: reason``). The shared flags
(``add_*``) are declared once here so that ``evaluate``, ``tune``, ``sweep`` and
``plan`` spell, default and explain them alike.
"""

from __future__ import annotations

import argparse
import math

from jaxplace.base.settings import MAX_TRAJECTORIES

#: Longest whole number a count flag reads (digits).
MAX_DIGITS = 20


def _whole(text: str) -> int:
    """A whole number of at most ``MAX_DIGITS`` digits."""
    if len(text.strip()) > MAX_DIGITS:
        raise argparse.ArgumentTypeError(
            f"must be a whole number of at most {MAX_DIGITS} digits, got {text[:MAX_DIGITS]!r}..."
        )
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None


def positive_int(text: str, high: int | None = None) -> int:
    """A whole number >= 1 (and <= ``high``), of at most ``MAX_DIGITS`` digits."""
    v = _whole(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    if high is not None and v > high:
        raise argparse.ArgumentTypeError(f"must be at most {high:,}, got {v:,}")
    return v


def at_most(high: int):
    """``positive_int`` bounded by ``high``."""

    def parse(text: str) -> int:
        return positive_int(text, high)

    return parse


def seed(text: str) -> int:
    """A seed in ``[0, 2**32)``."""
    v = _whole(text)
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


def number(low: float, high: float, *, integer: bool = False):
    """A number (a whole one if ``integer``) within ``[low, high]``."""

    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be {'a whole number' if integer else 'a number'}, got {text[:40]!r}"
            ) from None
        if not math.isfinite(v) or not low <= v <= high:
            raise argparse.ArgumentTypeError(f"must be within [{low:g}, {high:g}], got {text[:40]}")
        return v

    return parse


def trajectories(text: str):
    """``--trajectories``: a positive count (text that is a whole number), ``real`` or
    a trajectory file (any other text; ``./60`` for a file named like a number)."""
    stripped = text.strip()
    if stripped.lstrip("+-").isdigit():
        return positive_int(text, MAX_TRAJECTORIES)
    return text


# --------------------------------------------------------------------------- shared flags


def add_max_pixels(p: argparse.ArgumentParser, what: str) -> None:
    """``--max-pixels``: the largest image a converter decodes (checked from its header)."""
    from jaxplace.formats.floorplan import MAX_IMAGE_PIXELS

    p.add_argument(
        "--max-pixels",
        type=positive_int,
        default=MAX_IMAGE_PIXELS,
        metavar="N",
        help=f"refuse {what} if it has more than N pixels, read from its header before it is decoded "
        f"(default {MAX_IMAGE_PIXELS:,})",
    )


def add_max_objects(p: argparse.ArgumentParser, what: str) -> None:
    """``--max-objects``: the most objects a converter reads."""
    from jaxplace.formats.floorplan import DEFAULT_MAX_OBJECTS

    p.add_argument(
        "--max-objects",
        type=positive_int,
        default=DEFAULT_MAX_OBJECTS,
        metavar="N",
        help=f"refuse more than N {what} before placing any (default {DEFAULT_MAX_OBJECTS:,})",
    )


def add_train(p: argparse.ArgumentParser, default: str) -> None:
    """``--train``: the sequences ``I`` and the Q-learning baseline learn from."""
    p.add_argument(
        "--train",
        default=None,
        metavar="FILE|generated|mitlab1",
        help="the sequences the interaction model I and the Q-learning baseline learn from: a trajectory file "
        f"(the classes of its objects), 'generated' (128 sequences of the routine model) or 'mitlab1' "
        f"(subject 1's first week of the MIT activity data); {default}",
    )


def add_interaction(p: argparse.ArgumentParser) -> None:
    """``--interaction``: a given ``I`` instead of a learned one."""
    p.add_argument(
        "--interaction",
        default=None,
        metavar="FILE|generated|mitlab1",
        help="the interaction model I: a JSON file holding a 17x17 matrix as in scenario files "
        '({"classes": [...], "matrix": [[...]]}), used instead of learning I (Q-learning still learns from '
        "--train); or a name, the same as --train NAME",
    )


def add_seed(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--seed", type=seed, default=0, help=f"seed of {what} (default 0)")


def add_dynamics(p: argparse.ArgumentParser, what: str) -> None:
    """``--dynamics``: the robot dynamics backend (``sim.dynamics.BACKENDS``)."""
    p.add_argument(
        "--dynamics",
        default="kinematic",
        metavar="NAME",
        help=f"robot motion{what}: 'kinematic' (default: along the grid path at top speed, stops and turns "
        "instantly) or 'mjx' (a simulated mobile base stepped by MuJoCo MJX, with acceleration and yaw-rate "
        "limits; its settings are the base_* keys of --set)",
    )


def add_devices(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--devices", type=positive_int, default=None, metavar="N", help=f"local devices to shard {what} over (default: all)"
    )


def add_params(p: argparse.ArgumentParser, wins: str) -> None:
    """``--params FILE``: planner parameters every run starts from."""
    p.add_argument(
        "--params",
        default=None,
        metavar="FILE",
        help="planner parameters (keys of a scenario's 'params', e.g. jaxplace tune's params.json); "
        f"{wins} win over it",
    )


def add_next_model(p: argparse.ArgumentParser, what: str) -> None:
    """``--next-model FILE``: the fitted next-object model to plan with."""
    p.add_argument(
        "--next-model",
        default=None,
        metavar="FILE",
        help="a fitted next-object model file (docs/next-object.md, e.g. jaxplace tune --next's next_model.json) "
        f"to plan with; {what}; it wins over a next_model that --params names",
    )


def add_out(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--out", default=default, metavar="DIR", help=f"output folder (default {default}/)")


def add_quiet(p: argparse.ArgumentParser, what: str = "no progress bar") -> None:
    p.add_argument("--quiet", action="store_true", help=what)


def add_cache(p: argparse.ArgumentParser, *, top: bool) -> None:
    """``--no-cache`` and ``--cache-dir DIR`` (``cli.cache``), accepted before the
    command name (``top``: the ``jaxplace`` parser, which holds the defaults) and after
    it (a command's parser: no defaults, so that it keeps what was given before)."""
    default = {} if top else {"default": argparse.SUPPRESS}
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="compile without the persistent compilation cache (env JAXPLACE_NO_CACHE=1)",
        **default,
    )
    p.add_argument(
        "--cache-dir",
        metavar="DIR",
        help="the compilation cache's folder (default ~/.cache/jaxplace; env JAXPLACE_CACHE_DIR); "
        "it changes how long a run takes, never its results",
        **({"default": None} if top else default),
    )


__all__ = [
    "MAX_DIGITS",
    "MAX_TRAJECTORIES",
    "add_cache",
    "add_devices",
    "add_dynamics",
    "add_interaction",
    "add_out",
    "add_params",
    "add_quiet",
    "add_seed",
    "add_train",
    "at_most",
    "non_negative",
    "number",
    "positive",
    "positive_int",
    "seed",
    "trajectories",
]
