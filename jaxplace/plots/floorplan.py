"""The check-by-eye figure of a floor-plan conversion (``jaxplace convert-plan --overlay``).

Two panels on the plan's pixel axes: the converted grid over the original image
(blocked cells red, sealed rooms hatched blue, each object a square joined by a line
to its sensor, dropped sensors as crosses), and the grid alone with the objects
labelled by sensor id and the distance each was moved. matplotlib is imported inside
the function.
"""

from __future__ import annotations

import numpy as np

from jaxplace.core.interaction import CLASSES


def overlay_figure(rgb: np.ndarray, conv, *, title: str | None = None):
    """The figure (not saved): ``rgb`` the plan image (uint8 [H, W, 3]), ``conv`` a
    ``formats.floorplan.Conversion``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    env, px = conv.env, conv.px_per_cell
    h, w = env.shape
    extent = (0, w * px, h * px, 0)
    aspect = max(rgb.shape[1], w * px) / max(rgb.shape[0], h * px, 1)
    fig, axes = plt.subplots(2, 1, figsize=(10, max(3.0, 10 / aspect * 2 + 1.2)))
    cmap = plt.get_cmap("tab20")
    for ax, show_plan in zip(axes, (True, False)):
        if show_plan:
            ax.imshow(rgb, extent=(0, rgb.shape[1], rgb.shape[0], 0))
        blocked = np.where(env.free, np.nan, 1.0)
        ax.imshow(
            blocked,
            extent=extent,
            cmap=ListedColormap(["#d04040"]),
            alpha=0.35 if show_plan else 0.8,
            interpolation="nearest",
        )
        if conv.sealed_mask is not None and conv.sealed_mask.any():
            ax.contourf(
                (np.arange(w) + 0.5) * px,
                (np.arange(h) + 0.5) * px,
                conv.sealed_mask.astype(float),
                levels=[0.5, 1.5],
                colors="none",
                hatches=["///"],
            )
            ax.imshow(
                np.where(conv.sealed_mask, 1.0, np.nan),
                extent=extent,
                cmap=ListedColormap(["#3060d0"]),
                alpha=0.35,
                interpolation="nearest",
            )
        for s, (r, c), k, d in zip(conv.sensors, env.obj_cell, env.obj_class, conv.shift_m):
            cx, cy = (c + 0.5) * px, (r + 0.5) * px
            ax.plot([s.x, cx], [s.y, cy], color="k", lw=0.6)
            ax.plot(cx, cy, "s", ms=6, color=cmap(int(k) % 20), mec="k", mew=0.5)
            if not show_plan:
                ax.text(cx + 1, cy - 1, f"{s.sensor_id} ({d:.2f} m)", fontsize=5)
        for s in conv.dropped:
            ax.plot(s.x, s.y, "x", color="0.3", ms=4, mew=0.8)
        ax.set_xlim(0, max(rgb.shape[1], w * px))
        ax.set_ylim(max(rgb.shape[0], h * px), 0)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [
        plt.Line2D([], [], marker="s", ls="", color=cmap(i % 20), mec="k", label=CLASSES[i])
        for i in sorted(set(env.obj_class.tolist()))
    ]
    handles.append(plt.Line2D([], [], marker="x", ls="", color="0.3", label="dropped sensor"))
    if conv.sealed:
        handles.append(plt.Rectangle((0, 0), 1, 1, color="#3060d0", alpha=0.35, label="sealed room"))
    axes[1].legend(handles=handles, loc="lower left", ncol=5, fontsize=7)
    axes[0].set_title(
        title
        or (
            f"{env.name}: {h} x {w} cells of {env.resolution:g} m ({px:g} px per cell); blocked red, "
            f"sealed rooms blue, objects squares (line to the sensor)"
        ),
        fontsize=9,
    )
    axes[1].set_title("the grid alone: objects by sensor id, with how far each was moved", fontsize=9)
    fig.tight_layout()
    return fig


__all__ = ["overlay_figure"]
