"""A user's own data: trajectory files (JSON and CSV) replayed, training files, a
given interaction model, per-object help flags, converted activity logs, the MIT
activity data's replay through the same path, and bad input.

The closed-loop runs use the two small environments of ``tests/fixtures.py`` (here with
object names) with its static settings (``FAST``: ``--set max_time=60 --chunk
4``, 2 trajectories per environment and call), so the simulator compiled for the
closed-loop tests is reused; ``speed_std=0`` makes every walking speed 1 m/s, so that the person's motion
in the corridor is known exactly. The worked example of docs/own-data.md
(``examples/own_home``) compiles once more.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jaxplace.base.errors import InputError, Where
from jaxplace.cli import main as cli_main
from jaxplace.cli import main as jaxplace_main
from jaxplace.core.interaction import CLASSES, learn_interaction
from jaxplace.evaluation import inputs
from jaxplace.evaluation.pipeline import evaluate
from jaxplace.evaluation.report import output_files
from jaxplace.formats import activity_log
from jaxplace.formats import trajectories as tf
from jaxplace.sim.policies import APPROACHES
from tests.fixtures import FAST, ROOT, WAYPOINTS, corridor_env, flat_env, read_csv

EXAMPLES = ROOT / "examples" / "own_home"
SETTINGS = {"max_time": 60.0, "speed_std": 0.0}
RUN = [*FAST, "--set", "speed_std=0"]
NAMES = {"corridor": ("bed", "sofa", "chair", "cup", "toilet"), "flat": ("bed", "table", "fridge", "cup")}
COLS = (1, 13, 7, 19, 22)  # corridor object columns (row 1), fixtures.CORRIDOR_COLS
R, DT = 0.25, 0.1

#: The test trajectories, by name; corridor 0 and 2 are computed by hand below.
TRAJ = {
    "trajectories": [
        {"environment": "corridor", "objects": ["bed", "sofa"], "dwell_s": [4.05, 2.0], "start": "2024-03-04T07:09:00"},
        {"environment": "flat", "objects": ["bed", "fridge", "cup"], "dwell_s": [1.0, 3.0, 2.0]},
        {"environment": "corridor", "objects": ["toilet", "cup"], "dwell_s": [8.02, 1.5]},
        {"environment": "flat", "objects": ["table", "bed"], "dwell_s": [2.0, 0.0]},  # 0 s: raised to dt
    ]
}


def envs():
    return [replace(e, obj_name=NAMES[e.name], waypoints=wp) for e, wp in zip([corridor_env(), flat_env()], WAYPOINTS)]


def by_index(obj: dict) -> dict:
    """The same trajectories with every object by its index."""
    out = json.loads(json.dumps(obj))
    for t in out["trajectories"]:
        t["objects"] = [NAMES[t["environment"]].index(o) for o in t["objects"]]
    return out


def as_csv(obj: dict, mixed: bool = True) -> str:
    """The CSV form; ``mixed``: odd rows name objects by index."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trajectory", "environment", "object", "dwell_s", "start"])
    for i, t in enumerate(obj["trajectories"]):
        for k, (o, d) in enumerate(zip(t["objects"], t["dwell_s"])):
            ref = NAMES[t["environment"]].index(o) if mixed and k % 2 else o
            w.writerow([f"t{i}", t["environment"] if k == 0 else "", ref, d, t.get("start", "") if k == 0 else ""])
    return buf.getvalue()


def write_json(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("own")
    (d / "envs").mkdir()
    for e, stem in zip(envs(), ("a_corridor", "b_flat")):
        write_json(d / "envs" / f"{stem}.json", e.to_json())
    write_json(d / "names.json", TRAJ)
    write_json(d / "index.json", by_index(TRAJ))
    (d / "mixed.csv").write_text(as_csv(TRAJ))
    return d


@pytest.fixture(scope="module")
def replayed(files):
    """The trajectory file replayed through the Python pipeline."""
    env_list = envs()
    return evaluate(env_list, files / "names.json", 0, protocol=inputs.protocol(SETTINGS, env_list), chunk=4)


# --------------------------------------------------------------------------- replay by hand


def corridor_by_hand(a: int, b: int, d0: float, d1: float, c: int, u: float = 0.6) -> dict:
    """Static and Oracle on a corridor trajectory of two objects (``b`` needs help),
    the robot starting at column ``c``, by SPEC 10's rules (as test_sim's hand-made
    case): the person dwells ``d0`` at column ``a``, walks at 1 m/s, arrives (a
    call, in the step of arrival) and dwells ``d1``; steps end at ``t_k = 0.1 (k + 1)``.
    Static waits, answers the call and stops 0.5 m from the object; Oracle drives to
    the object's cell from the start (it arrives before the person here)."""
    t_arr = d0 + abs(b - a) * R / 1.0
    n = math.ceil((t_arr + d1) / DT - 1e-6)
    t = DT * (np.arange(n) + 1)
    person = np.where(t <= d0, a, np.where(t <= t_arr, a + np.sign(b - a) * (t - d0) / R, b))
    k_call = math.ceil(t_arr / DT - 1e-6) - 1
    gap = abs(c - b) * R
    room = max(0.0, gap - 0.5)
    s = np.sign(c - b)
    static = c - s * np.minimum(u * np.clip(t - DT * k_call, 0, None), room) / R
    oracle = c - s * np.minimum(u * t, gap) / R
    assert gap / u < t_arr - DT  # the Oracle is there before the call
    return {
        "static": (
            0.0 if gap <= 0.5 else gap / u,
            np.mean(np.abs(static - person)) * R,
            min(u * (n - k_call) * DT, room),
        ),
        "oracle": (0.0, np.mean(np.abs(oracle - person)) * R, gap),
        "steps": n,
    }


def test_replayed_file_gives_the_metrics_computed_by_hand(replayed):
    ev = replayed
    m = ev.result.metrics
    assert list(ev.trajectories.env) == [0, 1, 0, 1]
    np.testing.assert_array_equal(ev.trajectories.speed[:, 1], 1.0)  # speed_std = 0
    for i, (a, b) in ((0, (0, 1)), (2, (4, 3))):
        rec = TRAJ["trajectories"][i]
        row, c = (int(x) for x in ev.trajectories.robot_start[i])
        assert row == 1
        want = corridor_by_hand(COLS[a], COLS[b], *rec["dwell_s"], c)
        assert ev.result.duration_s[i] == pytest.approx(sum(rec["dwell_s"]) + abs(COLS[b] - COLS[a]) * R, abs=1e-3)
        assert (m.calls[i] == 1).all() and (m.active_steps[i] == want["steps"]).all()
        for name in ("static", "oracle"):
            j = APPROACHES.index(name)
            tta, near, travelled = want[name]
            assert m.time_to_assist_s[i, j] == pytest.approx(tta, abs=1e-4), (i, name, c)
            assert m.distance_to_person_m[i, j] == pytest.approx(near, abs=1e-4), (i, name, c)
            assert m.distance_travelled_m[i, j] == pytest.approx(travelled, abs=1e-4), (i, name, c)
    rec = ev.record["recorded"]
    assert rec["trajectories"] == 4 and rec["dwells"] == 9 and rec["raised_to_dt"] == 1
    assert rec["record_dwell_min"] is None and rec["cut_to_record_dwell_max"] == 0
    assert ev.trajectories.dwell[3, 1] == np.float32(DT)
    rows = list(csv.DictReader(io.StringIO(output_files(ev)["per_trajectory.csv"])))
    assert {r["start"] for r in rows if r["trajectory"] == "0"} == {"2024-03-04T07:09:00"}
    assert {r["start"] for r in rows if r["trajectory"] != "0"} == {""}


def test_names_indices_and_csv_give_the_same_tables(files, replayed, tmp_path):
    want = output_files(replayed)["per_trajectory.csv"]
    for name in ("names.json", "index.json", "mixed.csv"):
        out = tmp_path / name
        args = ["--envs", str(files / "envs"), "--trajectories", str(files / name), "--out", str(out), *RUN]
        assert cli_main(["evaluate", *args]) == 0
        assert (out / "per_trajectory.csv").read_text() == want, name
    # the parsers agree on the Recorded trajectories themselves
    env_list = envs()
    a = tf.load_trajectories(files / "names.json", env_list)
    assert (
        a == tf.load_trajectories(files / "index.json", env_list) == tf.load_trajectories(files / "mixed.csv", env_list)
    )
    assert a[0] == tf.Recorded(0, (0, 1), (4.05, 2.0), "2024-03-04T07:09:00")


def test_writers_read_back(files):
    env_list = envs()
    rec = tf.load_trajectories(files / "names.json", env_list)
    assert tf.parse_trajectories(json.loads(tf.dumps(tf.to_json(rec, env_list))), env_list, Where()) == rec
    assert tf.parse_trajectory_csv(tf.to_csv(rec, env_list), env_list) == rec


# --------------------------------------------------------------------------- training data, interaction model


TRAIN = {
    "trajectories": [
        {"environment": "corridor", "objects": ["bed", "bed", "sofa", "cup"], "dwell_s": [1, 2, 3, 4]},
        {"environment": "flat", "objects": ["table", "fridge", "cup", "table"], "dwell_s": [1, 1, 1, 1]},
        {"environment": "corridor", "objects": [1, 4], "dwell_s": [5, 5]},
        {"environment": "corridor", "objects": ["chair", "chair"], "dwell_s": [5, 5]},  # one class: no transition
    ]
}
#: Their class sequences, by hand.
TRAIN_CLASSES = [["bed", "sofa", "cup"], ["table", "refrigerator", "cup", "table"], ["sofa", "toilet"]]


def test_train_file_sets_i_as_learn_interaction_of_its_sequences(files, tmp_path):
    train = write_json(tmp_path / "train.json", TRAIN)
    env_list = envs()
    data = inputs.data(str(files / "names.json"), str(train), None, env_list, inputs.protocol(SETTINGS, env_list))
    assert data.training.sequences == TRAIN_CLASSES and data.training.name == "training file"
    out = tmp_path / "out"
    args = ["--envs", str(files / "envs"), "--trajectories", str(files / "names.json"), "--train", str(train)]
    assert cli_main(["evaluate", *args, "--out", str(out), *RUN]) == 0
    record = json.loads((out / "table1.json").read_text())
    assert record["interaction"]["matrix"] == np.round(learn_interaction(TRAIN_CLASSES), 6).tolist()
    assert record["interaction"]["name"] == "training file"
    assert record["qlearning"]["learned_from"].startswith("3 sequences: the classes of trajectory file")
    assert not np.allclose(record["interaction"]["matrix"], np.round(learn_interaction(data_default_training()), 6))


def data_default_training():
    return inputs.data(1, None, None, envs()).training.sequences


def test_interaction_file_is_used_instead_of_learning(files, replayed, tmp_path):
    rng = np.random.default_rng(0)
    m = rng.dirichlet(np.full(17, 0.3), size=17)
    order = list(reversed(CLASSES))  # any class order
    perm = [CLASSES.index(c) for c in order]
    path = write_json(tmp_path / "i.json", {"classes": order, "matrix": m[np.ix_(perm, perm)].tolist()})
    out = tmp_path / "out"
    args = ["--envs", str(files / "envs"), "--trajectories", str(files / "names.json"), "--interaction", str(path)]
    assert cli_main(["evaluate", *args, "--out", str(out), *RUN]) == 0
    record = json.loads((out / "table1.json").read_text())
    np.testing.assert_allclose(record["interaction"]["matrix"], m, atol=1e-6)
    assert record["interaction"]["name"] == "matrix file" and str(path) in record["interaction"]["given"]
    assert record["interaction"]["learned_from"] is None
    assert record["qlearning"]["learned_from"] == replayed.record["qlearning"]["learned_from"]  # still generated
    rows = read_csv(out / "per_trajectory.csv")
    base = list(csv.DictReader(io.StringIO(output_files(replayed)["per_trajectory.csv"])))
    for a, b in zip(rows, base):  # I does not reach the references
        if a["approach"] in ("static", "oracle", "follower", "qlearning"):
            assert a == b


# --------------------------------------------------------------------------- help flags


def test_per_object_help_flags_change_calls_and_the_planners_w(files, tmp_path, replayed):
    import jax
    import jax.numpy as jnp

    import jaxplace as jp
    from jaxplace.core.belief import significant
    from jaxplace.sim.world import env_world, scene

    # the sofa (a resting object: h = 1 by class) does not need help, the chair (office: 0) does
    help_dir = tmp_path / "envs"
    help_dir.mkdir()
    for stem, env in zip(("a_corridor", "b_flat"), envs()):
        obj = env.to_json()
        if env.name == "corridor":
            obj["objects"][1]["help"] = False
            obj["objects"][2]["help"] = True
        write_json(help_dir / f"{stem}.json", obj)
    traj = {
        "trajectories": [
            {"environment": "corridor", "objects": ["bed", "sofa"], "dwell_s": [2.0, 2.0]},
            {"environment": "corridor", "objects": ["bed", "chair"], "dwell_s": [2.0, 2.0]},
            {"environment": "flat", "objects": ["bed", "fridge"], "dwell_s": [2.0, 2.0]},
            {"environment": "flat", "objects": ["fridge", "table"], "dwell_s": [2.0, 2.0]},
        ]
    }
    path = write_json(tmp_path / "t.json", traj)
    calls = {}
    for label, d in (("class", files / "envs"), ("file", help_dir)):
        out = tmp_path / f"out_{label}"
        assert cli_main(["evaluate", "--envs", str(d), "--trajectories", str(path), "--out", str(out), *RUN]) == 0
        rows = read_csv(out / "per_trajectory.csv")
        calls[label] = [int(r["calls"]) for r in rows if r["approach"] == "jaxplace"]
    assert calls["class"] == [1, 0, 1, 0]  # sofa and fridge call (SPEC 3); chair and table do not
    assert calls["file"] == [0, 1, 1, 0]
    # the planner's w(n) in the closed loop's world sees the file's flags
    env_list, _ = inputs.environments(str(help_dir))
    flagged = evaluate(env_list, path, 0, protocol=inputs.protocol(SETTINGS, env_list), chunk=4)
    flags = np.array([True, False, True, True, False])  # bed, sofa, chair, cup, toilet
    np.testing.assert_array_equal(np.asarray(scene(env_world(flagged.world, 0)).obj_help), flags.astype(np.int32))
    obs = jp.make_observation(cell=[1, 4], theta=0.0, speed=1.0, last_object=0)
    plan = jax.jit(jp.plan)
    got, default = (
        plan(jp.Params().as_arrays(), scene(we), we.fields, ev.model, obs)
        for ev, we in ((flagged, env_world(flagged.world, 0)), (replayed, env_world(replayed.world, 0)))
    )
    sig = np.asarray(significant(got.belief, jnp.ones(5, bool)))  # every object is reachable
    by_hand = (sig & flags).sum(1) / sig.sum(1)
    np.testing.assert_allclose(np.asarray(got.w), by_hand, rtol=1e-6)
    class_flags = np.array([True, True, False, True, False])
    np.testing.assert_allclose(np.asarray(default.w), (sig & class_flags).sum(1) / sig.sum(1), rtol=1e-6)
    assert not np.allclose(np.asarray(got.w), np.asarray(default.w))


# --------------------------------------------------------------------------- dwell settings


def test_recorded_dwells_clip_only_when_asked():
    from jaxplace.sim.sampling import recorded_dwells
    from jaxplace.sim.settings import protocol

    rec = [tf.Recorded(0, (0, 1, 2), (0.0, 3.0, 500.0))]
    same, counts = recorded_dwells(rec, protocol().sampling, 0.1)
    assert same[0].dwell == (0.1, 3.0, 500.0) and counts["raised_to_dt"] == 1
    assert counts["raised_to_record_dwell_min"] == counts["cut_to_record_dwell_max"] == 0
    clipped, counts = recorded_dwells(rec, protocol({"record_dwell_min": 5, "record_dwell_max": 60}).sampling, 0.1)
    assert clipped[0].dwell == (5.0, 5.0, 60.0)
    assert counts == {"dwells": 3, "raised_to_record_dwell_min": 2, "cut_to_record_dwell_max": 1, "raised_to_dt": 0}
    with pytest.raises(ValueError, match="record_dwell_max"):
        protocol({"record_dwell_min": 10, "record_dwell_max": 5})


# --------------------------------------------------------------------------- the MIT activity data through the general path


def test_mit_replay_is_the_general_path_and_unchanged():
    from jaxplace.datasets import mitlab
    from jaxplace.envs import load_builtin
    from jaxplace.sim.settings import protocol

    env = load_builtin("mitlab1")
    w1, w2 = mitlab.split_weeks(mitlab.instances())
    # the replay as it was written before it went through trajectory files
    s2o = {s: i for i, s in enumerate(mitlab.sensor_ids(env))}
    before = []
    for inst in w2:
        r = mitlab.replay_objects(inst, s2o, env.obj_cell, *mitlab.DWELL_CLIP)
        if len(r.objects) >= 2:
            start = f"{inst.date}T{int(inst.start) // 3600:02d}:{int(inst.start) % 3600 // 60:02d}:{int(inst.start) % 60:02d}"
            before.append(tf.Recorded(0, tuple(r.objects), tuple(r.dwell), start))
    data = inputs.data("real", None, None, [env], protocol())
    assert list(data.trajectories.trajectories) == before
    assert mitlab.recorded_trajectories(env) == before
    assert data.training.name == "mitlab1"
    assert data.training.sequences == [s for s in mitlab.class_sequences(w1) if len(s) >= 2]
    # the files are trajectory files like a user's: written out and read back, the same
    env_list = [env]
    obj = mitlab.trajectory_file(None, 2, *mitlab.DWELL_CLIP)
    assert tf.parse_trajectories(json.loads(tf.dumps(obj)), env_list, Where()) == before
    assert all(isinstance(o, str) for t in obj["trajectories"] for o in t["objects"])  # by name
    train = tf.parse_trajectories(mitlab.training_file(), env_list, Where())
    assert tf.class_sequences(train, env_list) == data.training.sequences


# --------------------------------------------------------------------------- convert-log

LOG = """# a hand-made log (any order; ISO times)
start,end,object
2024-03-04T08:00:00,2024-03-04T08:01:00,bed
2024-03-04T08:01:30,2024-03-04T08:01:40,sofa
2024-03-04T08:01:45,2024-03-04T08:02:05,sofa
2024-03-04T08:03:00,2024-03-04T08:03:03,cup
2024-03-04T09:00:00,2024-03-04T09:00:00,toilet
2024-03-04T08:20:00,2024-03-04T08:20:30,chair
2024-03-05T07:00:00,2024-03-05T07:00:30,toilet
2024-03-05T07:04:00,2024-03-05T07:06:00,bed
"""


def corridor_file(tmp_path: Path) -> Path:
    return write_json(tmp_path / "corridor.json", envs()[0].to_json())


def test_convert_log_by_hand(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text(LOG)
    env = corridor_file(tmp_path)
    out = tmp_path / "traj.json"
    assert jaxplace_main(["convert-log", str(log), "--env", str(env), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "8 uses, 1 repeats merged, 2 stretches of fewer than 2 objects left out" in err
    got = json.loads(out.read_text())
    # 08:00 bed, sofa twice (one use, 08:01:30-08:02:05), cup; 08:20 chair alone (a gap of
    # 17 min before it): left out; 09:00 toilet alone: left out; next day toilet, bed
    # (3.5 min gap, below the default 5)
    assert got["trajectories"] == [
        {"environment": "corridor", "objects": ["bed", "sofa", "cup"], "dwell_s": [60.0, 35.0, 3.0],
         "start": "2024-03-04T08:00:00"},
        {"environment": "corridor", "objects": ["toilet", "bed"], "dwell_s": [30.0, 120.0],
         "start": "2024-03-05T07:00:00"},
    ]  # fmt: skip
    # a larger gap joins the chair to the first trajectory; the split keeps trajectories whole
    assert jaxplace_main(["convert-log", str(log), "--env", str(env), "--out", str(out), "--gap-min", "20",
                          "--split-at", "2024-03-05T00:00:00", "--quiet"]) == 0  # fmt: skip
    train, test = (json.loads((tmp_path / f"traj.{s}.json").read_text())["trajectories"] for s in ("train", "test"))
    assert [t["objects"] for t in train] == [["bed", "sofa", "cup", "chair"]]
    assert [t["objects"] for t in test] == [["toilet", "bed"]]
    # a log in seconds, written as CSV: no start
    secs = tmp_path / "secs.csv"
    secs.write_text("start,end,object\n0,60,bed\n70,75.5,cup\n1000,1001,sofa\n1001,1001,toilet\n")
    out_csv = tmp_path / "traj.csv"
    assert jaxplace_main(["convert-log", str(secs), "--env", str(env), "--out", str(out_csv), "--quiet"]) == 0
    rec = tf.load_trajectories(out_csv, envs()[:1])
    assert rec == [tf.Recorded(0, (0, 3), (60.0, 5.5)), tf.Recorded(0, (1, 4), (1.0, 0.0))]


def test_segments_and_merges():
    u = [activity_log.Use(i, s, e, o, None) for i, (s, e, o) in enumerate([(0, 100, 0), (10, 20, 1), (390, 400, 2)])]
    # overlapping uses: the gap is measured from the latest end (100 s), so 290 s < 300 s
    assert [[x.object for x in s] for s in activity_log.segments(u, 300.0)] == [[0, 1, 2]]
    assert [[x.object for x in s] for s in activity_log.segments(u, 200.0)] == [[0, 1], [2]]
    m = activity_log.merge_repeats([u[0], u[1]._replace(object=0), u[2]])
    assert [(x.start, x.end, x.object) for x in m] == [(0, 100, 0), (390, 400, 2)]


# --------------------------------------------------------------------------- the worked example


def test_worked_example_from_a_log_to_a_table(tmp_path, capsys):
    """docs/own-data.md's worked example: convert the example log, split at a day, evaluate."""
    traj = tmp_path / "home.json"
    assert jaxplace_main(["convert-log", str(EXAMPLES / "log.csv"), "--env", str(EXAMPLES / "home.json"),
                          "--out", str(traj), "--split-at", "2024-03-07T00:00:00"]) == 0  # fmt: skip
    assert "wrote" in capsys.readouterr().err
    train, test = tmp_path / "home.train.json", tmp_path / "home.test.json"
    out = tmp_path / "results"
    assert jaxplace_main(["evaluate", "--envs", str(EXAMPLES / "home.json"), "--trajectories", str(test),
                          "--train", str(train), "--out", str(out), *FAST]) == 0  # fmt: skip
    record = json.loads((out / "table1.json").read_text())
    n_test = len(json.loads(test.read_text())["trajectories"])
    assert record["trajectories"] == record["recorded"]["trajectories"] == n_test
    assert record["interaction"]["name"] == "training file"
    md = (out / "table1.md").read_text()
    assert all(f"| {label}" in md for label in ("jaxplace", "Predictive", "Q-learning", "Follower", "Oracle"))
    rows = read_csv(out / "per_trajectory.csv")
    assert all(r["start"].startswith(("2024-03-07", "2024-03-08")) for r in rows)


# --------------------------------------------------------------------------- bad input


def traj_with(**changes) -> dict:
    t = {"environment": "corridor", "objects": ["bed", "sofa"], "dwell_s": [1.0, 2.0]} | changes
    return {"trajectories": [t, TRAJ["trajectories"][1]]}


BAD_TRAJECTORIES = {  # JSON: file content, field, words
    "unknown_object": (traj_with(objects=["bed", "fridge"]), "trajectories[0].objects[1]", "no object named 'fridge'"),
    "empty_name": (traj_with(objects=["", "sofa"]), "trajectories[0].objects[0]", "empty"),
    "index_out_of_range": (traj_with(objects=[0, 7]), "trajectories[0].objects[1]", "out of range"),
    "unknown_environment": (traj_with(environment="kitchen"), "trajectories[0].environment", "'kitchen'"),
    "no_environment_of_two": (
        {"trajectories": [{"objects": [0, 1], "dwell_s": [1, 1]}]},
        "trajectories[0].environment",
        "missing",
    ),  # fmt: skip
    "lengths_differ": (traj_with(dwell_s=[1.0]), "trajectories[0].dwell_s", "1 dwell(s) for 2 objects"),
    "one_object": (traj_with(objects=["bed"], dwell_s=[1.0]), "trajectories[0].objects", "at least 2"),
    "negative_dwell": (traj_with(dwell_s=[1.0, -2.0]), "trajectories[0].dwell_s[1]", ">= 0"),
    "nan_dwell": (
        '{"trajectories": [{"environment": "corridor", "objects": [0, 1], "dwell_s": [NaN, 1]}]}',
        "trajectories[0].dwell_s[0]",
        "finite",
    ),  # fmt: skip
    "infinite_dwell": (traj_with(dwell_s=[1.0, 1e999]), "trajectories[0].dwell_s[1]", "finite"),
    "unknown_key": (traj_with(colour="red"), "trajectories[0].colour", "unknown key"),
    "unknown_top_key": ({"trajectory": []}, "trajectory", "unknown key"),
    "bad_start": (traj_with(start="yesterday"), "trajectories[0].start", "ISO time"),
    "empty": ({"trajectories": []}, "trajectories", "must not be empty"),
}

BAD_CSV = {  # CSV text, line, field, words
    "unknown_object": (
        "trajectory,environment,object,dwell_s\n0,corridor,bed,1\n0,,fridge,2\n",
        3,
        "object",
        "no object named 'fridge'",
    ),  # fmt: skip
    "bad_dwell": ("trajectory,environment,object,dwell_s\n0,corridor,bed,1\n0,,sofa,soon\n", 3, "dwell_s", "soon"),
    "negative_dwell": ("trajectory,environment,object,dwell_s\n0,corridor,bed,-1\n0,,sofa,1\n", 2, "dwell_s", ">= 0"),
    "one_object": ("trajectory,environment,object,dwell_s\n0,corridor,bed,1\n", 2, "object", "at least 2"),
    "unknown_column": ("trajectory,environment,object,dwell_s,room\n", 1, "room", "unknown column"),
    "missing_column": ("trajectory,environment,object\n0,corridor,bed\n", 1, "dwell_s", "missing required column"),
    "not_consecutive": (
        "trajectory,environment,object,dwell_s\na,corridor,bed,1\na,,sofa,1\nb,corridor,cup,1\nb,,bed,1\na,,cup,1\n",
        6,
        "trajectory",
        "consecutive",
    ),  # fmt: skip
    "environment_changes": (
        "trajectory,environment,object,dwell_s\n0,corridor,bed,1\n0,flat,cup,1\n",
        3,
        "environment",
        "differs",
    ),  # fmt: skip
}


def _bad_run(args, out: Path, capsys) -> str:
    rc = jaxplace_main(args)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert not out.exists()
    return err


def _evaluate_args(files, out, *flags):
    return ["evaluate", "--envs", str(files / "envs"), "--out", str(out), *flags, "--quiet"]


@pytest.mark.parametrize("case", sorted(BAD_TRAJECTORIES))
@pytest.mark.parametrize("flag", ["--trajectories", "--train"])
def test_bad_trajectory_file(case, flag, files, tmp_path, capsys):
    content, field, words = BAD_TRAJECTORIES[case]
    path = tmp_path / "bad.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    out = tmp_path / "out"
    flags = [flag, str(path)] + (["--trajectories", str(files / "names.json")] if flag == "--train" else [])
    err = _bad_run(_evaluate_args(files, out, *flags), out, capsys)
    assert f"{path}: field '{field}'" in err and words in err, err


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_trajectory_csv(case, files, tmp_path, capsys):
    text, line, field, words = BAD_CSV[case]
    path = tmp_path / "bad.csv"
    path.write_text(text)
    out = tmp_path / "out"
    err = _bad_run(_evaluate_args(files, out, "--trajectories", str(path)), out, capsys)
    assert f"{path}: line {line}: field '{field}'" in err and words in err, err


def _matrix(**changes):
    m = {"classes": list(CLASSES), "matrix": np.full((17, 17), 1 / 17).tolist()} | changes
    return m


BAD_INTERACTIONS = {
    "not_17_rows": (_matrix(matrix=np.full((16, 17), 1 / 17).tolist()), "matrix", "17x17"),
    "short_row": (_matrix(matrix=[[1.0]] + np.full((16, 17), 1 / 17).tolist()), "matrix[0]", "17x17"),
    "row_sum": (_matrix(matrix=[[0.5] * 17] + np.full((16, 17), 1 / 17).tolist()), "matrix[0]", "sums to 8.5"),
    "negative": (_matrix(matrix=[[-1.0] + [2 / 16] * 16] + np.full((16, 17), 1 / 17).tolist()), "matrix[0][0]", ">= 0"),
    "unknown_key": (_matrix(colour="red"), "colour", "unknown key"),
    "unknown_class": (_matrix(classes=["spaceship"] + list(CLASSES[1:])), "classes[0]", "unknown class"),
}


@pytest.mark.parametrize("case", sorted(BAD_INTERACTIONS))
def test_bad_interaction_file(case, files, tmp_path, capsys):
    obj, field, words = BAD_INTERACTIONS[case]
    path = write_json(tmp_path / "i.json", obj)
    out = tmp_path / "out"
    flags = ["--trajectories", str(files / "names.json"), "--interaction", str(path)]
    err = _bad_run(_evaluate_args(files, out, *flags), out, capsys)
    assert f"{path}: field '{field}'" in err and words in err, err


def test_bad_environment_and_scenario_keys(files, tmp_path, capsys):
    env = envs()[0].to_json()
    path = write_json(tmp_path / "env.json", env | {"colour": "red"})
    out = tmp_path / "out"
    err = _bad_run(["evaluate", "--envs", str(path), "--out", str(out), "--quiet"], out, capsys)
    assert f"{path}: field 'colour': unknown key" in err
    env["objects"][0]["size"] = 2
    path = write_json(tmp_path / "env2.json", env)
    err = _bad_run(["evaluate", "--envs", str(path), "--out", str(out), "--quiet"], out, capsys)
    assert f"{path}: field 'objects[0].size': unknown key" in err
    scenario = envs()[0].to_json() | {"human": {"cell": [1, 2], "theta": 0.0, "speed": 1.0}, "robots": []}
    path = write_json(tmp_path / "scenario.json", scenario)
    err = _bad_run(["plan", str(path), "--out", str(out)], out, capsys)
    assert f"{path}: scenario 0: field 'robots': unknown key" in err


BAD_LOGS = {  # log text, line, field, words
    "unparseable_start": ("start,end,object\n0,1,bed\nnoon,2,sofa\n", 3, "start", "unparseable time 'noon'"),
    "unparseable_end": ("start,end,object\n2024-03-04T08:00:00,2024-03-04T25:00:00,bed\n", 2, "end", "unparseable"),
    "end_before_start": ("start,end,object\n0,10,bed\n20,15,sofa\n", 3, "end", "before the start"),
    "mixed_kinds": (
        "start,end,object\n0,10,bed\n2024-03-04T08:00:00,2024-03-04T08:00:05,sofa\n",
        3,
        "start",
        "ISO times",
    ),  # fmt: skip
    "unknown_object": ("start,end,object\n0,10,bed\n12,15,fridge\n", 3, "object", "no object named 'fridge'"),
    "nan_time": ("start,end,object\n0,10,bed\nnan,15,sofa\n", 3, "start", "finite"),
    "unknown_column": ("start,end,object,room\n", 1, "room", "unknown column"),
    "missing_column": ("start,object\n0,bed\n", 1, "end", "missing required column"),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_bad_log(case, tmp_path, capsys):
    text, line, field, words = BAD_LOGS[case]
    log = tmp_path / "log.csv"
    log.write_text(text)
    out = tmp_path / "traj.json"
    err = _bad_run(["convert-log", str(log), "--env", str(corridor_file(tmp_path)), "--out", str(out)], out, capsys)
    assert f"{log}: line {line}: field '{field}'" in err and words in err, err


@pytest.mark.parametrize(
    ("flags", "words"),
    [
        (["--split-at", "100"], "the log has ISO times"),  # a time of the other kind
        (["--split-at", "2030-01-01T00:00:00"], "no trajectory begins at or after"),
        (["--gap-min", "0.1"], "no trajectory of at least 2 objects"),
    ],
)
def test_bad_split_or_empty_output(flags, words, tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("start,end,object\n2024-03-04T08:00:00,2024-03-04T08:01:00,bed\n"
                   "2024-03-04T08:02:00,2024-03-04T08:03:00,sofa\n")  # fmt: skip
    out = tmp_path / "traj.json"
    rc = jaxplace_main(["convert-log", str(log), "--env", str(corridor_file(tmp_path)), "--out", str(out), *flags])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err, err
    assert not any(p.name.startswith("traj") for p in tmp_path.iterdir())


def test_python_recorded_trajectories_are_checked(files):
    env_list = envs()
    with pytest.raises(InputError, match="out of range"):
        inputs.data([tf.Recorded(0, (0, 9), (1.0, 1.0))], None, None, env_list)
    with pytest.raises(InputError, match="finite"):
        inputs.data([tf.Recorded(1, (0, 1), (1.0, float("nan")))], None, None, env_list)
