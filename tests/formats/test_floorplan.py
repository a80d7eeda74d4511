"""The floor-plan converter on a synthetic plan drawn here (known walls and sensors)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxplace.base.errors import InputError
from jaxplace.core.interaction import CLASS_INDEX
from jaxplace.formats import floorplan


def _plan(tmp_path):
    """120 x 80 px at 0.025 m/px -> 12 x 8 cells of 0.25 m (10 px per cell).

    Outer walls 2 px thick on x = 20-21 and 98-99, y = 20-21 and 58-59 (cells col 2,
    col 9, row 2, row 5); an inner wall x = 60-61 for y = 20..40 (col 6, rows 2-3; its
    2 pixels at y = 40 are below min_wall_pixels so row 4 is the doorway); a 5 x 5 px
    black letter inside at cell (4, 4), which is not a wall; furniture in light grey at
    cell (3, 7)."""
    from PIL import Image

    img = np.full((80, 120, 3), 255, np.uint8)
    img[20:22, 20:100] = 60
    img[58:60, 20:100] = 60
    img[20:60, 20:22] = 60
    img[20:60, 98:100] = 60
    img[20:41, 60:62] = 60
    img[42:47, 42:47] = 0  # a letter
    img[31:39, 71:79] = 200  # furniture outline colour
    path = tmp_path / "plan.png"
    Image.fromarray(img).save(path)
    (tmp_path / "px.csv").write_text("# comment\nsensor_id,x,y,note\n1,45,35,\n2,61,30,on the wall\n3,80,45,\n")
    (tmp_path / "map.csv").write_text(
        "sensor_id,room,object,class,reason\n1,Kitchen,Fridge,refrigerator,x\n2,Kitchen,Cup,cup,y\n3,Hall,Light,,dropped\n"
    )
    return path


def test_synthetic_plan(tmp_path):
    img = _plan(tmp_path)
    conv = floorplan.convert_plan(img, tmp_path / "px.csv", tmp_path / "map.csv", 0.025, 0.25, name="t")
    env = conv.env
    expected = np.zeros((8, 12), bool)
    expected[3:5, 3:9] = True  # inside the outer walls
    expected[3, 6] = False  # the inner wall; (4, 6) is the doorway
    assert env.shape == (8, 12)
    np.testing.assert_array_equal(env.free, expected)
    assert env.resolution == 0.25
    # sensor 1 (45, 35) px lies in cell (3, 4); sensor 2 on the inner wall -> nearest
    # free cell centre from (3.0, 6.1) cells is (3, 5); sensor 3 is dropped
    np.testing.assert_array_equal(env.obj_cell, [[3, 4], [3, 5]])
    np.testing.assert_array_equal(env.obj_class, [CLASS_INDEX["refrigerator"], CLASS_INDEX["cup"]])
    assert conv.sensor_ids == ("1", "2")
    assert [s.sensor_id for s in conv.dropped] == ["3"]
    assert floorplan.convert(img, tmp_path / "px.csv", tmp_path / "map.csv", 0.025).free.sum() == expected.sum()


def test_scale_changes_grid(tmp_path):
    img = _plan(tmp_path)
    # 0.05 m/px: 5 px per cell -> 16 x 24 cells; outer walls in rows 4 and 11, cols 4
    # and 19; the inner wall (y 20..40) fills col 12 rows 4-7, row 8 gets 2 px (door)
    env = floorplan.convert(img, tmp_path / "px.csv", tmp_path / "map.csv", 0.05, 0.25)
    expected = np.zeros((16, 24), bool)
    expected[5:11, 5:19] = True
    expected[5:8, 12] = False
    np.testing.assert_array_equal(env.free, expected)


def test_leaky_plan_and_bad_tables(tmp_path):
    from PIL import Image

    img = _plan(tmp_path)
    a = np.asarray(Image.open(img)).copy()
    a[58:60, 40:80] = 255  # a 40 px hole in the outer wall: everything is outside
    Image.fromarray(a).save(tmp_path / "leak.png")
    with pytest.raises(InputError, match="enclosed"):
        floorplan.convert(tmp_path / "leak.png", tmp_path / "px.csv", tmp_path / "map.csv", 0.025)
    # an extra wall segment (data, not code) closes it again
    env = floorplan.convert(
        tmp_path / "leak.png", tmp_path / "px.csv", tmp_path / "map.csv", 0.025, extra_walls_px=[[38, 58, 82, 58]]
    )
    assert env.free.sum() == 11
    (tmp_path / "bad.csv").write_text("sensor_id,room,object,class,reason\n1,K,F,fridge,x\n")
    with pytest.raises(InputError, match="line 2: unknown class 'fridge'"):
        floorplan.read_sensor_table(tmp_path / "px.csv", tmp_path / "bad.csv")
    (tmp_path / "few.csv").write_text("sensor_id,room,object,class,reason\n1,K,F,cup,x\n")
    with pytest.raises(InputError, match="sensor 2 is not in the class map"):
        floorplan.read_sensor_table(tmp_path / "px.csv", tmp_path / "few.csv")


# --------------------------------------------------------------------------- jaxplace convert-plan


def _house(tmp_path):
    """240 x 140 px at 0.025 m/px -> 14 x 24 cells of 0.25 m (10 px per cell).

    Black outer walls 5 px thick (x 10-14 and 225-229, y 10-14 and 125-129); an inner
    wall x 120-124 with a doorway at y 60-90, drawn as a plan would: a grey door frame
    2 px wide across the doorway, the door leaf (2 px, from the hinge at (124, 60)) and
    its swing arc (1 px, radius 30 px) into the right room. A closet in the top right
    (walls x 160-164 for y <= 69, y 65-69 for x >= 160) has no door: a sealed room
    of 1.25 m2 (rows 2-5, cols 17-21)."""
    from PIL import Image

    img = np.full((140, 240, 3), 255, np.uint8)
    for y0, y1, x0, x1 in ((10, 15, 10, 230), (125, 130, 10, 230), (10, 130, 10, 15), (10, 130, 225, 230)):
        img[y0:y1, x0:x1] = 40
    img[10:60, 120:125] = 40
    img[91:130, 120:125] = 40
    img[60:91, 121:123] = 140  # the door frame, lighter than the walls
    img[60:62, 124:155] = 60  # the door leaf
    t = np.linspace(0, np.pi / 2, 400)
    img[np.round(60 + 30 * np.sin(t)).astype(int), np.round(124 + 30 * np.cos(t)).astype(int)] = 60  # the arc
    img[10:70, 160:165] = 40  # the closet
    img[65:70, 160:230] = 40
    Image.fromarray(img).save(tmp_path / "house.png")
    (tmp_path / "px.csv").write_text("sensor_id,x,y\n1,60,70\n2,150,100\n3,205,30\n4,122,40\n5,30,30\n")
    (tmp_path / "classes.csv").write_text(
        "sensor_id,room,object,class,reason\n1,Left,Bed,bed,\n2,Right,Cup,cup,\n3,Closet,Wardrobe,wardrobe,\n"
        "4,Left,Sofa,sofa,on the wall\n5,Left,Light switch,,a switch\n"
    )
    return tmp_path / "house.png"


def _convert(tmp_path, capsys, *extra, classes="classes.csv"):
    from jaxplace.cli import main

    extra = ("--min-wall-thickness", "3", *extra)  # door frames and arcs are 1-2 px lines, walls 5 px
    argv = ["convert-plan", str(tmp_path / "house.png"), "--sensors", str(tmp_path / "px.csv")]
    argv += ["--classes", str(tmp_path / classes), "--scale", "0.025", "--out", str(tmp_path / "env.json"), *extra]
    rc = main(argv)
    return rc, capsys.readouterr().err


def test_convert_plan_refuses_a_sensor_in_a_sealed_room(tmp_path, capsys):
    _house(tmp_path)
    rc, err = _convert(tmp_path, capsys)
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "object 2 (Wardrobe, sensor 3, Closet)" in err and "--max-snap 0.5 m" in err
    assert "sealed room at rows 2-5, cols 17-21" in err and "holding sensor(s) 3" in err
    moved = float(err.split("would move ")[1].split(" m")[0])
    assert moved > 0.5
    assert not (tmp_path / "env.json").exists()
    rc, err = _convert(tmp_path, capsys, "--max-snap", "5")  # the user accepts it: recorded, not hidden
    assert rc == 0, err
    obj = json.loads((tmp_path / "env.json").read_text())
    assert obj["objects"][2]["snapped_m"] == pytest.approx(moved, abs=0.01)


def test_convert_plan_door_frames_and_arcs_are_not_walls(tmp_path, capsys):
    from jaxplace.formats.environment import load_environment

    _house(tmp_path)
    (tmp_path / "no_closet.csv").write_text(
        (tmp_path / "classes.csv").read_text().replace("3,Closet,Wardrobe,wardrobe,", "3,Closet,Wardrobe,,closet")
    )
    rc, err = _convert(tmp_path, capsys, "--overlay", str(tmp_path / "fig" / "overlay.png"), classes="no_closet.csv")
    assert rc == 0, err
    assert (
        "1 sealed room(s)" in err and "sealed room at rows 2-5, cols 17-21 (1.2 m2, 20 cells), holding no sensor" in err
    )
    env = load_environment(tmp_path / "env.json")  # what was written loads back
    assert env.shape == (14, 24) and env.num_objects == 3
    assert env.free[7, 6] and env.free[10, 15]  # both rooms, joined through the doorway
    assert env.free[7, 12] and not env.free[4, 12]  # the doorway is open, the wall above it is not
    assert not env.free[2:6, 17:22].any()  # the closet is not part of the home
    obj = json.loads((tmp_path / "env.json").read_text())
    snapped = [o["snapped_m"] for o in obj["objects"]]
    assert len(snapped) == 3 and max(snapped) <= 0.5 and snapped[2] > snapped[0]  # the sofa sensor sits on a wall
    assert obj["sealed_rooms"] == [env.metadata["sealed_rooms"][0]] and obj["sensor_ids"] == ["1", "2", "4"]
    assert "house.png" in obj["source"] and str(tmp_path) not in json.dumps(obj)
    png = (tmp_path / "fig" / "overlay.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_strokes_as_walls_seal_the_doorway_unless_given_as_data(tmp_path, capsys):
    _house(tmp_path)
    (tmp_path / "no_closet.csv").write_text(
        (tmp_path / "classes.csv").read_text().replace("3,Closet,Wardrobe,wardrobe,", "3,Closet,Wardrobe,,closet")
    )
    # every stroke a wall (the converter's old reading): the frame and the arc seal the right room
    conv = floorplan.convert_plan(
        tmp_path / "house.png", tmp_path / "px.csv", tmp_path / "no_closet.csv", 0.025, min_wall_thickness_px=1
    )
    assert not conv.env.free[10, 15] and len(conv.sealed) == 2  # the right room is reported, not dropped
    assert any("2" in r.sensors for r in conv.sealed)
    rc, err = _convert(tmp_path, capsys, "--min-wall-thickness", "1", classes="no_closet.csv")
    assert rc == 2 and "object 1 (Cup, sensor 2, Right)" in err and "sealed room" in err
    assert "see --min-wall-thickness, --dark-threshold, --doorways" in err
    # the doorway and the door's swing given as data: open again
    (tmp_path / "doors.csv").write_text("x0,y0,x1,y1\n118,58,156,92\n")
    rc, err = _convert(
        tmp_path,
        capsys,
        "--min-wall-thickness",
        "1",
        "--doorways",
        str(tmp_path / "doors.csv"),
        classes="no_closet.csv",
    )
    assert rc == 0, err
    assert json.loads((tmp_path / "env.json").read_text())["objects"][1]["snapped_m"] < 0.5


@pytest.mark.parametrize(
    "flags, words",
    [
        (["--scale", "0"], "--scale"),
        (["--scale", "nan"], "--scale"),
        (["--scale", "1000"], "at most 4096 a side"),
        (["--max-snap", "-1"], "--max-snap"),
        (["--resolution", "1e-9"], "--resolution"),
        (["--out", ""], "--out"),
    ],
)
def test_convert_plan_bad_flags(tmp_path, capsys, flags, words):
    _house(tmp_path)
    from jaxplace.cli import main

    argv = [
        "convert-plan",
        str(tmp_path / "house.png"),
        "--sensors",
        str(tmp_path / "px.csv"),
        "--classes",
        str(tmp_path / "classes.csv"),
        "--scale",
        "0.025",
        "--out",
        str(tmp_path / "env.json"),
    ]
    assert main(argv + flags) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err
    assert not (tmp_path / "env.json").exists()


def test_convert_plan_reads_only_regular_image_files(tmp_path, capsys):
    import os

    _house(tmp_path)
    (tmp_path / "junk.png").write_bytes(b"\x89PNG not really")
    os.mkfifo(tmp_path / "fifo.png")
    for image in ("junk.png", "fifo.png"):
        from jaxplace.cli import main

        rc = main(
            [
                "convert-plan",
                str(tmp_path / image),
                "--sensors",
                str(tmp_path / "px.csv"),
                "--classes",
                str(tmp_path / "classes.csv"),
                "--scale",
                "0.025",
                "--out",
                str(tmp_path / "env.json"),
            ]
        )
        err = capsys.readouterr().err
        assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_convert_plan_reproduces_mitlab1(tmp_path, capsys):
    """The command with its defaults and the plan's own data (``scale.json``) gives the
    shipped ``mitlab1`` map and object cells, and records how far each object moved."""
    from jaxplace.cli import main
    from jaxplace.datasets.mitlab import DATA_DIR
    from jaxplace.envs import load_builtin

    scale = json.loads((DATA_DIR / "scale.json").read_text())
    (tmp_path / "walls.csv").write_text(
        "x0,y0,x1,y1\n" + "".join(f"{a},{b},{c},{d}\n" for a, b, c, d in scale["extra_walls_px"])
    )
    argv = [
        "convert-plan",
        str(DATA_DIR / "subject1" / "floorplan.png"),
        "--sensors",
        str(DATA_DIR / "subject1_sensors_px.csv"),
    ]
    argv += ["--classes", str(DATA_DIR / "class_map.csv"), "--scale", str(scale["metres_per_pixel"])]
    argv += ["--extra-walls", str(tmp_path / "walls.csv"), "--out", str(tmp_path / "mit.json"), "--quiet"]
    assert main(argv) == 0, capsys.readouterr().err
    got, ref = json.loads((tmp_path / "mit.json").read_text()), load_builtin("mitlab1")
    assert got["map"] == ref.to_json()["map"] and got["sensor_ids"] == ref.metadata["sensor_ids"]
    assert [o["cell"] for o in got["objects"]] == ref.obj_cell.tolist()
    assert 0 < max(o["snapped_m"] for o in got["objects"]) <= 0.5 and got["sealed_rooms"] == []
