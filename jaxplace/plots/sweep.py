"""Figures of a sweep (``evaluation.sweep``): each metric against each swept setting.

``plot_metric`` draws one metric, one panel per swept setting: for each value of the
setting, each approach's mean over the sweep's other combinations (the line) and
the range of those means (the band; none when the setting is the only one swept).
Several sweeps with the same grid (e.g. kinematic against MJX robots) can be drawn
together, one line style each. ``plot_sweep`` writes one PNG per metric
(``<metric>.png``): what ``jaxplace sweep`` writes.

matplotlib is imported inside the functions; every figure is written atomically
(``formats.files.save_figure``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxplace.formats.files import save_figure
from jaxplace.plots.simulation import COLOURS
from jaxplace.sim.metrics import BETTER, LABELS, METRICS
from jaxplace.sim.policies import LABELS as APPROACH_LABELS
from jaxplace.sim.settings import SETTINGS

STYLES = ("-", "--", ":", "-.")


def marginal(table, metric: str, key: str):
    """``(values, mean [V, A], low [V, A], high [V, A])``: for each value of setting
    ``key`` (sorted; ``None`` first), each approach's mean of ``metric`` over the
    combinations with that value, and the smallest and largest of those means."""
    vals = table.values[key]
    uniq = sorted(set(vals), key=lambda v: (v is not None, v if v is not None else 0.0))
    x = np.asarray(table.mean[metric], np.float64)
    mean, low, high = [], [], []
    for v in uniq:
        rows = x[[i for i, w in enumerate(vals) if w == v]]
        ok = np.isfinite(rows)
        cnt = ok.sum(axis=0)
        s = np.where(ok, rows, 0.0).sum(axis=0)
        mean.append(np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan))
        low.append(np.where(cnt > 0, np.where(ok, rows, np.inf).min(axis=0), np.nan))
        high.append(np.where(cnt > 0, np.where(ok, rows, -np.inf).max(axis=0), np.nan))
    return uniq, np.array(mean), np.array(low), np.array(high)


def _axis_label(key: str) -> str:
    doc = SETTINGS[key].doc if key in SETTINGS else ""
    unit = doc.split(",")[0] if "," in doc and len(doc.split(",")[0]) <= 6 else ""
    return f"{key} [{unit}]" if unit else key


def plot_metric(tables, metric: str, path, title: str | None = None):
    """``metric`` against each swept setting as a PNG (module doc). ``tables``: a
    ``sweep.Table``, or ``{label: Table}`` of sweeps over the same settings."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if not isinstance(tables, dict):
        tables = {"": tables}
    first = next(iter(tables.values()))
    keys = first.keys
    width = 4.2 * len(keys) + 2.4  # the legend takes the last 2.4 inches
    right = 1.0 - 2.4 / width
    fig, axes = plt.subplots(1, len(keys), figsize=(width, 3.4), dpi=120, squeeze=False, sharey=True)
    for ax, key in zip(axes[0], keys):
        numeric = True
        for s, (label, table) in enumerate(tables.items()):
            uniq, mean, low, high = marginal(table, metric, key)
            numeric = all(v is not None for v in uniq)
            xs = np.asarray(uniq, np.float64) if numeric else np.arange(len(uniq), dtype=np.float64)
            for a, name in enumerate(table.approaches):
                colour = COLOURS.get(name)
                text = APPROACH_LABELS.get(name, name) + (f" ({label})" if label else "")
                ax.plot(xs, mean[:, a], STYLES[s % len(STYLES)], marker="o", ms=3, color=colour, label=text)
                if len(keys) > 1:
                    ax.fill_between(xs, low[:, a], high[:, a], color=colour, alpha=0.12, lw=0)
            if not numeric:
                ax.set_xticks(xs, ["default" if v is None else f"{v:g}" for v in uniq])
        ax.set_xlabel(_axis_label(key))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"{LABELS.get(metric, metric)}\n({BETTER.get(metric, '?')} is better)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(right, 0.5), frameon=False, fontsize=8)
    note = "mean over trajectories; band: range over the other swept settings" if len(keys) > 1 else ""
    fig.suptitle(title or f"{LABELS.get(metric, metric)} against each swept setting", fontsize=9)
    if note:
        fig.text(0.5, 0.005, note, ha="center", va="bottom", fontsize=7, color="0.4")
    fig.tight_layout(rect=(0, 0.03, right, 1))
    save_figure(fig, path)
    plt.close(fig)
    return path


def plot_sweep(table, out) -> list[Path]:
    """One PNG per metric of ``sim.metrics.METRICS`` into folder ``out``
    (``<metric>.png``); returns their paths."""
    paths = []
    for m in METRICS:
        p = Path(out) / f"{m}.png"
        plot_metric(table, m, p)
        paths.append(p)
    return paths


__all__ = ["marginal", "plot_metric", "plot_sweep"]
