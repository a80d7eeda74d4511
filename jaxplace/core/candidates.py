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

A second, stronger rule then removes X when a *convex combination* of other cells
of its component beats it strictly in every object reachable there:
``sum_Y lam_Y g(Y) > g(X)``. Then for every ``a >= 0`` with any help expected,
``U(X) < sum_Y lam_Y U(Y) <= max_Y U(Y)``, so X is never a maximiser; the first
maximiser of every ``a`` survives whatever else is removed. The weights ``lam`` are
found by playing the matrix game ``min_j max_Y g_j(Y) - g_j(X)`` with multiplicative
weights for j and best responses for Y (``Pruning.hull_rounds`` rounds, Y among the
``Pruning.hull_support`` strongest cells); a cell is removed only if the average of the best
responses verifiably dominates it, so an unconverged game can only keep a cell, never
wrongly remove one. On apartment maps this leaves a few dozen cells (the objects and
a few cells beside clusters of them).

The pruning costs ``O(F^2 K)`` for F free cells: done once per map (and per help
flags and ``eps_d``), on maps of up to ``Pruning.max_cells`` cells; larger maps keep
every free cell as a candidate.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base.entry import any_tracer
from jaxplace.core.interaction import NUM_CLASSES
from jaxplace.core.utility import soft_argmax


class Pruning(NamedTuple):
    """Settings of ``prune`` (host-side; the rules stay exact whatever they are)."""

    hull: bool = True  # also apply the convex-combination rule
    hull_rounds: int = 256  # rounds of the matrix game per cell
    hull_support: int = 128  # candidate cells Y of the game (the strongest by sum of g)
    max_cells: int = 128 * 128  # larger maps keep every free cell (the pruning costs O(F^2 K))


_BLOCK = 256


class Candidates(NamedTuple):
    """Cells that can be the target, in row-major order, padded with -1."""

    index: Int[Array, " P"]  # flat cell index; -1 for padding
    obj: Int[Array, " Kh"]  # the helpable objects (only they enter U); -1 for padding
    inv_dist: Float[Array, "Kh P"]  # 1 / (d_j + eps_d) of those objects at those cells; 0 padding


def _keep_mask(
    inv_dist: Float[Array, "K H W"], free: Bool[Array, "H W"], label: Int[Array, "H W"], helpable: Bool[Array, " K"]
) -> Bool[Array, " HW"]:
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


def _hull_keep(
    g: Float[Array, "P K"], lab: Int[Array, " P"], support: Int[Array, " S"], rounds: int
) -> Bool[Array, " P"]:
    """False where a convex combination of support cells of the same component
    strictly beats the cell in every object with ``g > 0`` there (see module doc)."""
    gs = g[support]  # [S, K]
    ls = lab[support]

    def one(gx, lx, ix):
        rel = gx > 0  # objects reachable in this component
        m = gs - gx[None, :]  # [S, K] how much each support cell beats X per object
        ok_y = (ls == lx) & (support != ix)
        scale = jnp.maximum(jnp.max(jnp.abs(jnp.where(rel[None, :], m, 0.0))), 1e-12)
        eta = jnp.sqrt(8.0 * jnp.log(jnp.maximum(rel.sum(), 2).astype(jnp.float32)) / rounds) / scale

        def step(carry, _):
            cum, total = carry  # cumulative payoff per object; sum of chosen rows
            logits = jnp.where(rel, -eta * cum, -jnp.inf)
            a = jax.nn.softmax(logits - jnp.max(logits))
            score = jnp.where(ok_y, m @ a, -jnp.inf)
            y = jnp.argmax(score)
            row = m[y]
            return (cum + row, total + row), None

        zeros = jnp.zeros_like(gx)
        (_, total), _ = jax.lax.scan(step, (zeros, zeros), None, length=rounds)
        dominated = jnp.all(jnp.where(rel, total > 0, True)) & rel.any() & ok_y.any()
        return ~dominated

    return jax.vmap(one)(g, lab, jnp.arange(g.shape[0]))


_hull_keep_jit = jax.jit(_hull_keep, static_argnames="rounds")


def helpable_objects(scene, model) -> np.ndarray:
    """``planner.object_help`` on the host (bool [K])."""
    cls = np.clip(np.asarray(scene.obj_class), 0, NUM_CLASSES - 1)
    own = np.asarray(scene.obj_help)
    return np.where(own >= 0, own > 0, np.asarray(model.help)[cls]) & np.asarray(scene.obj_valid)


def prune(scene, fields, model, *, size: int | None = None, settings: Pruning = Pruning()) -> Candidates:
    """Candidate cells for one scene (host call: it syncs to size the result).

    ``size``: pad to this many cells (must hold them all); default: the count
    rounded up to a multiple of 32, so similar maps share compiled shapes.
    ``settings``: the ``Pruning`` rules and bounds.
    Its two kernels are compiled once per shape and cached, so a second plain call
    costs them and the host work around them; it cannot be traced (its result's size
    depends on the data): call it outside ``jit``/``vmap``/``grad`` and pass the
    ``Candidates`` in.
    """
    if any_tracer((scene, fields, model)):
        raise TypeError(
            "prune is a host function (its result's size depends on the data): call it outside "
            "jit/vmap/grad and pass its Candidates to plan or plan_states"
        )
    free = np.asarray(scene.free)
    helpable = helpable_objects(scene, model)
    k = fields.inv_dist.shape[0]
    inv_all = np.asarray(fields.inv_dist).reshape(k, -1)
    if free.size <= settings.max_cells:
        keep = np.asarray(_keep_mask_jit(fields.inv_dist, scene.free, fields.label, jnp.asarray(helpable)))
        idx = np.flatnonzero(keep).astype(np.int32)
        if settings.hull and len(idx) > 1 and helpable.any():
            g = np.where(helpable[:, None], inv_all[:, idx], 0.0).T.astype(np.float32)  # [P, K]
            lab = np.asarray(fields.label).reshape(-1)[idx]
            support = np.argsort(-g.sum(axis=1), kind="stable")[: min(settings.hull_support, len(idx))]
            kept = np.asarray(
                _hull_keep_jit(
                    jnp.asarray(g), jnp.asarray(lab), jnp.asarray(support.astype(np.int32)), settings.hull_rounds
                )
            )
            idx = idx[kept]
    else:
        idx = np.flatnonzero(free.reshape(-1)).astype(np.int32)
    p = size if size is not None else max(32, int(np.ceil(len(idx) / 32.0)) * 32)
    if len(idx) > p:
        raise ValueError(f"prune: {len(idx)} candidate cells do not fit size={p}")
    padded = np.full(p, -1, np.int32)
    padded[: len(idx)] = idx
    obj = np.flatnonzero(helpable).astype(np.int32)
    if obj.size == 0:
        obj = np.array([-1], np.int32)
    inv = inv_all[np.maximum(obj, 0)]
    inv_c = np.where((padded[None, :] >= 0) & (obj[:, None] >= 0), inv[:, np.maximum(padded, 0)], 0.0)
    return Candidates(jnp.asarray(padded), jnp.asarray(obj), jnp.asarray(inv_c.astype(np.float32)))


def candidate_utility(a: Float[Array, " K"], cand: Candidates) -> Float[Array, " P"]:
    """``U`` at each candidate cell (0 at padding)."""
    a_h = jnp.where(cand.obj >= 0, a[jnp.maximum(cand.obj, 0)], 0.0)
    return jnp.dot(a_h, cand.inv_dist, precision=jax.lax.Precision.HIGHEST)


def in_component(cand: Candidates, label: Int[Array, "H W"], robot: Int[Array, "2"]) -> Bool[Array, " P"]:
    """The candidates in the robot's connected component (False at padding)."""
    flat_lab = label.reshape(-1)
    return (cand.index >= 0) & (flat_lab[jnp.maximum(cand.index, 0)] == label[robot[0], robot[1]])


def select_candidate(
    a: Float[Array, " K"],
    cand: Candidates,
    label: Int[Array, "H W"],
    robot: Int[Array, "2"],
) -> tuple[Int[Array, "2"], Float[Array, ""]]:
    """``utility.select_target`` over the pruned candidates only (same tie rule:
    the candidates are in row-major order and ``argmax`` takes the first)."""
    h, w = label.shape
    u = candidate_utility(a, cand)  # [P]
    ok = in_component(cand, label, robot)
    masked = jnp.where(ok, u, -jnp.inf)
    i = jnp.argmax(masked)
    umax = masked[i]
    cell = cand.index[i]
    best = jnp.stack([cell // w, cell % w]).astype(jnp.int32)
    go = umax > 0
    return jnp.where(go, best, robot), jnp.where(jnp.isfinite(umax), jnp.maximum(umax, 0.0), 0.0)


def soft_select_candidate(
    a: Float[Array, " K"],
    cand: Candidates,
    label: Int[Array, "H W"],
    robot: Int[Array, "2"],
    tau_u: Float[Array, ""],
) -> tuple[Float[Array, " P"], Bool[Array, ""]]:
    """Relaxed ``select_candidate`` (SPEC 12): the probability of each candidate being
    the target (``utility.soft_argmax`` over the candidates in the robot's
    component), and whether the robot goes at all (some ``U > 0``; else it stays,
    as the exact rule). Tends to the one-hot of ``select_candidate``'s cell as
    ``tau_u -> 0``."""
    u = candidate_utility(a, cand)
    ok = in_component(cand, label, robot)
    p = soft_argmax(u, ok, tau_u)
    return p, p.sum() > 0
