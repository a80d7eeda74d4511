"""Every command on the homes ``evaluate`` accepts, or one line saying it cannot.

The homes: ``components`` (objects in one room, a second room without objects and a
free cell walled in on its own: several free components, cells from which no
object is reachable), ``tiny`` (two free cells, two objects) and ``one`` (a single
object: ``evaluate`` refuses it, a trajectory needs two). What is cheap runs here:
the refusals of ``evaluate``, ``sweep`` and ``tune`` (before any work), ``convert-map``
there and back and ``convert-log``; ``plan`` on such homes (the robot cut off from the
objects, one object, two free cells) is in ``tests/formats/test_scenario.py``'s batch,
and ``replay``'s robot cut off in ``tests/robot/test_online.py``. ``sweep``, ``tune``
and ``replay`` on ``components`` and ``tiny`` run their closed loops for a minute
and more; their home-specific parts are ``tests/evaluation/test_robust.py``'s
(tuning candidates of a walled-in cell, a home of two free cells).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jaxplace.cli import main
from tests.fixtures import one_line_error

HOMES = {
    "components": {
        "map": ["###########", "#....#..#.#", "#....#..###", "#....######", "###########"],
        "objects": [("bed", [1, 1]), ("cup", [2, 4]), ("table", [3, 2])],
    },
    "tiny": {"map": ["####", "#..#", "####"], "objects": [("bed", [1, 1]), ("cup", [1, 2])]},
    "one": {"map": ["#######", "#.....#", "#.....#", "#######"], "objects": [("bed", [1, 1])]},
}


def home(name: str) -> dict:
    h = HOMES[name]
    objects = [{"class": c, "cell": cell, "name": c} for c, cell in h["objects"]]
    return {"name": name, "resolution": 0.25, "map": h["map"], "objects": objects}


@pytest.fixture
def homes(tmp_path) -> dict[str, Path]:
    out = {}
    for name in HOMES:
        out[name] = tmp_path / f"{name}.json"
        out[name].write_text(json.dumps(home(name)))
    return out




def test_commands_that_walk_a_person_refuse_a_home_of_one_object_in_one_line(homes, tmp_path, capsys):
    one = str(homes["one"])
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(f"grid:\n  robot_speed: [1.0]\ntrajectories: 2\nenvs: {one}\n")
    argvs = {
        "evaluate": ["evaluate", "--envs", one, "--trajectories", "2", "--quiet"],
        "sweep": ["sweep", str(sweep), "--quiet"],
        "tune": ["tune", "--envs", f"{one},{homes['tiny']}", "--test-envs", str(homes["tiny"]), "--quiet"],
    }
    for command, argv in argvs.items():
        out = tmp_path / f"out_{command}"
        assert main([*argv, "--out", str(out)]) == 2, command
        one_line_error(capsys, one, "field 'objects'", "1 object(s): a trajectory needs at least 2 objects")
        assert not out.exists(), command


@pytest.mark.parametrize("name", list(HOMES))
def test_convert_map_there_and_back_and_convert_log_on_every_home(name, homes, tmp_path, capsys):
    from jaxplace.formats.environment import load_environment

    folder, back = tmp_path / "map", tmp_path / "back.json"
    assert main(["convert-map", str(homes[name]), "--out", str(folder), "--quiet"]) == 0
    argv = ["convert-map", str(folder / "map.yaml"), "--objects", str(folder / "objects.yaml"), "--out", str(back)]
    assert main([*argv, "--quiet"]) == 0
    a, b = load_environment(homes[name]), load_environment(back)
    np.testing.assert_array_equal(a.free, b.free)
    np.testing.assert_array_equal(a.obj_cell, b.obj_cell)
    log, traj = tmp_path / "log.csv", tmp_path / "traj.json"
    names = [c for c, _ in HOMES[name]["objects"]]
    log.write_text("start,end,object\n" + "".join(f"{10 * i},{10 * i + 5},{names[i % len(names)]}\n" for i in range(4)))
    rc = main(["convert-log", str(log), "--env", str(homes[name]), "--out", str(traj), "--quiet"])
    if len(names) > 1:
        assert rc == 0 and len(json.loads(traj.read_text())["trajectories"]) == 1
    else:
        assert rc == 2 and not traj.exists()
        one_line_error(capsys, str(log), "no trajectory of at least 2 objects")
