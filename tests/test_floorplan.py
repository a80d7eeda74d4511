"""The floor-plan converter on a synthetic plan drawn here (known walls and sensors)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxplace.errors import InputError
from jaxplace.formats import floorplan
from jaxplace.interaction import CLASS_INDEX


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
