"""``jaxplace demo`` and the built-in environments it runs on."""

import re

import numpy as np
import pytest

import jaxplace as jp
from jaxplace import envs
from jaxplace.base.errors import InputError
from jaxplace.core.interaction import ACTIVITIES, ACTIVITY_OF, CLASSES

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_builtin_names_are_the_environment_files():
    names = envs.builtin_names()
    assert "apartment" in names
    assert list(names) == sorted(names)
    assert "demo_routines" not in names  # data, not an environment


def test_unknown_builtin_is_a_clear_error():
    with pytest.raises(InputError) as e:
        envs.load_builtin("nope")
    msg = str(e.value)
    assert "'nope'" in msg and "apartment" in msg and "\n" not in msg


def test_apartment_is_a_plausible_home():
    env = envs.default_environment()
    assert env.name == "apartment" and env.resolution == 0.25
    h, w = env.shape
    area = h * w * env.resolution**2
    assert 100.0 <= area <= 150.0, area
    free = env.free
    # walled in: the border is blocked
    assert not free[0].any() and not free[-1].any() and not free[:, 0].any() and not free[:, -1].any()
    cells = env.obj_cell
    assert len(cells) >= 12
    assert all(free[r, c] for r, c in cells)
    assert len({(int(r), int(c)) for r, c in cells}) == len(cells), "two objects share a cell"
    activities = {ACTIVITY_OF[CLASSES[c]] for c in env.obj_class}
    assert activities == set(ACTIVITIES)
    # every object reaches every other (geodesic fields finite between all pairs)
    d = np.asarray(jp.geodesic_distance(free, cells, env.resolution))
    between = d[:, cells[:, 0], cells[:, 1]]
    assert np.all(np.isfinite(between))
    np.testing.assert_allclose(between, between.T, atol=1e-4)  # same graph both ways
    # rooms, not one open hall: some object pairs are much further apart by path than in a line
    straight = np.linalg.norm((cells[:, None, :] - cells[None, :, :]).astype(np.float64), axis=-1) * env.resolution
    assert np.max(between - straight) > 3.0


def test_demo_routines_learn_a_valid_model():
    routines = envs.read_data_json("demo_routines.json")
    assert routines["alpha"] > 0 and len(routines["sequences"]) >= 5
    interaction = jp.learn_interaction(routines["sequences"], routines["alpha"])
    np.testing.assert_allclose(interaction.sum(axis=1), 1.0, atol=1e-12)
    # the coffee machine is followed by something far from uniform
    assert interaction[jp.class_index("coffee machine")].max() > 3.0 / len(CLASSES)


def test_run_demo_writes_a_png_and_reports_the_decision(tmp_path):
    from jaxplace.demo import run_demo

    out = tmp_path / "figures" / "demo.png"  # parent folder does not exist yet
    text = run_demo(out)
    assert out.is_file()
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 80_000  # a drawn figure (two empty axes of this size: ~28 kB)
    assert [p.name for p in out.parent.iterdir()] == ["demo.png"]  # no temporary file left behind
    import matplotlib.image

    img = matplotlib.image.imread(str(out))
    assert img.shape[1] > img.shape[0] > 300  # two map panels side by side
    assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 50  # colour maps, not flat colour

    assert str(out) in text
    env = envs.default_environment()
    m = re.search(r"target: cell \[(\d+), (\d+)\]", text)
    assert m, text
    target = (int(m.group(1)), int(m.group(2)))
    m = re.search(r"robot: cell \[(\d+), (\d+)\]", text)
    robot = (int(m.group(1)), int(m.group(2)))
    # the target is a free cell the robot can reach (a candidate, SPEC 9)
    assert env.free[target]
    d = np.asarray(jp.geodesic_distance(env.free, np.array([robot]), env.resolution))[0]
    assert np.isfinite(d[target])
    # the reported path is a shortest one: its length is the geodesic distance
    m = re.search(r"robot path: (\d+) steps, ([0-9.]+) m", text)
    assert m, text
    assert float(m.group(2)) == pytest.approx(float(d[target]), abs=0.01)
    for key in ("person:", "n=1:", "n=4:", "w(n):", "utility"):
        assert key in text
