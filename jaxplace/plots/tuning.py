"""Figures of tuning (``jaxplace tune``): the loss curves, and the surrogate against
the exact closed-loop metric.

matplotlib is imported inside the functions; ``loss_figure`` / ``scatter_figure``
return a figure, ``figure_png`` turns one into PNG bytes (for ``formats.files.write_folder``).
"""

from __future__ import annotations

import io

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def loss_figure(history, title: str = "jaxplace tune", best_step: int | None = None, xlabel: str = "optimiser step"):
    """Training and validation objective against the optimiser step (``tune.History``;
    a black-box search's generations, ``xlabel`` "generation")."""
    plt = _plt()
    step = np.asarray(history.step, float)
    train = np.asarray(history.train, float)
    val = np.asarray(history.validation, float)
    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=120)
    ok = np.isfinite(train)
    ax.plot(step[ok], train[ok], "-", color="tab:blue", label="training")
    ok = np.isfinite(val)
    ax.plot(step[ok], val[ok], "o-", ms=3, color="tab:red", label="validation")
    if best_step is not None:
        ax.axvline(best_step, color="0.6", ls="--", lw=1, label=f"best ({xlabel.split()[-1]} {best_step})")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("objective")
    ax.legend(frameon=False)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def scatter_figure(surrogate, exact, title: str, xlabel: str, ylabel: str, highlight: dict | None = None):
    """The surrogate against the exact metric, one point per setting; ``highlight``:
    ``{label: (x, y)}`` points drawn on top."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.6, 4.0), dpi=120)
    ax.plot(surrogate, exact, "o", ms=4, color="tab:blue", alpha=0.8, label="random settings")
    for i, (label, (x, y)) in enumerate((highlight or {}).items()):
        ax.plot([x], [y], "*", ms=11, color=("tab:red", "tab:green", "tab:orange")[i % 3], label=label)
    lo = float(np.nanmin(np.concatenate([np.asarray(surrogate), np.asarray(exact)])))
    hi = float(np.nanmax(np.concatenate([np.asarray(surrogate), np.asarray(exact)])))
    ax.plot([lo, hi], [lo, hi], color="0.7", lw=1, ls="--")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(frameon=False, fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


#: How each method is drawn in ``learning_curves_figure``.
METHOD_STYLE = {
    "gradient": ("gradient (surrogate)", "tab:blue"),
    "cmaes": ("CMA-ES (exact)", "tab:red"),
    "random": ("random search (exact)", "tab:green"),
}


def learning_curves_figure(record: dict, cost: str = "seconds"):
    """The exact validation objective of each method's incumbent against its cost, one
    panel per space (``experiments/bench_blackbox.py``'s record: ``spaces[space][method]
    ["curve"]``, points with ``cost`` and the validation objective of the incumbent);
    the start's objective dotted."""
    plt = _plt()
    spaces = list(record["spaces"])
    fig, axes = plt.subplots(1, len(spaces), figsize=(5.0 * len(spaces), 3.6), dpi=120, squeeze=False)
    titles = {"eight": "the eight parameters", "full": "the eight and the next-object residual"}
    for ax, space in zip(axes[0], spaces):
        res = record["spaces"][space]
        for method, (label, color) in METHOD_STYLE.items():
            if method not in res:
                continue
            pts = res[method]["curve"]
            key = "incumbent" if method != "gradient" else "validation"
            x = [p[cost] for p in pts]
            y = [p[key] for p in pts]
            ax.step(x, y, where="post", color=color, label=label)
            ax.plot(x, y, "o", ms=3, color=color)
        if "start_validation" in res:
            ax.axhline(res["start_validation"], color="0.6", ls=":", lw=1, label="start")
        ax.set_xlabel("wall time [s]" if cost == "seconds" else "exact trajectory evaluations")
        ax.set_ylabel("exact validation objective [s]")
        ax.set_title(titles.get(space, space), fontsize=9)
        ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    return fig


def figure_png(fig, dpi: int = 120) -> bytes:
    """A figure as PNG bytes (and closed)."""
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def loss_png(history, best_step: int | None = None, title: str = "jaxplace tune", xlabel: str = "optimiser step") -> bytes:
    """``loss.png`` of ``jaxplace tune``."""
    return figure_png(loss_figure(history, title, best_step, xlabel))


__all__ = ["METHOD_STYLE", "figure_png", "learning_curves_figure", "loss_figure", "loss_png", "scatter_figure"]
