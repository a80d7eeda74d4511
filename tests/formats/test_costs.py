"""Work sized before it starts (``formats.memory``): ``convert-log``, ``convert-plan``,
``convert-map`` and ``replay`` count what a request asks for (the log's rows, an
image's pixels from its header, objects, a bag's messages from its metadata) and
estimate its memory before reading the rest, and refuse within 5 s, in one line
naming the figure, the limit and the flag that raises it, what exceeds the limit.

Every input here is a few bytes to a few MB: a header-only image claims its size
without holding the pixels (decoding it would fail, so a refusal naming the size
shows the size was checked first).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from jaxplace.cli import main
from tests.fixtures import ROOT, corridor_env, one_line_error

ONE_GIB = 1024**3




def refused(argv, capsys, *words) -> str:
    t0 = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 5
    return one_line_error(capsys, *words)


def memory(monkeypatch, n: float) -> None:
    monkeypatch.setattr("jaxplace.formats.memory.available_bytes", lambda: int(n))


# --------------------------------------------------------------------------- convert-log


@pytest.fixture
def named_env(tmp_path) -> Path:
    obj = corridor_env().to_json()
    obj["objects"] = [o | {"name": o["class"]} for o in obj["objects"]]
    p = tmp_path / "env.json"
    p.write_text(json.dumps(obj))
    return p


def test_convert_log_of_too_many_rows_is_refused_before_parsing(named_env, tmp_path, capsys, monkeypatch):
    from jaxplace.formats import activity_log, tables

    monkeypatch.setattr(tables, "parse_rows", lambda *a, **k: pytest.fail("the log was parsed"))
    log, out = tmp_path / "log.csv", tmp_path / "traj.json"
    log.write_bytes(b"start,end,object\n" + b"0,1,bed\n" * (activity_log.MAX_ROWS + 1))
    argv = ["convert-log", str(log), "--env", str(named_env), "--out", str(out)]
    refused(argv, capsys, str(log), "field '--max-rows'", f"{activity_log.MAX_ROWS + 1:,} rows", "limit of 1,000,000")
    assert not out.exists()


def test_convert_log_rows_limit_and_memory(named_env, tmp_path, capsys, monkeypatch):
    log, out = tmp_path / "log.csv", tmp_path / "traj.json"
    log.write_text("# a comment\nstart,end,object\n0,10,bed\n12,15,sofa\n")
    argv = ["convert-log", str(log), "--env", str(named_env), "--out", str(out), "--quiet"]
    refused([*argv, "--max-rows", "2"], capsys, "3 rows", "limit of 2", "--max-rows")
    assert main([*argv, "--max-rows", "3"]) == 0 and out.exists()
    out.unlink()
    log.write_text("start,end,object\n" + "0,10,bed\n12,15,sofa\n" * 1000)
    memory(monkeypatch, 1024**2)  # half of it: 512 KiB, for 2,000 rows of 1.5 KiB
    refused(argv, capsys, str(log), "2,000 rows", "about 3 MiB of memory", "1 MiB available")
    assert not out.exists()


# --------------------------------------------------------------------------- images


def header_only_pgm(path: Path, w: int, h: int) -> Path:
    path.write_bytes(f"P5\n{w} {h}\n255\n".encode())
    return path


@pytest.fixture
def plan_tables(tmp_path) -> tuple[Path, Path]:
    s, c = tmp_path / "sensors.csv", tmp_path / "classes.csv"
    s.write_text("sensor_id,x,y\n1,10,10\n2,30,30\n")
    c.write_text("sensor_id,room,object,class,reason\n1,a,bed,bed,\n2,a,cup,cup,\n")
    return s, c


def _plan_argv(image, tables, out, *extra):
    return ["convert-plan", str(image), "--sensors", str(tables[0]), "--classes", str(tables[1]), "--scale", "0.05",
            "--out", str(out), *extra]  # fmt: skip


def test_convert_plan_image_sized_from_its_header(plan_tables, tmp_path, capsys, monkeypatch):
    from jaxplace.formats.floorplan import MAX_IMAGE_PIXELS

    out = tmp_path / "env.json"
    big = header_only_pgm(tmp_path / "big.pgm", 20000, 20000)
    refused(_plan_argv(big, plan_tables, out), capsys, str(big), "400,000,000 pixels",
            f"limit of {MAX_IMAGE_PIXELS:,}", "--max-pixels")  # fmt: skip
    memory(monkeypatch, 8 * ONE_GIB)
    refused(_plan_argv(big, plan_tables, out, "--max-pixels", "500000000"), capsys, str(big), "of memory")
    memory(monkeypatch, 64 * ONE_GIB)
    wide = header_only_pgm(tmp_path / "wide.pgm", 6000, 10)  # 6000 px of 5 cm: 1200 cells of 0.25 m
    refused(_plan_argv(wide, plan_tables, out, "--resolution", "0.05"), capsys, str(wide), "6000 cells",
            "at most 4096 a side")  # fmt: skip
    assert not out.exists()


def test_convert_plan_sensor_rows_limit(plan_tables, tmp_path, capsys):
    out = tmp_path / "env.json"
    img = tmp_path / "plan.pgm"
    img.write_bytes(b"P5\n40 40\n255\n" + bytes([255]) * 1600)
    refused(_plan_argv(img, plan_tables, out, "--max-objects", "1"), capsys, str(plan_tables[0]), "2 sensor rows",
            "limit of 1", "--max-objects")  # fmt: skip
    assert not out.exists()


@pytest.fixture
def robot_map(tmp_path) -> Path:
    d = tmp_path / "map"
    d.mkdir()
    for name in ("map.yaml", "objects.yaml"):
        (d / name).write_bytes((ROOT / "examples" / "robot" / name).read_bytes())
    (d / "map.pgm").write_bytes((ROOT / "examples" / "robot" / "map.pgm").read_bytes())
    return d


def test_convert_map_image_and_objects_sized_first(robot_map, tmp_path, capsys, monkeypatch):
    from jaxplace.formats.floorplan import MAX_IMAGE_PIXELS

    out = tmp_path / "env.json"
    argv = ["convert-map", str(robot_map / "map.yaml"), "--objects", str(robot_map / "objects.yaml"), "--out", str(out)]
    n_obj = len(yaml.safe_load((robot_map / "objects.yaml").read_text())["objects"])
    refused([*argv, "--max-objects", "1"], capsys, "objects.yaml", f"{n_obj} objects", "limit of 1", "--max-objects")
    header_only_pgm(robot_map / "map.pgm", 9000, 9000)
    refused(argv, capsys, "map.yaml", "81,000,000 pixels", f"limit of {MAX_IMAGE_PIXELS:,}", "--max-pixels")
    memory(monkeypatch, 1 * ONE_GIB)
    refused([*argv, "--max-pixels", "100000000", "--resolution", "0.15"], capsys, "map.yaml", "of memory")
    assert not out.exists()


# --------------------------------------------------------------------------- replay


def test_replay_messages_counted_from_the_bags_metadata(tmp_path, capsys, monkeypatch):
    from jaxplace.robot import bag as bags

    walk = ROOT / "examples" / "robot" / "walk"
    out = tmp_path / "replay"
    argv = ["replay", str(walk), "--env", "apartment", "--out", str(out), "--quiet", "--no-animation"]
    real = bags.open_reader

    def no_messages(path):
        reader = real(path)
        reader.messages = lambda *a, **k: pytest.fail("messages were read")
        return reader

    monkeypatch.setattr(bags, "open_reader", no_messages)
    refused([*argv, "--max-messages", "100"], capsys, str(walk), "443 messages", "limit of 100", "--max-messages")
    memory(monkeypatch, 8 * 1024**2)
    refused(argv, capsys, str(walk), "443 messages", "of memory")
    assert not out.exists()


def test_nearest_free_in_chunks_equals_all_at_once():
    from jaxplace.formats.floorplan import nearest_free

    rng = np.random.default_rng(0)
    free = rng.random((40, 50)) < 0.3
    pts = rng.uniform(0, 40, (300, 2))
    cells, d = nearest_free(free, pts, chunk_bytes=4096)
    fr, fc = np.nonzero(free)
    dist = np.linalg.norm(pts[:, None] - np.stack([fr + 0.5, fc + 0.5], 1)[None], axis=-1)
    j = np.argmin(dist, axis=1)
    np.testing.assert_array_equal(cells, np.stack([fr[j], fc[j]], 1))
    np.testing.assert_allclose(d, dist[np.arange(300), j])


# --------------------------------------------------------------------------- every JSON and CSV input


def test_json_and_csv_inputs_are_sized_against_memory_before_parsing(tmp_path, capsys, monkeypatch):
    """A JSON document takes up to 18 times its bytes once parsed (lists of small lists,
    ``experiments/converter_memory.py``'s figures), a CSV row about 1 KiB: both are
    estimated before parsing, so a 256 MiB input on a small machine is one line, not an
    out-of-memory kill half way (``evaluate --trajectories FILE`` here)."""
    from jaxplace.formats import jsonio, tables

    def only_small(real, what):
        def parse(text, *a, **k):
            assert len(text) < 100_000, f"the {what} was parsed"
            return real(text, *a, **k)

        return parse

    monkeypatch.setattr(jsonio.json, "loads", only_small(jsonio.json.loads, "JSON"))
    monkeypatch.setattr(tables, "parse_rows", only_small(tables.parse_rows, "table"))
    traj_json, traj_csv = tmp_path / "t.json", tmp_path / "t.csv"
    traj_json.write_text(json.dumps({"trajectories": [[[1, 2], [3]]] * 20_000}))
    traj_csv.write_text("trajectory,object,dwell_s\n" + "0,bed,1\n" * 20_000)
    env = tmp_path / "corridor.json"
    env.write_text(json.dumps(corridor_env().to_json()))
    memory(monkeypatch, 4 * 1024**2)
    for path in (traj_json, traj_csv):
        argv = ["evaluate", "--envs", str(env), "--trajectories", str(path), "--quiet", "--out", str(tmp_path / "out")]
        assert main(argv) == 2
        one_line_error(capsys, str(path), "of memory", "available")
    assert not (tmp_path / "out").exists()


def test_a_checkpoint_that_unpacks_past_its_bound_is_refused_before_unpacking(monkeypatch):
    """``tune --resume`` reads the checkpoint beside ``--out``: a zip whose directory
    says it unpacks to more than ``MAX_UNPACKED_BYTES`` (a zip bomb: 8 MiB of zeros
    here, the bound lowered to 1 MiB) is one line before anything is unpacked."""
    import io
    import zipfile

    from jaxplace.base.errors import InputError
    from jaxplace.evaluation.tune import checkpoint

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("meta.npy", b"\0" * (8 * 1024**2))
    monkeypatch.setattr(checkpoint, "MAX_UNPACKED_BYTES", 1024**2)
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("the checkpoint was unpacked"))
    with pytest.raises(InputError, match="unpacks to 8,388,608 bytes, more than 1,048,576"):
        checkpoint.from_bytes(buf.getvalue(), "print", "run.checkpoint.npz")


def test_a_bags_metadata_goes_through_the_yaml_reader(tmp_path, capsys):
    """``rosbags`` parses ``metadata.yaml`` itself; the package's YAML reader reads it
    first, so aliases that expand (a million values here; a billion take a few more
    lines), a key given twice or a huge file are one line naming the file and the line."""
    walk = ROOT / "examples" / "robot" / "walk"
    bag = tmp_path / "bag"
    bag.mkdir()
    for f in walk.iterdir():
        (bag / f.name).write_bytes(f.read_bytes())
    meta = (walk / "metadata.yaml").read_text()
    laughs = "".join(f"x{i}: &x{i} [{', '.join([f'*x{i - 1}'] * 10)}]\n" for i in range(1, 7))
    out = tmp_path / "replay"
    argv = ["replay", str(bag), "--env", "apartment", "--out", str(out), "--quiet", "--no-animation"]
    for text, words in (
        (meta.replace("rosbag2_bagfile_information:", "x0: &x0 [0]\n" + laughs + "rosbag2_bagfile_information:"),
         ("metadata.yaml", "line 1", "not allowed")),
        (meta + "rosbag2_bagfile_information: {}\n", ("metadata.yaml", "twice")),
    ):  # fmt: skip
        (bag / "metadata.yaml").write_text(text)
        refused(argv, capsys, *words)
    assert not out.exists()
