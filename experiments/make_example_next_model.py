"""Write ``examples/own_home/next_model.json``: the counted next-object model of the
example flat (docs/next-object.md, "Using a fitted model").

The model is fitted on the training days of docs/own-data.md's worked example: the
trajectories of ``examples/own_home/log.csv`` that begin before 2024-03-07 (what
``jaxplace convert-log ... --split-at 2024-03-07T00:00:00`` writes to
``my_home.train.json``: 19 trajectories), by smoothed counts with backoff to SPEC's
class-level rows (``core.next_object.count_model``, pseudo-count 5, as ``jaxplace
tune --next counted``), over the ``I`` learned from the same trajectories' classes
(what ``evaluate --train my_home.train.json`` learns). Nothing of the two test days is
used. ``tests/formats/test_next_model.py`` checks that the shipped file is what this
script writes.

Usage: ``python experiments/make_example_next_model.py [--out examples/own_home/next_model.json]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HOME = ROOT / "examples" / "own_home"
SPLIT_AT = "2024-03-07T00:00:00"
STRENGTH = 5.0


def build() -> dict:
    """The model file's object (``formats.next_model.to_json``)."""
    from jaxplace.base.errors import Where
    from jaxplace.core.interaction import learn_interaction
    from jaxplace.core.next_object import count_model
    from jaxplace.formats import activity_log, next_model
    from jaxplace.formats.environment import load_environment
    from jaxplace.formats.trajectories import class_sequences

    env = load_environment(HOME / "home.json")
    uses, kind, origin = activity_log.load_log(HOME / "log.csv", env)
    train, _ = activity_log.split(activity_log.convert(uses, kind, origin), SPLIT_AT, Where(field="--split-at"))
    interaction = learn_interaction(class_sequences(train, [env]))
    nxt = count_model([r.objects for r in train], interaction, env.obj_class, strength=STRENGTH)
    fit = {
        "method": "counted",
        "strength": STRENGTH,
        "trajectories": len(train),
        "data": f"examples/own_home/log.csv, the trajectories beginning before {SPLIT_AT}",
        "interaction": "learned from the same trajectories' classes (evaluate --train my_home.train.json)",
        "written_by": "experiments/make_example_next_model.py",
    }
    return next_model.to_json(nxt, env, fit)


def main() -> None:
    from jaxplace.formats import next_model
    from jaxplace.formats.files import write_file

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(HOME / "next_model.json"))
    args = p.parse_args()
    write_file(args.out, next_model.dumps(build()))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
