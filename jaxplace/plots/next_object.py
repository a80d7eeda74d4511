"""Figures of the object-level next-object model (docs/next-object.md): transition
matrices side by side, and how a fitted one differs from the counted one.

matplotlib is imported inside the functions; ``transitions_figure`` returns a figure,
``transitions_png`` PNG bytes (``plots.tuning.figure_png``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxplace.plots.tuning import figure_png


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def class_order(obj_class: Sequence[int]) -> np.ndarray:
    """The objects ordered by class (stably), so that a class's objects sit together."""
    return np.argsort(np.asarray(obj_class), kind="stable")


def transitions_figure(
    matrices: dict,
    obj_class: Sequence[int],
    difference: tuple[str, str] | None = None,
    title: str = "next-object transitions",
    floor: float = 1e-4,
):
    """Each of ``matrices`` (label -> ``K x K`` row-stochastic matrix, rows the last
    object, columns the next) as an image of ``log10`` probability (below ``floor``
    clipped), objects ordered by class with the classes' boundaries drawn; with
    ``difference = (a, b)`` a last panel of ``log(a / b)`` (the logit change from
    ``b`` to ``a``, where both are positive)."""
    plt = _plt()
    order = class_order(obj_class)
    cls = np.asarray(obj_class)[order]
    edges = np.flatnonzero(np.diff(cls)) + 0.5
    n = len(matrices) + (difference is not None)
    fig, axes = plt.subplots(1, n, figsize=(3.1 * n + 0.6, 3.5), dpi=120, squeeze=False)
    axes = axes[0]

    def frame(ax, name):
        for e in edges:
            ax.axhline(e, color="w", lw=0.4)
            ax.axvline(e, color="w", lw=0.4)
        ax.set_title(name, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlabel("next object (by class)", fontsize=7)

    image = None
    for ax, (name, m) in zip(axes, matrices.items()):
        p = np.asarray(m, float)[np.ix_(order, order)]
        image = ax.imshow(np.log10(np.maximum(p, floor)), vmin=np.log10(floor), vmax=0.0, cmap="viridis")
        frame(ax, name)
    axes[0].set_ylabel("last object (by class)", fontsize=7)
    if image is not None:
        bar = fig.colorbar(image, ax=list(axes[: len(matrices)]), fraction=0.02, pad=0.01)
        bar.set_label("log10 probability", fontsize=7)
        bar.ax.tick_params(labelsize=6)
    if difference is not None:
        a, b = (np.asarray(matrices[k], float)[np.ix_(order, order)] for k in difference)
        ok = (a > 0) & (b > 0)
        d = np.where(ok, np.log(np.where(ok, a, 1.0)) - np.log(np.where(ok, b, 1.0)), 0.0)
        lim = max(float(np.abs(d).max()), 1e-6)
        ax = axes[-1]
        im = ax.imshow(d, vmin=-lim, vmax=lim, cmap="RdBu_r")
        frame(ax, f"log({difference[0]} / {difference[1]})")
        bar = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
        bar.set_label("logit change", fontsize=7)
        bar.ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=9)
    return fig


def transitions_png(matrices: dict, obj_class: Sequence[int], **kw) -> bytes:
    """``transitions_figure`` as PNG bytes."""
    return figure_png(transitions_figure(matrices, obj_class, **kw))


__all__ = ["class_order", "transitions_figure", "transitions_png"]
