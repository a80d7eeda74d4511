"""Data parallelism (``jaxplace.base.devices``): the batch axis sharded over several local
devices, and a run split over several processes, give exactly the results of one
device and one process.

The CPU is split into 4 host devices (``--xla_force_host_platform_device_count``),
which must happen before JAX starts, so every run here is a subprocess; the runs a test
compares share one where they can (`commands`), so that what they have in common
compiles once.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.fixtures import ROOT, write_envs

ARGS = ["--trajectories", "7", "--seed", "2", "--set", "max_time=60", "--chunk", "4", "--quiet"]


def env(devices: int = 4, **extra) -> dict:
    e = dict(os.environ)
    e["XLA_FLAGS"] = (
        f"{e.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}".strip()
    )  # the run's flags (conftest.py) kept
    e["JAX_PLATFORMS"] = "cpu"
    e["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), e.get("PYTHONPATH", "")) if p)
    e.update(extra)
    return e


def evaluate(envs: Path, out: Path, *flags, environ=None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "jaxplace.cli", "evaluate", "--envs", str(envs), "--out", str(out), *ARGS, *flags]
    return subprocess.run(cmd, env=environ or env(), capture_output=True, text=True, timeout=600)


def commands(runs: list[list[str]]) -> subprocess.CompletedProcess:
    """Several ``jaxplace`` commands, one after another, in one interpreter on the 4
    host devices (``jaxplace.cli.main``, as the command line runs them): the programs
    they share compile once. ``exits``: the commands' exit statuses."""
    script = (
        "import sys, json\n"
        "from jaxplace.cli import main\n"
        f"for argv in json.loads({json.dumps(runs)!r}):\n"
        "    print('exit', main(argv), flush=True)\n"
    )
    return subprocess.run([sys.executable, "-c", script], env=env(), capture_output=True, text=True, timeout=600)


def exits(r: subprocess.CompletedProcess) -> list[str]:
    return [line.split()[1] for line in r.stdout.splitlines() if line.startswith("exit ")]


@pytest.fixture(scope="module")
def envs(tmp_path_factory) -> Path:
    return write_envs(tmp_path_factory.mktemp("envs"))


@pytest.fixture(scope="module")
def evaluations(envs, tmp_path_factory) -> dict[str, Path]:
    """The evaluation on 1 device and on 3 of the 4 (one interpreter)."""
    folder = tmp_path_factory.mktemp("evaluations")
    outs = {d: folder / f"d{d}" for d in ("1", "3")}
    runs = [["evaluate", "--envs", str(envs), "--out", str(o), *ARGS, "--devices", d] for d, o in outs.items()]
    r = commands(runs)
    assert r.returncode == 0 and exits(r) == ["0", "0"], r.stderr
    return outs


@pytest.fixture(scope="module")
def one_device(evaluations) -> Path:
    return evaluations["1"]


def test_sharded_evaluation_equals_one_device(evaluations, one_device):
    """3 devices for 7 trajectories (a batch that does not divide: padded, unpadded)."""
    out = evaluations["3"]
    for name in ("per_trajectory.csv", "table1.csv"):
        assert (out / name).read_text() == (one_device / name).read_text()
    record = json.loads((out / "table1.json").read_text())
    assert len(record["devices"]) == 3 and record["processes"] == 1
    assert len(json.loads((one_device / "table1.json").read_text())["devices"]) == 1


def test_sharded_sweep_equals_one_device(envs, tmp_path):
    """A sweep of two dynamic combinations, 7 trajectories on 1 and on 3 of 4 devices
    in one process: the same results.csv."""
    config = tmp_path / "sweep.json"
    config.write_text(
        json.dumps(
            {
                "grid": {"robot_speed": [0.5, 0.8]},
                "set": {"max_time": 60},
                "trajectories": 7,
                "seed": 2,
                "envs": str(envs),
            }
        )
    )
    r = commands([["sweep", str(config), "--out", str(tmp_path / f"d{d}"), "--devices", d, "--quiet"] for d in "13"])
    assert r.returncode == 0 and exits(r) == ["0", "0"], r.stderr
    one, three = (tmp_path / "d1" / "results.csv").read_text(), (tmp_path / "d3" / "results.csv").read_text()
    assert one == three and one.count("\n") == 1 + 2 * 6
    assert len(json.loads((tmp_path / "d3" / "results.json").read_text())["devices"]) == 3


def test_too_many_devices_is_an_input_error(envs, tmp_path):
    r = evaluate(envs, tmp_path / "out", "--devices", "9")
    assert r.returncode == 2 and "--devices" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_on_loopback_merge_to_the_one_process_output(envs, one_device, tmp_path):
    out = tmp_path / "out"
    port = free_port()
    procs = []
    for i in (1, 0):
        environ = env(1, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2", JAX_PROCESS_ID=str(i))
        cmd = [sys.executable, "-m", "jaxplace.cli", "evaluate", "--envs", str(envs), "--out", str(out), *ARGS]
        procs.append(subprocess.Popen(cmd, env=environ, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    for name in ("per_trajectory.csv", "table1.csv"):
        assert (out / name).read_text() == (one_device / name).read_text()
    assert json.loads((out / "table1.json").read_text())["processes"] == 2
    assert not Path(f"{out}.shards").exists()


def test_process_slices_cover_every_item_once():
    from jaxplace.base.devices import Processes, process_slice

    for n in (0, 1, 7, 8, 100):
        for count in (1, 2, 3, 8):
            parts = [process_slice(n, Processes(i, count)) for i in range(count)]
            covered = [i for p in parts for i in range(n)[p]]
            assert covered == list(range(n))
            sizes = [p.stop - p.start for p in parts]
            assert max(sizes) - min(sizes) <= 1


def test_sharded_plans_equal_one_device(tmp_path):
    """7 scenarios on 3 distinct maps over 3 devices (neither batch divides: padded,
    unpadded), against one device: the same results, in input order."""
    rows = ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"]
    maps = [rows, rows[:2] + ["#..#....#"] + rows[3:], [r.replace("##.##", "#...#") for r in rows]]
    objects = [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [3, 7]}, {"class": "table", "cell": [1, 7]}]
    scenarios = [
        {
            "resolution": 0.25,
            "map": maps[i % 3],
            "objects": objects,
            "human": {
                "cell": [1 + 2 * (i % 2), 2 + i % 5],
                "theta": 0.4 * i - 1.0,
                "speed": 0.1 * i,
                "last_object": i % 3,
            },
            "params": {"n_max": 3},
        }
        for i in range(7)
    ]
    f = tmp_path / "scenarios.json"
    f.write_text(json.dumps({"scenarios": scenarios}))
    one, three, five = tmp_path / "one.json", tmp_path / "three.json", tmp_path / "five.json"
    r = commands(
        [["plan", str(f), "--out", str(out), "--devices", n] for out, n in ((one, "1"), (three, "3"), (five, "5"))]
    )
    assert r.returncode == 0 and exits(r) == ["0", "0", "2"], r.stderr
    a, b = json.loads(one.read_text()), json.loads(three.read_text())
    assert len(a["devices"]) == 1 and len(b["devices"]) == 3
    assert a["results"] == b["results"]
    assert [r["valid"] for r in a["results"]] == [True] * 7
    assert "--devices" in r.stderr and not five.exists()


TUNE_SCRIPT = r"""
import json
import jax, numpy as np
from tests.fixtures import PROTO, envs_with_waypoints, make_traj
from jaxplace.base import devices
from jaxplace.evaluation import surrogate, tune
from jaxplace.core.planner import default_model
from jaxplace.sim.world import build_world

world, _ = build_world(envs_with_waypoints())
traj = make_traj([
    (0, [0, 2, 1, 3], [2.0, 3.3, 1.7, 2.55], [0.0, 0.8, 1.3, 1.1], None, (1, 21)),
    (0, [4, 1, 0, 3, 1], [1.5, 2.0, 2.0, 1.0, 3.0], [0.0, 1.0, 0.9, 1.2, 0.7], None, (1, 3)),
    (1, [0, 2, 3, 1], [2.0, 1.0, 2.5, 1.0], [0.0, 1.0, 0.7, 1.3], [-1, 0, -1, 1], (3, 3)),
    (1, [3, 1, 2, 0, 2], [1.0, 2.0, 1.2, 1.0, 2.0], [0.0, 0.9, 1.1, 1.0, 0.8], None, (6, 8)),
])
model = default_model()
n_cand = surrogate.candidate_count(world, model, [0, 1])
kind, n_max = "assistance", PROTO.static.n_max
loss = lambda z, i: surrogate.objective(tune.decode(z), i, kind=kind, n_max=n_max).loss
z0 = tune.encode({**tune.default_values(0.25), "eps_d": 0.8})
out = {}
for n in (1, 3):
    mesh = devices.local_mesh(n)
    ss = surrogate.build_streams(PROTO, world, model, traj, 0, [0, 1], num_candidates=n_cand, dims=4, lanes=1,
                                 lane_multiple=n)
    inp = surrogate.inputs_of(ss, model)
    if n > 1:
        inp = inp._replace(data=devices.shard(inp.data, mesh), stream=devices.shard(inp.stream, mesh))
    value, grad = jax.jit(jax.value_and_grad(loss))(z0, inp)
    res = tune.fit(loss, inp, inp, z0, tune.FitSettings(steps=3, eval_every=1, patience=5))
    out[n] = {
        "lanes": len(ss.env_index),
        "sharding": str(inp.stream.active.sharding),
        "loss": float(value),
        "grad": {k: float(v) for k, v in grad.items()},
        "train": [float(x) for x in res.history.train],
        "best": tune.host_values(tune.decode(res.best)),
    }
print(json.dumps(out))
"""


def test_sharded_tuning_equals_one_device():
    """Data-parallel gradients: the lanes sharded over 3 devices (2 lanes padded with an
    empty one) give the one-device loss, gradient and 3 Adam steps, to float32
    rounding (the sums over lanes are reduced across devices in another order). Both
    in one interpreter (the repository on PYTHONPATH: the script imports tests.fixtures)."""
    r = subprocess.run([sys.executable, "-c", TUNE_SCRIPT], env=env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    one, three = out["1"], out["3"]
    assert one["lanes"] == 2 and three["lanes"] == 3
    assert one["loss"] == pytest.approx(three["loss"], rel=1e-6)
    for k, g in one["grad"].items():
        assert three["grad"][k] == pytest.approx(g, rel=1e-4, abs=1e-7), k
    np.testing.assert_allclose(three["train"], one["train"], rtol=1e-5)
    for k, v in one["best"].items():
        assert three["best"][k] == pytest.approx(v, rel=1e-4), k
