"""The prediction fit from counted models of several backoff strengths on the real home.

MIT subject 1, the split of ``jaxplace tune --trajectories real`` (training days 1-5 of
the first week, validation days 6-7): for each backoff pseudo-count ``s``
(``--strengths``; ``tune --next-strength``) the counted model, and the prediction fit
from it (``tune.predict.fit_predicted``, ``--next-penalty`` 0.01, early-stopped on
the validation days' log-likelihood): the mean log-likelihood per next-object event
of the training and validation days at the start and at the step kept, and the
validation log-likelihood at every evaluation. Writes ``strength.json`` into
``--out``.

    python experiments/next_object_strength.py --out experiments/results/next_object_strength
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--strengths", default="1,2,5,10,20,50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    from jaxplace.evaluation import provenance
    from jaxplace.evaluation.report import json_safe
    from jaxplace.evaluation.tune import TuneConfig, predict, run
    from jaxplace.formats.files import write_folder

    mach = machine.record()
    config = TuneConfig(trajectories="real", next="predicted", seed=args.seed)
    data = run.prepare(config, lambda m: print(m, file=sys.stderr))
    rows = []
    for s in (float(x) for x in args.strengths.split(",")):
        _, p = run.predicted_model(config._replace(next_strength=s), data)
        h = p.fit.history
        rows.append({
            "strength": s,
            **predict.record(p),
            "validation_at": {int(st): -float(v) for st, v in zip(h.step, h.validation) if np.isfinite(v)},
        })  # fmt: skip
        ll = p.log_likelihood
        print(f"s={s:g}: train {ll['train']['counted']:.3f} -> {ll['train']['fitted']:.3f}, validation "
              f"{ll['validation']['counted']:.3f} -> {ll['validation']['fitted']:.3f} (step {p.fit.best_step})")  # fmt: skip
    record = {
        **provenance.header("experiments/next_object_strength.py"),
        "machine": mach,
        "penalty": config.next_penalty,
        "train": data.train.description,
        "validation": data.validation.description,
        "rows": rows,
    }
    write_folder(args.out, {"strength.json": json.dumps(json_safe(record), indent=1) + "\n"})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
