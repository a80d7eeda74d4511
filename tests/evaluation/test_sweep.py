"""``jaxplace sweep``: the grid runs as one vmapped program per group and equals each
combination run alone; a sweep killed midway and rerun gives exactly the rows of an
uninterrupted one; bad configs and foreign folders are refused before anything is
written.

Runs on the two small environments of ``tests/fixtures.py`` (written to files) with
``max_time = 60`` and 4 trajectories; every sweep here has the same shapes, so the
grid program compiles once for the module.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from jaxplace import cli
from jaxplace.evaluation import pipeline, sweep
from jaxplace.sim import settings as settings_mod
from jaxplace.sim.driver import simulate
from jaxplace.sim.metrics import METRICS
from jaxplace.sim.settings import SETTINGS
from tests.fixtures import ROOT, read_csv, write_envs

APPROACHES = ["jaxplace", "follower", "oracle"]
# robot_speed, follow_distance (simulation) and eps_a (planner) are dynamic: one program;
# follow_distance 1.0 needs more iterations of the Follower's walk than 0.5 (the grid's
# loops are sized for the largest). speed_mean changes the sampled trajectories: two
# groups of the same static shapes, still one compilation.
CONFIG_YAML = """\
grid:
  robot_speed: [0.5, 1.0]
  follow_distance: [0.5, 1.0]
  eps_a: [0.05, 3e-1]     # YAML 1.1 would read 3e-1 as a string
  speed_mean: [0.8, 1.2]
set: {max_time: 60}
trajectories: 4
seed: 3
envs: envs
approaches: [jaxplace, follower, oracle]
"""
CHUNK = ["--chunk", "8"]  # 2 combinations x 4 trajectories per call: 4 calls per group
N_COMB = 16


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    write_envs(d / "envs")
    (d / "sweep.yaml").write_text(CONFIG_YAML)
    return d


WATCHER = """
import os, signal, sys, time
path, pid, lines = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
deadline = time.monotonic() + 600
while time.monotonic() < deadline:
    try:
        with open(path, "rb") as f:
            if f.read().count(b"\\n") > lines:
                break
    except FileNotFoundError:
        pass
    time.sleep(0.002)
os.kill(pid, signal.SIGKILL)
"""


class Killed:
    """A sweep started as a subprocess and killed with SIGKILL as soon as the rows of
    its first combination are in ``results.csv`` (it runs while the in-process sweep
    compiles, so the two compilations overlap). The watcher is a process of its own,
    not a thread of this one, so that its reaction does not wait for this process's
    interpreter lock while it compiles and traces."""

    def __init__(self, base: Path):
        self.out = base / "killed"
        self.csv = self.out / "results.csv"
        env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
        cmd = [sys.executable, "-m", "jaxplace.cli", "sweep", str(base / "sweep.yaml"), "--out", str(self.out)]
        self.proc = subprocess.Popen(
            [*cmd, *CHUNK, "--quiet"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        watch = [sys.executable, "-c", WATCHER, str(self.csv), str(self.proc.pid), str(len(APPROACHES))]
        self.watcher = subprocess.Popen(watch)

    def join(self) -> int:
        self.watcher.wait(timeout=600)
        return self.proc.wait(timeout=600)


@pytest.fixture(scope="module")
def killed(base):
    k = Killed(base)
    yield k
    for p in (k.watcher, k.proc):
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def swept(base, killed):
    """The uninterrupted sweep, through the ``jaxplace`` command line."""
    out = base / "full"
    before = sweep.simulate_grid._cache_size()
    assert cli.main(["sweep", str(base / "sweep.yaml"), "--out", str(out), *CHUNK, "--quiet"]) == 0
    return out, sweep.simulate_grid._cache_size() - before


def test_outputs(swept):
    out, _ = swept
    rows = read_csv(out / "results.csv")
    keys = ["robot_speed", "follow_distance", "eps_a", "speed_mean"]
    assert list(rows[0]) == sweep.csv_header(keys)
    assert len(rows) == N_COMB * len(APPROACHES)
    combos = {tuple(r[k] for k in keys) for r in rows}
    assert combos == {
        (a, f, b, c) for a in ("0.5", "1.0") for f in ("0.5", "1.0") for b in ("0.05", "0.3") for c in ("0.8", "1.2")
    }
    assert all(r["n"] == "4" for r in rows)
    record = json.loads((out / "results.json").read_text())
    assert record["seed"] == 3 and record["config"]["trajectories"] == 4
    assert record["kinds"] == dict(zip(keys, ["dynamic", "dynamic", "dynamic", "host"]))
    assert len(record["combinations"]) == N_COMB and len(record["results"]) == len(rows)
    for c in record["combinations"]:
        assert set(c["settings"]) == set(SETTINGS) and c["settings"]["max_time"] == 60.0
        assert all(c["settings"][k] == v for k, v in c["swept"].items())
    for m in METRICS:
        assert (out / f"{m}.png").stat().st_size > 1000


def test_one_compilation_for_groups_of_the_same_static_settings(swept):
    _, compiled = swept
    assert compiled == 1  # two sampling groups, one static configuration


def test_grid_equals_each_combination_alone(base, swept):
    """Every row equals the evaluation of its combination alone (``driver.simulate``
    with that combination's settings and its group's trajectories)."""
    out, _ = swept
    cfg = sweep.load_config(base / "sweep.yaml")
    rows = read_csv(out / "results.csv")
    setups = {}
    for combo in sweep.combinations(cfg.grid):
        proto = settings_mod.protocol({**cfg.fixed, **combo})
        key = combo["speed_mean"]
        if key not in setups:
            setups[key] = pipeline.setup(list(zip(cfg.envs, cfg.labels)), 4, 3, protocol=proto)
        su = setups[key]
        res = simulate(proto, su.world, su.trajectories, cfg.approaches, su.model, seed=3)
        alone = sweep.summary_rows(combo, cfg.approaches, {m: getattr(res.metrics, m) for m in METRICS})
        head = [sweep.format_value(v) for v in combo.values()]
        got = [r for r in rows if [r[k] for k in cfg.keys] == head]
        assert [r["approach"] for r in got] == list(cfg.approaches)
        for want, row in zip(alone, got):
            for col, w in zip(sweep.csv_header(cfg.keys), want):
                if col.endswith(("_mean", "_std")) and w:
                    # float32 rounding: XLA fuses the batched program differently
                    assert float(row[col]) == pytest.approx(float(w), rel=1e-5, abs=1e-6), (combo, col)
                else:
                    assert row[col] == w, (combo, col)
    # the settings matter, so a grid that ran one combination everywhere would fail here
    tta = {
        tuple(r[k] for k in cfg.keys): float(r["time_to_assist_s_mean"]) for r in rows if r["approach"] == "follower"
    }
    assert all(tta[("0.5", *rest)] > tta[("1.0", *rest)] for (speed, *rest) in tta)


def test_sigkill_midway_then_rerun_gives_the_uninterrupted_rows(base, swept, killed):
    out, _ = swept
    full = (out / "results.csv").read_bytes()
    n_app = len(APPROACHES)
    assert killed.join() == -signal.SIGKILL
    target, csv_path = killed.out, killed.csv
    part = csv_path.read_bytes()
    lines = full.split(b"\n")
    k = (part.count(b"\n") - 1) // n_app  # complete combinations written before the kill
    assert 1 <= k < N_COMB, "the kill came after the sweep finished"
    assert full.startswith(part)  # what was written is what an uninterrupted run writes
    # a kill in the middle of the next write: one complete row of a combination and half a line
    nxt = 1 + k * n_app
    with open(csv_path, "ab") as f:
        f.write(lines[nxt] + b"\n" + lines[nxt + 1][: len(lines[nxt + 1]) // 2])
    cfg = sweep.load_config(base / "sweep.yaml")
    resumed = sweep.run_sweep(cfg, target, chunk=8)
    assert resumed.skipped == k and resumed.simulated == N_COMB - k
    assert csv_path.read_bytes() == full
    again = sweep.run_sweep(cfg, target, chunk=8)  # finished: nothing is simulated, nothing changes
    assert again.simulated == 0 and csv_path.read_bytes() == full
    assert sorted(p.name for p in target.iterdir()) == ["results.csv", "results.json", "sweep.json"]


# --------------------------------------------------------------------------- refused


def _config(base: Path, name: str, text: str) -> Path:
    p = base / name
    p.write_text(text)
    return p


BAD = {
    "unknown_setting": (
        "bad.yaml",
        CONFIG_YAML.replace("speed_mean:", "walking_pace:"),
        "grid.walking_pace",
        "unknown",
    ),
    "empty_grid": ("bad.yaml", "grid: {}\nenvs: envs\n", "grid", "empty"),
    "empty_values": ("bad.yaml", "grid: {robot_speed: []}\nenvs: envs\n", "grid.robot_speed", "at least one"),
    "out_of_range": ("bad.yaml", "grid: {robot_speed: [0.5, -1]}\nenvs: envs\n", "grid.robot_speed[1]", "> 0"),
    "not_whole": ("bad.yaml", "grid: {n_max: [2, 2.5]}\nenvs: envs\n", "grid.n_max[1]", "whole"),
    "combination": (
        "bad.yaml",
        "grid: {dwell_min: [5, 30]}\nset: {dwell_max: 20}\nenvs: envs\n",
        "set.dwell_max",
        "dwell_min",
    ),
    "unknown_key": ("bad.yaml", "grid: {robot_speed: [1]}\ngird: 1\n", "gird", "unknown key"),
    "unknown_dynamics": ("bad.yaml", "grid: {robot_speed: [1]}\ndynamics: warp\n", "dynamics", "kinematic"),
    "unknown_approach": ("bad.yaml", "grid: {robot_speed: [1]}\napproaches: [teleport]\n", "approaches", "unknown"),
    "bad_envs": ("bad.yaml", "grid: {robot_speed: [1]}\nenvs: nowhere.json\n", "envs", "no such"),
    "malformed_yaml": ("bad.yaml", "grid: {robot_speed: [0.5, 1.0\n", None, "invalid YAML at line"),
    "malformed_json": ("bad.json", '{"grid": {"robot_speed": [0.5,]}}', None, "invalid JSON at line 1"),
    "not_a_mapping": ("bad.yaml", "- robot_speed\n", None, "must be a mapping"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_config_exits_2_naming_file_and_key(case, base, capsys):
    name, text, field, words = BAD[case]
    path = _config(base, name, text)
    out = base / f"out_{case}"
    rc = cli.main(["sweep", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("jaxplace: error: ")
    assert str(path) in err and words in err
    if field is not None:
        assert f"field '{field}'" in err
    assert not out.exists()


def test_another_sweep_into_the_same_folder_is_refused(base, swept, capsys):
    out, _ = swept
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    other = _config(base, "other.yaml", CONFIG_YAML.replace("seed: 3", "seed: 4"))
    assert cli.main(["sweep", str(other), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out) in err and "another sweep" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_folder_with_other_files_is_refused(base, capsys):
    out = base / "foreign"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert cli.main(["sweep", str(base / "sweep.yaml"), "--out", str(out), "--quiet"]) == 2
    assert "notes.txt" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


# --------------------------------------------------------------------------- pieces


def test_every_setting_has_a_kind():
    from jaxplace.core.params import FieldConfig, Params
    from jaxplace.sim.settings import SimParams

    for key in SETTINGS:
        k = sweep.kind(key)
        assert k in ("dynamic", "static", "fields", "host")
        if k == "dynamic":  # a leaf of the pytrees the grid is vmapped over
            assert key in SimParams._fields or key in Params._fields
    assert sweep.kind("f_update") == "static" and sweep.kind("n_max") == "static"
    assert {sweep.kind(k) for k in FieldConfig._fields} == {"fields"}


def test_combinations_keep_groups_together():
    grid = {"robot_speed": (0.5, 1.0), "n_max": (2, 4), "eps_a": (0.1, 0.2)}
    combos = sweep.combinations(grid)
    assert len(combos) == 8 and all(list(c) == list(grid) for c in combos)
    assert [c["n_max"] for c in combos] == [2, 2, 2, 2, 4, 4, 4, 4]
    assert len({tuple(c.values()) for c in combos}) == 8


@pytest.mark.parametrize("n_comb,sizes,chunk", [(8, [2, 2], 8), (5, [3, 1], 16), (3, [40, 7], 16), (1, [1], 1)])
def test_layout_fits_the_chunk_and_covers_everything(n_comb, sizes, chunk):
    lay = sweep.layout(n_comb, sizes, chunk)
    assert lay.per_call * len(sizes) * lay.per_env <= max(chunk, len(sizes))
    assert lay.per_env * lay.trajectory_calls >= max(sizes)
    assert lay.per_call >= 1 and (lay.per_call == 1 or lay.trajectory_calls == 1)


def test_rows_are_the_same_for_any_chunk(base, swept):
    """Metrics are finished on the host from the loop's totals, so how the pairs are
    batched (``--chunk``) changes no byte of ``results.csv``."""
    out, _ = swept
    other = base / "chunk32"
    assert cli.main(["sweep", str(base / "sweep.yaml"), "--out", str(other), "--chunk", "32", "--quiet"]) == 0
    assert (other / "results.csv").read_bytes() == (out / "results.csv").read_bytes()
