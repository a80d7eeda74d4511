"""Reports of an evaluation: summaries with paired t-tests, and the Table I files.

* ``summarise``: per approach and metric the mean, std and count over trajectories,
  and a paired t-test (t, p) of the reference approach against each other one;
* ``table_markdown`` / ``table_csv``: Table I; ``paper_comparison_markdown``: our
  means beside the paper's Table I;
* ``per_trajectory_csv``: one row per trajectory and approach with every metric;
* ``output_files``: the contents of every file ``jaxplace evaluate`` writes.
"""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np

from jaxplace.evaluation.stats import paired_ttest
from jaxplace.sim.metrics import BETTER, COMFORT_METRICS, METRICS, TABLE1_METRICS
from jaxplace.sim.metrics import LABELS as METRIC_LABELS
from jaxplace.sim.policies import LABELS

#: The files ``jaxplace evaluate`` writes.
OUTPUT_FILES = ("table1.md", "table1.csv", "table1.json", "per_trajectory.csv")

#: Table I of the paper (means only; the paper reports no spread), for comparison.
PAPER_TABLE1 = {
    "jaxplace": {"time_to_assist_s": 0.63, "distance_to_person_m": 19.83, "distance_travelled_m": 83.90},
    "predictive": {"time_to_assist_s": 3.69, "distance_to_person_m": 8.54, "distance_travelled_m": 172.81},
    "qlearning": {"time_to_assist_s": 5.94, "distance_to_person_m": 6.90, "distance_travelled_m": 151.98},
    "follower": {"time_to_assist_s": 2.61, "distance_to_person_m": 3.23, "distance_travelled_m": 144.16},
}


def summarise(metrics: dict, approaches: tuple[str, ...], reference: str) -> dict:
    """Means, stds and paired t-tests from per-trajectory metrics ``{name: [N, A]}``."""

    ref = approaches.index(reference)
    rows = {}
    for a, name in enumerate(approaches):
        row = {}
        for m in METRICS:
            x = np.asarray(metrics[m][:, a], np.float64)
            ok = np.isfinite(x)
            entry = {
                "mean": float(x[ok].mean()) if ok.any() else None,
                "std": float(x[ok].std(ddof=1)) if ok.sum() > 1 else None,
                "n": int(ok.sum()),
            }
            if a != ref:
                tt = paired_ttest(np.asarray(metrics[m][:, ref]), x)
                entry["t"] = None if math.isnan(tt.t) else (tt.t if math.isfinite(tt.t) else str(tt.t))
                entry["p"] = None if math.isnan(tt.p) else tt.p
                entry["pairs"] = tt.n
                entry["mean_diff"] = None if math.isnan(tt.mean_diff) else tt.mean_diff
            row[m] = entry
        rows[name] = row
    return rows


def _fmt(x, digits=2) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, str):
        return x
    return f"{x:.{digits}f}"


def _fmt_p(p) -> str:
    if p is None:
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def _metric_tables(summary: dict, approaches, reference: str, metrics, labels: dict) -> list[str]:
    """Markdown lines: means and stds of ``metrics``, then the paired t-tests
    (``labels``: each approach's row label)."""
    head = METRIC_LABELS
    lines = [
        "| Approach | " + " | ".join(f"{head[m]} ({BETTER[m]} is better)" for m in metrics) + " |",
        "|---|" + "---|" * len(metrics),
    ]
    for name in approaches:
        cells = [f"{_fmt(summary[name][m]['mean'])} ± {_fmt(summary[name][m]['std'])}" for m in metrics]
        lines.append(f"| {labels.get(name, name)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Paired t-tests, {labels.get(reference, reference)} against each approach (two-sided, alpha = 0.05; "
        "t > 0: the reference has the larger value):",
        "",
        "| Against | " + " | ".join(f"{head[m]}: t, p" for m in metrics) + " |",
        "|---|" + "---|" * len(metrics),
    ]
    for name in approaches:
        if name == reference:
            continue
        cells = []
        for m in metrics:
            e = summary[name][m]
            sig = "" if e["p"] is None or e["p"] >= 0.05 else " *"
            cells.append(f"{_fmt(e['t'])}, {_fmt_p(e['p'])}{sig}")
        lines.append(f"| {labels.get(name, name)} | " + " | ".join(cells) + " |")
    return lines


def table_markdown(
    summary: dict,
    approaches,
    reference: str,
    meta: dict,
    *,
    title: str = "Table I (jaxplace evaluate)",
    labels: dict | None = None,
) -> str:
    """Table I and the comfort of the person, with paired t-tests (Markdown).
    ``labels``: row labels of approaches, over ``sim.policies.LABELS``."""
    labels = {**LABELS, **(labels or {})}
    lines = [
        f"# {title}",
        "",
        f"{meta['trajectories']} trajectories in {meta['environments']} environments, seed {meta['seed']}; "
        "mean ± std over trajectories (time until assistance: over trajectories with at least one call).",
        "",
        *_metric_tables(summary, approaches, reference, TABLE1_METRICS, labels),
        "",
        "## Comfort of the person",
        "",
        "Share of the time the robot is within the intimate (0.45 m) and personal (1.2 m) zones of the person, "
        "the closest it came, and how often per minute it turned back (direction of travel turning by more "
        "than 90 degrees within one second while moving).",
        "",
        *_metric_tables(summary, approaches, reference, COMFORT_METRICS, labels),
        "",
        "`*`: significant at p < 0.05.",
        "",
    ]
    return "\n".join(lines)


def paper_comparison_markdown(summary: dict, approaches) -> str:
    """Our means next to the paper's Table I (Markdown)."""

    head = {m: label[0].lower() + label[1:] for m, label in METRIC_LABELS.items()}
    lines = [
        "# Table I: jaxplace vs the paper",
        "",
        "Means over trajectories. Paper: its Table I (its own 8 homes, 540 trajectories, no spread reported).",
        "",
        "| Approach | " + " | ".join(f"{head[m]}: ours / paper" for m in TABLE1_METRICS) + " |",
        "|---|" + "---|" * len(TABLE1_METRICS),
    ]
    for name in approaches:
        paper = PAPER_TABLE1.get(name)
        cells = []
        for m in TABLE1_METRICS:
            ours = summary[name][m]["mean"]
            theirs = "–" if paper is None else f"{paper[m]:.2f}"
            cells.append(f"{'n/a' if ours is None else f'{ours:.2f}'} / {theirs}")
        lines.append(f"| {LABELS.get(name, name)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_csv(summary: dict, approaches, reference: str) -> str:

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["approach", "metric", "mean", "std", "n", "reference", "t", "p"])
    for name in approaches:
        for m in METRICS:
            e = summary[name][m]
            w.writerow(
                [name, m, _csv(e["mean"]), _csv(e["std"]), e["n"], reference, _csv(e.get("t")), _csv(e.get("p"))]
            )
    return buf.getvalue()


def _csv(x) -> str:
    if x is None:
        return ""
    if isinstance(x, str):
        return x
    return repr(float(x))


def per_trajectory_csv(result, trajectories, approaches, env_names, starts=()) -> str:
    """One row per trajectory and approach; ``start``: when a recorded trajectory
    began (``starts[i]``, ISO time), empty for sampled ones."""

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["trajectory", "environment", "approach", *METRICS, "calls", "objects", "duration_s", "completed", "start"]
    )
    n_obj = (np.asarray(trajectories.objects) >= 0).sum(axis=1)
    m = result.metrics
    for i in range(len(n_obj)):
        env = env_names[int(trajectories.env[i])]
        for a, name in enumerate(approaches):
            vals = [getattr(m, k)[i, a] for k in METRICS]
            w.writerow(
                [
                    i,
                    env,
                    name,
                    *("" if not np.isfinite(v) else repr(float(v)) for v in vals),
                    int(m.calls[i, a]),
                    int(n_obj[i]),
                    repr(float(result.duration_s[i])) if np.isfinite(result.duration_s[i]) else "",
                    int(bool(result.completed[i])),
                    (starts[i] if i < len(starts) else None) or "",
                ]
            )
    return buf.getvalue()


def json_safe(x):
    """``x`` with non-finite floats as strings (strict JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else str(x)
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


def output_files(ev) -> dict[str, str]:
    """The contents of the four output files of an ``Evaluation``."""
    ref = ev.record["reference"]
    meta = {"trajectories": ev.record["trajectories"], "environments": len(ev.env_names), "seed": ev.record["seed"]}
    return {
        "table1.md": table_markdown(ev.summary, ev.approaches, ref, meta),
        "table1.csv": table_csv(ev.summary, ev.approaches, ref),
        "table1.json": json.dumps(json_safe(ev.record), indent=1, allow_nan=False) + "\n",
        "per_trajectory.csv": per_trajectory_csv(ev.result, ev.trajectories, ev.approaches, ev.env_names, ev.starts),
    }


__all__ = [
    "OUTPUT_FILES",
    "PAPER_TABLE1",
    "json_safe",
    "output_files",
    "paper_comparison_markdown",
    "per_trajectory_csv",
    "summarise",
    "table_csv",
    "table_markdown",
]
