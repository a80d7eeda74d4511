"""The ``jaxplace`` command line: bad input is one line on stderr with exit status 2
and no output file; ``plan`` prints nothing but its JSON and imports nothing heavy."""

import copy
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

import jaxplace
from jaxplace.cli import main
from jaxplace.core.interaction import CLASSES, uniform_interaction
from tests.fixtures import DATA, ROOT

MAP_FILE_SCENARIOS = DATA / "scenarios_map_file.json"

GOOD = {
    "resolution": 0.25,
    "map": ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"],
    "objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [3, 7]}, {"class": "table", "cell": [1, 7]}],
    "human": {"cell": [3, 4], "theta": 0.0, "speed": 0.5},
    "robot": {"cell": [1, 4]},
    "interaction_model": {"classes": list(CLASSES), "matrix": uniform_interaction().tolist()},
    "params": {"n_max": 3},
}


def _set(path, value):
    def f(s):
        *head, last = path
        for p in head:
            s = s[p]
        s[last] = value

    return f


def _del(path):
    def f(s):
        *head, last = path
        for p in head:
            s = s[p]
        del s[last]

    return f


# (mutation of scenario 1, the field the message must name); "__RAW__" values are
# replaced by raw JSON text (numbers json.dumps cannot write)
BAD = {
    "unknown class": (_set(["objects", 1, "class"], "piano"), "objects[1].class"),
    "object on a blocked cell": (_set(["objects", 2, "cell"], [2, 2]), "objects[2].cell"),
    "object outside the map": (_set(["objects", 0, "cell"], [5, 1]), "objects[0].cell"),
    "human outside the map": (_set(["human", "cell"], [-1, 2]), "human.cell"),
    "robot outside the map": (_set(["robot", "cell"], [1, 9]), "robot.cell"),
    "ragged map rows": (_set(["map", 2], "#.##.##."), "map[2]"),
    "bad map character": (_set(["map", 1], "#...x...#"), "map[1]"),
    "matrix 16 rows": (lambda s: s["interaction_model"]["matrix"].pop(), "interaction_model.matrix"),
    "matrix row of 18": (lambda s: s["interaction_model"]["matrix"][3].append(0.0), "interaction_model.matrix[3]"),
    "row not summing to 1": (_set(["interaction_model", "matrix", 5, 0], 0.9), "interaction_model.matrix[5]"),
    "unknown matrix class": (_set(["interaction_model", "classes", 4], "piano"), "interaction_model.classes[4]"),
    "duplicate matrix class": (_set(["interaction_model", "classes", 0], "sofa"), "interaction_model.classes[2]"),
    "NaN literal in matrix": (
        _set(["interaction_model", "matrix", 0, 0], float("nan")),
        "interaction_model.matrix[0][0]",
    ),
    "NaN literal theta": (_set(["human", "theta"], float("nan")), "human.theta"),
    "Infinity literal resolution": (_set(["resolution"], float("inf")), "resolution"),
    "-Infinity literal param": (_set(["params", "eps_a"], float("-inf")), "params.eps_a"),
    "overflowing number speed": (_set(["human", "speed"], "__RAW__1e999"), "human.speed"),
    "overflowing number in cell": (_set(["human", "cell"], ["__RAW__1e999", 1]), "human.cell"),
    "missing human": (_del(["human"]), "human"),
    "missing speed": (_del(["human", "speed"]), "human.speed"),
    "missing resolution": (_del(["resolution"]), "resolution"),
    "missing objects": (_del(["objects"]), "objects"),
    "missing map": (_del(["map"]), "map"),
    "missing object class": (_del(["objects", 0, "class"]), "objects[0].class"),
    "wrong type theta": (_set(["human", "theta"], "north"), "human.theta"),
    "wrong type objects": (_set(["objects"], {"class": "bed"}), "objects"),
    "wrong type cell": (_set(["human", "cell"], [1.5, 2]), "human.cell"),
    "wrong type map_file": (lambda s: (s.pop("map"), s.update(map_file=3)), "map_file"),
    "missing map_file": (lambda s: (s.pop("map"), s.update(map_file="nope.map")), "map_file"),
    "negative speed": (_set(["human", "speed"], -1.0), "human.speed"),
    "bad last_object": (_set(["human", "last_object"], 3), "human.last_object"),
    "fractional last_object": (_set(["human", "last_object"], 0.5), "human.last_object"),
    "unknown last_class": (_set(["human", "last_class"], "piano"), "human.last_class"),
    "unknown params key": (_set(["params", "lookahed"], 1.0), "params.lookahed"),
    "bad n_max": (_set(["params", "n_max"], 0), "params.n_max"),
    "unknown scenario key": (_set(["robt"], {"cell": [1, 1]}), "robt"),
    "non-positive resolution": (_set(["resolution"], 0), "resolution"),
}


def bad_file(tmp_path, mutate) -> Path:
    bad = copy.deepcopy(GOOD)
    mutate(bad)
    text = json.dumps({"scenarios": [GOOD, bad]})
    text = text.replace('"__RAW__', "").replace('1e999"', "1e999")
    p = tmp_path / "scenarios.json"
    p.write_text(text)
    return p


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_one_line_exit_2_no_output(case, tmp_path, capsys):
    mutate, field = BAD[case]
    path = bad_file(tmp_path, mutate)
    out = tmp_path / "out.json"
    rc = main(["plan", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("jaxplace: error: ")
    assert f"{path}: scenario 1: field '{field}'" in lines[0], lines[0]
    assert "Traceback" not in captured.err
    assert sorted(os.listdir(tmp_path)) == ["scenarios.json"]  # no output, no temporary file


def test_file_level_errors(tmp_path, capsys):
    cases = {
        "missing.json": None,
        "syntax.json": '{"scenarios": [',
        "empty_list.json": '{"scenarios": []}',
        "not_object.json": "[1, 2]",
    }
    for name, text in cases.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        rc = main(["plan", str(tmp_path / name), "--out", str(tmp_path / "out.json")])
        err = capsys.readouterr().err
        assert rc == 2 and len(err.splitlines()) == 1 and err.startswith(f"jaxplace: error: {tmp_path / name}: ")
    assert not (tmp_path / "out.json").exists()


def test_existing_output_untouched_on_error(tmp_path, capsys):
    out = tmp_path / "out.json"
    out.write_text("old")
    path = bad_file(tmp_path, BAD["negative speed"][0])
    assert main(["plan", str(path), "--out", str(out)]) == 2
    assert out.read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["out.json", "scenarios.json"]


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["plan"],
        ["frobnicate"],
        ["plan", "x.json", "--bogus"],
        ["demo", "extra"],
        ["--nope"],
        ["evaluate", "--trajectories", "0"],
    ],
)
def test_usage_errors_are_one_line(argv, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.splitlines()) == 1 and captured.err.startswith("jaxplace: error: ")


def test_unwritable_output_is_an_error(tmp_path, capsys):
    rc = main(["plan", str(MAP_FILE_SCENARIOS), "--out", str(tmp_path / "no" / "such" / "dir.json")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "cannot write" in err


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"jaxplace {jaxplace.__version__}"


def test_demo_calls_run_demo(monkeypatch, tmp_path, capsys):
    calls = []

    def run_demo(out_path=None):
        calls.append(out_path)
        return f"wrote {out_path}"

    monkeypatch.setitem(sys.modules, "jaxplace.demo", types.SimpleNamespace(run_demo=run_demo))
    assert main(["demo", "--out", str(tmp_path / "fig.png")]) == 0
    assert main(["demo"]) == 0
    assert calls == [str(tmp_path / "fig.png"), None]
    assert capsys.readouterr().out.splitlines()[0] == f"wrote {tmp_path / 'fig.png'}"


def _env():
    env = dict(os.environ)
    env.pop("JAX_PLATFORMS", None)  # as a user's shell: the CLI must keep JAX quiet itself
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_plan_end_to_end_stdout_is_json_only(tmp_path):
    """``python -m jaxplace.cli plan FILE``: stdout is the JSON and nothing else,
    stderr is empty, and no heavy module was imported; ``--out`` writes the same."""
    modules = tmp_path / "modules.json"
    script = (
        "import atexit, json, runpy, sys\n"
        f"atexit.register(lambda: open({str(modules)!r}, 'w').write(json.dumps(sorted(sys.modules))))\n"
        f"sys.argv = ['jaxplace', 'plan', {str(MAP_FILE_SCENARIOS)!r}]\n"
        "runpy.run_module('jaxplace.cli', run_name='__main__')\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=_env(), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    doc = json.loads(proc.stdout)
    assert [r["valid"] for r in doc["results"]] == [True, True]
    assert [len(r["belief"]) for r in doc["results"]] == [4, 2]  # n_max of each scenario
    assert [len(r["belief"][0]) for r in doc["results"]] == [3, 2]  # its own object count
    loaded = {m.split(".")[0] for m in json.loads(modules.read_text())}
    assert not loaded & {"matplotlib", "mujoco", "mujoco_mjx"}, loaded & {"matplotlib", "mujoco", "mujoco_mjx"}

    out = tmp_path / "res.json"
    assert main(["plan", str(MAP_FILE_SCENARIOS), "--out", str(out)]) == 0
    assert_close(json.loads(out.read_text()), doc)
    assert sorted(os.listdir(tmp_path)) == ["modules.json", "res.json"]


def assert_close(a, b):
    assert a.keys() == b.keys() and len(a["results"]) == len(b["results"])
    for x, y in zip(a["results"], b["results"]):
        assert x["target"] == y["target"] and x["valid"] == y["valid"]
        for bx, by in zip(x["belief"], y["belief"]):
            assert bx == pytest.approx(by, rel=1e-5, abs=1e-7)
        assert x["w"] == pytest.approx(y["w"], rel=1e-5)
        assert x["utility_max"] == pytest.approx(y["utility_max"], rel=1e-5)


def test_bad_input_end_to_end(tmp_path):
    path = bad_file(tmp_path, BAD["unknown class"][0])
    out = tmp_path / "out.json"
    proc = subprocess.run(
        [sys.executable, "-m", "jaxplace.cli", "plan", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith(
        f"jaxplace: error: {path}: scenario 1: field 'objects[1].class': unknown class 'piano'"
    )
    assert not out.exists()
