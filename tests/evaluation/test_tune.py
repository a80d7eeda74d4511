"""Tuning (``jaxplace tune``): the parameter space, the objectives, the fit, and bad input.

* ``encode`` / ``decode`` keep every parameter in its valid range (reparametrisation,
  no clipping) and invert each other.
* The surrogate's streams see what the closed loop sees: the calls for help found in
  the person records are SPEC 10's (every arrival at a helpable object after the
  first); splitting the streams into parallel lanes changes no objective.
* The objectives' gradients are finite and equal central finite differences.
* The prediction objective recovers known likelihood exponents from observations
  whose next objects were drawn from the exact planner's belief with them.
* Bad input to ``tune`` and to ``--params`` is one line naming the file or flag and
  the field, exit status 2, nothing written.

The closed-loop cases run on the small world and protocol of ``tests/fixtures.py`` (shared
shapes).
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplace as jp
from jaxplace.cli import main
from jaxplace.cli import main as cli_main
from jaxplace.core.interaction import CLASS_INDEX
from jaxplace.core.params import Params, Temperatures
from jaxplace.core.planner import default_model
from jaxplace.evaluation import surrogate, tune
from jaxplace.evaluation.planning import plan_scenarios
from jaxplace.formats.environment import Environment
from jaxplace.formats.scenario import load_scenarios
from jaxplace.sim.settings import SimParams
from jaxplace.sim.world import build_world, scene
from tests.fixtures import PROTO, ROOT, envs_with_waypoints, make_traj

COLD = Temperatures(tau_w=1e-6, tau_u=1e-4, tau_away=1e-6, tau_v=1e-6)


# --------------------------------------------------------------------------- parameter space


def test_decode_keeps_every_parameter_in_range_and_inverts_encode():
    rng = np.random.default_rng(0)
    for _ in range(20):
        z = {k: jnp.float32(rng.normal(0, 4)) for k in tune.TUNED}
        v = tune.host_values(tune.decode(z))
        assert all(math.isfinite(x) for x in v.values())
        for k, how in tune.TUNED.items():
            assert v[k] >= 0 if how == "softplus" else v[k] > 0
        assert v["away_angle"] < math.pi
        back = tune.host_values(tune.decode(tune.encode(v)))
        for k in tune.TUNED:
            assert back[k] == pytest.approx(v[k], rel=1e-4, abs=1e-6)
    d = tune.default_values(0.25)
    assert tune.host_values(tune.decode(tune.encode(d))) == pytest.approx(d, rel=1e-6)
    assert d["eps_d"] == 0.25 and d["sig_k"] == 1.0  # SPEC's values


# --------------------------------------------------------------------------- streams and objectives


def room_env() -> Environment:
    free = np.zeros((12, 16), bool)
    free[1:11, 1:15] = True
    free[5, 4:11] = False  # a wall in the middle
    objs = [
        ("bed", (1, 1)),
        ("cup", (1, 14)),
        ("chair", (10, 1)),
        ("sofa", (10, 14)),
        ("table", (6, 7)),
        ("toilet", (3, 8)),
        ("laptop", (8, 12)),
    ]
    return Environment(
        free,
        0.25,
        np.array([c for _, c in objs], np.int32),
        np.array([CLASS_INDEX[n] for n, _ in objs], np.int32),
        name="room",
    )


@pytest.fixture(scope="module")
def small():
    """The corridor and the flat of ``tests/fixtures.py`` (trajectories on both) and a room
    (``room_env``, for the synthetic case), in one world (one compiled shape)."""
    envs = [*envs_with_waypoints(), room_env()]
    world, _ = build_world(envs)
    rows = [
        (0, [0, 2, 1, 3], [2.0, 3.3, 1.7, 2.55], [0.0, 0.8, 1.3, 1.1], None, (1, 21)),
        (0, [4, 1, 0, 3, 1], [1.5, 2.0, 2.0, 1.0, 3.0], [0.0, 1.0, 0.9, 1.2, 0.7], None, (1, 3)),
        (1, [0, 2, 3, 1], [2.0, 1.0, 2.5, 1.0], [0.0, 1.0, 0.7, 1.3], [-1, 0, -1, 1], (3, 3)),
        (1, [3, 1, 2, 0, 2], [1.0, 2.0, 1.2, 1.0, 2.0], [0.0, 0.9, 1.1, 1.0, 0.8], None, (6, 8)),
    ]
    traj = make_traj(rows)
    model = default_model()
    n_cand = surrogate.candidate_count(world, model, [0, 1, 2])
    ss = surrogate.build_streams(PROTO, world, model, traj, 0, [0, 1], num_candidates=n_cand, dims=4)
    inp = surrogate.inputs_of(ss, model)
    return world, traj, model, ss, inp


def test_streams_count_the_calls_of_the_closed_loop(small):
    """Every arrival at a helpable object after the first one is a call (SPEC 10; these
    trajectories end well within the horizon): the streams find exactly those."""
    world, traj, model, ss, _ = small
    order = np.argsort(np.asarray(traj.env), kind="stable")  # streams run environment by environment
    helpable = np.asarray(world.obj_help)
    expected = [int(sum(helpable[int(traj.env[i]), o] for o in traj.objects[i][1:] if o >= 0)) for i in order]
    assert sum(expected) > 0
    np.testing.assert_array_equal(ss.calls, expected)
    # one stream entry per planner update while the trajectory is active, each trajectory once
    n_updates = np.bincount(np.asarray(ss.stream.traj)[np.asarray(ss.stream.active)], minlength=len(order))
    assert np.all(n_updates > 0) and len(n_updates) == len(order)


@pytest.mark.parametrize("kind", surrogate.OBJECTIVES)
def test_objective_gradients_are_finite_and_equal_finite_differences(small, kind):
    *_, inp = small
    n_max = PROTO.static.n_max

    def f(z):
        return surrogate.objective(tune.decode(z), inp, kind=kind, n_max=n_max).loss

    vg = jax.jit(jax.value_and_grad(f))
    fj = jax.jit(f)
    z0 = tune.encode({**tune.default_values(0.25), "eps_d": 0.8, "alpha_t": 1.4})
    value, g = vg(z0)
    assert np.isfinite(float(value)) and all(np.isfinite(float(x)) for x in g.values())
    moving = 0
    for k in ("alpha_a", "alpha_t", "eps_t", "min_speed", "sig_k", "eps_d"):
        h = 1e-2
        up = {**z0, k: z0[k] + h}
        down = {**z0, k: z0[k] - h}
        fd = (float(fj(up)) - float(fj(down))) / (2 * h)
        assert float(g[k]) == pytest.approx(fd, rel=0.1, abs=5e-3), (kind, k, float(g[k]), fd)
        moving += abs(fd) > 5e-3
    assert moving >= 2
    if kind == "prediction":  # the weighting parameters do not act on the belief
        assert float(g["sig_k"]) == 0.0 and float(g["eps_d"]) == 0.0


def test_lanes_change_nothing_but_the_layout(small):
    """Trajectories split over parallel lanes give the same objectives (the soft robot
    restarts at every trajectory)."""
    world, traj, model, ss, inp = small
    two = surrogate.build_streams(
        PROTO, world, model, traj, 0, [0, 1], num_candidates=ss.data.embed.shape[1], dims=4, lanes=2
    )
    assert two.env_index == (0, 0, 1, 1) and np.asarray(two.stream.active).sum() == np.asarray(ss.stream.active).sum()
    values = tune.decode(tune.encode(tune.default_values()))
    a = surrogate.objective_jit(values, inp, kind="assistance", n_max=PROTO.static.n_max)
    b = surrogate.objective_jit(values, surrogate.inputs_of(two, model), kind="assistance", n_max=PROTO.static.n_max)
    for x, y in zip(a, b):
        assert float(y) == pytest.approx(float(x), rel=2e-5)


def test_objective_compiles_once(small):
    *_, inp = small
    z = tune.encode(tune.default_values())
    surrogate.objective_jit(tune.decode(z), inp, kind="assistance", n_max=PROTO.static.n_max)
    size = surrogate.objective_jit._cache_size()
    z2 = {k: v + 0.1 for k, v in z.items()}
    surrogate.objective_jit(tune.decode(z2), inp, kind="assistance", n_max=PROTO.static.n_max)
    assert surrogate.objective_jit._cache_size() == size


# --------------------------------------------------------------------------- recovering known exponents


TRUE = {"alpha_a": 1.6, "alpha_t": 0.6}
#: Recovery tolerance of each exponent (absolute), for 3000 observations.
TOLERANCE = 0.15


def synthetic_inputs(world, e: int, model, sizes: tuple[int, ...], seed: int):
    """Observations in environment ``e`` (one set per size), each with its next object
    drawn from the exact planner's bel^1 under the true exponents."""
    n = sum(sizes)
    rng = np.random.default_rng(seed)
    we = jax.tree_util.tree_map(lambda x: x[e], world)
    free = np.argwhere(np.asarray(we.free))
    k = int(np.asarray(we.obj_valid).sum())
    cells = free[rng.integers(len(free), size=n)]
    obs = jp.Observation(
        jnp.asarray(cells, jnp.int32),
        jnp.asarray(rng.uniform(-math.pi, math.pi, n), jnp.float32),
        jnp.asarray(rng.uniform(0.3, 1.5, n), jnp.float32),
        jnp.asarray(rng.integers(k, size=n), jnp.int32),
        jnp.full((n,), -1, jnp.int32),
        jnp.full((n, 2), -1, jnp.int32),
    )
    truth = Params(alpha_a=TRUE["alpha_a"], alpha_t=TRUE["alpha_t"]).as_arrays()
    bel = np.asarray(jax.jit(jp.plan_states)(truth, scene(we), we.fields, model, obs).belief[:, 0], np.float64)
    nxt = np.array([rng.choice(bel.shape[1], p=b / b.sum()) for b in bel], np.int32)
    n_max = PROTO.static.n_max
    next_obj = np.full((n, n_max), -1, np.int32)
    next_obj[:, 0] = nxt
    data, _ = surrogate.env_data(world, e, model, num_candidates=surrogate.candidate_count(world, model, [e]), dims=2)
    minus = jnp.full((n,), -1, jnp.int32)
    stream = surrogate.Stream(
        obs, jnp.ones((n,), bool), jnp.zeros((n,), bool), minus, minus, minus, jnp.asarray(next_obj), minus + 1
    )
    out, start = [], 0
    for size in sizes:
        part = jax.tree_util.tree_map(lambda x, a=start, b=start + size: jnp.asarray(x)[a:b][None], stream)
        start += size
        out.append(
            surrogate.Inputs(
                jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], data),
                part,
                model,
                COLD.as_arrays(),
                surrogate.AssistanceSettings().as_arrays(),
                Params().as_arrays(),
                SimParams().as_arrays(),
                jnp.ones((1,), bool),
            )
        )
    return out


def test_prediction_objective_recovers_known_exponents(small):
    world = small[0]
    rng = np.random.default_rng(1)
    model = jp.make_model(rng.dirichlet(np.ones(17) * 0.5, size=17))
    train, val = synthetic_inputs(world, 2, model, (3000, 500), 2)
    n_max = PROTO.static.n_max
    fixed = {k: jnp.float32(v) for k, v in tune.default_values(0.25).items()}

    def loss(z, inp):
        values = {**fixed, "alpha_a": jax.nn.softplus(z["a"]), "alpha_t": jax.nn.softplus(z["t"])}
        return surrogate.objective(values, inp, kind="prediction", n_max=n_max).loss

    z0 = {"a": jnp.float32(math.log(math.e - 1)), "t": jnp.float32(math.log(math.e - 1))}  # both exponents 1
    res = tune.fit(loss, train, val, z0, tune.FitSettings(steps=100, learning_rate=0.1, eval_every=10, patience=100))
    got = {"alpha_a": float(jax.nn.softplus(res.best["a"])), "alpha_t": float(jax.nn.softplus(res.best["t"]))}
    for k in TRUE:
        assert got[k] == pytest.approx(TRUE[k], abs=TOLERANCE), got
    assert res.history.validation[-1] < res.history.validation[0]


# --------------------------------------------------------------------------- --params


SCENARIO = {
    "resolution": 0.25,
    "map": ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"],
    "objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [3, 7]}, {"class": "table", "cell": [1, 7]}],
    "human": {"cell": [3, 4], "theta": 0.3, "speed": 0.5},
    "params": {"n_max": 3},
}


def test_a_params_file_applies_unless_a_scenario_sets_its_own(tmp_path):
    pf = tmp_path / "params.json"
    pf.write_text(json.dumps({"alpha_a": 3.0, "eps_t": 0.5, "sig_k": 0.5}))
    sc = tmp_path / "s.json"
    own = {**SCENARIO, "params": {"alpha_a": 1.0, "n_max": 3}}
    sc.write_text(json.dumps({"scenarios": [SCENARIO, own]}))
    from jaxplace.formats.scenario import load_params_file

    values = load_params_file(pf)
    a, b = load_scenarios(sc, values)
    assert a.params.alpha_a == 3.0 and a.params.eps_t == 0.5 and a.params.sig_k == 0.5
    assert b.params.alpha_a == 1.0 and b.params.eps_t == 0.5  # its own key wins, the file fills the rest
    ref = tmp_path / "r.json"
    ref.write_text(json.dumps({**SCENARIO, "params": {"alpha_a": 3.0, "eps_t": 0.5, "sig_k": 0.5, "n_max": 3}}))
    assert plan_scenarios([a]) == plan_scenarios(load_scenarios(ref))


def test_plan_with_params_file_end_to_end(tmp_path, capsys):
    pf = tmp_path / "params.json"
    pf.write_text(json.dumps({"alpha_t": 2.0}))
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps(SCENARIO))
    assert main(["plan", str(sc), "--params", str(pf)]) == 0
    with_file = json.loads(capsys.readouterr().out)
    assert main(["plan", str(sc)]) == 0
    without = json.loads(capsys.readouterr().out)
    assert with_file["results"][0]["valid"] and with_file["results"][0]["belief"] != without["results"][0]["belief"]


BAD_PARAMS = {
    "unknown key": ({"alpha_a": 1.0, "warp": 2.0}, "warp"),
    "negative": ({"eps_a": -0.1}, "eps_a"),
    "non-finite": ('__RAW__{"alpha_t": Infinity}', "alpha_t"),
    "huge": ('__RAW__{"eps_d": 1e999}', "eps_d"),
    "not a number": ({"sig_k": "high"}, "sig_k"),
}


def _write_params(path, obj):
    path.write_text(obj[len("__RAW__") :] if isinstance(obj, str) else json.dumps(obj))
    return path


@pytest.mark.parametrize("case", sorted(BAD_PARAMS))
def test_bad_params_file_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    obj, field = BAD_PARAMS[case]
    pf = _write_params(tmp_path / "bad_params.json", obj)
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps(SCENARIO))
    out = tmp_path / "plan.json"
    assert main(["plan", str(sc), "--params", str(pf), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(pf) in err and f"'{field}'" in err, err
    assert not out.exists()
    out_dir = tmp_path / "ev"
    rc = cli_main(["evaluate", "--params", str(pf), "--envs", "home_0,home_1", "--out", str(out_dir), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and str(pf) in err and f"'{field}'" in err, err
    assert not out_dir.exists()


# --------------------------------------------------------------------------- bad input to tune


BAD_TUNE = {
    "unknown objective": (["--objective", "speed"], "--objective"),
    "one environment: an empty split": (["--envs", "home_0"], "--envs"),
    "fewer trajectories than environments": (
        ["--envs", "home_0,home_1,home_2", "--trajectories", "2"],
        "--trajectories",
    ),
    "held-out homes tuned on": (["--envs", "home_0,home_1", "--test-envs", "home_1"], "--test-envs"),
    "every built-in home tuned on": (["--envs", ",".join(f"home_{i}" for i in range(8))], "--test-envs"),
    "zero steps": (["--steps", "0"], "--steps"),
    "unknown dynamics": (["--dynamics", "hover"], "--dynamics"),
    "negative travel weight": (["--travel-weight", "-1"], "--travel-weight"),
    "no such environment": (["--envs", "nowhere.json,home_0"], "--envs"),
    "real on two homes": (["--trajectories", "real", "--envs", "home_0,home_1"], "--envs"),
    "an object-level model on generated homes": (["--next", "decision"], "--next"),
    "an unknown next-object method": (["--next", "oracle"], "--next"),
    "training days of generated homes": (["--train-days", "2"], "--train-days"),
    "no training days": (["--trajectories", "real", "--train-days", "0"], "--train-days"),
    "best of the methods cannot resume": (["--trajectories", "real", "--next", "best", "--resume"], "--resume"),
}


@pytest.mark.parametrize("homes", [2, 3])
def test_generated_homes_cover_every_class_for_any_count(homes):
    """As few as 2 generated homes (the fewest tuning splits) still hold every class."""
    from jaxplace.core.interaction import CLASSES

    made = tune.generated_homes(0, homes)
    assert len(made) == homes and len({e.name for e, _ in made}) == homes
    classes = {CLASSES[int(c)] for e, _ in made for c in e.obj_class}
    assert classes == set(CLASSES)


@pytest.mark.parametrize("case", sorted(BAD_TUNE))
def test_bad_tune_input_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    flags, field = BAD_TUNE[case]
    out = tmp_path / "tuned"
    rc = main(["tune", *flags, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and field in err, err
    assert not out.exists()


def test_tune_trajectory_file_names_the_file(tmp_path, capsys):
    f = tmp_path / "recorded.json"
    f.write_text("{}")
    out = tmp_path / "tuned"
    assert main(["tune", "--envs", "home_0,home_1", "--trajectories", str(f), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(f) in err, err
    assert not out.exists()
    assert main(["tune", "--trajectories", str(f), "--out", str(out), "--quiet"]) == 2  # no --envs
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--envs" in err, err
    assert not out.exists()


def test_tune_on_a_users_recorded_home(tmp_path, capsys):
    """A user's own flat and object-use log (``examples/own_home``): the log's first days
    tune (split in time), its last day is the held-out Table I."""
    from pathlib import Path

    home = ROOT / "examples" / "own_home"
    train, test = tmp_path / "flat.train.json", tmp_path / "flat.test.json"
    log = str(home / "log.csv")
    env = str(home / "home.json")
    split = ["--out", str(tmp_path / "flat.json"), "--split-at", "2024-03-08", "--quiet"]
    assert main(["convert-log", log, "--env", env, *split]) == 0, capsys.readouterr().err
    out = tmp_path / "tuned"
    flags = ["--envs", env, "--trajectories", str(train), "--test-trajectories", str(test)]
    assert main(["tune", *flags, "--steps", "2", "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    n_train = len(json.loads(train.read_text())["trajectories"])
    sp = report["splits"]
    assert sp["train"]["trajectories"] + sp["validation"]["trajectories"] == n_train
    assert sp["validation"]["trajectories"] == max(1, n_train // 3)
    assert "start time" in sp["validation"]["description"]
    assert report["test"]["trajectories"] == len(json.loads(test.read_text())["trajectories"])
    assert report["test"]["environments"] == [json.loads(Path(env).read_text())["name"]]
    assert set(json.loads((out / "params.json").read_text())) == set(tune.TUNED)


# --------------------------------------------------------------------------- checkpoint and resume

#: A subprocess that runs ``jaxplace tune`` and SIGKILLs itself right after the first
#: checkpoint is on disk (mid-fit: the kill a time limit gives, at a known step).
KILLED_AFTER_CHECKPOINT = """
import os, signal, sys
from jaxplace.formats import files
real = files.write_file
def write_file(path, data, **kw):
    real(path, data, **kw)
    if str(path).endswith(".checkpoint.npz"):
        os.kill(os.getpid(), signal.SIGKILL)
files.write_file = write_file
from jaxplace.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_killed_tune_resumes_to_the_result_of_a_run_never_stopped(tmp_path, capsys):
    """SIGKILL after the first checkpoint (step 5 of 12), ``--resume``: the same
    ``params.json`` and ``history.csv`` as an uninterrupted run, and no checkpoint left.
    Without ``--resume`` the checkpoint is not overwritten; a checkpoint of other settings
    is refused."""
    import os
    import subprocess
    import sys
    from dataclasses import replace

    from tests.fixtures import WAYPOINTS, flat_env, write_env, write_envs

    folder = write_envs(tmp_path / "envs")
    envs = f"{folder / 'a_corridor.json'},{folder / 'b_flat.json'}"
    held_out = folder / "c_flat.json"  # the flat under another name: a held-out home of the same shapes
    write_env(held_out, replace(flat_env(), name="flat_held_out"), WAYPOINTS[1])
    flags = ["--envs", envs, "--test-envs", str(held_out), "--trajectories", "6", "--test-trajectories", "4"]
    flags += ["--steps", "12", "--seed", "1", "--quiet"]
    out = tmp_path / "resumed"
    environ = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    cmd = [sys.executable, "-c", KILLED_AFTER_CHECKPOINT, "tune", *flags, "--out", str(out)]
    r = subprocess.run(cmd, env=environ, capture_output=True, text=True, timeout=600)
    ckpt = tmp_path / "resumed.checkpoint.npz"
    assert r.returncode == -9 and ckpt.is_file() and not out.exists(), r.stderr
    state = tune.checkpoint.from_bytes(ckpt.read_bytes(), tune.checkpoint.fingerprint(_config(flags)), str(ckpt))
    assert state.step == 5 and state.history.step == list(range(6))

    assert main(["tune", *flags, "--out", str(out)]) == 2  # the checkpoint is not overwritten
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and str(ckpt) in err and "--resume" in err, err
    other = [f if f != "12" else "13" for f in flags]
    assert main(["tune", *other, "--out", str(out), "--resume"]) == 2
    assert "other settings" in capsys.readouterr().err and ckpt.is_file()

    assert main(["tune", *flags, "--out", str(out), "--resume"]) == 0, capsys.readouterr().err
    assert not ckpt.exists()
    never = tmp_path / "never"
    assert main(["tune", *flags, "--out", str(never)]) == 0, capsys.readouterr().err
    assert not (tmp_path / "never.checkpoint.npz").exists()
    for name in ("params.json", "history.csv"):
        assert (out / name).read_bytes() == (never / name).read_bytes(), name
    assert (never / "history.csv").read_text().count("\n") == 1 + 13


def _config(flags):
    """The ``TuneConfig`` the command line makes of ``tune FLAGS``."""
    from jaxplace.cli import build_parser
    from jaxplace.cli.tune import config_of

    return config_of(build_parser().parse_args(["tune", *flags]))


def test_next_best_keeps_the_method_with_the_lowest_exact_validation_objective(monkeypatch):
    """``--next best``: of the fits, the one whose exact validation time until
    assistance plus travel_weight x travel is lowest; the record says which and why."""
    from types import SimpleNamespace

    from jaxplace.evaluation.tune import run

    config = tune.TuneConfig(trajectories="real", next="best")
    fake = {"none": (4.4, 20.0), "counted": (4.2, 60.0), "predicted": (4.3, 40.0), "decision": (3.9, 21.0)}
    data = SimpleNamespace(
        setup=SimpleNamespace(model=SimpleNamespace(_replace=lambda **k: k["next"]), protocol=None, world=None),
        validation=SimpleNamespace(trajectories=None),
        dynamics=None,
    )
    fits = {m: SimpleNamespace(best={**tune.encode(tune.default_values(0.25)), "tag": m}) for m in fake}
    seen = []

    def exact_metrics(values, protocol, world, model, trajectories, seed, **kw):
        seen.append(model)
        return "result"

    order = iter(fake)
    monkeypatch.setattr(run, "exact_metrics", exact_metrics)
    monkeypatch.setattr(run, "mean_metrics", lambda r: dict(zip(("time_to_assist_s", "distance_travelled_m"), fake[next(order)])))
    monkeypatch.setattr(run, "with_next", lambda values, z, model: values if model is None else {**values, "next": model})
    models = {"none": None, "counted": "counted model", "predicted": "predicted model", "decision": "counted model"}
    chosen, why = run.choose_method(config._replace(surrogate=config.surrogate._replace(travel_weight=0.01)), data, fits, models, lambda m: None)
    assert chosen == "decision" and why["chosen"] == "decision"
    assert seen[1:] == ["counted model", "predicted model", "counted model"]  # each method's own model
    assert why["validation"]["counted"]["objective"] == pytest.approx(4.2 + 0.6)
    assert "lowest exact validation objective" in why["why"]
    heavy = config._replace(surrogate=config.surrogate._replace(travel_weight=1.0))
    order = iter(fake)
    assert run.choose_method(heavy, data, fits, models, lambda m: None)[0] == "none"  # 24.4 < 24.9 < 44.3 < 64.2
    assert list(run.BEST_OF) == list(fake)
