"""Scenario files and batched planning (jaxplace.formats.scenario, jaxplace.evaluation.planning).

One scenario file holding every case below (maps of different sizes, resolutions,
object counts, ``n_max`` and field settings, map files, invalid cases) is planned in
one call; each result is compared with a direct call of the planner core on that
scenario's own, unpadded arrays (``make_scene`` / ``prepare`` / ``plan``) built here
from hand-written inputs, never from the parser's output.
"""

import copy
import json
import math
import os
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxplace.base.errors import InputError, Where
from jaxplace.core.interaction import CLASS_INDEX, CLASSES, default_help, learn_interaction, uniform_interaction
from jaxplace.core.params import FieldConfig, Params
from jaxplace.core.planner import make_model, make_observation, make_scene, plan, prepare, static_sizes
from jaxplace.evaluation.planning import plan_scenarios
from jaxplace.formats.scenario import load_scenarios, parse_interaction_model, parse_scenarios
from tests.fixtures import DATA

_prepare = jax.jit(prepare, static_argnames=("max_steps", "snap_cells"))
_plan = jax.jit(plan, static_argnums=5)


def direct(
    rows,
    resolution,
    objects,
    cell,
    theta,
    speed,
    *,
    last_object=-1,
    last_class=-1,
    robot=None,
    interaction=None,
    help=None,
    params=Params(),
    config=FieldConfig(),
    n_max=4,
):
    """The planner core on one unpadded scene, from hand-written inputs."""
    free = np.array([[c == "." for c in r] for r in rows])
    scene = make_scene(free, resolution, [o[1] for o in objects], [CLASS_INDEX[o[0]] for o in objects])
    fields = _prepare(scene, config, **static_sizes(config, [resolution]))
    model = make_model(interaction, help)
    obs = make_observation(cell, theta, speed, last_object, last_class, robot)
    return jax.device_get(_plan(params.as_arrays(), scene, fields, model, obs, n_max))


def scenario_json(rows, resolution, objects, cell, theta, speed, **extra):
    human = {"cell": list(cell), "theta": theta, "speed": speed}
    human.update(extra.pop("human", {}))
    return {
        "resolution": resolution,
        "map": list(rows),
        "objects": [{"class": c, "cell": list(x)} for c, x in objects],
        "human": human,
        **extra,
    }


def assert_same(result, ref, k):
    """A scenario result equals a direct ``Plan`` (object count ``k``)."""
    assert result["valid"] is True and bool(ref.valid)
    assert len(result["belief"]) == ref.belief.shape[0] and all(len(b) == k for b in result["belief"])
    np.testing.assert_allclose(np.array(result["belief"]), ref.belief[:, :k], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.array(result["w"]), ref.w, rtol=1e-5, atol=1e-7)
    assert result["target"] == [int(v) for v in ref.target]
    assert result["utility_max"] == pytest.approx(float(ref.utility_max), rel=1e-5)


def assert_results_equal(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], list) and key != "target":
            np.testing.assert_allclose(np.array(a[key]), np.array(b[key]), rtol=1e-5, atol=1e-7)
        elif isinstance(a[key], float):
            assert a[key] == pytest.approx(b[key], rel=1e-5)
        else:
            assert a[key] == b[key]


# --------------------------------------------------------------------------- cases

ROOM_A = ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"]
OBJ_A = [("bed", (1, 1)), ("cup", (3, 7)), ("table", (1, 7))]
ROOM_B = ["#####", "#...#", "#...#", "#####"]
OBJ_B = [("sofa", (1, 1)), ("laptop", (2, 3))]
ROOM_C = ["########", "#......#", "#.####.#", "#.#..#.#", "#......#", "#......#", "########"]
OBJ_C = [("bottle", (1, 1)), ("toilet", (1, 6)), ("wardrobe", (5, 6)), ("chair", (5, 1)), ("microwave", (3, 3))]
WALL = ["#########", "#########", "#########", "#########", "#.......#", "#.......#", "#########"]
SPLIT = ["#######", "#..#..#", "#######"]  # two rooms, no door

RNG = np.random.default_rng(3)
M_RANDOM = RNG.dirichlet(np.ones(17) * 0.3, size=17)  # I[a, b] in CLASSES order
PERM = RNG.permutation(17)
M_USER = M_RANDOM[np.ix_(PERM, PERM)]  # the same model listed in the order CLASSES[PERM]
REORDERED = {"classes": [CLASSES[p] for p in PERM], "matrix": M_USER.tolist()}
M_LEARNED = learn_interaction([["microwave", "table"]] * 20 + [["table", "bed"]] * 5 + [["bed", "cup"]] * 5)
LEARNED = {"classes": list(CLASSES), "matrix": M_LEARNED.tolist()}
OVERRIDES = {"eps_a": 0.5, "alpha_t": 2.0, "away_angle": 1.0, "lookahead": 0.0, "eps_d": 0.1, "n_max": 3}
HELP = {"table": True, "bed": False}

A_ARGS = (ROOM_A, 0.25, OBJ_A, (3, 4), math.pi / 2, 0.5)
B_ARGS = (ROOM_B, 0.5, OBJ_B, (1, 3), 0.0, 0.8)
C_ARGS = (ROOM_C, 0.25, OBJ_C, (4, 3), -math.pi / 2, 1.0)
P_ARGS = (ROOM_A, 0.25, OBJ_A, (3, 3), 0.0, 0.5)
L_ARGS = (ROOM_A, 0.25, OBJ_A, (1, 4), math.pi / 2, 0.3)
B_PARAMS = {"n_max": 2, "lookahead": 0.0}

CASES = {
    "a": scenario_json(*A_ARGS, human={"last_object": 0}),
    "b": scenario_json(*B_ARGS, params=B_PARAMS),
    "c": scenario_json(*C_ARGS, robot={"cell": [1, 3]}, params={"snap_radius": 0.5}),
    # a person deep inside the wall band, beyond the snap radius
    "person_far": scenario_json(WALL, 0.25, [("bed", (4, 1))], (1, 3), 0.0, 0.5, params={"snap_radius": 0.5}),
    "reordered": scenario_json(*A_ARGS, human={"last_object": 2}, interaction_model=REORDERED),
    "params": scenario_json(*P_ARGS, params=OVERRIDES, help=HELP),
    "default": scenario_json(*P_ARGS),
    "last_class": scenario_json(*L_ARGS, human={"last_class": "microwave"}, interaction_model=LEARNED),
    "last_unknown": scenario_json(*L_ARGS, interaction_model=LEARNED),
    # [0, 4] is wall; its only nearest free cell (one cell away) is [1, 4]
    "on_wall": scenario_json(ROOM_A, 0.25, OBJ_A, (0, 4), 0.0, 0.5),
    "on_wall_moved": scenario_json(ROOM_A, 0.25, OBJ_A, (1, 4), 0.0, 0.5),
    "robot_far": scenario_json(
        WALL, 0.25, [("bed", (4, 1))], (4, 4), 0.0, 0.5, robot={"cell": [1, 4]}, params={"snap_radius": 0.25}
    ),
    "robot_near": scenario_json(
        WALL, 0.25, [("bed", (4, 1))], (4, 4), 0.0, 0.5, robot={"cell": [3, 4]}, params={"snap_radius": 0.25}
    ),
    # where [3, 4] snaps to (one cell)
    "robot_moved": scenario_json(
        WALL, 0.25, [("bed", (4, 1))], (4, 4), 0.0, 0.5, robot={"cell": [4, 4]}, params={"snap_radius": 0.25}
    ),
    "unreachable": scenario_json(SPLIT, 0.25, [("bed", (1, 5)), ("cup", (1, 4))], (1, 1), 0.0, 0.5),
    "no_objects": scenario_json(SPLIT, 0.25, [], (1, 1), 0.0, 0.5),
    # homes evaluate accepts (tests/evaluation/test_homes.py): the robot in the room without objects
    "robot_cut_off": scenario_json(SPLIT, 0.25, [("bed", (1, 5)), ("cup", (1, 4))], (1, 4), 0.0, 0.5,
                                   robot={"cell": [1, 1]}),  # fmt: skip
    "one_object": scenario_json(SPLIT, 0.25, [("bed", (1, 5))], (1, 4), 0.0, 0.5, robot={"cell": [1, 5]}),
    "two_cells": scenario_json(["####", "#..#", "####"], 0.25, [("bed", (1, 1)), ("cup", (1, 2))], (1, 1), 0.0, 0.5),
}
# the scenarios of tests/data/scenarios_map_file.json, appended to the same file
MAP_FILE_CASES = ("movingai", "ring")


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """Plan all cases from one file, in a copy of tests/data, from another folder."""
    root = tmp_path_factory.mktemp("scen")
    shutil.copytree(DATA, root / "data")
    file_cases = json.loads((DATA / "scenarios_map_file.json").read_text())["scenarios"]
    path = root / "data" / "all.json"
    path.write_text(json.dumps({"scenarios": list(CASES.values()) + file_cases}))
    cwd = Path.cwd()
    try:
        (root / "elsewhere").mkdir()
        os.chdir(root / "elsewhere")  # map_file paths follow the JSON file, not the cwd
        results = plan_scenarios(load_scenarios(path))
    finally:
        os.chdir(cwd)
    assert len(results) == len(CASES) + len(MAP_FILE_CASES)
    return dict(zip(list(CASES) + list(MAP_FILE_CASES), results))


# --------------------------------------------------------------------------- planning


def test_batch_of_different_sizes_equals_each_alone(planned):
    assert_same(planned["a"], direct(*A_ARGS, last_object=0), 3)
    assert_same(planned["b"], direct(*B_ARGS, n_max=2, config=FieldConfig(lookahead=0.0)), 2)
    assert_same(planned["c"], direct(*C_ARGS, robot=(1, 3), config=FieldConfig(snap_radius=0.5)), 5)
    assert_same(planned["default"], direct(*P_ARGS), 3)


def test_interaction_model_classes_in_another_order(planned):
    np.testing.assert_array_equal(parse_interaction_model(REORDERED, Where()), M_RANDOM)
    got = planned["reordered"]
    assert_same(got, direct(*A_ARGS, last_object=2, interaction=M_RANDOM), 3)
    # the test can see a wrong order: the matrix read as if in CLASSES order plans differently
    wrong = direct(*A_ARGS, last_object=2, interaction=M_USER)
    assert not np.allclose(np.array(got["belief"]), wrong.belief[:, :3], atol=1e-3)


def test_params_and_help_overrides_take_effect(planned):
    h = default_help()
    h[CLASS_INDEX["table"]], h[CLASS_INDEX["bed"]] = True, False
    ref = direct(
        *P_ARGS,
        params=Params(eps_a=0.5, alpha_t=2.0, away_angle=1.0),
        config=FieldConfig(lookahead=0.0, eps_d=0.1),
        n_max=3,
        help=h,
    )
    got, base = planned["params"], planned["default"]
    assert_same(got, ref, 3)
    assert len(got["w"]) == 3 and len(base["w"]) == 4
    assert not np.allclose(got["belief"], base["belief"][:3], atol=1e-3)
    assert got["utility_max"] != pytest.approx(base["utility_max"], rel=1e-3)


def test_last_class_and_unknown_last_object(planned):
    assert_same(planned["last_class"], direct(*L_ARGS, last_class=CLASS_INDEX["microwave"], interaction=M_LEARNED), 3)
    assert_same(planned["last_unknown"], direct(*L_ARGS, interaction=M_LEARNED), 3)
    assert not np.allclose(planned["last_class"]["belief"][0], planned["last_unknown"]["belief"][0], atol=1e-3)


def test_map_files_relative_to_the_json_file(planned):
    # tests/data/maps/small.map by hand ('.', 'G', 'S' passable; '@', 'T' blocked)
    movingai = ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"]
    obj0 = [("bed", (1, 1)), ("cup", (3, 7)), ("toilet", (1, 7))]
    assert_same(planned["movingai"], direct(movingai, 0.25, obj0, (3, 3), 0.0, 0.6, last_class=CLASS_INDEX["cup"]), 3)
    ring = ["#####", "#...#", "#.#.#", "#####"]
    obj1 = [("sofa", (1, 1)), ("laptop", (2, 3))]
    ref = direct(ring, 0.5, obj1, (1, 2), 3.14159, 0.4, robot=(2, 1), n_max=2, config=FieldConfig(lookahead=0.0))
    assert_same(planned["ring"], ref, 2)


def test_blocked_person_is_snapped_not_an_error(planned):
    assert planned["on_wall"]["valid"] is True
    assert_results_equal(planned["on_wall"], planned["on_wall_moved"])


def test_invalid_scenarios_have_reasons(planned):
    for name, words in [
        ("person_far", "person cell [1, 3]"),
        ("robot_far", "robot cell [1, 4]"),
        ("unreachable", "no object is reachable"),
        ("no_objects", "no object is reachable"),
    ]:
        r = planned[name]
        assert r["valid"] is False and words in r["reason"], (name, r)
        assert r["belief"] is None and r["w"] is None and r["target"] is None and r["utility_max"] is None
    assert planned["robot_near"]["valid"] is True  # a blocked robot cell within reach is snapped
    assert_results_equal(planned["robot_near"], planned["robot_moved"])


def test_a_robot_cut_off_from_the_objects_stays_and_the_plan_says_so(planned):
    """The robot in a room no object is in: the planner keeps to the robot's part of
    the free space, where nothing helps, so it stays; the result says so in a note
    rather than a silent target of utility 0. A home of one object, or of two free
    cells, plans as any other."""
    r = planned["robot_cut_off"]
    assert r["valid"] is True and r["target"] == [1, 1] and r["utility_max"] == 0.0
    assert r["note"] == "no object is reachable from the robot's cell [1, 1]: no cell it can reach helps, so it stays"
    assert all("note" not in res for name, res in planned.items() if name != "robot_cut_off")
    assert planned["one_object"]["valid"] and planned["one_object"]["utility_max"] > 0
    assert planned["two_cells"]["valid"] and planned["two_cells"]["target"] in ([1, 1], [1, 2])


# --------------------------------------------------------------------------- bad input


def _base():
    s = scenario_json(*A_ARGS)
    s["interaction_model"] = {"classes": list(CLASSES), "matrix": uniform_interaction().tolist()}
    return s


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda s: s["interaction_model"]["matrix"][2].__setitem__(0, 0.5), "interaction_model.matrix[2]"),
        (lambda s: s["interaction_model"]["matrix"].pop(), "interaction_model.matrix"),
        (lambda s: s["interaction_model"]["matrix"][4].pop(), "interaction_model.matrix[4]"),
        (lambda s: s["interaction_model"]["matrix"][1].__setitem__(3, -0.1), "interaction_model.matrix[1][3]"),
        (lambda s: s["interaction_model"]["matrix"][1].__setitem__(3, float("nan")), "interaction_model.matrix[1][3]"),
        (lambda s: s["interaction_model"]["classes"].__setitem__(5, "piano"), "interaction_model.classes[5]"),
        (lambda s: s["interaction_model"]["classes"].__setitem__(16, "bed"), "interaction_model.classes[16]"),
        (lambda s: s["interaction_model"]["classes"].pop(), "interaction_model.classes"),
        (lambda s: s["interaction_model"].pop("matrix"), "interaction_model.matrix"),
        (lambda s: s.update(help={"piano": True}), "help.piano"),
        (lambda s: s.update(help={"bed": 1}), "help.bed"),
        (lambda s: s.update(params={"eps_x": 1.0}), "params.eps_x"),
        (lambda s: s.update(params={"n_max": 0}), "params.n_max"),
        (lambda s: s.update(params={"eps_t": 0.0}), "params.eps_t"),
        (lambda s: s.update(params={"lookahead": float("inf")}), "params.lookahead"),
        (lambda s: s["human"].update(last_object=3), "human.last_object"),
        (lambda s: s["human"].update(last_object=1, last_class="bed"), "human.last_class"),
        (lambda s: s["human"].update(speed=-0.1), "human.speed"),
        (lambda s: s.update(robot={"cel": [1, 1]}), "robot.cel"),
    ],
)
def test_parse_errors_name_scenario_and_field(mutate, field):
    good = _base()
    bad = copy.deepcopy(good)
    mutate(bad)
    parse_scenarios({"scenarios": [good]})  # the unmutated scenario is fine
    with pytest.raises(InputError) as e:
        parse_scenarios({"scenarios": [good, bad]}, file="x.json")
    assert e.value.scenario == 1 and e.value.field == field and e.value.file == "x.json"
    assert "\n" not in str(e.value)


def test_single_scenario_file_is_scenario_zero(tmp_path):
    s = _base()
    s["human"]["theta"] = "north"
    p = tmp_path / "s.json"
    p.write_text(json.dumps(s))
    with pytest.raises(InputError) as e:
        load_scenarios(p)
    assert e.value.scenario == 0 and e.value.field == "human.theta"
    with pytest.raises(InputError, match="non-empty"):
        parse_scenarios({"scenarios": []})
    with pytest.raises(InputError) as e:
        parse_scenarios([_base()])
    assert e.value.scenario is None
