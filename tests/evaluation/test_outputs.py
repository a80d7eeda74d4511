"""Outputs never clobber or mix, inputs are read only from where they should be.

* ``jaxplace evaluate`` killed (``SIGKILL``, through the test-only hook of
  ``formats.files``) at each point of committing its output folder leaves the old set
  or the new set under ``--out``, never a mix; the next write into that folder leaves
  no temporary behind. One kill runs the whole command (simulation included) in a
  subprocess; the other points replace the simulation by a stub in the subprocess, so
  that they cost a second each, and run the command's own commit. The later run is
  ``write_folder`` itself, in-process (what every command's commit calls).
* ``--out`` that is a symlink, a device, a FIFO, a folder (for a file) or empty is
  refused before any work, leaving the target as it was.
* ``map_file`` outside the scenario's folder is refused unless
  ``--allow-outside-maps``; no error message shows a file's contents.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from jaxplace.cli import main
from jaxplace.evaluation.report import OUTPUT_FILES
from jaxplace.formats.files import KILL_AT_ENV, NO_EXCHANGE_ENV, recover_folder, write_folder
from tests.fixtures import ROOT, WAYPOINTS, corridor_env, disk_full_at

OLD = {name: f"old {name}\n" for name in OUTPUT_FILES}

SCENARIO = {
    "resolution": 0.25,
    "map": ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"],
    "objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [3, 7]}],
    "human": {"cell": [3, 4], "theta": 0.0, "speed": 0.5},
}


def _env(**extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("JAX_PLATFORMS", "cpu")
    env.update(extra)
    return env


def _envs_dir(tmp_path: Path) -> Path:
    d = tmp_path / "envs"
    d.mkdir()
    obj = corridor_env().to_json() | {"waypoints": WAYPOINTS[0].tolist()}
    (d / "corridor.json").write_text(json.dumps(obj))
    return d


def _snapshot(out: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(out.iterdir())}


def _temporaries(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def assert_old_or_new(out: Path) -> str:
    """The folder holds exactly the old set or exactly a new (complete) set."""
    files = _snapshot(out)
    assert sorted(files) == sorted(OUTPUT_FILES), files.keys()
    if files == OLD:
        return "old"
    assert not any(text.startswith("old ") for text in files.values()), "a mix of old and new files"
    record = json.loads(files["table1.json"])
    assert record["command"] == "jaxplace evaluate"
    return "new"


# a subprocess running ``jaxplace evaluate`` with the simulation and the tables stubbed
STUBBED = """
import sys
from jaxplace import cli
from jaxplace.evaluation import pipeline, report
report.output_files = lambda ev: {n: ('{"command": "jaxplace evaluate"}' if n == "table1.json" else "new " + n)
                                  for n in report.OUTPUT_FILES}
pipeline.evaluate = lambda *a, **k: None
sys.exit(cli.main(["evaluate", *sys.argv[1:]]))
"""


def _run_stubbed(envs: Path, out: Path, **env) -> subprocess.CompletedProcess:
    args = ["--envs", str(envs), "--trajectories", "2", "--quiet", "--out", str(out)]
    return subprocess.run(
        [sys.executable, "-c", STUBBED, *args], capture_output=True, text=True, env=_env(**env), timeout=120
    )


def test_evaluate_killed_while_committing_leaves_old_or_new(tmp_path):
    """The whole command, killed right after the new set replaced the old one."""
    envs, out = _envs_dir(tmp_path), tmp_path / "results"
    write_folder(out, OLD)
    fast = ["--trajectories", "2", "--approaches", "static", "--set", "max_time=20", "--chunk", "2", "--quiet"]
    proc = subprocess.run(
        [sys.executable, "-m", "jaxplace.cli", "evaluate", "--envs", str(envs), "--out", str(out), *fast],
        capture_output=True,
        text=True,
        env=_env(**{KILL_AT_ENV: "committed"}),
        timeout=300,
    )
    assert proc.returncode == -9, proc.stderr  # killed by the hook
    assert assert_old_or_new(out) == "new"
    assert _temporaries(out)  # the old set, not yet deleted when the process died
    write_folder(out, OLD)  # the next run into the folder
    assert _snapshot(out) == OLD and _temporaries(out) == []


@pytest.mark.parametrize(
    "point, exchange, expect",
    [("written", True, "old"), ("committed", True, "new"), ("aside", False, "old"), ("committed", False, "new")],
)
def test_every_kill_point_leaves_old_or_new(tmp_path, point, exchange, expect):
    envs, out = _envs_dir(tmp_path), tmp_path / "results"
    write_folder(out, OLD)
    env = {KILL_AT_ENV: point} | ({} if exchange else {NO_EXCHANGE_ENV: "1"})
    proc = _run_stubbed(envs, out, **env)
    assert proc.returncode == -9, proc.stderr
    if point == "aside":  # the fallback's one gap: the old set waits beside the target
        assert not out.exists() and any(".old." in n for n in _temporaries(out))
        recover_folder(out)  # what the next run into the folder does first
    assert assert_old_or_new(out) == expect
    new = {name: f"newer {name}\n" for name in OUTPUT_FILES}
    write_folder(out, new)  # a later run finishes and cleans up
    assert _snapshot(out) == new and _temporaries(out) == []


# --------------------------------------------------------------------------- --out


def _targets(tmp_path: Path) -> dict[str, Path]:
    real = tmp_path / "real.json"
    real.write_text("keep")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    folder = tmp_path / "folder"
    folder.mkdir()
    return {"symlink": link, "fifo": fifo, "device": Path(os.devnull), "empty": Path("")}


@pytest.mark.parametrize("kind", ["symlink", "fifo", "device", "empty", "folder"])
def test_plan_out_refused_before_any_work(kind, tmp_path, capsys):
    targets = _targets(tmp_path) | {"folder": tmp_path / "folder"}
    scen = tmp_path / "s.json"
    scen.write_text(json.dumps(SCENARIO))
    out = "" if kind == "empty" else str(targets[kind])
    assert main(["plan", str(scen), "--out", out]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "'--out'" in err and "Traceback" not in err
    assert (tmp_path / "real.json").read_text() == "keep" and (tmp_path / "link.json").is_symlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "folder", "link.json", "real.json", "s.json"]


@pytest.mark.parametrize("kind", ["symlink", "fifo", "device", "empty"])
def test_evaluate_out_refused_before_any_work(kind, tmp_path, capsys, monkeypatch):
    from jaxplace.evaluation import pipeline

    def no_work(*a, **k):
        raise AssertionError("evaluate started although --out is unusable")

    monkeypatch.setattr(pipeline, "evaluate", no_work)
    target = _targets(tmp_path)[kind]
    if kind == "symlink":
        (tmp_path / "dir").mkdir()
        target = tmp_path / "dirlink"
        target.symlink_to(tmp_path / "dir")
    out = "" if kind == "empty" else str(target)
    assert main(["evaluate", "--trajectories", "2", "--quiet", "--out", out]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "'--out'" in err


# --------------------------------------------------------------------------- inputs


def test_map_file_stays_in_the_input_folder(tmp_path, capsys):
    secret = tmp_path / "secret.map"
    secret.write_text("#x#\n#.#\n")  # 'x' must never appear in a message
    inner = tmp_path / "inner"
    inner.mkdir()
    (inner / "link.map").symlink_to(secret)
    for ref in (str(secret), "../secret.map", "link.map"):
        scen = {k: v for k, v in SCENARIO.items() if k != "map"} | {"map_file": ref}
        (inner / "s.json").write_text(json.dumps(scen))
        assert main(["plan", str(inner / "s.json")]) == 2
        err = capsys.readouterr().err
        assert "outside the folder" in err and "field 'map_file'" in err and len(err.splitlines()) == 1
        # allowed explicitly, the map is read, and its bad character is not quoted
        assert main(["plan", str(inner / "s.json"), "--allow-outside-maps"]) == 2
        err = capsys.readouterr().err
        assert "'#' (blocked) or '.' (free)" in err and "x" not in err.split("map_file", 1)[1], err


def test_inputs_are_regular_files_only(tmp_path, capsys):
    fifo = tmp_path / "in.json"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero"), tmp_path):
        assert main(["plan", str(path)]) == 2  # returns at once: nothing is opened for reading
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and ("not a regular file" in err or "folder" in err)


def test_a_full_disk_at_each_output_step_leaves_the_old_outputs(tmp_path, capsys, monkeypatch):
    """``evaluate`` (simulation and tables stubbed: what is tested is the writing) with
    the disk full at its 1st, 2nd, ... file: each time one line naming ``--out``, the
    previous set whole, no temporary left; once every file fits, the new set."""
    from jaxplace.evaluation import pipeline, report

    monkeypatch.setattr(
        report,
        "output_files",
        lambda ev: {n: ('{"command": "jaxplace evaluate"}' if n == "table1.json" else "new " + n) for n in OUTPUT_FILES},
    )
    monkeypatch.setattr(pipeline, "evaluate", lambda *a, **k: None)
    envs, out = _envs_dir(tmp_path), tmp_path / "results"
    write_folder(out, OLD)
    argv = ["evaluate", "--envs", str(envs), "--trajectories", "2", "--quiet", "--out", str(out)]
    for k in range(1, len(OUTPUT_FILES) + 1):
        with monkeypatch.context() as m:
            calls = disk_full_at(m, k)
            assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "No space left on device" in err and "--out" in err, err
        assert calls == list(range(1, k + 1))
        assert _snapshot(out) == OLD and _temporaries(out) == [], k
        assert not Path(f"{out}.lock").exists()
    with monkeypatch.context() as m:
        calls = disk_full_at(m, len(OUTPUT_FILES) + 1)
        assert main(argv) == 0, capsys.readouterr().err
    assert len(calls) == len(OUTPUT_FILES) and assert_old_or_new(out) == "new"


def test_a_full_disk_while_writing_a_file_leaves_the_old_one(tmp_path, capsys, monkeypatch):
    """``convert-log`` (one file, ``write_file``): the old file whole, no temporary."""
    env = tmp_path / "env.json"
    obj = corridor_env().to_json()
    obj["objects"] = [o | {"name": o["class"]} for o in obj["objects"]]
    env.write_text(json.dumps(obj))
    log = tmp_path / "log.csv"
    log.write_text("start,end,object\n0,10,bed\n12,15,sofa\n")
    out = tmp_path / "traj.json"
    out.write_text("old\n")
    with monkeypatch.context() as m:
        disk_full_at(m, 1)
        assert main(["convert-log", str(log), "--env", str(env), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "No space left on device" in err, err
    assert out.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["env.json", "log.csv", "traj.json"]


# --------------------------------------------------------------------------- a sweep's resumable rows

SWEEP = "grid:\n  robot_speed: [0.5, 1.0, 1.5]\ntrajectories: 2\nseed: 0\nenvs: envs\napproaches: [static, jaxplace]\n"


def _stub_sweep(monkeypatch) -> None:
    """``jaxplace sweep`` with the simulation stubbed (what is tested is the writing):
    combination ``j``'s metrics are all ``j + 1``, so every row is known; the figures
    are files of a few bytes written as the real ones are (``files.write_file``)."""
    from types import SimpleNamespace

    import numpy as np

    from jaxplace.cli import sweep as sweep_cli
    from jaxplace.evaluation import pipeline
    from jaxplace.evaluation.sweep import run as sweep_run
    from jaxplace.formats.files import write_file
    from jaxplace.sim.metrics import METRICS

    def run_group(protocols, world, trajectories, approaches, model, *, skip=None, **_):
        for j in range(len(protocols)):
            if skip is None or not skip(j):
                yield [j], {m: np.full((1, 2, len(approaches)), j + 1.0) for m in METRICS}

    def figures(table, out):
        paths = [Path(out) / f"{m}.png" for m in METRICS]
        for p in paths:
            write_file(p, b"png")
        return paths

    monkeypatch.setattr(pipeline, "setup", lambda *a, **k: SimpleNamespace(world=None, trajectories=None, model=None))
    monkeypatch.setattr(sweep_run, "run_group", run_group)
    monkeypatch.setattr(sweep_cli, "_figures", figures)


def test_a_full_disk_at_each_step_of_a_sweep_leaves_whole_rows_and_resumes(tmp_path, capsys, monkeypatch):
    """A sweep writes ``sweep.json``, the header of ``results.csv``, one append per
    combination, ``results.json`` and the figures. The disk full at each of these in
    turn, after half of the write went in: one line naming ``--out``, every row in
    ``results.csv`` whole (a prefix of whole combinations of the uninterrupted run's),
    no temporary, no lock; the same command then resumes to the uninterrupted rows."""
    from jaxplace.evaluation.sweep import output_names
    from jaxplace.sim.metrics import METRICS

    _stub_sweep(monkeypatch)
    _envs_dir(tmp_path)
    config = tmp_path / "sweep.yaml"
    config.write_text(SWEEP)
    full = tmp_path / "full"
    assert main(["sweep", str(config), "--out", str(full), "--quiet"]) == 0, capsys.readouterr().err
    rows = (full / "results.csv").read_bytes()
    combos, approaches = 3, 2
    steps = 2 + combos + 1 + len(METRICS)
    for k in range(1, steps + 1):
        out = tmp_path / f"out{k}"
        argv = ["sweep", str(config), "--out", str(out), "--quiet"]
        with monkeypatch.context() as m:
            calls = disk_full_at(m, k, torn=True)
            assert main(argv) == 2, k
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "No space left on device" in err and "'--out'" in err, (k, err)
        assert calls == list(range(1, k + 1)), k
        names = sorted(os.listdir(out)) if out.exists() else []
        assert set(names) <= set(output_names()) and not Path(f"{out}.lock").exists(), (k, names)
        assert ("sweep.json" in names) == (k > 1), k
        if "results.csv" in names:
            part = (out / "results.csv").read_bytes()
            whole = min(max(k - 3, 0), combos)  # the combinations appended before the failing write
            assert part == b"".join(line + b"\n" for line in rows.split(b"\n")[: 1 + whole * approaches]), k
        else:
            assert k <= 2, k
        assert main(argv) == 0, capsys.readouterr().err  # the same command resumes
        assert (out / "results.csv").read_bytes() == rows, k
        assert sorted(os.listdir(out)) == sorted(os.listdir(full)), k
