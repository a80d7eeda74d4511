"""The MIT activity data, subject 1: the shipped mitlab1 environment, the activities parser,
the learned interaction models and the replayed trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from jaxplace.base.errors import InputError
from jaxplace.datasets import mitlab

GOOD = """Bathing,4/1/2003,20:41:35,21:32:50
100,68,93
Toilet Flush,Sink faucet - hot,Shower faucet
20:51:52,21:5:23,20:51:58,
21:5:20,23:10:23,20:52:5,
Toileting,4/2/2003,23:50:0,0:10:0
100,68
Toilet Flush,Sink faucet - hot
23:55:1,0:2:3
23:56:0,0:2:30
"""


def test_parser_quirks():
    a, b = mitlab.parse_activities_text(GOOD)
    assert a.label == "Bathing" and a.line == 1 and str(a.date) == "2003-04-01"
    # unpadded 21:5:23 = 76123 s; sensors reordered by activation time
    assert a.sensors == ("100", "93", "68")
    assert a.activation == (20 * 3600 + 51 * 60 + 52.0, 20 * 3600 + 51 * 60 + 58.0, 21 * 3600 + 5 * 60 + 23.0)
    # the sink's deactivation 23:10:23 is after the activity's end 21:32:50: kept as recorded
    assert a.deactivation[2] == 23 * 3600 + 10 * 60 + 23.0 > a.end
    # times past midnight count as the next day
    assert b.end == 86400.0 + 600.0 and b.activation[1] == 86400.0 + 123.0


@pytest.mark.parametrize(
    ("text", "line"),
    [
        (GOOD.replace("100,68,93", "100,68"), 3),  # the objects line is longer than the sensor line
        (GOOD.replace("21:5:23", "21:5:x"), 4),
        (GOOD.replace("0:2:30", "0:2:30\nExtra,4/2/2003,1:0:0,1:1:0"), 11),  # incomplete block
        (GOOD.replace("4/2/2003", "2003-04-02"), 6),
    ],
)
def test_parser_rejects_malformed(text, line):
    with pytest.raises(InputError, match=f"line {line}:"):
        mitlab.parse_activities_text(text, "x.csv")


def test_mitlab1_objects_free_and_reachable():
    import jax.numpy as jnp

    from jaxplace.core.geodesic import geodesic_distance
    from jaxplace.envs import builtin_names, load_builtin

    assert "mitlab1" in builtin_names()
    env = load_builtin("mitlab1")
    assert env.num_objects >= 17
    assert env.free[env.obj_cell[:, 0], env.obj_cell[:, 1]].all()
    d = np.asarray(geodesic_distance(jnp.asarray(env.free), jnp.asarray(env.obj_cell), jnp.float32(env.resolution)))
    assert np.isfinite(d[:, env.obj_cell[:, 0], env.obj_cell[:, 1]]).all()


def test_weeks_and_interaction_models():
    inst = mitlab.instances()
    w1, w2 = mitlab.split_weeks(inst)
    assert len(w1) + len(w2) == len(inst) and w1 and w2
    assert max(i.date for i in w1) < min(i.date for i in w2)
    assert {i.line for i in w1}.isdisjoint({i.line for i in w2})
    from jaxplace.core.interaction import learn_interaction
    from jaxplace.sim.routines import training_sequences

    m = mitlab.interaction_model()
    assert m.shape == (17, 17) and (m > 0).all()
    np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-12)
    assert not np.allclose(m, learn_interaction(training_sequences(0)))
    seqs = mitlab.class_sequences(w1)
    np.testing.assert_array_equal(m, learn_interaction(seqs))
    assert all(a != b for s in seqs for a, b in zip(s[:-1], s[1:]))  # repeats merged


def test_real_trajectories():
    from jaxplace.envs import load_builtin
    from jaxplace.sim.sampling import replay
    from jaxplace.sim.settings import Sampling

    env, cfg = load_builtin("mitlab1"), Sampling()
    recorded = mitlab.recorded_trajectories(env, cfg.dwell_min, cfg.dwell_max)
    t = replay(recorded, [env], seed=3, sampling=cfg)
    _, w2 = mitlab.split_weeks(mitlab.instances())
    assert 0 < len(t.env) <= len(w2)
    n = t.num_objects
    assert (n >= 2).all() and t.objects.shape[1] == cfg.max_objects
    valid = t.objects >= 0
    assert (t.objects[valid] < env.num_objects).all()
    assert ((t.dwell[valid] >= cfg.dwell_min) & (t.dwell[valid] <= cfg.dwell_max)).all()
    assert (t.speed[:, 0] == 0).all() and (t.waypoint == -1).all()
    assert env.free[t.robot_start[:, 0], t.robot_start[:, 1]].all()
    t2 = replay(recorded, [env], seed=3, sampling=cfg)
    np.testing.assert_array_equal(t.robot_start, t2.robot_start)
