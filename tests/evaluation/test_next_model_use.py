"""A fitted next-object model file used everywhere (docs/next-object.md, "Using a
fitted model"): ``plan`` (``--next-model``, ``--params``' ``next_model``, a scenario's
own ``next_model``, as a file or inline), ``evaluate`` (``--next-model``), ``sweep`` (the
``next_model`` key) and the Python calls. With a model, ``plan`` equals the planner
called on the same ``Model`` built in Python, a scenario carrying the model equals
the flag, and a sweep's rows equal the closed loop run alone with it; a model of
another home is refused, in one line, by every door; a malformed file is refused
naming its field; without a model nothing in the outputs changes.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

import jaxplace as jp
from jaxplace.base.errors import InputError
from jaxplace.cli import main
from jaxplace.core.interaction import CLASSES, uniform_interaction
from jaxplace.core.next_object import NextObject
from jaxplace.evaluation import inputs, pipeline, sweep
from jaxplace.evaluation.planning import plan_scenarios
from jaxplace.formats import next_model
from jaxplace.formats.environment import to_scene
from jaxplace.formats.scenario import load_scenarios
from tests.fixtures import corridor_env, flat_env, write_env

MAP = ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"]
OBJECTS = [
    {"class": "bed", "cell": [1, 1], "name": "bed"},
    {"class": "cup", "cell": [3, 7], "name": "cup"},
    {"class": "table", "cell": [1, 7], "name": "table"},
    {"class": "chair", "cell": [3, 1], "name": "chair"},
]
#: Two observations of the person in one small home (the model's home).
SCENARIOS = [
    {"name": "small", "resolution": 0.25, "map": MAP, "objects": OBJECTS,
     "human": {"cell": [3, 4], "theta": 0.0, "speed": 0.8, "last_object": 3}, "robot": {"cell": [1, 4]}},
    {"name": "small", "resolution": 0.25, "map": MAP, "objects": OBJECTS,
     "human": {"cell": [1, 4], "theta": 3.14159, "speed": 0.5, "last_object": 2},
     "interaction_model": {"classes": list(CLASSES), "matrix": uniform_interaction().tolist()}},
]  # fmt: skip


def residual(k: int, seed: int = 0) -> np.ndarray:
    return (2.0 * np.random.default_rng(seed).normal(size=(k, k))).astype(np.float32)


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    """A folder with the scenario file, its home's model file and one of another home."""
    d = tmp_path_factory.mktemp("next_use")
    (d / "scenarios.json").write_text(json.dumps({"scenarios": SCENARIOS}))
    env = load_scenarios(d / "scenarios.json")[0].env
    next_model.write(d / "model.json", NextObject(residual(4)), env, {"method": "test"})
    next_model.write(d / "flat_model.json", NextObject(residual(4, 1)), flat_env(), {"method": "test"})
    return d


def plan_cli(args, out: Path) -> dict:
    assert main(["plan", *map(str, args), "--out", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def planned(home):
    """``plan`` without a model and with ``--next-model``."""
    return plan_cli([home / "scenarios.json"], home / "none.json"), plan_cli(
        [home / "scenarios.json", "--next-model", home / "model.json"], home / "flag.json"
    )


def test_plan_with_a_model_equals_the_planner_on_the_same_model_built_in_python(home, planned):
    _, flag = planned
    for s, r in zip(load_scenarios(home / "scenarios.json"), flag["results"]):
        scene = to_scene(s.env)
        model = jp.make_model(s.interaction, s.help, next=NextObject(residual(4)))
        obs = jp.make_observation(s.person_cell, s.theta, s.speed, s.last_object, s.last_class, s.robot_cell)
        want = jp.plan(s.params.as_arrays(), scene, jp.prepare(scene), model, obs, n_max=s.n_max)
        np.testing.assert_allclose(r["belief"], np.asarray(want.belief), atol=1e-6)
        np.testing.assert_allclose(r["w"], np.asarray(want.w), atol=1e-6)
        assert r["target"] == [int(v) for v in want.target] and r["next_model"] == 0
    (used,) = flag["next_models"]
    assert used["path"] == str(home / "model.json") and used["environment"] == "small"
    assert used["sha256"] == next_model.read(home / "model.json").sha256 and used["fit"] == {"method": "test"}


def test_without_a_model_plan_writes_what_it_wrote_before(planned):
    """No ``next_model`` key, no ``next_models``: the default output is unchanged; and the
    model changes the plans (so the equalities here can fail)."""
    none, flag = planned
    assert set(none) == {"results", "devices"} and all("next_model" not in r for r in none["results"])
    assert [r["belief"] for r in none["results"]] != [r["belief"] for r in flag["results"]]


def test_a_scenario_carrying_the_model_equals_the_flag(home, planned):
    """Scenario 0 names the file, scenario 1 holds it inline; ``--params`` naming the
    model gives the same plans, and ``--next-model`` wins over it."""
    _, flag = planned
    carried = copy.deepcopy(SCENARIOS)
    carried[0]["next_model"] = "model.json"
    carried[1]["next_model"] = json.loads((home / "model.json").read_text())
    (home / "carried.json").write_text(json.dumps({"scenarios": carried}))
    got = plan_cli([home / "carried.json"], home / "carried.out.json")
    strip = lambda rs: [{k: v for k, v in r.items() if k != "next_model"} for r in rs]  # noqa: E731
    assert strip(got["results"]) == strip(flag["results"])
    assert [r["next_model"] for r in got["results"]] == [0, 1]
    file, inline = got["next_models"]
    assert inline["path"] is None and "scenario 1 (inline)" in inline["source"] and file["sha256"] == inline["sha256"]
    (home / "params.json").write_text(json.dumps({"next_model": "model.json"}))
    via_params = plan_cli([home / "scenarios.json", "--params", home / "params.json"], home / "params.out.json")
    assert strip(via_params["results"]) == strip(flag["results"])
    (home / "params_other.json").write_text(json.dumps({"next_model": "flat_model.json"}))
    wins = plan_cli(
        [home / "scenarios.json", "--params", home / "params_other.json", "--next-model", home / "model.json"],
        home / "wins.json",
    )
    assert wins["results"] == flag["results"]


def test_plan_scenarios_takes_a_next_object_or_a_loaded_file(home, planned):
    _, flag = planned
    scenarios = load_scenarios(home / "scenarios.json")
    for given in (NextObject(residual(4)), next_model.read(home / "model.json"), str(home / "model.json")):
        got = plan_scenarios(scenarios, next_model=given)
        for a, b in zip(got, flag["results"]):
            assert a["target"] == b["target"]
            np.testing.assert_allclose(a["belief"], b["belief"], atol=1e-7)


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "door",
    ["plan --next-model", "plan --params", "scenario file", "scenario inline", "evaluate --next-model",
     "evaluate --params", "sweep next_model"],
)  # fmt: skip
def test_a_model_of_another_home_is_refused_by_every_door(home, door, capsys, tmp_path):
    """Exit status 2, one line naming where the model came from and why; nothing
    written."""
    flat = write_env(tmp_path / "flat.json", flat_env())
    other = home / "flat_model.json"
    (tmp_path / "params.json").write_text(json.dumps({"next_model": str(other)}))
    out = tmp_path / "out"
    if door.startswith(("plan", "scenario")):
        scen = copy.deepcopy(SCENARIOS)
        if door == "scenario file":
            scen[1]["next_model"] = str(other)
        elif door == "scenario inline":
            scen[1]["next_model"] = json.loads(other.read_text())
        (tmp_path / "s.json").write_text(json.dumps({"scenarios": scen}))
        extra = {"plan --next-model": ["--next-model", other], "plan --params": ["--params", tmp_path / "params.json"]}
        argv = ["plan", tmp_path / "s.json", *extra.get(door, []), "--out", out]
        if door.startswith("scenario"):
            argv.append("--allow-outside-maps")  # the model file lies in another folder
    elif door.startswith("evaluate"):
        corridor = write_env(tmp_path / "corridor.json", corridor_env())
        flag = ["--next-model", home / "model.json"] if door == "evaluate --next-model" else []
        flag = flag or ["--params", tmp_path / "params.json"]
        argv = ["evaluate", "--envs", f"{flat},{corridor}", "--trajectories", "2", *flag, "--out", out, "--quiet"]
    else:
        (tmp_path / "sweep.yaml").write_text(
            f"grid: {{robot_speed: [0.5]}}\ntrajectories: 2\nenvs: flat.json\nnext_model: {home / 'model.json'}\n"
        )
        argv = ["sweep", tmp_path / "sweep.yaml", "--out", out, "--quiet"]
    assert main([str(a) for a in argv]) == 2
    err = _one_line(capsys)
    source = "s.json" if door == "scenario inline" else "model.json"  # where the model came from
    assert "belongs to its home" in err and source in err, err
    if door == "evaluate --params":  # the flat's model on the flat and the corridor: the corridor is named
        assert "'corridor'" in err and "1 of the 2 environments" in err and "'flat'" not in err.split(";")[0], err
    if door == "evaluate --next-model":  # the small home's model: both are named
        assert "2 of the 2 environments ('flat', 'corridor')" in err, err
    if door.startswith("scenario"):
        assert "scenario 1" in err and "field 'next_model" in err, err
    assert not out.exists()


def test_the_python_entry_points_refuse_another_home(home):
    """``evaluate``/``setup`` with a file, a loaded file or a ``NextObject`` of another
    size; ``plan_scenarios`` likewise."""
    envs = [flat_env()]
    for given in (home / "model.json", next_model.read(home / "model.json")):
        with pytest.raises(InputError, match="belongs to its home"):
            pipeline.setup(envs, 2, next_model=given)
    with pytest.raises(InputError, match="given in Python for 5 objects; environment 'flat' has 4"):
        pipeline.setup(envs, 2, next_model=NextObject(residual(5)))
    with pytest.raises(InputError, match=r"scenario 0: .*belongs to its home"):
        plan_scenarios(load_scenarios(home / "scenarios.json"), next_model=home / "flat_model.json")
    with pytest.raises(InputError, match="must be a model file's path"):
        inputs.next_model(3)


@pytest.mark.parametrize("door", ["plan --next-model", "scenario file", "scenario inline", "evaluate", "sweep"])
def test_a_malformed_model_file_is_refused_naming_its_field(home, door, capsys, tmp_path):
    """Every door reads a model through the one parser: the error names the file (or
    the scenario file and scenario) and the field."""
    flat = write_env(tmp_path / "flat.json", flat_env())
    bad = json.loads((home / "flat_model.json").read_text())
    bad["residual"][2][1] = "x"
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    out = tmp_path / "out"
    scen = copy.deepcopy(SCENARIOS)
    if door == "scenario file":
        scen[0]["next_model"] = "bad.json"
    if door == "scenario inline":
        scen[0]["next_model"] = bad
    (tmp_path / "s.json").write_text(json.dumps({"scenarios": scen}))
    (tmp_path / "sweep.yaml").write_text("grid: {robot_speed: [0.5]}\ntrajectories: 2\nenvs: flat.json\nnext_model: bad.json\n")
    argv = {
        "plan --next-model": ["plan", tmp_path / "s.json", "--next-model", tmp_path / "bad.json", "--out", out],
        "scenario file": ["plan", tmp_path / "s.json", "--out", out],
        "scenario inline": ["plan", tmp_path / "s.json", "--out", out],
        "evaluate": ["evaluate", "--envs", flat, "--next-model", tmp_path / "bad.json", "--out", out, "--quiet"],
        "sweep": ["sweep", tmp_path / "sweep.yaml", "--out", out, "--quiet"],
    }[door]
    assert main([str(a) for a in argv]) == 2
    err = _one_line(capsys)
    if door == "scenario inline":
        assert err.startswith(f"jaxplace: error: {tmp_path / 's.json'}: scenario 0: field 'next_model.residual[2][1]'"), err
    else:
        assert err.startswith(f"jaxplace: error: {tmp_path / 'bad.json'}: field 'residual[2][1]'"), err
    assert not out.exists()


SWEEP_YAML = """\
grid: {robot_speed: [0.5, 1.0]}
set: {max_time: 60}
trajectories: 2
seed: 1
envs: flat.json
approaches: [jaxplace]
next_model: flat_model.json
"""


def test_a_sweep_with_the_key_plans_with_the_model(home, tmp_path, monkeypatch):
    """The closed loop of every group gets the model (padded to the world's objects),
    ``results.json`` records it, and the fingerprint depends on it (a config without
    it has no such key, so its fingerprint is what it was). The loop itself is
    stubbed (it would compile for 40 s here): that each row equals its combination
    run alone is ``test_sweep.py``'s, and the closed loop with a model runs in
    ``test_docs.py`` (docs/next-object.md's sweep and evaluation)."""
    from jaxplace.evaluation.sweep import run as sweep_run
    from jaxplace.sim.metrics import METRICS

    write_env(tmp_path / "flat.json", flat_env())
    (tmp_path / "flat_model.json").write_text((home / "flat_model.json").read_text())
    (tmp_path / "sweep.yaml").write_text(SWEEP_YAML)
    models = []

    def stub(protocols, world, trajectories, approaches, model, **kw):
        models.append(model)
        n = len(np.asarray(trajectories.env))
        yield list(range(len(protocols))), {m: np.ones((len(protocols), n, len(approaches))) for m in METRICS}

    monkeypatch.setattr(sweep_run, "run_group", stub)
    cfg = sweep.load_config(tmp_path / "sweep.yaml")
    sweep.run_sweep(cfg, tmp_path / "out")  # the command's path without its figures
    (model,) = models
    r = np.asarray(model.next.residual)
    np.testing.assert_allclose(r[:4, :4], residual(4, 1), atol=1e-6)
    assert not r[4:].any() and not r[:, 4:].any() and model.next.second is None
    record = json.loads((tmp_path / "out" / "results.json").read_text())
    assert record["next_model"]["sha256"] == cfg.next_model.sha256 == next_model.read(home / "flat_model.json").sha256
    assert record["config"]["next_model"]["sha256"] == cfg.next_model.sha256
    assert len(record["results"]) == 2 and all(row["n"] == 2 for row in record["results"])
    (tmp_path / "plain.yaml").write_text(SWEEP_YAML.replace("next_model: flat_model.json\n", ""))
    plain = sweep.load_config(tmp_path / "plain.yaml")
    assert "next_model" not in plain.to_dict() and plain.fingerprint != cfg.fingerprint
