"""``base.memo``: content keys and the bounded store; the evaluation's world tables
reused only for the same inputs, and the same arrays either way."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxplace.base import memo
from jaxplace.evaluation import pipeline
from tests.fixtures import PROTO, corridor_env, flat_env


def test_equal_content_gives_equal_keys_and_any_change_another():
    a = {"x": np.arange(6, dtype=np.int32).reshape(2, 3), "s": [["bed", "sofa"]], "n": 3}
    b = {"n": 3, "s": [["bed", "sofa"]], "x": np.arange(6, dtype=np.int32).reshape(2, 3)}
    assert memo.key(a) == memo.key(b)
    changed = [
        {**a, "x": a["x"].astype(np.int64)},  # dtype
        {**a, "x": a["x"].reshape(3, 2)},  # shape
        {**a, "x": a["x"] + (np.arange(6).reshape(2, 3) == 5)},  # one element
        {**a, "s": [["bed", "sofa", "cup"]]},
        {**a, "n": 3.0},  # type
        {**a, "m": 3},
    ]
    keys = {memo.key(c) for c in changed}
    assert memo.key(a) not in keys and len(keys) == len(changed)
    # a large array inside a dataclass is digested whole (its repr abbreviates)
    env, other = corridor_env(), corridor_env()
    free = other.free.copy()
    free[1, 11] = False
    assert memo.key(env) == memo.key(corridor_env()) != memo.key(dataclasses.replace(other, free=free))
    with pytest.raises(TypeError):
        memo.key(object())


def test_the_store_keeps_the_most_recent_and_makes_arrays_read_only():
    m, calls = memo.Memo(2), []

    def compute(v):
        calls.append(v)
        return (np.full(3, v), [np.zeros(2)])

    for k in ("a", "b", "a", "c", "a", "b"):
        value, hit = m.get_or_compute(k, lambda k=k: compute(k))
    assert calls == ["a", "b", "c", "b"] and len(m) == 2  # "b" dropped when "c" came
    with pytest.raises(ValueError):
        value[0][0] = 1.0
    with pytest.raises(ValueError):
        value[1][0][0] = 1.0


def test_a_second_setup_of_the_same_homes_reuses_the_tables_and_gives_the_same_arrays():
    pipeline.TABLES.clear()
    envs, proto = [corridor_env(), flat_env()], PROTO
    first = pipeline.setup(envs, 4, 0, protocol=proto)
    again = pipeline.setup([corridor_env(), flat_env()], 6, 0, protocol=proto)
    other_seed = pipeline.setup(envs, 4, 1, protocol=proto)
    assert not first.timing_s["tables_reused"] and again.timing_s["tables_reused"]
    assert not other_seed.timing_s["tables_reused"]  # the Q-learning baseline walks its seed's paths
    pipeline.TABLES.clear()
    fresh = pipeline.setup(envs, 6, 0, protocol=proto)
    assert not fresh.timing_s["tables_reused"]
    for a, b in ((fresh.world, again.world), (fresh.tables, again.tables), (fresh.trajectories, again.trajectories)):
        leaves, others = jax.tree.leaves(a), jax.tree.leaves(b)
        assert len(leaves) == len(others) > 0
        for x, y in zip(leaves, others):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
