"""The batch runner (``jaxplace.base.batching``): the layouts cover every item once and
pad with copies of real items, the results come back in input order with the padding
dropped, batched equals one by one, and splitting the calls over several devices
changes nothing.

The devices test splits the CPU into 4 host devices (``--xla_force_host_platform_device_count``),
which must happen before JAX starts, so it runs in a subprocess.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.base import batching
from jaxplace.base.devices import Processes, process_slice

ROOT = Path(__file__).resolve().parents[2]


def covered(calls) -> list[int]:
    return [int(i) for c in calls for i in c.items]


@pytest.mark.parametrize("n,per,size,fill", [(7, 3, None, "first"), (7, 3, 4, "last"), (1, 5, 8, "first"), (8, 4, None, "last")])
def test_chunk_calls_cover_every_item_once_and_pad_with_real_items(n, per, size, fill):
    items = np.random.default_rng(n).permutation(100)[:n]
    calls = batching.chunk_calls(items, per, size, fill=fill)
    assert covered(calls) == items.tolist()  # every item once, in order
    for c in calls:
        assert c.index.shape == ((size or per),) and c.real.shape == c.index.shape
        part = c.items
        assert np.all(c.index[~c.real] == (part[0] if fill == "first" else part[-1]))
        assert c.count == len(part) and np.all(c.real[: len(part)]) and not np.any(c.real[len(part) :])


def test_unpadded_chunk_calls_hold_only_their_items():
    calls = batching.chunk_calls(np.arange(10, 20), 4, pad=False)
    assert [c.index.tolist() for c in calls] == [[10, 11, 12, 13], [14, 15, 16, 17], [18, 19]]
    assert all(c.real.all() for c in calls)


def test_chunk_calls_refuse_a_batch_smaller_than_the_chunk():
    with pytest.raises(ValueError):
        batching.chunk_calls(np.arange(10), 4, 3)


def test_group_calls_hold_every_group_in_every_call():
    groups = [np.array([5, 9, 2, 7, 11]), np.array([0]), np.array([3, 4, 8])]
    calls = batching.group_calls(groups, 2)
    assert len(calls) == 3 and all(c.index.shape == (3, 2) for c in calls)
    for g, row in zip(groups, range(3)):
        assert [int(i) for c in calls for i in c.index[row][c.real[row]]] == g.tolist()
        for c in calls:
            assert np.all(c.index[row][~c.real[row]] == g[0])  # padded with the group's first item
    assert sorted(covered(calls)) == sorted(np.concatenate(groups).tolist())


@pytest.mark.parametrize("largest,most,multiple", [(67, 32, 1), (67, 32, 4), (10, 3, 1), (1, 128, 3), (5, 0, 1)])
def test_balanced_calls_are_even_and_fit(largest, most, multiple):
    per = batching.balanced(largest, most, multiple)
    calls = -(-largest // per)
    assert per % multiple == 0 and per * calls >= largest
    assert calls == -(-largest // max(1, most)) or per > max(1, most)  # as few calls as the chunk allows
    assert per * (calls - 1) < largest  # no call is padding only


def test_sizes_from_memory_and_buckets():
    assert batching.memory_chunk(1000, 100, 64) == 10
    assert batching.memory_chunk(1000, 100, 4) == 4
    assert batching.memory_chunk(10, 100, 64) == 1
    assert batching.bucketed_size(5, 16) == 8  # one call: the batch bucket
    assert batching.bucketed_size(40, 16) == 16  # several calls: the chunk
    assert batching.bucketed_size(5, 16, 3) == 9  # a multiple of the devices


def f(x, y):
    """A function of one item that is not trivially vectorisable."""
    return {"a": jnp.sin(x) * y[0] + jnp.cumsum(y), "b": (x > 0.3).astype(jnp.int32)}


f_batch = jax.jit(jax.vmap(f))


def test_batched_equals_one_by_one_padding_dropped_order_kept():
    rng = np.random.default_rng(0)
    n = 23
    x = rng.normal(size=n).astype(np.float32)
    y = rng.normal(size=(n, 5)).astype(np.float32)
    env = rng.integers(0, 3, n)
    groups = [np.flatnonzero(env == e) for e in range(3)]
    calls = batching.group_calls(groups, batching.balanced(max(map(len, groups)), 4))
    seen = []

    def step(call, batch):
        bx, by = batch
        out = f_batch(bx.reshape(-1), by.reshape((-1, 5)))
        return jax.tree_util.tree_map(lambda v: v.reshape(call.index.shape + v.shape[1:]), out)

    def inputs(call):
        return x[call.index], y[call.index]

    out = batching.run(calls, step, inputs, n=n, progress=seen.append)
    alone = [jax.jit(f)(x[i], y[i]) for i in range(n)]
    for i in range(n):
        np.testing.assert_array_equal(out["a"][i], np.asarray(alone[i]["a"]))
        assert out["b"][i] == int(alone[i]["b"])
    assert sum(seen) == n and len(seen) == len(calls)
    flat = batching.run(batching.chunk_calls(np.arange(n), 8), lambda c, b: f_batch(*b), inputs, n=n, ahead=2)
    np.testing.assert_array_equal(flat["a"], out["a"])
    np.testing.assert_array_equal(flat["b"], out["b"])


def test_scatter_keeps_leading_axes():
    call = batching.group_calls([np.array([2, 0]), np.array([1])], 2)[0]
    res = np.arange(3 * 2 * 2).reshape(3, 2, 2)  # [lead, G, per]
    out = batching.scatter(None, call, res, 3, axis=1)
    assert out.shape == (3, 3)
    np.testing.assert_array_equal(out[:, [2, 0, 1]], res[:, call.real])


def test_dispatch_keeps_calls_ahead_in_order():
    calls = batching.chunk_calls(np.arange(10), 3)
    order = []

    def step(call, _):
        order.append(("dispatch", int(call.index[0])))
        return np.asarray(call.index)

    for call, res in batching.dispatch(calls, step, ahead=1):
        order.append(("collect", int(call.index[0])))
        np.testing.assert_array_equal(res, call.index)
    assert order == [
        ("dispatch", 0), ("dispatch", 3), ("collect", 0), ("dispatch", 6), ("collect", 3),
        ("dispatch", 9), ("collect", 6), ("collect", 9),
    ]  # fmt: skip


def test_merged_process_shares_are_the_whole():
    n = 11
    whole = {"m": np.arange(n * 2).reshape(n, 2), "t": np.arange(n) * 0.5}
    for count in (1, 2, 3):
        shares = [process_slice(n, Processes(i, count)) for i in range(count)]
        parts = [jax.tree_util.tree_map(lambda v, s=s: v[s], whole) for s in shares]
        merged = batching.merge(parts)
        for k in whole:
            np.testing.assert_array_equal(merged[k], whole[k])


SHARD_SCRIPT = r"""
import json, sys
import jax, jax.numpy as jnp, numpy as np
from jaxplace.base import batching, devices

def f(x, y):
    return jnp.sin(x) * y[0] + jnp.cumsum(y)

f_batch = jax.jit(jax.vmap(jax.vmap(f)))
rng = np.random.default_rng(1)
n = 29
x = rng.normal(size=n).astype(np.float32)
y = rng.normal(size=(n, 5)).astype(np.float32)
env = rng.integers(0, 2, n)
groups = [np.flatnonzero(env == e) for e in range(2)]
out = {}
for d in (1, 3):
    mesh = devices.local_mesh(d)
    calls = batching.group_calls(groups, batching.balanced(max(map(len, groups)), 5, mesh.size))
    shardings = []

    def step(call, batch):
        sharding = getattr(batch[0], "sharding", None)  # numpy on one device: placed by the call
        shardings.append(1 if sharding is None else len(sharding.device_set))
        return f_batch(*batch)

    res = batching.run(calls, step, lambda c: (x[c.index], y[c.index]), n=n, mesh=mesh, shard_axis=1)
    out[d] = {"res": res.tolist(), "devices": sorted(set(shardings)), "per": int(calls[0].index.shape[1])}
print(json.dumps(out))
"""


def test_sharded_over_several_devices_equals_one_device():
    e = dict(os.environ)
    e["XLA_FLAGS"] = f"{e.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4".strip()  # the run's flags (conftest.py) kept
    e["JAX_PLATFORMS"] = "cpu"
    e["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), e.get("PYTHONPATH", "")) if p)
    r = subprocess.run([sys.executable, "-c", SHARD_SCRIPT], env=e, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    one, three = out["1"], out["3"]
    assert one["devices"] == [1] and three["devices"] == [3] and three["per"] % 3 == 0
    assert one["res"] == three["res"]
