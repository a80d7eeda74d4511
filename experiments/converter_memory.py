"""Experiment: the peak memory of each converter and of ``replay`` per unit of its input,
the figures behind the estimates those commands make before any work
(``formats.memory``: ``activity_log.BYTES_PER_ROW``, ``floorplan.BYTES_PER_PIXEL``,
``nav2.BYTES_PER_PIXEL``, ``robot.bag.BYTES_PER_MESSAGE``, ``robot.replay.BYTES_PER_UPDATE``).

Each part runs the library function the command runs on an input of a known size,
twice at two sizes, under ``tracemalloc`` (numpy's arrays are traced too), and reports
the peak per unit of the larger less the smaller (what one more row, pixel or message
costs, without the fixed part). A benchmark, not a test.

* ``log``: ``activity_log.load_log`` and ``convert`` on logs of 20,000 and 80,000 rows
  (ISO times, the example home's objects);
* ``plan``: ``floorplan.convert_plan`` on a synthetic plan (four rooms, one sensor
  each) of 500 x 500 and 1,000 x 1,000 pixels;
* ``map``: ``nav2.convert`` on a trinary PGM of 500 x 500 and 1,000 x 1,000 pixels;
* ``json``: ``formats.jsonio.loads`` on documents of five shapes (lists of small
  integers, of floats, of objects, a map's rows, lists of small lists), the peak per
  byte of text (``jsonio.BYTES_PER_BYTE``);
* ``bag``: ``robot.bag.read_bag`` on the example walk of 60 and 240 s (10 Hz tracks),
  and ``robot.replay.replay`` over it (one update per track message).

Usage: ``python experiments/converter_memory.py [--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import record  # noqa: E402


def peak(fn) -> int:
    tracemalloc.start()
    tracemalloc.reset_peak()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def per_unit(make, run, sizes) -> dict:
    peaks = [peak(lambda a=make(n): run(a)) for n in sizes]
    return {"sizes": list(sizes), "peak_bytes": peaks, "bytes_per_unit": (peaks[1] - peaks[0]) / (sizes[1] - sizes[0])}


def log_part(tmp: Path) -> dict:
    from jaxplace.formats import activity_log
    from jaxplace.formats.environment import load_environment

    env = load_environment(ROOT / "examples" / "own_home" / "home.json")
    names = [n for n in env.obj_name]

    def make(n):
        p = tmp / f"log{n}.csv"
        import datetime as dt

        t0, lines = dt.datetime(2024, 3, 4, 7), ["start,end,object"]
        for i in range(n):
            a, b = t0 + dt.timedelta(seconds=30 * i), t0 + dt.timedelta(seconds=30 * i + 10)
            lines.append(f"{a.isoformat()},{b.isoformat()},{names[i % len(names)]}")
        p.write_text("\n".join(lines) + "\n")
        return p

    def run(p):
        uses, kind, origin = activity_log.load_log(p, env)
        activity_log.convert(uses, kind, origin)

    return per_unit(make, run, (20_000, 80_000))


def plan_part(tmp: Path) -> dict:
    from PIL import Image

    from jaxplace.formats import floorplan

    def make(n):
        img = np.full((n, n, 3), 255, np.uint8)
        t = max(2, n // 100)
        for k in (0, n // 2, n - t):
            img[k : k + t, :] = 0
            img[:, k : k + t] = 0
        img[n // 2 : n // 2 + t, n // 4 : n // 4 + n // 10] = 255  # doorways
        img[n // 4 : n // 4 + n // 10, n // 2 : n // 2 + t] = 255
        img[3 * n // 4 - n // 20 : 3 * n // 4 + n // 20, n // 2 : n // 2 + t] = 255
        img[n // 2 : n // 2 + t, 3 * n // 4 - n // 20 : 3 * n // 4 + n // 20] = 255
        p = tmp / f"plan{n}.png"
        Image.fromarray(img).save(p)
        (tmp / f"s{n}.csv").write_text(
            "sensor_id,x,y\n" + "".join(f"{i},{x},{y}\n" for i, (x, y) in enumerate(
                [(n // 4, n // 4), (3 * n // 4, n // 4), (n // 4, 3 * n // 4), (3 * n // 4, 3 * n // 4)]))
        )  # fmt: skip
        (tmp / f"c{n}.csv").write_text(
            "sensor_id,room,object,class,reason\n0,a,bed,bed,\n1,b,cup,cup,\n2,c,sofa,sofa,\n3,d,sink,washbasin,\n"
        )
        return p, n

    def run(a):
        p, n = a
        floorplan.convert_plan(p, tmp / f"s{n}.csv", tmp / f"c{n}.csv", 0.01, 0.25)

    out = per_unit(make, run, (500, 1000))
    out["sizes"] = [n * n for n in out["sizes"]]
    out["bytes_per_unit"] = (out["peak_bytes"][1] - out["peak_bytes"][0]) / (out["sizes"][1] - out["sizes"][0])
    return out


def map_part(tmp: Path) -> dict:
    from jaxplace.formats import nav2

    def make(n):
        d = tmp / f"map{n}"
        d.mkdir()
        px = np.full((n, n), 254, np.uint8)
        px[:, :2] = px[:2, :] = px[:, -2:] = px[-2:, :] = 0
        (d / "map.pgm").write_bytes(f"P5\n{n} {n}\n255\n".encode() + px.tobytes())
        (d / "map.yaml").write_text(
            "image: map.pgm\nmode: trinary\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.25\n"
        )
        return d / "map.yaml", n

    def run(a):
        nav2.convert(a[0])

    out = per_unit(make, run, (500, 1000))
    out["sizes"] = [n * n for n in out["sizes"]]
    out["bytes_per_unit"] = (out["peak_bytes"][1] - out["peak_bytes"][0]) / (out["sizes"][1] - out["sizes"][0])
    return out


def json_part() -> dict:
    import random

    from jaxplace.formats import jsonio

    rng = random.Random(0)
    docs = {
        "integers": [rng.randint(0, 9) for _ in range(2_000_000)],
        "floats": [rng.random() for _ in range(500_000)],
        "objects": [{"class": "bed", "cell": [i % 50, i % 7]} for i in range(200_000)],
        "map rows": {"map": ["." * 4000 for _ in range(2000)]},
        "small lists": [[[1, 2], [3]] for _ in range(300_000)],
    }
    out = {}
    for name, doc in docs.items():
        text = json.dumps(doc)
        p = peak(lambda t=text: jsonio.loads(t, "doc"))
        out[name] = {"bytes": len(text), "peak_bytes": p, "bytes_per_byte": p / len(text)}
    return out


def bag_part(tmp: Path) -> dict:
    sys.path.insert(0, str(ROOT / "experiments"))
    from make_example_bag import write_bag

    from jaxplace.envs import load_builtin
    from jaxplace.robot import bag as bags
    from jaxplace.robot import replay as rp
    from jaxplace.robot.online import Planner

    env = load_builtin("apartment")
    recs = {}

    def make(seconds):
        p = tmp / f"walk{seconds}"
        write_bag(p, env, seconds)
        return p

    def read(p):
        recs[p] = bags.read_bag(p, object_names=env.obj_name or ())

    sizes = (60, 240)
    read_out = per_unit(make, read, sizes)
    msgs = [len(recs[tmp / f"walk{s}"].recording.tracks) for s in sizes]
    read_out["sizes"] = msgs
    read_out["bytes_per_unit"] = (read_out["peak_bytes"][1] - read_out["peak_bytes"][0]) / (msgs[1] - msgs[0])
    rp.replay(Planner(env), recs[tmp / "walk60"].recording)  # compiled before it is measured
    peaks = [peak(lambda s=s, p=Planner(env): rp.replay(p, recs[tmp / f"walk{s}"].recording)) for s in sizes]
    updates = {"sizes": msgs, "peak_bytes": peaks, "bytes_per_unit": (peaks[1] - peaks[0]) / (msgs[1] - msgs[0])}
    return {"read_bag": read_out, "replay": updates}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        result = {"log": log_part(tmp), "plan": plan_part(tmp), "map": map_part(tmp), "json": json_part(),
                  "bag": bag_part(tmp)}  # fmt: skip
    result = {"machine": record(), **result}
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
