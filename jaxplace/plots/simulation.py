"""Figures of the evaluation: the paper's Fig. 2 and Fig. 4, and an animation.

* ``plot_belief_std`` (Fig. 2): the curve of ``evaluation.spread.belief_std_curve``.
* ``plot_trajectory`` (Fig. 4): one environment from above with the person's path
  and each approach's robot path.
* ``animate_trajectory``: an animated GIF of one trajectory (matplotlib's
  ``PillowWriter``).

matplotlib is imported inside the functions (the simulator does not need it); every
figure is written atomically (``formats.files.save_figure``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxplace.formats.files import save_figure
from jaxplace.sim.policies import LABELS

#: One colour per approach (Table I order), the person in black.
COLOURS = {
    "jaxplace": "tab:red",
    "predictive": "gold",
    "qlearning": "tab:green",
    "follower": "tab:purple",
    "static": "tab:orange",
    "oracle": "tab:blue",
}


def plot_belief_std(curve: np.ndarray, path, n_chosen: int = 4):
    """Fig. 2 as a PNG: std of the belief over the objects against ``n``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    n = np.arange(1, len(curve) + 1)
    fig, ax = plt.subplots(figsize=(5, 3.4), dpi=120)
    ax.plot(n, curve, "o-", color="tab:blue")
    ax.axvline(n_chosen, color="0.6", ls="--", lw=1, label=f"n_max = {n_chosen}")
    ax.set_xlabel("n (n-th next object)")
    ax.set_ylabel("mean std of bel$^n$ over objects")
    ax.set_xticks(n)
    ax.set_ylim(bottom=0)
    ax.legend(frameon=False)
    ax.set_title("Fig. 2: how sharp the prediction of the n-th next goal is", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def _draw_map(ax, env, obj_help):
    ax.imshow(~env.free, cmap="Greys", vmin=0, vmax=1.6, origin="upper", interpolation="nearest")
    for k, (r, c) in enumerate(env.obj_cell):
        helpful = bool(obj_help[k])
        ax.plot(c, r, "s", ms=5, mfc="tab:cyan" if helpful else "white", mec="k", mew=0.6, zorder=3)
    ax.set_xticks([])
    ax.set_yticks([])


def plot_trajectory(env, trace, approaches: Sequence[str], path, obj_help=None, title: str | None = None):
    """Fig. 4 as a PNG: the map from above, the person's path (black) and each
    approach's robot path (one colour each). ``trace``: ``simulate.simulate_trace``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if obj_help is None:
        obj_help = env.help_flags()
    active = np.asarray(trace.active)
    last = int(np.flatnonzero(active).max()) + 1 if active.any() else len(active)
    n = len(approaches)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    h, w = env.shape
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols * max(w / h, 0.6), 3.2 * rows), dpi=120, squeeze=False)
    person = np.asarray(trace.person_pos)[:last]
    for a, name in enumerate(approaches):
        ax = axes[a // cols][a % cols]
        _draw_map(ax, env, obj_help)
        ax.plot(person[:, 1], person[:, 0], "-", color="k", lw=1.0, alpha=0.6, label="person")
        robot = np.asarray(trace.robot_pos)[:last, a]
        ax.plot(robot[:, 1], robot[:, 0], "-", color=COLOURS.get(name, "tab:orange"), lw=1.6, label="robot")
        ax.plot(robot[0, 1], robot[0, 0], "o", color=COLOURS.get(name, "tab:orange"), ms=5, mec="k")
        ax.plot(person[0, 1], person[0, 0], "o", color="k", ms=4)
        ax.set_title(LABELS.get(name, name), fontsize=8)
    for a in range(n, rows * cols):
        axes[a // cols][a % cols].axis("off")
    axes[0][0].legend(loc="lower left", fontsize=6, frameon=True)
    fig.suptitle(title or f"Fig. 4: {env.name}, person (black) and robot paths; cyan squares: h = 1", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def animate_trajectory(
    env, trace, approaches: Sequence[str], path, obj_help=None, stride: int = 10, fps: int = 10, max_frames: int = 300
):
    """An animated GIF of one trajectory: the person (black) and every approach's
    robot (coloured, with a fading trail), one frame every ``stride`` steps."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    if obj_help is None:
        obj_help = env.help_flags()
    active = np.asarray(trace.active)
    last = int(np.flatnonzero(active).max()) + 1 if active.any() else len(active)
    stride = max(stride, int(np.ceil(last / max_frames)))
    frames = list(range(0, last, stride))
    person = np.asarray(trace.person_pos)
    robots = np.asarray(trace.robot_pos)
    times = np.asarray(trace.time)
    h, w = env.shape
    fig, ax = plt.subplots(figsize=(5 * max(w / h, 0.6) + 2.2, 5), dpi=90)
    _draw_map(ax, env, obj_help)
    (p_dot,) = ax.plot([], [], "o", color="k", ms=7, label="person")
    dots, trails = [], []
    for name in approaches:
        c = COLOURS.get(name, "tab:orange")
        (t_line,) = ax.plot([], [], "-", color=c, lw=1.2, alpha=0.6)
        (d,) = ax.plot([], [], "o", color=c, ms=6, mec="k", label=LABELS.get(name, name))
        dots.append(d)
        trails.append(t_line)
    text = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", fontsize=8)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    fig.tight_layout()
    trail = 60

    def draw(k):
        p_dot.set_data([person[k, 1]], [person[k, 0]])
        for a in range(len(approaches)):
            lo = max(0, k - trail)
            trails[a].set_data(robots[lo : k + 1, a, 1], robots[lo : k + 1, a, 0])
            dots[a].set_data([robots[k, a, 1]], [robots[k, a, 0]])
        text.set_text(f"t = {times[k]:.1f} s")
        return [p_dot, text, *dots, *trails]

    import tempfile
    from pathlib import Path

    from jaxplace.formats.files import write_file

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    with tempfile.TemporaryDirectory() as tmp:  # Pillow writes to a path; the result is committed atomically
        part = Path(tmp) / "animation.gif"
        anim.save(str(part), writer=PillowWriter(fps=fps))
        write_file(path, part.read_bytes())
    plt.close(fig)
    return path
