"""Exact pruning of the robot's candidate cells (a speed-up of SPEC 9, same answers).

``U(X) = sum_j a_j g_j(X)`` with ``a >= 0`` and ``g_j = 1 / (d_j + eps_d)`` over the
helpable objects. A cell X can never be the chosen target if another cell Y of its
connected component

* has ``g(Y) >= g(X)`` for every object and comes first in row-major order
  (then ``U(Y) >= U(X)`` for every ``a``, and ties go to Y), or
* has ``g_j(Y) > g_j(X)`` for every object reachable in that component
  (then ``U(Y) > U(X)`` whenever any help is expected there at all).

Removing such cells keeps the first maximiser for every possible ``a``: if the true
target M were removed by Y, Y would be an earlier cell with ``U(Y) >= U(M)`` or a
cell with ``U(Y) > U(M)``; either contradicts M being the first maximiser. What is
left is a Pareto front, typically a few hundred of several thousand cells, so
evaluating ``U`` only there is much cheaper and picks the same target (up to float
rounding in exact ties).

The pruning costs ``O(F^2 K)`` for F free cells: done once per map (and per help
flags and ``eps_d``), on maps of up to ``MAX_PRUNE_CELLS`` cells; larger maps keep
every free cell as a candidate.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace.interaction import NUM_CLASSES

MAX_PRUNE_CELLS = 128 * 128
_BLOCK = 256


class Candidates(NamedTuple):
    """Cells that can be the target, in row-major order, padded with -1."""

    index: Int[Array, " P"]  # flat cell index; -1 for padding
    obj: Int[Array, " Kh"]  # the helpable objects (only they enter U); -1 for padding
    inv_dist: Float[Array, "Kh P"]  # 1 / (d_j + eps_d) of those objects at those cells; 0 padding


def _keep_mask(inv_dist: Float[Array, "K H W"], free: Bool[Array, "H W"], label: Int[Array, "H W"], helpable: Bool[Array, " K"]) -> Bool[Array, " HW"]:
    k, h, w = inv_dist.shape
    g = jnp.where(helpable[:, None], inv_dist.reshape(k, h * w), 0.0).T  # [HW, K]
    lab = jnp.where(free, label, -1).reshape(-1)
    n = h * w
    pad = (-n) % _BLOCK
    idx = jnp.arange(n + pad)
    g_x = jnp.pad(g, ((0, pad), (0, 0)))
    lab_x = jnp.pad(lab, (0, pad), constant_values=-1)

    def block(start):
        gx = jax.lax.dynamic_slice_in_dim(g_x, start, _BLOCK)  # [b, K]
        lx = jax.lax.dynamic_slice_in_dim(lab_x, start, _BLOCK)
        ix = jax.lax.dynamic_slice_in_dim(idx, start, _BLOCK)
        same = (lx[:, None] == lab[None, :]) & (lx[:, None] >= 0)  # [b, HW]
        ge = jnp.all(g[None, :, :] >= gx[:, None, :], axis=-1)
        gt = jnp.all((g[None, :, :] > gx[:, None, :]) | (gx[:, None, :] == 0), axis=-1)
        earlier = jnp.arange(n)[None, :] < ix[:, None]
        other = jnp.arange(n)[None, :] != ix[:, None]
        dominated = jnp.any(same & other & ((ge & earlier) | gt), axis=1)
        return (lx >= 0) & ~dominated

    keep = jax.lax.map(block, jnp.arange(0, n + pad, _BLOCK))
    return keep.reshape(-1)[:n]


_keep_mask_jit = jax.jit(_keep_mask)


def helpable_objects(obj_class, obj_valid, help_by_class) -> np.ndarray:
    cls = np.clip(np.asarray(obj_class), 0, NUM_CLASSES - 1)
    return np.asarray(help_by_class)[cls] & np.asarray(obj_valid)


def prune(scene, fields, model, *, size: int | None = None) -> Candidates:
    """Candidate cells for one scene (host call: it syncs to size the result).

    ``size``: pad to this many cells (must hold them all); default: the count
    rounded up to a multiple of 128, so similar maps share compiled shapes.
    """
    free = np.asarray(scene.free)
    helpable = helpable_objects(scene.obj_class, scene.obj_valid, model.help)
    if free.size <= MAX_PRUNE_CELLS:
        keep = np.asarray(_keep_mask_jit(fields.inv_dist, scene.free, fields.label, jnp.asarray(helpable)))
    else:
        keep = free.reshape(-1).copy()
    idx = np.flatnonzero(keep).astype(np.int32)
    p = size if size is not None else max(128, int(np.ceil(len(idx) / 128.0)) * 128)
    if len(idx) > p:
        raise ValueError(f"prune: {len(idx)} candidate cells do not fit size={p}")
    padded = np.full(p, -1, np.int32)
    padded[: len(idx)] = idx
    k = fields.inv_dist.shape[0]
    obj = np.flatnonzero(helpable).astype(np.int32)
    if obj.size == 0:
        obj = np.array([-1], np.int32)
    inv = np.asarray(fields.inv_dist).reshape(k, -1)[np.maximum(obj, 0)]
    inv_c = np.where((padded[None, :] >= 0) & (obj[:, None] >= 0), inv[:, np.maximum(padded, 0)], 0.0)
    return Candidates(jnp.asarray(padded), jnp.asarray(obj), jnp.asarray(inv_c.astype(np.float32)))


def select_candidate(
    a: Float[Array, " K"],
    cand: Candidates,
    label: Int[Array, "H W"],
    robot: Int[Array, "2"],
) -> tuple[Int[Array, "2"], Float[Array, ""]]:
    """``utility.select_target`` over the pruned candidates only (same tie rule:
    the candidates are in row-major order and ``argmax`` takes the first)."""
    h, w = label.shape
    a_h = jnp.where(cand.obj >= 0, a[jnp.maximum(cand.obj, 0)], 0.0)
    u = jnp.dot(a_h, cand.inv_dist, precision=jax.lax.Precision.HIGHEST)  # [P]
    flat_lab = label.reshape(-1)
    ok = (cand.index >= 0) & (flat_lab[jnp.maximum(cand.index, 0)] == label[robot[0], robot[1]])
    masked = jnp.where(ok, u, -jnp.inf)
    i = jnp.argmax(masked)
    umax = masked[i]
    cell = cand.index[i]
    best = jnp.stack([cell // w, cell % w]).astype(jnp.int32)
    go = umax > 0
    return jnp.where(go, best, robot), jnp.where(jnp.isfinite(umax), jnp.maximum(umax, 0.0), 0.0)
