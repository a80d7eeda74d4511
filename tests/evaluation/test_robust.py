"""Regression tests: every input that once ended in a traceback, a hang, a memory
blow-up or a misleading result (the examples of the "works anywhere" issue) now ends
with exit status 2 and one line naming the file and the field, quickly.

Inputs that used to hang run in one subprocess with a timeout, so a regression fails
the test instead of stalling the suite. ``plan`` is also checked to compute fields once
per distinct map and to plan in memory-bounded chunks with the same results.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxplace.base.errors import InputError
from jaxplace.cli import args as cli_args
from jaxplace.cli import main
from jaxplace.evaluation import planning
from jaxplace.formats import scenario as scenario_mod
from tests.fixtures import ROOT, one_line_error

GOOD = {
    "resolution": 0.25,
    "map": ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"],
    "objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [3, 7]}, {"class": "table", "cell": [1, 7]}],
    "human": {"cell": [3, 4], "theta": 0.3, "speed": 0.5, "last_object": 1},
    "robot": {"cell": [1, 4]},
    "params": {"eps_a": 0.1, "alpha_t": 1.0, "eps_d": 0.25, "away_angle": 1.5, "n_max": 3},
}
ENV = {k: GOOD[k] for k in ("resolution", "map", "objects")}


def with_raw(doc: dict, path: list, raw: str) -> str:
    """``doc`` as JSON text with the value at ``path`` written as the raw text ``raw``."""
    doc = copy.deepcopy(doc)
    x = doc
    for p in path[:-1]:
        x = x[p]
    x[path[-1]] = "@@RAW@@"
    return json.dumps(doc).replace('"@@RAW@@"', raw)




# --------------------------------------------------------------------------- jaxplace plan

PLAN_CASES = {
    # name: (path of the value, raw JSON text, field the message names)
    "10**400 resolution": (["resolution"], "1" + "0" * 400, "resolution"),
    "10**400 in a cell": (["human", "cell", 0], "1" + "0" * 400, "human.cell"),
    "5000-digit theta": (["human", "theta"], "9" * 5000, "human.theta"),
    "10**400 n_max": (["params", "n_max"], "1" + "0" * 400, "params.n_max"),
    "resolution 1e-320": (["resolution"], "1e-320", "resolution"),
    "resolution 3.5e38": (["resolution"], "3.5e38", "resolution"),
    "n_max 1e39": (["params", "n_max"], "1e39", "params.n_max"),
    "n_max 65": (["params", "n_max"], "65", "params.n_max"),
    "alpha_a 1e39": (["params", "alpha_a"], "1e39", "params.alpha_a"),
    "alpha_t 1e300": (["params", "alpha_t"], "1e300", "params.alpha_t"),
    "eps_a 1e300": (["params", "eps_a"], "1e300", "params.eps_a"),
    "eps_a subnormal": (["params", "eps_a"], "1e-45", "params.eps_a"),
    "eps_d subnormal": (["params", "eps_d"], "1e-45", "params.eps_d"),
    "theta 1e300": (["human", "theta"], "1e300", "human.theta"),
    "speed 1e30": (["human", "speed"], "1e30", "human.speed"),
    "snap_radius 1e6": (["params", "snap_radius"], "1e6", "params.snap_radius"),
}


@pytest.mark.parametrize("case", list(PLAN_CASES))
def test_plan_examples_exit_2_naming_the_field(case, tmp_path, capsys):
    path, raw, field = PLAN_CASES[case]
    p = tmp_path / "s.json"
    p.write_text(with_raw(GOOD, path, raw))
    out = tmp_path / "out.json"
    assert main(["plan", str(p), "--out", str(out)]) == 2
    one_line_error(capsys, f"{p}: scenario 0: field '{field}'")
    assert not out.exists()


def test_plan_empty_out_and_endless_inputs(tmp_path, capsys):
    p = tmp_path / "s.json"
    p.write_text(json.dumps(GOOD))
    assert main(["plan", str(p), "--out", ""]) == 2
    one_line_error(capsys, "field '--out': empty path")
    assert main(["plan", "/dev/zero"]) == 2  # an endless device file: refused before reading
    one_line_error(capsys, "not a regular file")


# These used to hang (minutes: an unrolled loop per lookahead step or snap offset) or
# to block forever (a FIFO). One subprocess runs them all, each through ``main``.
HANG_SCRIPT = """
import json, sys, time
from jaxplace.cli import main
out = []
for argv in json.loads(sys.argv[1]):
    t = time.perf_counter()
    rc = main(argv)
    out.append([rc, time.perf_counter() - t])
print(json.dumps(out))
"""


def test_inputs_that_used_to_hang(tmp_path):
    cases = {
        "lookahead 20": (["params", "lookahead"], "20"),
        "lookahead 100": (["params", "lookahead"], "100"),
        "snap_radius 20": (["params", "snap_radius"], "20"),
        "resolution 1e-45": (["resolution"], "1e-45"),
    }
    argvs = []
    for name, (path, raw) in cases.items():
        p = tmp_path / f"{name.replace(' ', '_')}.json"
        p.write_text(with_raw(GOOD, path, raw))
        argvs.append(["plan", str(p)])
    os.mkfifo(tmp_path / "fifo.json")
    argvs.append(["plan", str(tmp_path / "fifo.json")])
    # the largest lookahead and snap radius accepted (the map's diagonal) plan in bounded time
    diag = 0.25 * float(np.hypot(5, 9))
    big = tmp_path / "diagonal.json"
    big.write_text(json.dumps(GOOD | {"params": GOOD["params"] | {"lookahead": diag, "snap_radius": diag}}))
    argvs.append(["plan", str(big), "--out", str(tmp_path / "diagonal_out.json")])
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.setdefault("JAX_PLATFORMS", "cpu")
    proc = subprocess.run(
        [sys.executable, "-c", HANG_SCRIPT, json.dumps(argvs)],
        capture_output=True,
        text=True,
        env=env,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    results = json.loads(proc.stdout.splitlines()[-1])
    errors = proc.stderr.splitlines()
    assert [rc for rc, _ in results] == [2, 2, 2, 2, 2, 0], proc.stderr
    assert len(errors) == 5 and all(e.startswith("jaxplace: error: ") for e in errors), proc.stderr
    assert "lookahead" in errors[0] and "diagonal" in errors[0] and "snap_radius" in errors[2]
    assert "resolution" in errors[3] and "not a regular file" in errors[4]
    assert all(seconds < 5 for _, seconds in results[:5]), results  # refused before any work
    assert json.loads((tmp_path / "diagonal_out.json").read_text())["results"][0]["valid"] is True


# --------------------------------------------------------------------------- jaxplace evaluate


def _env_file(tmp_path: Path, text: str | bytes, name: str = "env.json") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


@pytest.fixture
def no_simulation(monkeypatch):
    from jaxplace.evaluation import pipeline

    def fail(*a, **k):
        raise AssertionError("the evaluation started although its input is bad")

    monkeypatch.setattr(pipeline, "evaluate", fail)


EVALUATE_CASES = {
    "non-UTF-8 byte": (json.dumps(ENV).replace('"bed"', '"b\\u00e9d"').encode().replace(b"\\u00e9", b"\xff"), "UTF-8"),
    "nested 100000 deep": ("[" * 100000 + "]" * 100000, "nested more than 64 deep"),
    "NUL in map_file": (json.dumps({k: v for k, v in ENV.items() if k != "map"} | {"map_file": "a\u0000b"}), "NUL"),
    "resolution 1e300": (json.dumps(ENV | {"resolution": 1e300}), "field 'resolution'"),
    "10**400 in an object cell": (with_raw(ENV, ["objects", 0, "cell", 1], "1" + "0" * 400), "objects[0].cell"),
}


@pytest.mark.parametrize("case", list(EVALUATE_CASES))
def test_evaluate_bad_environment_files(case, tmp_path, capsys, no_simulation):
    text, words = EVALUATE_CASES[case]
    p = _env_file(tmp_path, text)
    out = tmp_path / "out"
    assert main(["evaluate", "--envs", str(p), "--trajectories", "2", "--quiet", "--out", str(out)]) == 2
    line = one_line_error(capsys, str(p), words)
    assert "cannot be reached" not in line
    assert not out.exists()


@pytest.mark.parametrize(
    "flags, words",
    [
        (["--trajectories", "1000000000"], "at most 10,000,000"),
        (["--trajectories", "9" * 5000], "--trajectories"),
        (["--set", "dt=1e-320"], "--set dt"),
        (["--set", "f_update=1e8"], "--set f_update"),
        (["--set", "max_time=1e300"], "--set max_time"),
        (["--set", "eps_a=1e-45"], "--set eps_a"),
        (["--set", "lookahead=50"], "diagonal of the smallest map"),
        (["--chunk", "1000000000"], "--chunk"),
    ],
)
def test_evaluate_bad_flags(flags, words, tmp_path, capsys, no_simulation):
    p = _env_file(tmp_path, json.dumps(ENV))
    out = tmp_path / "out"
    assert main(["evaluate", "--envs", str(p), "--quiet", "--out", str(out), *flags]) == 2
    line = one_line_error(capsys, words)
    assert len(line) < 300  # no 300-digit number in the message
    assert not out.exists()


def test_trajectories_sized_against_memory(monkeypatch):
    from jaxplace.evaluation import inputs

    monkeypatch.setattr("jaxplace.formats.memory.available_bytes", lambda: 8 * 1024**3)
    inputs.check_work(100_000, ("jaxplace", "static"))
    with pytest.raises(InputError, match="need about .* of memory") as e:
        inputs.check_work(5_000_000, ("jaxplace", "static", "oracle"))
    assert e.value.field == "--trajectories"
    assert cli_args.MAX_TRAJECTORIES == 10_000_000


def test_environment_name_is_never_a_path():
    from jaxplace.base.errors import Where
    from jaxplace.datasets import mitlab
    from jaxplace.formats.environment import parse_environment

    env = parse_environment(ENV | {"name": "../../../etc/passwd"}, Where(file="e.json"))
    with pytest.raises(InputError, match="sensor_ids"):
        mitlab.recorded_trajectories(env)


# --------------------------------------------------------------------------- plan: fields per map, chunks


def test_plan_computes_fields_once_per_map_and_chunks(monkeypatch):
    scenarios = []
    rng = np.random.default_rng(5)
    free_cells = [(r, c) for r, row in enumerate(GOOD["map"]) for c, ch in enumerate(row) if ch == "."]
    for i in range(20):
        s = copy.deepcopy(GOOD)
        s["human"] = {"cell": list(free_cells[rng.integers(len(free_cells))]), "theta": float(i) / 3, "speed": 0.4}
        s["objects"][i % 3]["class"] = ["sofa", "cup", "toilet"][i % 3]  # classes differ, cells do not
        scenarios.append(s)
    parsed = scenario_mod.parse_scenarios({"scenarios": scenarios}, file="many.json")
    calls = []
    real = planning.prepare_batch

    def counting(scene, config, **kw):
        calls.append(scene.free.shape[0])
        return real(scene, config, **kw)

    monkeypatch.setattr(planning, "prepare_batch", counting)
    per = planning.field_bytes(8, 16, 4)
    seen = []
    chunked = planning.plan_scenarios(
        parsed, chunk_bytes=8 * planning.PLAN_FACTOR * per, progress=lambda done, total: seen.append((done, total))
    )  # chunks of 8
    assert seen == [(8, 20), (16, 20), (20, 20)]  # the progress bar's steps
    assert calls == [1]  # one distinct map, object cells and field settings: one scene prepared
    alone = [planning.plan_scenarios([s])[0] for s in parsed[:5]]
    for a, b in zip(chunked, alone):
        assert a["target"] == b["target"] and a["valid"] == b["valid"]
        np.testing.assert_allclose(a["belief"], b["belief"], rtol=1e-5, atol=1e-7)
    assert len({json.dumps(r["belief"]) for r in chunked}) > 5  # the scenarios differ


def test_plan_refuses_a_map_too_large_for_memory(monkeypatch):
    monkeypatch.setattr(planning, "device_free_bytes", lambda device=None: 10_000)
    parsed = scenario_mod.parse_scenarios(GOOD, file="s.json")
    with pytest.raises(InputError, match="needs about .* of memory") as e:
        planning.plan_scenarios(parsed)
    assert e.value.file == "s.json" and e.value.scenario == 0 and e.value.field == "map"


def test_a_result_that_is_not_finite_is_an_error_not_a_traceback():
    """Were a result ever to hold inf or NaN (inputs are bounded so that none does), it
    is refused before anything is written, naming the scenario."""
    from jaxplace.core.planner import Plan

    s = scenario_mod.parse_scenarios(GOOD, file="s.json")[0]
    bad = Plan(
        valid=np.array([True]),
        belief=np.array([[[np.inf, 0.0, 0.0]] * 3]),
        w=np.ones((1, 3)),
        target=np.array([[1, 1]]),
        utility_max=np.array([1.0]),
        status=np.array([0]),
    )
    with pytest.raises(InputError, match="not finite") as e:
        planning._result(s, bad, 0)
    assert e.value.file == "s.json" and e.value.scenario == 0


def test_plan_chunks_are_sized_from_the_free_memory_of_the_device(monkeypatch):
    """A quarter of what the device has free, at most ``CHUNK_BYTES``, per device."""
    monkeypatch.setattr(planning, "device_free_bytes", lambda device=None: 400 * 1024**2)
    assert planning.chunk_budget() == 100 * 1024**2
    monkeypatch.setattr(planning, "device_free_bytes", lambda device=None: 64 * 1024**3)
    assert planning.chunk_budget() == planning.CHUNK_BYTES


# --------------------------------------------------------------------------- CSV tables

BIG_FIELD = "x" * (1024 * 1024)  # 1 MiB: past the csv module's field limit


def test_convert_log_with_a_1_mib_field(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text(f"# a comment\nstart,end,object\n0,10,bed\n12,15,{BIG_FIELD}\n")
    env = _env_file(tmp_path, json.dumps(ENV))
    out = tmp_path / "traj.json"
    assert main(["convert-log", str(log), "--env", str(env), "--out", str(out)]) == 2
    line = one_line_error(capsys, f"{log}: line 4: ", "longer than")
    assert len(line) < 300
    assert not out.exists()


def test_evaluate_trajectory_csv_with_a_1_mib_field(tmp_path, capsys, no_simulation):
    traj = tmp_path / "traj.csv"
    traj.write_text(f"trajectory,object,dwell_s\n0,bed,1\n0,{BIG_FIELD},2\n")
    env = _env_file(tmp_path, json.dumps(ENV))
    out = tmp_path / "out"
    assert main(["evaluate", "--envs", str(env), "--trajectories", str(traj), "--quiet", "--out", str(out)]) == 2
    one_line_error(capsys, f"{traj}: line 3: ", "longer than")
    assert not out.exists()


def test_floor_plan_tables_with_a_1_mib_field(tmp_path):
    from jaxplace.formats import floorplan

    (tmp_path / "px.csv").write_text("sensor_id,x,y\n1,2,3\n")
    (tmp_path / "map.csv").write_text(f"sensor_id,room,object,class,reason\n1,kitchen,{BIG_FIELD},cup,\n")
    with pytest.raises(InputError, match="longer than") as e:
        floorplan.read_sensor_table(tmp_path / "px.csv", tmp_path / "map.csv")
    assert e.value.file == str(tmp_path / "map.csv") and e.value.line == 2
    (tmp_path / "doors.csv").write_text(f'x0,y0,x1,y1\n\n\n"{BIG_FIELD}",0,1,1\n')
    with pytest.raises(InputError, match="longer than") as e:
        floorplan.read_boxes(tmp_path / "doors.csv", "--doorways")
    assert e.value.line == 4


# --------------------------------------------------------------------------- jaxplace sweep: configs

HUGE = "1" + "0" * 400


def _sweep_config(tmp_path: Path, text: str, name: str = "sweep.yaml") -> Path:
    _env_file(tmp_path, json.dumps(ENV))
    p = tmp_path / name
    p.write_text(text)
    return p


def sweep_refused(tmp_path: Path, config: Path, capsys, *words) -> str:
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--quiet"]) == 2
    line = one_line_error(capsys, str(config), *words)
    assert len(line) - len(str(config)) < 250  # no 400-digit number in the message
    assert not out.exists()
    return line


def test_evaluate_set_400_digit_integer(tmp_path, capsys, no_simulation):
    p = _env_file(tmp_path, json.dumps(ENV))
    out = tmp_path / "out"
    assert main(["evaluate", "--envs", str(p), "--quiet", "--out", str(out), "--set", f"robot_speed={HUGE}"]) == 2
    line = one_line_error(capsys, "--set robot_speed")
    assert len(line) < 300 and not out.exists()


@pytest.mark.parametrize(
    "text, field",
    [
        (f"grid: {{robot_speed: [0.5, {HUGE}]}}\nenvs: env.json\n", "grid.robot_speed[1]"),
        (f"grid: {{robot_speed: [0.5]}}\nset: {{max_time: {HUGE}}}\nenvs: env.json\n", "set.max_time"),
        (f"grid: {{n_max: [{HUGE}]}}\nenvs: env.json\n", "grid.n_max[0]"),
        (f"grid: {{robot_speed: [0.5]}}\ntrajectories: {HUGE}\nenvs: env.json\n", "trajectories"),
        (f"grid: {{robot_speed: [0.5]}}\nseed: -{HUGE}\nenvs: env.json\n", "seed"),
    ],
)
def test_sweep_config_400_digit_integers(text, field, tmp_path, capsys):
    sweep_refused(tmp_path, _sweep_config(tmp_path, text), capsys, f"field '{field}'")


def test_sweep_config_5000_digit_integer(tmp_path, capsys):
    config = _sweep_config(tmp_path, f"grid: {{robot_speed: [{'9' * 5000}]}}\nenvs: env.json\n")
    sweep_refused(tmp_path, config, capsys, "field 'grid.robot_speed[0]'", "finite")


def test_a_huge_integer_is_described_by_its_digits():
    from jaxplace.base.errors import Where
    from jaxplace.formats import jsonio

    with pytest.raises(InputError, match="float32's range.*an integer of about 401 digits"):
        jsonio.number(10**400, Where(field="x"))
    assert jsonio.describe(10**5000) == "an integer of about 5001 digits"


def _laughs(levels: int = 9) -> str:
    """A billion laughs: ``levels`` anchors, each a list of nine aliases of the last."""
    lines = ['l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"l{i}: &l{i} [{','.join([f'*l{i - 1}'] * 9)}]" for i in range(1, levels + 1)]
    return "\n".join(lines)


def _run_isolated(argvs: list, timeout: float = 60) -> tuple[list, list[str]]:
    """``main(argv)`` for each of ``argvs`` in one subprocess (``HANG_SCRIPT``): a hang
    fails the test instead of stalling the suite. Each case's exit status and seconds,
    and the lines of stderr."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.setdefault("JAX_PLATFORMS", "cpu")
    proc = subprocess.run(
        [sys.executable, "-c", HANG_SCRIPT, json.dumps(argvs)], capture_output=True, text=True, env=env, timeout=timeout
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1]), proc.stderr.splitlines()


def test_sweep_config_yaml_aliases_are_refused(tmp_path):
    """A billion laughs used to hang (its expansion written into an error message);
    aliases and anchors are refused as the parser meets them, naming the line."""
    bomb = _laughs()
    texts = {
        "grid": f"bombs:\n  {bomb.replace(chr(10), chr(10) + '  ')}\ngrid: {{robot_speed: *l9}}\nenvs: env.json\n",
        "top-level list": f"- {bomb.replace(chr(10), chr(10) + '  ')}\n- *l9\n",
        "anchor only": "grid: {robot_speed: &speeds [0.5, 1.0]}\nenvs: env.json\n",
    }
    warm = _sweep_config(tmp_path, "- 1\n", "warm.yaml")  # imports the sweep and YAML modules: not timed
    argvs = [["sweep", str(warm), "--out", str(tmp_path / "out"), "--quiet"]]
    for name, text in texts.items():
        config = _sweep_config(tmp_path, text, name.replace(" ", "_") + ".yaml")
        argvs.append(["sweep", str(config), "--out", str(tmp_path / "out"), "--quiet"])
    results, errors = _run_isolated(argvs)
    assert [rc for rc, _ in results] == [2, 2, 2, 2] and len(errors) == 4, errors
    argvs, results, errors = argvs[1:], results[1:], errors[1:]
    assert all(seconds < 0.5 for _, seconds in results), results
    for argv, line, err in zip(argvs, [2, 1, 1], errors):
        assert err.startswith(f"jaxplace: error: {argv[1]}: invalid YAML at line {line} ") and "not allowed" in err, err
    assert not (tmp_path / "out").exists()


def _grid(keys: list[str], n: int) -> str:
    return "grid:\n" + "".join(f"  {k}: [{', '.join(str(0.1 * (i + 1))[:4] for i in range(n))}]\n" for k in keys)


@pytest.mark.parametrize(
    "text, figure",
    [
        (_grid(["robot_speed"], 2) + "trajectories: 10000000\nenvs: env.json\n", "20,000,000"),
        # 100,000 combinations (the most a grid may have) of 540 trajectories (the default)
        (
            _grid(["robot_speed", "follow_distance", "eps_a", "alpha_t", "q_beta"], 10) + "envs: env.json\n",
            "54,000,000",
        ),
    ],
)
def test_sweep_of_too_many_simulations_is_refused_before_any_work(text, figure, tmp_path, capsys, monkeypatch):
    from jaxplace.evaluation.sweep import config as sweep_config
    from jaxplace.sim import settings as settings_mod

    def no_work(*a, **k):
        raise AssertionError("the sweep's combinations were checked although it is too large")

    monkeypatch.setattr(settings_mod, "protocol", no_work)
    t = time.perf_counter()
    line = sweep_refused(tmp_path, _sweep_config(tmp_path, text), capsys, "field 'trajectories'", figure)
    assert time.perf_counter() - t < 5
    assert f"at most {sweep_config.MAX_SIMULATIONS:,}" in line and "MAX_SIMULATIONS" in line


# --------------------------------------------------------------------------- homes


def flat_with_a_walled_in_cell():
    """The flat of ``tests.fixtures`` two columns wider, with one free cell walled in
    on its own at row 3, column 10 (a gap between furniture in a drawn floor plan)."""
    from dataclasses import replace

    from tests.fixtures import flat_env

    env = flat_env()
    free = np.zeros((8, 12), bool)
    free[:, :10] = env.free
    free[3, 10] = True
    return replace(env, free=free, name="flat_gap")


def test_tune_candidates_leave_out_a_walled_in_cell():
    """A free cell of its own is kept by the dominance rule (no cell of its component
    beats it) but no person walks there; ``tune`` stopped with a traceback on such a
    home ("candidate cells in more than one component") where ``evaluate`` works. The
    tuning candidates are those of the objects' component: the same as without the cell."""
    from dataclasses import replace

    from jaxplace.core.candidates import Pruning, prune
    from jaxplace.core.planner import default_model
    from jaxplace.evaluation import surrogate
    from jaxplace.sim.world import build_world, env_world, scene
    from tests.fixtures import WAYPOINTS, flat_env

    model = default_model()
    gap = replace(flat_with_a_walled_in_cell(), waypoints=WAYPOINTS[1])
    plain = replace(flat_env(), waypoints=WAYPOINTS[1])
    world, _ = build_world([plain, gap], shape=(8, 12))
    walled = 3 * 12 + 10
    assert walled in np.asarray(prune(scene(env_world(world, 1)), env_world(world, 1).fields, model,
                                      settings=Pruning(hull=False)).index)  # fmt: skip
    n = surrogate.candidate_count(world, model, [0, 1])
    (a, _), (b, info) = (surrogate.env_data(world, e, model, num_candidates=n, dims=4) for e in (0, 1))
    assert walled not in np.asarray(b.cand.index) and info.candidates > 0
    np.testing.assert_array_equal(np.asarray(a.cand.index), np.asarray(b.cand.index))
    np.testing.assert_array_equal(np.asarray(a.cand.inv_dist), np.asarray(b.cand.inv_dist))
    np.testing.assert_array_equal(np.asarray(a.embed), np.asarray(b.embed))


def test_tune_refuses_objects_in_two_components_in_one_line():
    from dataclasses import replace

    from jaxplace.core.planner import default_model
    from jaxplace.evaluation import surrogate
    from jaxplace.sim.world import build_world, env_world

    env = flat_with_a_walled_in_cell()
    env = replace(env, obj_cell=np.concatenate([env.obj_cell[:-1], [[3, 10]]]).astype(np.int32))
    world, _ = build_world([env])
    with pytest.raises(ValueError, match="more than one component"):
        surrogate.tuning_candidates(env_world(world, 0), default_model())


# --------------------------------------------------------------------------- encodings, duplicate keys

BOM = b"\xef\xbb\xbf"
NAMED = ENV | {"name": "flat", "objects": [o | {"name": o["class"]} for o in ENV["objects"]]}
LOG = "start,end,object\n0,10,bed\n12,15,cup\n30,40,table\n"


def test_a_byte_order_mark_is_read_by_every_text_reader(tmp_path, capsys):
    """Spreadsheets and Windows editors start UTF-8 files with a byte-order mark: the
    JSON, YAML and CSV readers read such a file as the same file without it."""
    from jaxplace.evaluation.sweep import config as sweep_config
    from jaxplace.formats import jsonio, tables

    sweep = (ROOT / "examples" / "sweep.yaml").read_bytes()
    for name, data, read in (
        ("env.json", json.dumps(ENV).encode(), jsonio.read_json),
        ("sweep.yaml", sweep, sweep_config.read_config),
        ("table.csv", LOG.encode(), tables.read_rows),
    ):
        plain, marked = tmp_path / name, tmp_path / f"bom_{name}"
        plain.write_bytes(data)
        marked.write_bytes(BOM + data)
        assert read(marked) == read(plain), name
    outs = []
    for prefix in (b"", BOM):
        env = _env_file(tmp_path, prefix + json.dumps(NAMED).encode(), f"env{len(prefix)}.json")
        log = _env_file(tmp_path, prefix + LOG.encode(), f"log{len(prefix)}.csv")
        out = tmp_path / f"traj{len(prefix)}.json"
        assert main(["convert-log", str(log), "--env", str(env), "--out", str(out)]) == 0, capsys.readouterr().err
        outs.append(json.loads(out.read_text())["trajectories"])
    assert outs[0] == outs[1]


def test_a_utf16_file_is_refused_naming_its_encoding(tmp_path, capsys):
    env = _env_file(tmp_path, json.dumps(ENV).encode("utf-16"))
    out = tmp_path / "traj.json"
    log = _env_file(tmp_path, LOG, "log.csv")
    assert main(["convert-log", str(log), "--env", str(env), "--out", str(out)]) == 2
    one_line_error(capsys, str(env), "UTF-16", "UTF-8")
    assert not out.exists()


DUPLICATES = {
    "a top-level key": ('{"resolution": 0.25, ' + json.dumps(ENV)[1:], '"resolution"'),
    "a key inside a list": (json.dumps(ENV).replace('"class": "bed"', '"class": "bed", "class": "cup"'), '"class"'),
}


@pytest.mark.parametrize("text,key", DUPLICATES.values(), ids=DUPLICATES.keys())
def test_a_json_key_given_twice_is_an_error(text, key, tmp_path, capsys):
    """JSON keeps the last of two equal keys without a word: a file edited by hand (two
    ``resolution`` lines) would run with one of them silently."""
    env = _env_file(tmp_path, text)
    log = _env_file(tmp_path, LOG, "log.csv")
    out = tmp_path / "traj.json"
    assert main(["convert-log", str(log), "--env", str(env), "--out", str(out)]) == 2
    one_line_error(capsys, str(env), key, "twice")
    assert not out.exists()


def test_a_yaml_key_given_twice_is_an_error(tmp_path, capsys):
    config = tmp_path / "sweep.yaml"
    config.write_text((ROOT / "examples" / "sweep.yaml").read_text() + "seed: 5\nseed: 6\n")
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--quiet"]) == 2
    one_line_error(capsys, str(config), "'seed'", "twice", "line")
    assert not out.exists()


# --------------------------------------------------------------------------- one run per output


def _stub_evaluate(monkeypatch, calls: list):
    from jaxplace.evaluation import pipeline

    def stub(*a, **k):
        calls.append(1)
        raise InputError("the stub ran", field="--out")

    monkeypatch.setattr(pipeline, "evaluate", stub)


def test_a_second_run_into_one_output_is_refused(tmp_path, capsys, monkeypatch):
    """``OUT.lock`` held by a live process (another run): refused in one line naming it,
    before any work, the lock left as it was."""
    from jaxplace.formats.files import lock_path

    calls = []
    _stub_evaluate(monkeypatch, calls)
    env = _env_file(tmp_path, json.dumps(ENV))
    out = tmp_path / "out"
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        import socket

        held = f"{other.pid} {socket.gethostname()} {time.time():.0f}\n"
        Path(lock_path(out)).write_text(held)
        assert main(["evaluate", "--envs", str(env), "--trajectories", "2", "--out", str(out), "--quiet"]) == 2
        one_line_error(capsys, lock_path(out), "another run", f"process {other.pid}", "--out")
        assert calls == [] and Path(lock_path(out)).read_text() == held and not out.exists()
    finally:
        other.kill()
        other.wait()


def test_the_lock_of_a_killed_run_is_taken_over_and_released(tmp_path, capsys, monkeypatch):
    import socket

    from jaxplace.formats.files import lock_path

    calls = []
    _stub_evaluate(monkeypatch, calls)
    env = _env_file(tmp_path, json.dumps(ENV))
    out = tmp_path / "out"
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # its process id now belongs to no process
    Path(lock_path(out)).write_text(f"{gone.pid} {socket.gethostname()} {time.time():.0f}\n")
    assert main(["evaluate", "--envs", str(env), "--trajectories", "2", "--out", str(out), "--quiet"]) == 2
    one_line_error(capsys, "the stub ran")
    assert calls == [1] and not Path(lock_path(out)).exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("out")] == []


# --------------------------------------------------------------------------- tune's size


TUNE_TOO_LARGE = {
    "a million homes": (["--homes", "1000000"], "--homes", "at most 10,000"),
    "homes past the memory": (["--homes", "5000"], "--homes", "of distance tables"),
    "1e11 steps": (["--steps", "100000000000"], "--steps", "at most 100,000"),
    "9 million held-out trajectories": (["--test-trajectories", "9000000"], "--test-trajectories", "of memory"),
}


@pytest.mark.parametrize("flags,field,words", TUNE_TOO_LARGE.values(), ids=TUNE_TOO_LARGE.keys())
def test_tune_too_large_is_refused_before_any_work(flags, field, words, tmp_path, capsys, monkeypatch):
    """``tune --homes 1000000`` (and the like) started generating homes and never
    answered; now it is refused within seconds, naming the flag, the figure and the limit."""
    from jaxplace.envs import generator

    monkeypatch.setattr("jaxplace.formats.memory.available_bytes", lambda: 8 * 1024**3)
    monkeypatch.setattr(generator, "generate_homes", lambda *a, **k: pytest.fail("homes were generated"))
    out = tmp_path / "tuned"
    t0 = time.perf_counter()
    assert main(["tune", *flags, "--out", str(out), "--quiet"]) == 2
    assert time.perf_counter() - t0 < 5
    one_line_error(capsys, f"field '{field}'", words)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_tune_on_a_home_of_two_free_cells():
    """A home with fewer candidate cells than the embedding's dimensions (2 cells, 4
    dimensions): ``tune`` stopped with a numpy broadcasting traceback; the embedding
    now has zeros in the coordinates it does not need, and keeps the distances."""
    from jaxplace.base.errors import Where
    from jaxplace.core.planner import default_model
    from jaxplace.evaluation import surrogate
    from jaxplace.formats.environment import parse_environment
    from jaxplace.sim.world import build_world

    tiny = {"name": "tiny", "resolution": 0.25, "map": ["####", "#..#", "####"],
            "objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [1, 2]}]}  # fmt: skip
    world, _ = build_world([parse_environment(tiny, Where(file="tiny.json"))])
    model = default_model()
    n = surrogate.candidate_count(world, model, [0])
    data, info = surrogate.env_data(world, 0, model, num_candidates=n, dims=4)
    assert info.candidates == 2 and data.embed.shape == (n, 4)
    e = np.asarray(data.embed)[:2]
    assert np.linalg.norm(e[0] - e[1]) == pytest.approx(0.25, rel=1e-5)
    pts = surrogate.mds(np.array([[0.0, 3.0], [3.0, 0.0]]), 8)
    assert pts.shape == (2, 8) and np.linalg.norm(pts[0] - pts[1]) == pytest.approx(3.0, rel=1e-6)


def _open_map(rows: int, cols: int) -> dict:
    """An environment of one open room, ``rows`` x ``cols`` free cells inside its wall."""
    grid = ["#" * (cols + 2)] + ["#" + "." * cols + "#" for _ in range(rows)] + ["#" * (cols + 2)]
    return {"resolution": 0.25, "map": grid,
            "objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [rows, cols]}]}  # fmt: skip


@pytest.mark.parametrize(
    "rows,free_gib,words",
    [(300, 64, ["90,000 free cells", "at most 65,536"]), (200, 4, ["40,000 free cells", "of distance tables"])],
    ids=["more free cells than the bound", "tables past the memory"],
)
def test_a_map_too_large_for_its_distance_tables_is_refused(rows, free_gib, words, tmp_path, capsys, no_simulation,
                                                            monkeypatch):  # fmt: skip
    """A 512 x 512 MovingAI map (235,900 free cells: 222 GB of all-pairs distances)
    made ``evaluate`` abort inside XLA (exit status 134); the tables are now sized
    before they are allocated."""
    monkeypatch.setattr("jaxplace.formats.memory.available_bytes", lambda: free_gib * 1024**3)
    env = _env_file(tmp_path, json.dumps(_open_map(rows, rows)), "big.json")
    out = tmp_path / "out"
    t0 = time.perf_counter()
    assert main(["evaluate", "--envs", str(env), "--trajectories", "2", "--quiet", "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 5
    one_line_error(capsys, str(env), "field 'map'", *words)
    assert not out.exists()
