"""Regenerate the ``mitlab1`` environment and its figures.

    PYTHONPATH=. python experiments/mitlab_convert.py [--data DIR] [--figures experiments/figures]

``--data`` (default: the copy shipped in ``jaxplace/envs/data/mitlab``) holds
``subject1/floorplan.png``.

Writes ``jaxplace/envs/data/mitlab1.json`` (the converted subject 1 apartment, with
``sensor_ids`` per object and ``waypoints``), ``mitlab1_overlay.png`` (the grid and
objects over the original plan) and ``interaction_heatmaps.png`` (``I`` learned from
subject 1's first week beside ``I`` learned from the generated routines), and prints
the conversion report and how the two interaction models differ.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from jaxplace.core.interaction import CLASSES
from jaxplace.datasets import mitlab
from jaxplace.formats import floorplan
from jaxplace.formats.environment import default_waypoints

ROOT = Path(__file__).resolve().parents[1]
ENV_JSON = ROOT / "jaxplace" / "envs" / "data" / "mitlab1.json"


def convert_subject1(data: Path) -> floorplan.Conversion:
    scale = json.loads((mitlab.DATA_DIR / "scale.json").read_text())
    return floorplan.convert_plan(
        data / "subject1" / "floorplan.png",
        mitlab.DATA_DIR / "subject1_sensors_px.csv",
        mitlab.DATA_DIR / "class_map.csv",
        scale["metres_per_pixel"],
        scale["resolution"],
        name="mitlab1",
        dark_threshold=scale["dark_threshold"],
        max_chroma=scale["max_chroma"],
        min_wall_extent_px=scale["min_wall_extent_px"],
        min_wall_pixels=scale["min_wall_pixels"],
        bridge_px=scale["bridge_px"],
        extra_walls_px=scale["extra_walls_px"],
    )


def check(conv: floorplan.Conversion) -> float:
    """Every object on a free cell, all mutually reachable; returns the largest
    object-to-object geodesic distance (m)."""
    import jax.numpy as jnp

    from jaxplace.core.geodesic import geodesic_distance

    env = conv.env
    assert env.free[env.obj_cell[:, 0], env.obj_cell[:, 1]].all(), "object on a blocked cell"
    d = np.asarray(geodesic_distance(jnp.asarray(env.free), jnp.asarray(env.obj_cell), jnp.float32(env.resolution)))
    pair = d[:, env.obj_cell[:, 0], env.obj_cell[:, 1]]
    assert np.isfinite(pair).all(), "objects not mutually reachable"
    return float(pair.max())


def write_env(conv: floorplan.Conversion, data: Path) -> dict:
    obj = conv.env.to_json()
    obj["source"] = (
        "MIT activity recognition data (Munguia Tapia, Intille and Larson, Pervasive 2004), subject 1 "
        "(mitlab/subject1/floorplan.png), converted by jaxplace.formats.floorplan with "
        "jaxplace/envs/data/mitlab/{subject1_sensors_px.csv, class_map.csv, scale.json}; "
        "regenerate with experiments/mitlab_convert.py"
    )
    obj["metres_per_pixel"] = json.loads((mitlab.DATA_DIR / "scale.json").read_text())["metres_per_pixel"]
    obj["sensor_ids"] = list(conv.sensor_ids)
    obj["dropped_sensors"] = [f"{s.sensor_id} {s.object} ({s.room}): {s.reason}" for s in conv.dropped]
    obj["waypoints"] = default_waypoints(conv.env).tolist()
    ENV_JSON.write_text(json.dumps(obj, indent=1) + "\n")
    return obj


def overlay_figure(conv: floorplan.Conversion, data: Path, out: Path) -> None:
    """``jaxplace convert-plan``'s check-by-eye figure (``plots.floorplan``) of mitlab1."""
    import matplotlib.pyplot as plt

    from jaxplace.plots.floorplan import overlay_figure as overlay

    h, w = conv.env.shape
    title = (
        f"mitlab1 over the plan of subject 1 (MIT activity data): {h}x{w} cells of {conv.env.resolution} m "
        f"({conv.px_per_cell:g} px/cell), blocked cells red, objects squares (line to the sensor)"
    )
    fig = overlay(floorplan.read_image(data / "subject1" / "floorplan.png"), conv, title=title)
    fig.savefig(out, dpi=150)
    plt.close(fig)


def heatmap_figure(out: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxplace.core.interaction import learn_interaction
    from jaxplace.sim.routines import training_sequences

    real, gen = mitlab.interaction_model(), learn_interaction(training_sequences(0))
    fig, axes = plt.subplots(1, 3, figsize=(19, 6.5))
    for ax, m, title, cmap, vmin in (
        (axes[0], real, "I learned from the MIT activity data, subject 1, week 1 (mitlab1)", "viridis", 0.0),
        (axes[1], gen, "I learned from the generated routines (generated)", "viridis", 0.0),
        (axes[2], real - gen, "difference mitlab1 - generated", "RdBu_r", -1.0),
    ):
        im = ax.imshow(m, cmap=cmap, vmin=vmin, vmax=1.0)
        ax.set_xticks(range(len(CLASSES)), CLASSES, rotation=90, fontsize=7)
        ax.set_yticks(range(len(CLASSES)), CLASSES, fontsize=7)
        ax.set_xlabel("next class b")
        ax.set_ylabel("current class a")
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return mitlab.compare_interaction(real, gen)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=mitlab.DATA_DIR)
    ap.add_argument("--figures", type=Path, default=ROOT / "experiments" / "figures")
    args = ap.parse_args()
    args.figures.mkdir(parents=True, exist_ok=True)
    conv = convert_subject1(args.data)
    longest = check(conv)
    write_env(conv, args.data)
    env = conv.env
    print(f"mitlab1: {env.shape[0]}x{env.shape[1]} cells, {int(env.free.sum())} free, {env.num_objects} objects")
    print(f"  largest object-to-object geodesic distance {longest:.2f} m")
    print(f"  sensor -> object cell: mean {conv.shift_m.mean():.2f} m, max {conv.shift_m.max():.2f} m")
    print(f"  dropped {len(conv.dropped)} sensors:")
    for s in conv.dropped:
        print(f"    {s.sensor_id} {s.object} ({s.room}): {s.reason}")
    overlay_figure(conv, args.data, args.figures / "mitlab1_overlay.png")
    cmp = heatmap_figure(args.figures / "interaction_heatmaps.png")
    print(json.dumps(cmp, indent=1))
    print(json.dumps(mitlab.replay_report(args.data), indent=1))


if __name__ == "__main__":
    main()
