"""Robot maps (``jaxplace.formats.nav2``, ``jaxplace convert-map``) on map files drawn
here: a map written and read back is the same environment; an obstacle at a known
metric pose lands on its cell (origin, row order, negate, each threshold, unknown
pixels); PGM (P5, P2) and PNG read alike; a fine map is brought to coarse cells
conservatively with the origin kept; every malformed input is one line naming the
file and field, exit status 2 and nothing written."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import numpy as np
import pytest

from jaxplace.base.frame import MapFrame, cell_of, centre_of
from jaxplace.cli import main
from jaxplace.core.interaction import CLASS_INDEX
from jaxplace.formats import nav2, yamlio
from jaxplace.formats.environment import Environment, load_environment
from tests.fixtures import flat_env

FREE, BLOCKED = 254, 0


def write_pgm(path, pixels, *, plain: bool = False, maxval: int = 255):
    """A greyscale PGM: binary (P5) or plain text (P2)."""
    pixels = np.asarray(pixels)
    h, w = pixels.shape
    if plain:
        rows = "\n".join(" ".join(str(int(v)) for v in row) for row in pixels)
        path.write_text(f"P2\n# a comment\n{w} {h}\n{maxval}\n{rows}\n")
    else:
        path.write_bytes(f"P5\n{w} {h}\n{maxval}\n".encode() + pixels.astype(np.uint8).tobytes())
    return path


def write_map(folder, pixels=None, *, image="map.pgm", text=None, **keys):
    """``map.yaml`` (keys as ``map_saver`` writes them, overridden by ``keys``; a value
    of ``None`` drops the key) beside ``image`` drawn from ``pixels``."""
    meta = {
        "image": image,
        "mode": "trinary",
        "resolution": 0.1,
        "origin": [0.0, 0.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.25,
    }
    meta.update(keys)
    if pixels is not None:
        write_pgm(folder / image, pixels)
    path = folder / "map.yaml"
    lines = [f"{k}: {json.dumps(v)}" for k, v in meta.items() if v is not None]
    path.write_text(text if text is not None else "\n".join(lines) + "\n")
    return path


def write_objects(folder, objects, waypoints=None, name="objects.yaml"):
    doc = {"objects": objects} | ({"waypoints": waypoints} if waypoints is not None else {})
    path = folder / name
    path.write_text(json.dumps(doc) if name.endswith(".json") else yamlio.dumps(doc))
    return path


def cli(argv, capsys):
    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


# --------------------------------------------------------------------------- round trip


def test_a_written_map_reads_back_as_the_same_environment(tmp_path):
    """Environment -> map.yaml + map.pgm + objects.yaml (2 x 2 pixels per cell) -> the
    same grid, origin, objects and waypoints; written again, the same bytes."""
    env = replace(
        flat_env(),
        origin=(-3.25, 1.5),
        obj_name=("bed", "table", "fridge", "cup"),
        obj_help=np.array([True, False, True, True]),
        waypoints=np.array([[3, 4], [5, 7]], np.int32),
    )
    nav2.write_nav2(env, tmp_path / "m", resolution=env.resolution / 2)
    assert sorted(os.listdir(tmp_path / "m")) == ["map.pgm", "map.yaml", "objects.yaml"]
    assert (tmp_path / "m" / "map.pgm").read_bytes().startswith(b"P5\n20 16\n255\n")
    conv = nav2.convert(tmp_path / "m" / "map.yaml", tmp_path / "m" / "objects.yaml", resolution=env.resolution)
    back = conv.env
    assert conv.factor == 2 and conv.image_shape == (16, 20)
    np.testing.assert_array_equal(back.free, env.free)
    assert back.origin == env.origin and back.resolution == env.resolution
    np.testing.assert_array_equal(back.obj_cell, env.obj_cell)
    np.testing.assert_array_equal(back.obj_class, env.obj_class)
    np.testing.assert_array_equal(back.obj_help, env.obj_help)
    np.testing.assert_array_equal(back.waypoints, env.waypoints)
    assert back.obj_name == env.obj_name and back.name == "flat"
    assert not conv.snapped_m.any() and not conv.waypoints_snapped_m.any()
    again = nav2.nav2_files(back, resolution=env.resolution / 2)
    for name, data in again.items():
        assert (tmp_path / "m" / name).read_bytes() == (data.encode() if isinstance(data, str) else data), name
    fine = nav2.load_nav2_environment(tmp_path / "m" / "map.yaml", tmp_path / "m" / "objects.yaml")
    assert fine.shape == (16, 20) and fine.resolution == env.resolution / 2
    np.testing.assert_array_equal(fine.free, np.repeat(np.repeat(env.free, 2, 0), 2, 1))


# --------------------------------------------------------------------------- poses and pixels


def test_an_obstacle_at_a_known_pose_lands_on_its_cell(tmp_path):
    """0.1 m pixels, origin (-1, 2), a 6 x 8 image: the point (-0.25, 2.15) is 7.5
    pixels right of and 1.5 up from the lower-left corner, so it lies in pixel
    (6 - 1 - 1, 7) = (4, 7) (the image's top row is the largest y): an obstacle drawn
    there is cell (4, 7); objects at known poses land on their cells, one inside the
    obstacle moves to the nearest free cell. With ``negate`` the same obstacle is drawn
    white on black."""
    pixels = np.full((6, 8), FREE)
    pixels[4, 7] = BLOCKED
    objects = [
        {"name": "cup", "class": "cup", "position": [-0.95, 2.55]},  # 0.5 pixels from the top-left corner
        {"name": "laptop", "class": "laptop", "position": [-0.25, 2.25]},  # one pixel above the obstacle: (3, 7)
        # inside the obstacle, at (4.8, 7.3) pixels: the nearest free centre is (5, 7)'s
        # (5.5, 7.5), 0.73 pixels away; (4, 6)'s is 0.85 away
        {"name": "bed", "class": "bed", "position": [-0.27, 2.12]},
    ]
    for negate in (0, 1):
        folder = tmp_path / f"negate{negate}"
        folder.mkdir()
        drawn = 255 - pixels if negate else pixels
        yaml = write_map(folder, drawn, origin=[-1.0, 2.0, 0.0], negate=negate)
        conv = nav2.convert(yaml, write_objects(folder, objects))
        expected = np.ones((6, 8), bool)
        expected[4, 7] = False
        np.testing.assert_array_equal(conv.env.free, expected)
        assert conv.env.origin == (-1.0, 2.0)
        assert conv.env.obj_cell.tolist() == [[0, 0], [3, 7], [5, 7]]
        np.testing.assert_allclose(conv.snapped_m, [0.0, 0.0, 0.1 * np.hypot(0.7, 0.2)], atol=1e-9)


@pytest.mark.parametrize(
    "mode,negate,values,expected",
    [
        # p = (255 - v) / 255: free below 0.25 (v >= 192), occupied above 0.65 (v <= 89)
        ("trinary", 0, [254, 192, 191, 90, 89, 0, 205], [0, 0, -1, -1, 100, 100, 0]),
        # p = v / 255: free below 0.25 (v <= 63), occupied above 0.65 (v >= 166)
        ("trinary", 1, [0, 63, 64, 165, 166, 255], [0, 0, -1, -1, 100, 100]),
        # between the thresholds: rint((p - 0.25) / 0.4 * 100); 0 is free
        # (191: p = 0.251 rounds to 0, free as map_server publishes it)
        ("scale", 0, [192, 191, 190, 140, 90, 89], [0, 0, 1, 50, 99, 100]),
        # raw: the value itself where 0..100, else unknown
        ("raw", 0, [0, 1, 50, 100, 101, 255], [0, 1, 50, 100, -1, -1]),
        ("raw", 1, [0, 100, 101], [0, 100, -1]),  # negate does not apply to raw values
    ],
)
def test_pixel_values_and_thresholds(tmp_path, mode, negate, values, expected):
    """Each pixel's value as ``map_server`` reads it, and only 0 is a free cell
    (unknown and partly occupied pixels are blocked)."""
    yaml = write_map(tmp_path, [values], mode=mode, negate=negate)
    values_read, _ = nav2.read_occupancy(nav2.read_map_info(yaml))
    assert values_read.tolist() == [expected]
    env = nav2.load_nav2_environment(yaml)
    assert env.free.tolist() == [[v == 0 for v in expected]]


def test_map_savers_unknown_grey_reads_as_free_under_its_default_threshold(tmp_path, capsys):
    """Grey 205 (p = 0.196) is below map_saver's default free_thresh 0.25: free, as
    map_server reads it, and counted and said; below 0.196 it stays blocked."""
    yaml = write_map(tmp_path, [[254, 205, 205, 0]])
    conv = nav2.convert(yaml)
    assert conv.env.free.tolist() == [[True, True, True, False]] and conv.unknown_read_free == 2
    rc, _, err = cli(["convert-map", str(yaml), "--out", str(tmp_path / "env.json")], capsys)
    assert rc == 0 and "2 pixels of grey 205" in err
    yaml = write_map(tmp_path, [[254, 205, 205, 0]], free_thresh=0.19)
    conv = nav2.convert(yaml)
    assert conv.env.free.tolist() == [[True, False, False, False]] and conv.unknown_read_free == 0


def test_pgm_p5_p2_and_png_read_alike(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(1)
    pixels = rng.choice([0, 205, 254], size=(7, 9)).astype(np.uint8)
    pixels[3, 4] = 254
    grids = []
    for name in ("p5.pgm", "p2.pgm", "grey.png", "rgb.png", "p2_maxval_1000.pgm"):
        folder = tmp_path / name.replace(".", "_")
        folder.mkdir()
        if name == "p5.pgm":
            write_pgm(folder / name, pixels)
        elif name == "p2.pgm":
            write_pgm(folder / name, pixels, plain=True)
        elif name == "p2_maxval_1000.pgm":
            write_pgm(folder / name, np.round(pixels / 255 * 1000).astype(int), plain=True, maxval=1000)
        elif name == "grey.png":
            Image.fromarray(pixels).save(folder / name)
        else:
            Image.fromarray(np.stack([pixels] * 3, -1)).save(folder / name)
        grids.append(nav2.load_nav2_environment(write_map(folder, image=name, free_thresh=0.19)).free)
    for g in grids[1:]:
        np.testing.assert_array_equal(g, grids[0])
    np.testing.assert_array_equal(grids[0], pixels == 254)


def test_alpha_as_map_server_reads_it(tmp_path):
    """Trinary mode averages an opaque alpha (255) in with the colour channels: opaque
    grey 180 is free in an RGBA image (p = 0.22) and unknown in an RGB one (p = 0.29);
    a transparent white pixel is unknown (p = 0.25). Scale mode: every pixel not fully
    opaque is unknown, and alpha is not averaged in."""
    from PIL import Image

    rgba = np.array([[[180, 180, 180, 255], [255, 255, 255, 0], [254, 254, 254, 255], [254, 254, 254, 254]]], np.uint8)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "rgba.png")
    Image.fromarray(rgba[..., :3], "RGB").save(tmp_path / "rgb.png")
    cases = [("rgba.png", "trinary", [0, -1, 0, 0]), ("rgb.png", "trinary", [-1, 0, 0, 0]),
             ("rgba.png", "scale", [11, -1, 0, -1])]  # fmt: skip
    for image, mode, expected in cases:
        values, _ = nav2.read_occupancy(nav2.read_map_info(write_map(tmp_path, image=image, mode=mode)))
        assert values.tolist() == [expected], (image, mode)


# --------------------------------------------------------------------------- coarser cells


def test_a_fine_map_is_brought_to_coarse_cells_conservatively(tmp_path):
    """12 x 11 pixels of 0.05 m at 0.25 m cells (5 x 5 pixels): blocks anchored at the
    lower-left corner, so the top coarse row (2 image rows + 3 padded) and the right
    column (1 image column + 4 padded) are blocked; one blocked pixel blocks its cell;
    the origin stays and a metric pose lands on the cell that holds its pixel."""
    pixels = np.full((12, 11), FREE)
    pixels[8, 6] = BLOCKED  # 3 pixels up from the bottom: coarse row 2, column 1
    origin = (0.5, -0.5)
    yaml = write_map(tmp_path, pixels, resolution=0.05, origin=[*origin, 0.0])
    x, y = centre_of(MapFrame(0.05, 12, *origin), 3, 2)  # pixel (3, 2): 8 up, 2 right
    objects = write_objects(tmp_path, [{"class": "cup", "position": [x, y]}])
    env = nav2.load_nav2_environment(yaml, objects, resolution=0.25)
    assert env.shape == (3, 3) and env.origin == origin and env.resolution == 0.25
    assert env.free.tolist() == [[False, False, False], [True, True, False], [True, False, False]]
    assert env.obj_cell.tolist() == [[1, 0]]
    row, col = cell_of(env.frame, x, y)
    assert (int(np.ceil(row)) - 1, int(np.floor(col))) == (1, 0)
    one = nav2.load_nav2_environment(yaml, objects)  # at the map's own 0.05 m
    assert one.shape == (12, 11) and one.obj_cell.tolist() == [[3, 2]]
    assert nav2.downsample(np.ones((10, 10), bool), 5).all()  # whole blocks: nothing padded


def test_objects_on_blocked_cells_move_to_the_nearest_free_cell(tmp_path, capsys):
    pixels = np.full((4, 10), FREE)
    pixels[:, 4:7] = BLOCKED  # a wall 3 pixels (0.3 m) thick
    yaml = write_map(tmp_path, pixels)
    objects = write_objects(
        tmp_path,
        [{"name": "sofa", "class": "sofa", "position": [0.42, 0.25], "help": False}],  # pixel (1, 4), wall's left
        waypoints=[[0.65, 0.05]],  # pixel (3, 6): nearest free (3, 7)
        name="objects.json",
    )
    out = tmp_path / "env.json"
    rc, _, err = cli(["convert-map", str(yaml), "--objects", str(objects), "--out", str(out)], capsys)
    assert rc == 0, err
    written = json.loads(out.read_text())
    assert written["objects"] == [
        {"class": "sofa", "cell": [1, 3], "name": "sofa", "help": False, "snapped_m": round(np.hypot(0.07, 0.0), 4)}
    ]
    assert written["waypoints"] == [[3, 7]]
    assert written["metres_per_pixel"] == 0.1 and "map.yaml" in written["source"]
    assert "moved at most 0.07 m" in err


# --------------------------------------------------------------------------- the command


def test_convert_map_both_ways_and_the_environment_loads(tmp_path, capsys):
    env = replace(flat_env(), origin=(2.0, -4.5), obj_name=("bed", "table", "fridge", "cup"))
    src = tmp_path / "flat.json"
    src.write_text(json.dumps(env.to_json()))
    folder = tmp_path / "robot"
    rc, out, err = cli(["convert-map", str(src), "--out", str(folder), "--resolution", "0.05"], capsys)
    assert rc == 0 and out == "", err
    assert "50 x 40 pixels of 0.05 m" in err
    meta = yamlio.read_yaml(folder / "map.yaml")
    assert meta == {"image": "map.pgm", "mode": "trinary", "resolution": 0.05, "origin": [2.0, -4.5, 0.0],
                    "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.25}  # fmt: skip
    back = tmp_path / "back.json"
    argv = ["convert-map", str(folder / "map.yaml"), "--objects", str(folder / "objects.yaml")]
    rc, out, err = cli(argv + ["--resolution", "0.25", "--out", str(back), "--name", "flat"], capsys)
    assert rc == 0 and out == "", err
    loaded = load_environment(back)
    assert loaded.origin == (2.0, -4.5) and loaded.name == "flat"
    np.testing.assert_array_equal(loaded.free, env.free)
    np.testing.assert_array_equal(loaded.obj_cell, env.obj_cell)
    assert loaded.obj_name == env.obj_name
    assert loaded.obj_class.tolist() == [CLASS_INDEX[c] for c in ("bed", "table", "refrigerator", "cup")]


def _good(tmp_path):
    pixels = np.full((6, 8), FREE)
    pixels[:, 0] = BLOCKED
    yaml = write_map(tmp_path, pixels)
    objects = write_objects(tmp_path, [{"class": "bed", "position": [0.35, 0.35]}, {"class": "cup", "position": [0.55, 0.15]}])
    return yaml, objects


def _text(path, old, new):
    text = path.read_text()
    assert old in text, (old, text)
    path.write_text(text.replace(old, new))


BAD = {
    "missing key": (lambda y, o: _text(y, "free_thresh: 0.25\n", ""), "map.yaml", "free_thresh", "missing"),
    "thresholds in the wrong order": (lambda y, o: _text(y, "free_thresh: 0.25", "free_thresh: 0.65"), "map.yaml",
                                      "free_thresh", "below occupied_thresh"),
    "threshold above 1": (lambda y, o: _text(y, "occupied_thresh: 0.65", "occupied_thresh: 65"), "map.yaml",
                          "occupied_thresh", "<= 1"),
    "missing image": (lambda y, o: (y.parent / "map.pgm").unlink(), "map.yaml", "image", "cannot read"),
    "undecodable image": (lambda y, o: (y.parent / "map.pgm").write_bytes(b"P5\nnot a map"), "map.yaml", "image",
                          "cannot"),
    "truncated image": (lambda y, o: (y.parent / "map.pgm").write_bytes(b"P5\n8 6\n255\n\xfe\xfe"), "map.yaml",
                        "image", "cannot"),
    "image too large": (lambda y, o: (y.parent / "map.pgm").write_bytes(b"P5\n20000 1\n255\n"), "map.yaml", "image",
                        "at most 16384 a side"),
    "grid too large": (lambda y, o: write_pgm(y.parent / "map.pgm", np.full((1, 5000), FREE)), "map.yaml", "image",
                       "at most 4096 a side"),
    "rotated map": (lambda y, o: _text(y, "origin: [0.0, 0.0, 0.0]", "origin: [0.0, 0.0, 0.1]"), "map.yaml",
                    "origin[2]", "rotated"),
    "origin of two values": (lambda y, o: _text(y, "origin: [0.0, 0.0, 0.0]", "origin: [0.0, 0.0]"), "map.yaml",
                             "origin", "[x, y, yaw]"),
    "unknown key": (lambda y, o: _text(y, "mode: ", "mdoe: "), "map.yaml", "mdoe", "unknown key"),
    "unknown mode": (lambda y, o: _text(y, '"trinary"', "binary"), "map.yaml", "mode", "unknown mode"),
    "negate 2": (lambda y, o: _text(y, "negate: 0", "negate: 2"), "map.yaml", "negate", "0 or 1"),
    "duplicate key": (lambda y, o: _text(y, "negate: 0", "negate: 0\nnegate: 1"), "map.yaml", None,
                      "key 'negate' appears twice"),
    "object outside": (lambda y, o: _text(o, "[0.55, 0.15]", "[0.55, 0.65]"), "objects.yaml", "objects[1].position",
                       "outside the map"),
    "object behind the origin": (lambda y, o: _text(o, "[0.55, 0.15]", "[-0.01, 0.15]"), "objects.yaml",
                                 "objects[1].position", "outside the map"),
    "object too far in a wall": (lambda y, o: _text(o, "[0.35, 0.35]", "[0.02, 0.35]"), "objects.yaml",
                                 "objects[0].position", "--max-snap"),
    "unknown class": (lambda y, o: _text(o, "class: cup", "class: piano"), "objects.yaml", "objects[1].class",
                      "unknown class"),
    "unknown object key": (lambda y, o: _text(o, "class: cup", "class: cup\n  pose: 1"), "objects.yaml",
                           "objects[1].pose", "unknown key"),
    "position of three values": (lambda y, o: _text(o, "[0.55, 0.15]", "[0.55, 0.15, 0.0]"), "objects.yaml",
                                 "objects[1].position", "[x, y]"),
    "objects not a list": (lambda y, o: o.write_text("objects: {class: bed}\n"), "objects.yaml", "objects",
                           "must be a list"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_input_is_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    break_it, file, field, words = BAD[case]
    yaml, objects = _good(tmp_path)
    argv = ["convert-map", str(yaml), "--objects", str(objects), "--out", str(tmp_path / "env.json")]
    rc, out, err = cli(argv, capsys)
    assert rc == 0, err  # the good files convert
    (tmp_path / "env.json").unlink()
    break_it(yaml, objects)
    before = sorted(os.listdir(tmp_path))
    rc, out, err = cli(argv + (["--max-snap", "0.05"] if "wall" in case else []), capsys)
    assert rc == 2 and out == "" and "Traceback" not in err
    assert len(err.splitlines()) == 1 and err.startswith(f"jaxplace: error: {tmp_path / file}: "), err
    if field is not None:
        assert f"field '{field}'" in err, err
    assert words in err, err
    assert sorted(os.listdir(tmp_path)) == before  # no output, no temporary


@pytest.mark.parametrize(
    "extra,field,words",
    [
        (["--resolution", "0.12"], "resolution", "not a whole multiple"),
        (["--resolution", "0.05"], "resolution", "not a whole multiple"),  # finer than the map
    ],
)
def test_a_resolution_that_does_not_divide_into_pixels_is_refused(tmp_path, capsys, extra, field, words):
    yaml, objects = _good(tmp_path)
    rc, _, err = cli(["convert-map", str(yaml), "--out", str(tmp_path / "env.json")] + extra, capsys)
    assert rc == 2 and len(err.splitlines()) == 1 and f"{yaml}: field '{field}'" in err and words in err, err
    assert not (tmp_path / "env.json").exists()


def test_writing_a_map_refuses_what_it_cannot_write(tmp_path, capsys):
    src = tmp_path / "flat.json"
    src.write_text(json.dumps(flat_env().to_json()))
    cases = [
        (["--resolution", "0.1"], "--resolution", "whole number"),
        (["--objects", str(src)], "--objects", "applies to reading a map file"),
    ]
    big = tmp_path / "big.json"  # 100 x 100 cells of 1 m: at 0.005 m, 20000 pixels a side
    big.write_text(json.dumps({"resolution": 1.0, "map": ["." * 100] * 100, "objects": []}))
    cases.append((["--resolution", "0.005"], "--resolution", "at most 16384 a side"))
    for extra, field, words in cases:
        source = big if extra == ["--resolution", "0.005"] else src
        rc, _, err = cli(["convert-map", str(source), "--out", str(tmp_path / "robot")] + extra, capsys)
        assert rc == 2 and len(err.splitlines()) == 1 and f"field '{field}'" in err and words in err, err
        assert not (tmp_path / "robot").exists()
    rc, _, err = cli(["convert-map", str(tmp_path / "flat.txt"), "--out", str(tmp_path / "robot")], capsys)
    assert rc == 2 and "give a Nav2 map file (.yaml, .yml)" in err, err


def test_writer_and_reader_agree_on_an_environment_with_no_origin_and_no_names(tmp_path):
    env = Environment(
        np.array([[True, True], [False, True]]), 0.5, np.array([[1, 1]], np.int32), np.array([CLASS_INDEX["cup"]])
    )
    nav2.write_nav2(env, tmp_path / "m")
    assert yamlio.read_yaml(tmp_path / "m" / "objects.yaml") == {
        "name": "environment",
        "objects": [{"class": "cup", "position": [0.75, 0.25]}],
    }
    back = nav2.load_nav2_environment(tmp_path / "m" / "map.yaml", tmp_path / "m" / "objects.yaml")
    np.testing.assert_array_equal(back.free, env.free)
    assert back.obj_cell.tolist() == [[1, 1]] and back.origin == (0.0, 0.0) and back.obj_help is None


def test_the_shipped_example_is_the_flat_written_as_a_robot_map():
    """``examples/robot/`` is what docs/robot.md says made it: the flat of
    ``examples/own_home/home.json`` at the origin (-2, -1.5) as a 0.05 m map."""
    from tests.fixtures import ROOT

    env = load_environment(ROOT / "examples" / "own_home" / "home.json")
    files = nav2.nav2_files(replace(env, origin=(-2.0, -1.5)), resolution=0.05)
    folder = ROOT / "examples" / "robot"
    assert set(os.listdir(folder)) - set(files) == {"walk"}  # beside the map: the replay page's example bag
    for name, data in files.items():
        assert (folder / name).read_bytes() == (data.encode() if isinstance(data, str) else data), name
