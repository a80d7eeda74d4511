"""The animation of a replay: the person, the belief over the objects and the goal on
the map, one frame per update (subsampled to at most ``max_frames``).

Left, the map in the ``map`` frame (metres, ``x`` right, ``y`` up; ``base.frame``):
walls, the objects (the last one used ringed), the person with their heading and a
trail, the planner's target, the goal sent and the robot's path to it (from the
robot's cell, when the replay has its pose). Right, the
belief over the objects for the next use (bel^1). The map, the labels and the axes
are drawn once; each frame redraws only what moves (blitting), and Pillow writes
the frames as a GIF, as matplotlib's ``PillowWriter`` does (matplotlib is imported
inside the function).
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np

from jaxplace.base.frame import centre_of
from jaxplace.robot.online import Update

#: Most frames of an animation by default.
MAX_FRAMES = 300
#: Memory one frame of the animation takes (bytes): the figure's 720 x 336 pixels kept
#: at one byte each (quantised), twice for the encoder's copy.
FRAME_BYTES = 2 * 720 * 336


def frame_indices(n: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """At most ``max_frames`` update indices spread evenly over ``n`` updates (the
    first and the last included)."""
    if n <= 0:
        return np.zeros(0, np.int64)
    return np.unique(np.linspace(0, n - 1, min(n, max(1, int(max_frames)))).round().astype(np.int64))


def replay_animation(env, updates: Sequence[Update], *, max_frames: int = MAX_FRAMES, fps: int = 10) -> bytes:
    """The animated GIF of ``updates`` over ``env`` (module doc), as bytes."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from PIL import Image

    frames = frame_indices(len(updates), max_frames)
    f = env.frame
    h, w = env.shape
    r = env.resolution
    extent = (f.origin_x, f.origin_x + w * r, f.origin_y, f.origin_y + h * r)
    names = [n or str(k) for k, n in enumerate(env.obj_name or ("",) * env.num_objects)]
    obj = np.array([centre_of(f, int(a), int(b)) for a, b in env.obj_cell]).reshape(-1, 2)
    person = np.array([u.person[:2] if u.person is not None else (np.nan, np.nan) for u in updates]).reshape(-1, 2)

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.0, 4.2), dpi=80, gridspec_kw={"width_ratios": [max(w / h, 0.6) * 1.6, 1.0]})
    ax.imshow(env.free.astype(np.float32), cmap=ListedColormap(["#3a3a3a", "white"]), vmin=0, vmax=1, extent=extent,
              origin="upper", interpolation="nearest", zorder=0)  # fmt: skip
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.plot(obj[:, 0], obj[:, 1], "s", color="tab:green", ms=5, zorder=2)
    for k, (x, y) in enumerate(obj):
        ax.annotate(names[k], (x, y), xytext=(0, -6), textcoords="offset points", ha="center", va="top", fontsize=5.5)
    (trail,) = ax.plot([], [], "-", color="#e7298a", lw=1.0, alpha=0.5, zorder=3)
    (dot,) = ax.plot([], [], "o", color="#e7298a", ms=7, mec="k", zorder=5, label="person")
    (heading,) = ax.plot([], [], "-", color="#e7298a", lw=2.0, zorder=5)
    (used,) = ax.plot([], [], "o", mfc="none", mec="tab:green", ms=11, mew=2.0, zorder=4)
    (path,) = ax.plot([], [], "-", color="#1f4e9c", lw=1.2, alpha=0.8, zorder=3)
    (robot,) = ax.plot([], [], "o", color="#1f4e9c", ms=7, mec="k", zorder=5, label="robot")
    (target,) = ax.plot([], [], "x", color="tab:orange", ms=8, mew=2.0, zorder=6, label="target")
    (goal,) = ax.plot([], [], "*", color="#1f4e9c", ms=14, mec="k", zorder=6, label="goal")
    ax.legend(loc="upper right", fontsize=6, framealpha=0.8)
    text = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", fontsize=7,
                   bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})  # fmt: skip
    bars = bx.barh(np.arange(env.num_objects), np.zeros(env.num_objects), color="tab:green")
    bx.set_yticks(np.arange(env.num_objects), names, fontsize=6)
    bx.invert_yaxis()
    bx.set_xlim(0, 1)
    bx.set_xlabel("belief of the next object used", fontsize=7)
    bx.tick_params(axis="x", labelsize=6)
    fig.tight_layout()
    t0 = updates[0].stamp if len(updates) else 0.0

    def cell_xy(cell):
        return centre_of(f, int(cell[0]), int(cell[1]))

    def draw(i):
        u = updates[int(i)]
        lo = max(0, int(i) - 50)
        trail.set_data(person[lo : i + 1, 0], person[lo : i + 1, 1])
        if u.person is not None:
            x, y, yaw, _ = u.person
            dot.set_data([x], [y])
            heading.set_data([x, x + 0.6 * math.cos(yaw)], [y, y + 0.6 * math.sin(yaw)])
        else:
            dot.set_data([], [])
            heading.set_data([], [])
        used.set_data(*([[obj[u.last_object, 0]], [obj[u.last_object, 1]]] if u.last_object >= 0 else [[], []]))
        target.set_data(*([[v] for v in cell_xy(u.target)] if u.target is not None else [[], []]))
        goal.set_data(*([[u.goal_pose[0]], [u.goal_pose[1]]] if u.goal_pose is not None else [[], []]))
        if len(u.path):
            xs, ys = centre_of(f, np.asarray(u.path)[:, 0], np.asarray(u.path)[:, 1])
            path.set_data(xs, ys)
            robot.set_data([xs[0]], [ys[0]])
        else:
            path.set_data([], [])
            robot.set_data([], [])
        bel = np.asarray(u.belief)[0] if u.person is not None else np.zeros(env.num_objects)
        for b, v in zip(bars, bel):
            b.set_width(float(v))
        text.set_text(f"t = {u.stamp - t0:.1f} s  {u.status}{'  new goal' if u.new_goal else ''}")

    # the static figure drawn once; each frame restores it and draws the moving artists (blitting)
    moving = [trail, path, used, heading, dot, robot, target, goal, text]
    for a in (*moving, *bars):
        a.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for i in frames:
        draw(int(i))
        canvas.restore_region(background)
        for a in moving:
            ax.draw_artist(a)
        for b in bars:
            bx.draw_artist(b)
        canvas.blit(fig.bbox)
        rgb = Image.frombuffer("RGBA", canvas.get_width_height(), bytes(canvas.buffer_rgba())).convert("RGB")
        images.append(rgb.quantize(colors=128, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))
    plt.close(fig)
    buf = io.BytesIO()
    if images:  # as matplotlib's PillowWriter writes a GIF
        images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return buf.getvalue()


__all__ = ["FRAME_BYTES", "MAX_FRAMES", "frame_indices", "replay_animation"]
