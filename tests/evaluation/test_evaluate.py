"""``jaxplace evaluate``: outputs, their consistency, determinism, and bad input.

Runs on the two small environments of ``tests/fixtures.py`` (written to files here) with
the static settings of its ``PROTO`` (``FAST``), so the simulator compiled for the
closed-loop tests is reused.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.special
import scipy.stats

from jaxplace.cli import evaluate
from jaxplace.cli import main as cli_main
from jaxplace.evaluation.report import OUTPUT_FILES
from jaxplace.sim.metrics import METRICS
from jaxplace.sim.policies import APPROACHES
from tests.fixtures import FAST, read_csv, write_envs


@pytest.fixture
def env_dir(tmp_path):
    return write_envs(tmp_path / "envs")


def test_evaluate_writes_consistent_tables(env_dir, tmp_path):
    out = tmp_path / "out"
    rc = cli_main(["evaluate", "--envs", str(env_dir), "--trajectories", "6", "--seed", "3", "--out", str(out), *FAST])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)
    rows = read_csv(out / "per_trajectory.csv")
    assert len(rows) == 6 * len(APPROACHES)
    assert {r["environment"] for r in rows} == {"corridor", "flat"}
    table = {(r["approach"], r["metric"]): r for r in read_csv(out / "table1.csv")}
    for m in METRICS:
        ref = np.array([float(r[m]) if r[m] else np.nan for r in rows if r["approach"] == "jaxplace"])
        for a in APPROACHES:
            x = np.array([float(r[m]) if r[m] else np.nan for r in rows if r["approach"] == a])
            ok = np.isfinite(x)
            assert float(table[(a, m)]["mean"]) == pytest.approx(x[ok].mean(), rel=1e-9)
            assert float(table[(a, m)]["std"]) == pytest.approx(x[ok].std(ddof=1), rel=1e-9)
            if a == "jaxplace":
                continue
            both = ok & np.isfinite(ref)
            if np.allclose(ref[both], x[both]):
                continue  # identical columns: t undefined
            want = scipy.stats.ttest_rel(ref[both], x[both])
            assert float(table[(a, m)]["t"]) == pytest.approx(want.statistic, rel=1e-6)
            assert float(table[(a, m)]["p"]) == pytest.approx(want.pvalue, rel=1e-6)
    record = json.loads((out / "table1.json").read_text())
    assert record["seed"] == 3 and record["trajectories"] == 6
    assert record["settings"]["max_time"] == 60.0
    assert record["approaches"] == list(APPROACHES)
    assert [e["name"] for e in record["environments"]] == ["corridor", "flat"]
    for key in ("settings_by_kind", "dynamics", "interaction", "qlearning", "seeds"):
        assert key in record
    md = (out / "table1.md").read_text()
    assert "Paired t-tests" in md and "Oracle" in md and "Q-learning" in md


def test_same_seed_same_files(env_dir, tmp_path):
    outs = []
    for name in ("o1", "o2"):
        out = tmp_path / name
        args = ["--envs", str(env_dir), "--trajectories", "4", "--seed", "5", "--out", str(out), *FAST]
        assert cli_main(["evaluate", *args]) == 0
        outs.append((out / "per_trajectory.csv").read_text())
    assert outs[0] == outs[1]


def test_add_parser_registers_the_command(env_dir, tmp_path):
    parser = argparse.ArgumentParser(prog="jaxplace")
    sub = parser.add_subparsers(dest="command")
    evaluate.add_parser(sub)
    args = parser.parse_args(["evaluate", "--trajectories", "7", "--approaches", "static,oracle"])
    assert args.command == "evaluate" and args.trajectories == 7 and args.func is evaluate.run
    assert args.approaches == "static,oracle" and args.out == evaluate.DEFAULT_OUT


# --------------------------------------------------------------------------- bad input


def _bad_env(tmp_path: Path, name: str, obj: dict) -> Path:
    d = tmp_path / "bad"
    d.mkdir(exist_ok=True)
    p = d / f"{name}.json"
    p.write_text(json.dumps(obj))
    return p


def _room(rows):
    return {"resolution": 0.25, "map": rows}


BAD_ENVS = {
    "no_free_cell": (_room(["####", "####"]) | {"objects": []}, "map", "no free cell"),
    "unreachable": (
        _room(["#######", "#..#..#", "#######"])
        | {"objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [1, 5]}]},
        "objects[1].cell",
        "cannot be reached",
    ),
    "unknown_class": (
        _room(["#####", "#...#", "#####"])
        | {"objects": [{"class": "spaceship", "cell": [1, 1]}, {"class": "cup", "cell": [1, 3]}]},
        "objects[0].class",
        "unknown class",
    ),
    "one_object": (
        _room(["#####", "#...#", "#####"]) | {"objects": [{"class": "bed", "cell": [1, 1]}]},
        "objects",
        "at least 2 objects",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_ENVS))
def test_bad_environment_exits_2_naming_file_and_field(case, tmp_path, capsys):
    obj, field, words = BAD_ENVS[case]
    path = _bad_env(tmp_path, case, obj)
    out = tmp_path / "out"
    rc = cli_main(["evaluate", "--envs", str(path), "--trajectories", "2", "--out", str(out), *FAST])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert str(path) in err and f"'{field}'" in err and words in err
    assert not out.exists()


BAD_FLAGS = {
    "trajectories_zero": (["--trajectories", "0"], "--trajectories"),
    "trajectories_text": (["--trajectories", "many"], "--trajectories"),
    "seed_negative": (["--seed", "-1"], "--seed"),
    "unknown_approach": (["--approaches", "jaxplace,teleport"], "--approaches"),
    "empty_approach": (["--approaches", "jaxplace,,static"], "--approaches"),
    "missing_envs": (["--envs", "/nonexistent/envs.json"], "--envs"),
    "unknown_builtin": (["--envs", "no_such_home"], "--envs"),
    "negative_speed": (["--set", "robot_speed=-1"], "--set robot_speed"),
    "too_short_trajectories": (["--set", "min_objects=1"], "--set min_objects"),
    "unknown_setting": (["--set", "warp=9"], "--set"),
    "setting_not_a_number": (["--set", "dt=fast"], "--set dt"),
    "bad_rate": (["--set", "f_update=3"], "--set f_update"),
    "real_needs_mitlab1": (["--trajectories", "real"], "'trajectories[0].environment'"),
    "trajectories_not_a_count": (["--trajectories", "lots"], "--trajectories"),
    "unknown_interaction": (["--interaction", "mine"], "--interaction"),
}


@pytest.mark.parametrize("case", sorted(BAD_FLAGS))
def test_nonsense_flag_exits_2_naming_the_flag(case, env_dir, tmp_path, capsys):
    flags, field = BAD_FLAGS[case]
    out = tmp_path / "out"
    base = ["--envs", str(env_dir), "--trajectories", "2", "--out", str(out), "--quiet"]
    rc = cli_main(["evaluate", *base, *flags])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert field in err
    assert not out.exists()


def test_failure_leaves_an_existing_output_folder_untouched(tmp_path, capsys):
    path = _bad_env(tmp_path, "one_object", BAD_ENVS["one_object"][0])
    out = tmp_path / "out"
    out.mkdir()
    (out / "table1.md").write_text("old")
    rc = cli_main(["evaluate", "--envs", str(path), "--out", str(out), *FAST])
    assert rc == 2
    assert [p.name for p in out.iterdir()] == ["table1.md"] and (out / "table1.md").read_text() == "old"
    assert not any(p.name.startswith(".out.") for p in tmp_path.iterdir())


def test_out_is_a_file(env_dir, tmp_path, capsys):
    out = tmp_path / "taken"
    out.write_text("x")
    rc = cli_main(["evaluate", "--envs", str(env_dir), "--out", str(out), *FAST])
    assert rc == 2 and "--out" in capsys.readouterr().err and out.read_text() == "x"


# --------------------------------------------------------------------------- statistics


@pytest.mark.parametrize("n", [2, 3, 7, 40, 540])
def test_paired_ttest_statistic(n):
    from jaxplace.evaluation.stats import paired_ttest

    rng = np.random.default_rng(n)
    a = rng.normal(size=n)
    for shift in (0.0, 0.3, 3.0):
        b = a + rng.normal(shift, 1.0, size=n)
        got = paired_ttest(a, b)
        d = a - b
        t = d.mean() / (d.std(ddof=1) / np.sqrt(n))
        assert got.t == pytest.approx(t, rel=1e-10)
        assert got.p == pytest.approx(2 * scipy.stats.t.sf(abs(t), n - 1), rel=1e-8, abs=1e-300)
        assert got.df == n - 1 and got.n == n and got.mean_diff == pytest.approx(d.mean())


def test_paired_ttest_edge_cases():
    from jaxplace.evaluation.stats import paired_ttest

    same = paired_ttest([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert np.isnan(same.t) and np.isnan(same.p)
    shifted = paired_ttest([2.0, 3.0, 4.0], [1.0, 2.0, 3.0])  # every difference 1: t = +inf
    assert shifted.t == np.inf and shifted.p == 0.0
    nan_pairs = paired_ttest([1.0, np.nan, 3.0, 5.0], [0.0, 1.0, np.nan, 1.0])  # pairs 0 and 3 only
    want = scipy.stats.ttest_rel([1.0, 5.0], [0.0, 1.0])
    assert nan_pairs.n == 2 and nan_pairs.t == pytest.approx(want.statistic)
    one = paired_ttest([1.0, np.nan], [0.0, 1.0])
    assert one.n == 1 and np.isnan(one.t) and np.isnan(one.p)
