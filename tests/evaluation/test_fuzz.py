"""Fuzzing the command line: mutated scenario files for ``jaxplace plan``, mutated
environment files and flags for ``jaxplace evaluate``.

Every case must end, within ``CASE_SECONDS``, either with exit status 0 and a valid
output, or with exit status 2 and exactly one line ``jaxplace: error: ...`` on stderr
(no traceback) and no output file. The cases are drawn from a fixed seed, so a failure
reproduces; each failing case's mutation is in the assertion message.

Most cases run in-process through ``jaxplace.cli.main`` (a ``SIGALRM`` bounds each);
a few run the real command in a subprocess. Mutations keep the static shapes of the
base scenario whenever they leave it valid (same map buckets, object bucket, ``n_max``
and field bounds), so the planner compiles once for the whole fuzz. For ``evaluate``
the simulation itself is replaced by a stub: what is fuzzed is the checking of its
inputs, which must all happen before any work (``test_evaluate`` runs the real thing).
"""

from __future__ import annotations

import copy
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxplace.cli import main
from jaxplace.core.interaction import CLASSES, uniform_interaction
from tests.fixtures import ROOT

CASE_SECONDS = 45.0  # one case (the base scenario's programs are compiled before the cases)
N_SCENARIO, N_ENV, N_FLAGS = 240, 60, 60

BASE = {
    "resolution": 0.25,
    "map": ["#########", "#.......#", "#.##.##.#", "#.......#", "#########"],
    "objects": [
        {"class": "bed", "cell": [1, 1], "name": "bed"},
        {"class": "cup", "cell": [3, 7]},
        {"class": "table", "cell": [1, 7], "help": True},
    ],
    "human": {"cell": [3, 4], "theta": 0.3, "speed": 0.5, "last_object": 1},
    "robot": {"cell": [1, 4]},
    "interaction_model": {"classes": list(CLASSES), "matrix": uniform_interaction().tolist()},
    "help": {"cup": False},
    "params": {"eps_a": 0.1, "alpha_t": 1.0, "eps_d": 0.25, "away_angle": 1.5, "n_max": 3},
}

RAW = "__RAW__"  # a value written into the JSON text as is (numbers json.dumps cannot write)
NUMBERS = [0, -1, 1, 2, 0.5, -0.0, 1e-7, 1e-45, 1e-320, 3.5e38, 1e39, 1e300, 123456789, float("nan")]
NUMBERS += [float("inf"), -float("inf"), RAW + "1" + "0" * 400, RAW + "9" * 5000, RAW + "-1e999"]
OTHERS = ["", "x", "bed", None, True, False, [], {}, [1, 2], {"a": 1}, "\u0000", "é"]
#: Fields that set a static bound: a valid new value would compile a new program, so
#: they only get values that are invalid or their own.
STATIC_FIELDS = {"resolution", "lookahead", "snap_radius", "n_max"}


def paths(x, prefix=()):
    """Every path to a node of a JSON value."""
    yield prefix
    if isinstance(x, dict):
        for k, v in x.items():
            yield from paths(v, (*prefix, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from paths(v, (*prefix, i))


def get(x, path):
    for p in path:
        x = x[p]
    return x


def pick_value(rng: random.Random, path) -> object:
    if path and path[-1] in STATIC_FIELDS:
        return rng.choice([v for v in NUMBERS if not isinstance(v, (int, float)) or not -1e-9 <= v < 100] + OTHERS)
    return rng.choice(NUMBERS + OTHERS)


def mutate(doc: dict, rng: random.Random) -> tuple[dict, str]:
    """One or two random mutations of a JSON document; returns it and a description."""
    doc = copy.deepcopy(doc)
    notes = []
    for _ in range(rng.choice((1, 1, 2))):
        if not doc:
            break
        top = rng.choice(list(doc))  # a top-level key first, so the 289 matrix entries do not dominate
        path = rng.choice(list(paths(doc[top], (top,))))
        parent, key = get(doc, path[:-1]), path[-1]
        op = rng.choice(["value", "value", "nudge", "nudge", "delete", "add_key", "dup", "map_char", "type"])
        leaf = get(doc, path)
        if op == "nudge" and isinstance(leaf, (int, float)) and not isinstance(leaf, bool):
            if key in STATIC_FIELDS:  # a valid change here would compile a new program
                continue
            parent[key] = leaf + rng.choice((-1, 1)) if isinstance(leaf, int) else leaf * rng.choice((0.5, 0.9, 2.0))
            notes.append(f"nudge {'.'.join(map(str, path))}")
            continue
        if op == "map_char" and "map" in doc and isinstance(doc["map"], list) and doc["map"]:
            rows = doc["map"]
            i = rng.randrange(len(rows))
            if isinstance(rows[i], str) and rows[i]:
                j = rng.randrange(len(rows[i]))
                rows[i] = rows[i][:j] + rng.choice("#.x ") + rows[i][j + 1 :]
                notes.append(f"map[{i}][{j}]")
                continue
        if op == "delete":
            del parent[key]
        elif op == "add_key" and isinstance(get(doc, path), dict):
            get(doc, path)[rng.choice(["extra", "snapped_m", "name", "help", "waypoints"])] = pick_value(rng, path)
        elif op == "dup" and isinstance(parent, list) and len(parent) < 4:
            parent.append(copy.deepcopy(parent[key]))
        elif op == "type":
            parent[key] = rng.choice([[get(doc, path)], {"v": get(doc, path)}, str(get(doc, path))[:20]])
        else:
            parent[key] = pick_value(rng, path)
        notes.append(f"{op} {'.'.join(map(str, path))}")
    return doc, "; ".join(notes)


def dumps(doc) -> str:
    text = json.dumps(doc, ensure_ascii=False)
    for raw in (v for v in NUMBERS if isinstance(v, str)):
        text = text.replace(json.dumps(raw), raw[len(RAW) :])
    return text


def text_mutation(text: str, rng: random.Random) -> tuple[bytes, str]:
    """Damage the file's text: truncate it, or put in a byte that is not UTF-8 or a NUL."""
    data = text.encode("utf-8")
    i = rng.randrange(len(data))
    kind = rng.choice(["truncate", "byte", "nest"])
    if kind == "truncate":
        return data[:i], f"truncated at {i}"
    if kind == "nest":
        return b"[" * 100000 + b"]" * 100000, "nested 100000 deep"
    return data[:i] + rng.choice([b"\xff", b"\x00", b"\xc3"]) + data[i:], f"bad byte at {i}"


class Timeout(BaseException):  # not an Exception: no ``except Exception`` may swallow it
    pass


def _alarm(signum, frame):
    raise Timeout


def run_case(argv: list[str], capsys) -> tuple[int, str, str, float]:
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
    t0 = time.perf_counter()
    try:
        rc = main(argv)
    except Timeout:
        rc = "timeout"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    out = capsys.readouterr()
    return rc, out.out, out.err, time.perf_counter() - t0


def assert_contract(rc, out, err, seconds, what: str, outputs: list[Path]):
    assert rc in (0, 2), f"{what}: exit {rc}\n{err[-2000:]}"
    assert seconds < CASE_SECONDS, f"{what}: took {seconds:.1f} s"
    assert "Traceback" not in err, f"{what}: {err[-2000:]}"
    if rc == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("jaxplace: error: "), f"{what}: {err!r}"
        assert not any(p.exists() for p in outputs), f"{what}: an output was written"


def assert_valid_plan(path: Path, what: str):
    results = json.loads(path.read_text())["results"]
    assert len(results) == 1, what
    r = results[0]
    if not r["valid"]:
        assert isinstance(r["reason"], str) and r["reason"], what
        return
    bel = np.array(r["belief"])
    assert np.isfinite(bel).all() and np.allclose(bel.sum(axis=1), 1.0, atol=1e-4), what
    w = np.array(r["w"])
    assert ((w >= 0) & (w <= 1)).all() and math.isfinite(r["utility_max"]) and r["utility_max"] >= 0, what
    assert len(r["target"]) == 2 and all(isinstance(v, int) for v in r["target"]), what


def test_fuzz_plan_scenario_files(tmp_path, capsys):
    rng = random.Random(14)
    out = tmp_path / "out.json"
    for n_max in (3, 4):  # compile the programs every valid case uses (n_max 4: a deleted override)
        (tmp_path / "warm.json").write_text(dumps(BASE | {"params": BASE["params"] | {"n_max": n_max}}))
        assert main(["plan", str(tmp_path / "warm.json"), "--out", str(out)]) == 0
    counts = {0: 0, 2: 0}
    for case in range(N_SCENARIO):
        if case % 12 == 11:
            data, what = text_mutation(json.dumps(BASE), rng)
        else:
            doc, what = mutate(BASE, rng)
            data = dumps(doc).encode("utf-8")
        path = tmp_path / f"case{case}.json"
        path.write_bytes(data)
        out.unlink(missing_ok=True)
        rc, stdout, err, seconds = run_case(["plan", str(path), "--out", str(out)], capsys)
        what = f"case {case} ({what})"
        assert_contract(rc, stdout, err, seconds, what, [out])
        if rc == 0:
            assert_valid_plan(out, what)
        counts[rc] += 1
        path.unlink()
    assert counts[0] >= 30 and counts[2] >= 100, counts  # both kinds of ending were exercised


@pytest.fixture
def stubbed_evaluate(monkeypatch):
    """``jaxplace evaluate`` with the simulation replaced: its inputs are checked for
    real, and reaching the stub means every check passed."""
    from jaxplace.evaluation import pipeline, report

    reached = []
    monkeypatch.setattr(pipeline, "evaluate", lambda *a, **k: reached.append(k.get("protocol")))
    monkeypatch.setattr(report, "output_files", lambda ev: {n: "stub\n" for n in report.OUTPUT_FILES})
    return reached


ENV = {k: BASE[k] for k in ("resolution", "map", "objects")}


def test_fuzz_evaluate_environment_files(tmp_path, capsys, stubbed_evaluate):
    rng = random.Random(1400)
    for case in range(N_ENV):
        out = tmp_path / f"res{case}"
        if case % 10 == 9:
            data, what = text_mutation(json.dumps(ENV), rng)
        else:
            doc, what = mutate(ENV, rng)
            data = dumps(doc).encode("utf-8")
        path = tmp_path / f"env{case}.json"
        path.write_bytes(data)
        rc, stdout, err, seconds = run_case(
            ["evaluate", "--envs", str(path), "--trajectories", "3", "--quiet", "--out", str(out)], capsys
        )
        assert_contract(rc, stdout, err, seconds, f"case {case} ({what})", [out])
        if rc == 0:
            assert sorted(os.listdir(out)) == sorted(["table1.md", "table1.csv", "table1.json", "per_trajectory.csv"])
        path.unlink()
    assert len(stubbed_evaluate) >= 5, "too few environments passed the checks"


FLAG_VALUES = ["0", "-1", "1", "3", "1e-320", "1e8", "1e39", "nan", "inf", "", "x", "9" * 5000, "1000000000", "0.3"]


def test_fuzz_evaluate_flags(tmp_path, capsys, stubbed_evaluate):
    from jaxplace.sim.settings import SETTINGS

    rng = random.Random(140)
    env = tmp_path / "env.json"
    env.write_text(json.dumps(ENV))
    keys = [*SETTINGS, "warp", ""]
    counts = {0: 0, 2: 0}
    for case in range(N_FLAGS):
        out = tmp_path / f"res{case}"
        argv = ["evaluate", "--envs", str(env), "--quiet", "--out", str(out)]
        for _ in range(rng.randint(1, 3)):
            flag = rng.choice(
                ["--trajectories", "--seed", "--chunk", "--set", "--set", "--approaches", "--interaction"]
            )
            if flag == "--set":
                value = f"{rng.choice(keys)}={rng.choice(FLAG_VALUES)}"
            elif flag == "--approaches":
                value = rng.choice(["jaxplace", "static,oracle", "teleport", "jaxplace,,static", "", "static,static"])
            elif flag == "--interaction":
                value = rng.choice(["generated", "mitlab1", "mine", ""])
            else:
                value = rng.choice(FLAG_VALUES)
            argv += [flag, value]
        rc, stdout, err, seconds = run_case(argv, capsys)
        assert_contract(rc, stdout, err, seconds, f"case {case} ({' '.join(argv[6:])[:300]})", [out])
        counts[rc] += 1
    assert counts[0] >= 5 and counts[2] >= 20, counts


@pytest.mark.parametrize(
    "mutation",
    [
        lambda d: d["params"].update(lookahead=20.0),
        lambda d: d.update(resolution=1e-45),
        lambda d: d["human"].update(speed="fast"),
    ],
)
def test_fuzz_cases_through_the_real_command(tmp_path, mutation):
    doc = copy.deepcopy(BASE)
    mutation(doc)
    path = tmp_path / "s.json"
    path.write_text(dumps(doc))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, "-m", "jaxplace.cli", "plan", str(path), "--out", str(tmp_path / "o.json")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert_contract(proc.returncode, proc.stdout, proc.stderr, 0.0, "subprocess", [tmp_path / "o.json"])
    assert proc.returncode == 2
