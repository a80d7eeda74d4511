"""Figures of the planner: an environment, and one plan as in the paper's Fig. 3.

matplotlib is imported inside the functions (it is heavy, and the core stays free of
it); the functions draw on given axes or make a figure, never call ``show`` and work
with the Agg backend. Axes are in metres, ``x = col * r`` to the right and
``y = row * r`` downwards (SPEC 1: row grows downwards, as in an image).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jaxplace.core.interaction import CLASSES
from jaxplace.core.utility import object_weights

PERSON = "#e7298a"  # pink
ROBOT = "#1f4e9c"  # blue
TRAIL = "black"
WALL = "#3a3a3a"
FLOOR = "white"


def _centre(cell, r: float) -> tuple[float, float]:
    """(x, y) in metres of a cell's centre (SPEC 1: metres are cells * r)."""
    return float(cell[1]) * r, float(cell[0]) * r


def _extent(h: int, w: int, r: float) -> tuple[float, float, float, float]:
    """imshow extent that puts cell (row, col)'s centre at (col * r, row * r)."""
    return (-0.5 * r, (w - 0.5) * r, (h - 0.5) * r, -0.5 * r)


def _draw_map(ax, env) -> None:
    from matplotlib.colors import ListedColormap

    h, w = env.shape
    r = env.resolution
    ax.imshow(
        env.free.astype(np.float32),
        cmap=ListedColormap([WALL, FLOOR]),
        vmin=0,
        vmax=1,
        extent=_extent(h, w, r),
        interpolation="nearest",
        zorder=0,
    )
    x0, x1, y1, y0 = _extent(h, w, r)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _object_labels(env) -> list[str]:
    names = env.obj_name if env.obj_name else ()
    return [
        (names[j] if j < len(names) and names[j] else CLASSES[int(env.obj_class[j])]) for j in range(env.num_objects)
    ]


_LABEL_SPOTS = (  # (dx, dy) in points, ha, va: below, above, the sides, the diagonals, further out
    (0, -6, "center", "top"),
    (0, 6, "center", "bottom"),
    (6, 0, "left", "center"),
    (-6, 0, "right", "center"),
    (4, -5, "left", "top"),
    (-4, -5, "right", "top"),
    (4, 5, "left", "bottom"),
    (-4, 5, "right", "bottom"),
    (0, -14, "center", "top"),
    (0, 14, "center", "bottom"),
)


def _label_objects(ax, env, *, fontsize: float = 6.5, color: str = "black", obstacles=()) -> None:
    """Object names, each put at the spot around its object that overlaps least (first
    wins) with the labels placed before, the object markers and the ``obstacles``
    ((x, y, radius) in metres), inside the axes. Call once the figure's layout is
    final (it measures the text on the canvas)."""
    fig = ax.figure
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    r = env.resolution
    to_px = ax.transData.transform
    pt = fig.dpi / 72.0
    taken = []
    for x, y in (_centre(c, r) for c in env.obj_cell):
        px, py = to_px((x, y))
        taken.append((px - 3 * pt, py - 3 * pt, px + 3 * pt, py + 3 * pt))
    for x, y, rad in obstacles:
        (x0, y0), (x1, y1) = to_px((x - rad, y + rad)), to_px((x + rad, y - rad))
        taken.append((min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)))
    axbox = ax.get_window_extent(renderer)

    def cost(b) -> float:
        outside = b.width * b.height - max(0.0, min(b.x1, axbox.x1) - max(b.x0, axbox.x0)) * max(
            0.0, min(b.y1, axbox.y1) - max(b.y0, axbox.y0)
        )
        over = sum(
            max(0.0, min(b.x1, t[2]) - max(b.x0, t[0])) * max(0.0, min(b.y1, t[3]) - max(b.y0, t[1])) for t in taken
        )
        return over + 4.0 * outside

    for j, name in enumerate(_object_labels(env)):
        xy = _centre(env.obj_cell[j], r)
        best = None
        for spot in _LABEL_SPOTS:
            ann = _annotate(ax, name, xy, spot, fontsize, color)
            b = ann.get_window_extent(renderer)
            c = cost(b)
            ann.remove()
            if best is None or c < best[0]:
                best = (c, spot, b)
            if c == 0:
                break
        _annotate(ax, name, xy, best[1], fontsize, color)
        b = best[2]
        taken.append((b.x0, b.y0, b.x1, b.y1))


def _annotate(ax, text: str, xy, spot, fontsize: float, color: str):
    dx, dy, ha, va = spot
    return ax.annotate(
        text,
        xy,
        xytext=(dx, dy),
        textcoords="offset points",
        ha=ha,
        va=va,
        fontsize=fontsize,
        color=color,
        zorder=6,
        bbox={"boxstyle": "round,pad=0.12", "fc": "white", "ec": "none", "alpha": 0.75},
    )


def plot_environment(env, ax=None, *, help=None, title: str | None = None):
    """The map (blocked dark, free white) and its objects labelled by name or class.
    Helpable objects (``h = 1``, default per class) are filled, the others hollow.
    Returns the axes."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    if ax is None:
        h, w = env.shape
        _, ax = plt.subplots(figsize=(max(4.0, 0.12 * w), max(3.0, 0.12 * h) + 0.6), layout="constrained")
    _draw_map(ax, env)
    flags = env.help_flags(None if help is None else np.asarray(help, bool))
    r = env.resolution
    for j in range(env.num_objects):
        x, y = _centre(env.obj_cell[j], r)
        helpable = bool(flags[j])
        ax.plot(x, y, "s", ms=6, mec="black", mfc="black" if helpable else "white", mew=1.0, zorder=5)
    ax.legend(
        handles=[
            Line2D([], [], ls="", marker="s", mfc="black", mec="black", label="object, robot can help (h = 1)"),
            Line2D([], [], ls="", marker="s", mfc="white", mec="black", label="object, no help (h = 0)"),
        ],
        loc="upper left",
        bbox_to_anchor=(0.0, -0.12),
        ncol=2,
        fontsize=7,
        frameon=False,
    )
    ax.set_title(title or f"{env.name}: {env.shape[0]} x {env.shape[1]} cells at {r:g} m")
    _label_objects(ax, env)
    return ax


def significant_mask(belief: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """SPEC 8's significant objects per n, by the planner's own rule
    (``belief.significant``, tie margin included). Bool [N, K]."""
    from jaxplace.core.belief import significant

    return np.asarray(significant(jnp.asarray(belief, jnp.float32), jnp.asarray(reach, bool)))


def reachable_objects(env, person_cell) -> np.ndarray:
    """Which objects lie in the person's connected component. Bool [K]."""
    from jaxplace.base.grid import components_host

    lab = components_host(env.free)
    p = lab[int(person_cell[0]), int(person_cell[1])]
    return np.array([p >= 0 and lab[int(r), int(c)] == p for r, c in env.obj_cell], bool)


def _path_xy(path, r: float) -> np.ndarray:
    """Cells [L, 2] -> (x, y) points, repeated trailing cells dropped."""
    p = np.asarray(path, np.int64).reshape(-1, 2)
    if len(p) > 1:
        keep = np.ones(len(p), bool)
        keep[1:] = np.any(p[1:] != p[:-1], axis=1)
        p = p[keep]
    return np.stack([p[:, 1] * r, p[:, 0] * r], axis=1).astype(np.float64)


def path_length_m(path, r: float) -> float:
    """Length in metres of a cell path (repeated cells ignored)."""
    xy = _path_xy(path, r)
    return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) if len(xy) > 1 else 0.0


def _draw_person(ax, person_cell, theta: float, r: float, trail=None) -> None:
    x, y = _centre(person_cell, r)
    if trail is not None and len(np.asarray(trail)) > 1:
        t = _path_xy(trail, r)
        ax.plot(t[:, 0], t[:, 1], color=TRAIL, lw=1.6, zorder=7)
    L = 0.9
    ax.annotate(
        "",
        xy=(x + L * math.cos(theta), y + L * math.sin(theta)),
        xytext=(x, y),
        arrowprops={"arrowstyle": "-|>", "color": PERSON, "lw": 1.8, "mutation_scale": 10},
        zorder=9,
    )
    ax.plot(x, y, "o", ms=9, mfc=PERSON, mec="white", mew=1.0, zorder=10)


def _draw_robot(ax, robot_cell, r: float) -> None:
    x, y = _centre(robot_cell, r)
    ax.plot(x, y, "o", ms=9, mfc=ROBOT, mec="white", mew=1.0, zorder=10)


def plot_plan(
    env,
    plan,
    utility,
    person_cell,
    theta: float,
    robot_cell,
    path,
    ax_pair=None,
    *,
    trail=None,
    help=None,
    last_object: int | None = None,
):
    """A figure like the paper's Fig. 3 for one plan.

    (a) The map and its objects; the likely next objects for each ``n`` (SPEC 8's
    significant objects of ``bel^n``) as green discs labelled ``n``, darker for a
    higher belief; the person (pink, arrow: heading ``theta``) with the ``trail``
    (cells) they walked from the last object; the robot (blue).
    (b) The utility map over the candidate cells (blue, darker = higher ``U``, log
    scale), the helpable objects shaded by their weight in ``U``, the target (circle)
    and the robot's shortest ``path`` (cells, e.g. from ``geodesic.shortest_path``).

    ``plan``: a ``planner.Plan`` for one observation (device or host arrays);
    ``utility``: ``[H, W]`` from ``plan_with_utility``; ``help``: ``h`` per class
    (default ``interaction.default_help()``); ``last_object``: index, for the title.
    Draws on ``ax_pair`` (two axes; legends and numbers go below them) if given, else
    on a new figure with a caption row. Returns the figure.
    """
    import matplotlib.pyplot as plt

    if ax_pair is None:
        fig = plt.figure(figsize=(13.0, 5.6), layout="constrained")
        gs = fig.add_gridspec(2, 2, height_ratios=[1.0, 0.22])
        ax_a, ax_b = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])
        cap_a, cap_b = fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])
        for c in (cap_a, cap_b):
            c.set_axis_off()
    else:
        ax_a, ax_b = ax_pair
        cap_a = cap_b = None
    fig = ax_a.figure
    k = env.num_objects
    bel = np.asarray(plan.belief, np.float64)[:, :k]
    wn = np.asarray(plan.w, np.float64)
    target = np.asarray(plan.target, np.int64)
    obj_help = env.help_flags(None if help is None else np.asarray(help, bool))
    sig = significant_mask(bel, reachable_objects(env, person_cell))
    names = _object_labels(env)
    r = env.resolution

    discs = _prediction_panel(ax_a, cap_a, env, bel, sig, person_cell, theta, robot_cell, trail, names, last_object)
    target_xy = _utility_panel(
        ax_b,
        cap_b,
        env,
        bel,
        wn,
        obj_help,
        utility,
        target,
        float(plan.utility_max),
        person_cell,
        theta,
        robot_cell,
        path,
        trail,
    )
    marks = [(*_centre(person_cell, r), 0.25), (*_centre(robot_cell, r), 0.25)]
    _label_objects(ax_a, env, obstacles=discs + marks)
    _label_objects(ax_b, env, color="0.2", obstacles=[(*target_xy, 0.45)] + marks)
    return fig


def _caption(ax, cap, handles, text: str) -> None:
    """Legend (top) and a block of numbers (below it) in the caption axes ``cap``, or
    below ``ax`` when there is none."""
    if cap is None:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.1), ncol=3, fontsize=7, frameon=False)
        ax.text(0.0, -0.22, text, transform=ax.transAxes, ha="left", va="top", fontsize=7, family="monospace")
        return
    cap.legend(handles=handles, loc="upper left", ncol=3, fontsize=7, frameon=False, borderaxespad=0.0)
    cap.text(0.0, 0.0, text, transform=cap.transAxes, ha="left", va="bottom", fontsize=7, family="monospace")


def _prediction_panel(ax, cap, env, bel, sig, person_cell, theta, robot_cell, trail, names, last_object):
    """Panel (a). Returns the green discs drawn, as (x, y, radius) in metres."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    r = env.resolution
    n_max = bel.shape[0]
    _draw_map(ax, env)
    for j in range(env.num_objects):
        ax.plot(*_centre(env.obj_cell[j], r), "s", ms=4.5, mfc="black", mec="black", zorder=5)
    greens = plt.get_cmap("Greens")
    norm = Normalize(0.0, max(float(bel[sig].max()) if sig.any() else 1.0, 1e-9))
    rad = 0.24  # m
    discs = []
    for j in range(env.num_objects):
        ns = [n for n in range(n_max) if sig[n, j]]
        x, y = _centre(env.obj_cell[j], r)
        for i, n in enumerate(ns):
            cx, cy = x + (i - (len(ns) - 1) / 2) * 2.1 * rad, y - 0.55
            shade = 0.25 + 0.75 * float(norm(bel[n, j]))
            ax.add_patch(Circle((cx, cy), rad, fc=greens(shade), ec="#00441b", lw=0.6, zorder=8))
            ax.text(
                cx,
                cy,
                str(n + 1),
                ha="center",
                va="center",
                fontsize=6.5,
                fontweight="bold",
                color="white" if shade > 0.6 else "black",
                zorder=9,
            )
            discs.append((cx, cy, rad))
    _draw_person(ax, person_cell, theta, r, trail)
    _draw_robot(ax, robot_cell, r)
    # the colour bar spans the disc shades actually used (0.25 .. 1 of the colour map)
    from matplotlib.colors import ListedColormap

    used = ListedColormap(greens(np.linspace(0.25, 1.0, 256)))
    cb = ax.figure.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=used), ax=ax, shrink=0.8, pad=0.01)
    cb.set_label("belief bel$^n$ of a likely next object", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    after = f" after the {names[last_object]}" if last_object is not None and last_object >= 0 else ""
    ax.set_title(f"(a) likely next objects for n = 1..{n_max}{after}", fontsize=10)
    handles = [
        Line2D([], [], ls="", marker="o", ms=8, mfc=greens(0.7), mec="#00441b", label="n-th next object, likely"),
        Line2D([], [], ls="", marker="s", ms=4.5, mfc="black", mec="black", label="object"),
        Line2D([], [], ls="", marker="o", ms=8, mfc=PERSON, mec="white", label="person (arrow: heading)"),
        Line2D([], [], color=TRAIL, lw=1.6, label="path from the last object"),
        Line2D([], [], ls="", marker="o", ms=8, mfc=ROBOT, mec="white", label="robot"),
    ]
    lines = []
    for n in range(n_max):
        order = [j for j in np.argsort(-bel[n], kind="stable") if sig[n, j]][:3]
        lines.append(f"n={n + 1}: " + ", ".join(f"{names[j]} {bel[n, j]:.2f}" for j in order))
    _caption(ax, cap, handles, "\n".join(lines))
    return discs


def _utility_panel(ax, cap, env, bel, wn, obj_help, utility, target, umax, person_cell, theta, robot_cell, path, trail):
    """Panel (b). Returns the target's (x, y) in metres."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    r = env.resolution
    h, w = env.shape
    _draw_map(ax, env)
    u = np.asarray(utility, np.float64)[:h, :w]
    pos = u > 0
    if pos.any():
        top = float(u[pos].max())
        norm = LogNorm(vmin=top * 1e-2, vmax=top)
        shown = np.ma.masked_where(~pos, np.clip(u, top * 1e-2, None))
        im = ax.imshow(shown, cmap="Blues", norm=norm, extent=_extent(h, w, r), interpolation="nearest", zorder=1)
        cb = ax.figure.colorbar(im, ax=ax, shrink=0.8, pad=0.01)
        lo = int(math.floor(math.log10(top * 1e-2)))
        ticks = [m * 10.0**e for e in range(lo, lo + 4) for m in (1, 2, 5) if top * 1e-2 <= m * 10.0**e <= top]
        cb.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
        cb.ax.minorticks_off()
        cb.set_label("utility U(X) (log scale)", fontsize=8)
        cb.ax.tick_params(labelsize=7)
    a = np.asarray(object_weights(jnp.asarray(bel, jnp.float32), jnp.asarray(wn, jnp.float32), jnp.asarray(obj_help)))
    anorm = Normalize(0.0, max(float(a.max()), 1e-9))
    blues = plt.get_cmap("Blues")
    for j in range(env.num_objects):
        x, y = _centre(env.obj_cell[j], r)
        if obj_help[j]:
            ax.plot(x, y, "s", ms=7, mfc=blues(0.2 + 0.8 * float(anorm(a[j]))), mec=ROBOT, mew=1.0, zorder=5)
        else:
            ax.plot(x, y, "s", ms=5, mfc="white", mec="0.45", mew=1.0, zorder=5)
    xy = _path_xy(path, r)
    if len(xy) > 1:
        ax.plot(xy[:, 0], xy[:, 1], color=ROBOT, lw=1.8, ls="--", zorder=7)
    tx, ty = _centre(target, r)
    ax.add_patch(Circle((tx, ty), 0.45, fc="none", ec=ROBOT, lw=2.2, zorder=9))
    _draw_person(ax, person_cell, theta, r, trail)
    _draw_robot(ax, robot_cell, r)
    ax.set_title("(b) utility map, the robot's target and its path", fontsize=10)
    handles = [
        Line2D([], [], ls="", marker="s", ms=7, mfc=blues(0.7), mec=ROBOT, label="helpable object (shade: weight)"),
        Line2D([], [], ls="", marker="s", ms=5, mfc="white", mec="0.45", label="object, no help (h = 0)"),
        Line2D([], [], ls="", marker="o", ms=11, mfc="none", mec=ROBOT, mew=2, label="target (largest U)"),
        Line2D([], [], color=ROBOT, lw=1.8, ls="--", label="robot's shortest path"),
        Line2D([], [], ls="", marker="o", ms=8, mfc=ROBOT, mec="white", label="robot"),
        Line2D([], [], ls="", marker="o", ms=8, mfc=PERSON, mec="white", label="person"),
    ]
    text = (
        "w(n) = " + ", ".join(f"{x:.2f}" for x in wn) + "\n"
        f"target cell ({int(target[0])}, {int(target[1])}) = (x {tx:.2f} m, y {ty:.2f} m)\n"
        f"U(target) = {umax:.3f}; path {path_length_m(path, r):.2f} m"
    )
    _caption(ax, cap, handles, text)
    return tx, ty
