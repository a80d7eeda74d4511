"""Environments as one batched world of cached arrays, for the closed-loop simulator.

``build_world`` pads a list of environments (maps of different sizes, different
object and waypoint counts) to common static shapes and caches, per environment:

* the planner's fields (``planner.prepare``: distance and path heading from every
  object, inverse distances, components, snapping);
* an **all-pairs** geodesic table ``pair_dist[F, F]`` over the free cells (metres,
  ``inf`` between components), computed exactly with ``geodesic.distance_cells`` in
  batches of source cells. The robot's target is an arbitrary cell that changes at
  ``f_update``, and the table gives ``d_target(Y)`` for every target without a new
  distance transform: a 50 x 50 home with 2,000 free cells is 16 MB of float32;
* the neighbour table ``neighbours[F, 8]`` (SPEC 2 moves: 8-connected, no corner
  cutting), so a shortest-path step towards any target is 8 table look-ups
  (``step_towards``, SPEC 2's step rule and tie order);
* waypoint cells (detours), the direction each object is faced from, and the goal
  values of the Q-learning baseline.

A ``World`` is the same NamedTuple as ``EnvWorld`` with a leading environment axis;
``env_world(world, e)`` takes one out. Everything is a plain array, so the
simulator can ``vmap`` over trajectories with one ``EnvWorld`` shared.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace import geodesic
from jaxplace.environment import Environment, padded_arrays
from jaxplace.interaction import NUM_CLASSES, default_help
from jaxplace.params import FieldConfig
from jaxplace.planner import Fields, Scene, make_scene, prepare, static_sizes

#: Sources per distance-transform call when filling the all-pairs table.
PAIR_BATCH = 256


class EnvWorld(NamedTuple):
    """One environment's cached arrays (padded to the world's static shapes)."""

    free: Bool[Array, "H W"]
    resolution: Float[Array, ""]  # metres per cell
    obj_cell: Int[Array, "K 2"]
    obj_class: Int[Array, " K"]
    obj_valid: Bool[Array, " K"]
    obj_help: Bool[Array, " K"]  # ground truth h of each object (calls for help)
    obj_facing: Float[Array, " K"]  # rad, heading of a person using the object (SPEC 1 frame)
    fields: Fields  # planner caches: [K, H, W] distance / heading / inverse distance, ...
    wp_cell: Int[Array, "P 2"]  # detour waypoints
    wp_valid: Bool[Array, " P"]
    cell_index: Int[Array, "H W"]  # row of each free cell in the tables; -1 blocked
    free_cells: Int[Array, "F 2"]  # (row, col) of each table row; (0, 0) padding
    neighbours: Int[Array, "F 8"]  # table row of each allowed move (SPEC order); -1 none
    pair_dist: Float[Array, "F F"]  # geodesic metres between free cells; inf apart/padding
    q_values: Float[Array, "K H W"]  # goal values V_g of the Q-learning baseline
    q_log_prior: Float[Array, " K"]  # its log prior over goals (-inf padding)


#: The batched world: every ``EnvWorld`` leaf with a leading environment axis ``[E, ...]``.
World = EnvWorld


class WorldInfo(NamedTuple):
    """Host-side facts about a built world (for reports)."""

    names: tuple[str, ...]
    shape: tuple[int, int]  # padded H, W
    num_objects: int  # padded K
    num_free: int  # padded F
    num_waypoints: int  # padded P
    free_cells: tuple[int, ...]  # F of each environment
    build_seconds: float


# --------------------------------------------------------------------------- queries


def env_world(world: World, e) -> EnvWorld:
    """Environment ``e`` of a batched world."""
    return jax.tree_util.tree_map(lambda x: x[e], world)


def scene(w: EnvWorld) -> Scene:
    """The planner's ``Scene`` of an environment."""
    return Scene(w.free, w.resolution, w.obj_cell, w.obj_class, w.obj_valid)


def index_of(w: EnvWorld, cell: Int[Array, "2"]) -> Int[Array, ""]:
    """Table row of a cell; -1 if it is blocked or outside the grid."""
    h, wd = w.cell_index.shape
    inside = (cell[0] >= 0) & (cell[0] < h) & (cell[1] >= 0) & (cell[1] < wd)
    idx = w.cell_index[jnp.clip(cell[0], 0, h - 1), jnp.clip(cell[1], 0, wd - 1)]
    return jnp.where(inside, idx, -1)


def table_dist(w: EnvWorld, i: Int[Array, "..."], j: Int[Array, "..."]) -> Float[Array, "..."]:
    """Geodesic metres between table rows ``i`` and ``j`` (inf if either is -1)."""
    f = w.pair_dist.shape[0]
    d = w.pair_dist[jnp.clip(i, 0, f - 1), jnp.clip(j, 0, f - 1)]
    return jnp.where((i >= 0) & (j >= 0), d, jnp.inf)


def cell_dist(w: EnvWorld, a: Int[Array, "2"], b: Int[Array, "2"]) -> Float[Array, ""]:
    """Geodesic metres between two cells (inf if blocked or apart)."""
    return table_dist(w, index_of(w, a), index_of(w, b))


def step_towards(w: EnvWorld, cell: Int[Array, "2"], target: Int[Array, "2"]) -> Int[Array, ""]:
    """SPEC 2 shortest-path step from ``cell`` towards ``target``: the neighbour index
    (0..7, SPEC order) of the first allowed move ``Y`` with
    ``cost(X,Y) + d_target(Y) <= min + 1e-4 r``; -1 at the target or if none exists."""
    i = index_of(w, cell)
    t = index_of(w, target)
    f = w.pair_dist.shape[0]
    nb = w.neighbours[jnp.clip(i, 0, f - 1)]  # [8]
    cost = jnp.asarray(geodesic.STEP_CELLS) * w.resolution
    total = jnp.where(nb >= 0, cost + table_dist(w, nb, jnp.broadcast_to(t, nb.shape)), jnp.inf)
    best = jnp.min(total)
    first = jnp.argmax(total <= best + 1e-4 * w.resolution).astype(jnp.int32)
    here = table_dist(w, i, t)
    ok = (i >= 0) & jnp.isfinite(here) & (here > 0) & jnp.isfinite(best)
    return jnp.where(ok, first, -1)


# --------------------------------------------------------------------------- building


def object_facing(free: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Heading (rad) of a person using each object: towards the first blocked
    orthogonal neighbour of its cell (E, S, W, N), else the first blocked diagonal
    one (SE, SW, NW, NE), else 0. The furniture is next to the cell where one stands."""
    h, w = free.shape
    order = [(0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, -1), (-1, 1)]
    out = np.zeros(len(cells), np.float32)
    for k, (r, c) in enumerate(np.asarray(cells).reshape(-1, 2)):
        for dr, dc in order:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w) or not free[rr, cc]:
                out[k] = math.atan2(dr, dc)
                break
    return out


def neighbour_table(free: np.ndarray, index: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Table row of each allowed move from each free cell (SPEC 2), -1 where not allowed."""
    h, w = free.shape
    out = np.full((len(cells), 8), -1, np.int32)
    padded = np.zeros((h + 2, w + 2), bool)
    padded[1:-1, 1:-1] = free
    for n, (dr, dc) in enumerate(geodesic.NEIGHBOURS.tolist()):
        rr, cc = cells[:, 0] + dr, cells[:, 1] + dc
        ok = padded[rr + 1, cc + 1]
        if dr != 0 and dc != 0:
            ok &= padded[cells[:, 0] + dr + 1, cells[:, 1] + 1] & padded[cells[:, 0] + 1, cells[:, 1] + dc + 1]
        out[ok, n] = index[rr[ok], cc[ok]]
    return out


_prepare = jax.jit(prepare, static_argnames=("config", "max_steps", "snap_cells"))


@jax.jit
def _pair_rows(free: Array, sources: Array, cells: Array) -> Array:
    """Cells [C*B] fields from ``sources`` [C, B, 2], read at ``cells`` [N, 2]: one
    compiled call, the chunks mapped on the device (no host round trip per chunk)."""

    def chunk(src):
        d, _ = geodesic.distance_cells(free, src)
        return d[:, cells[:, 0], cells[:, 1]]

    rows = jax.lax.map(chunk, sources)
    return rows.reshape((-1, cells.shape[0]))


def pair_table(free: np.ndarray, cells: np.ndarray, resolution: float, size: int) -> np.ndarray:
    """All-pairs geodesic metres between ``cells`` (free), padded to ``[size, size]``
    with inf. Exact: one distance transform per source, ``PAIR_BATCH`` at a time."""
    n = len(cells)
    n_chunks = max(1, -(-size // PAIR_BATCH))  # static per world size: one compilation
    src = np.full((n_chunks * PAIR_BATCH, 2), -1, np.int32)
    src[:n] = cells
    at = np.zeros((size, 2), np.int32)
    at[:n] = cells
    d = np.asarray(_pair_rows(free, src.reshape(n_chunks, PAIR_BATCH, 2), at))
    out = np.full((size, size), np.inf, np.float32)
    out[:n, :n] = d[:n, :n] * np.float32(resolution)
    return out


def distance_values(fields_dist: Array) -> Array:
    """Goal values ``-d_j(X)`` (the optimal values of a unit-speed walker with step
    cost = length), used for the Q-learning baseline when no learned values are given."""
    return jnp.where(jnp.isfinite(fields_dist), -fields_dist, -jnp.inf)


def build_world(
    envs: list[Environment],
    waypoints: list[np.ndarray] | None = None,
    *,
    help: np.ndarray | None = None,
    field_config: FieldConfig = FieldConfig(),
    q_values: list[np.ndarray] | None = None,
    q_log_prior: list[np.ndarray] | None = None,
    shape: tuple[int, int] | None = None,
    num_objects: int | None = None,
    num_free: int | None = None,
) -> tuple[World, WorldInfo]:
    """Pad ``envs`` (with their waypoint cells) into one batched ``World``.

    ``help``: h per class (default SPEC 3) for the calls; ``q_values`` /
    ``q_log_prior``: per-env ``[K_e, H_e, W_e]`` goal values and ``[K_e]`` log goal
    prior of the Q-learning baseline (``qlearning.learn``; default ``-distance`` and
    uniform); ``shape`` / ``num_objects`` / ``num_free`` force larger padding
    (so that worlds built apart share one compiled simulator).
    """
    import time

    t0 = time.perf_counter()
    if not envs:
        raise ValueError("build_world: no environments")
    waypoints = [np.zeros((0, 2), np.int32)] * len(envs) if waypoints is None else waypoints
    help_cls = default_help() if help is None else np.asarray(help, bool)
    if help_cls.shape != (NUM_CLASSES,):
        raise ValueError("build_world: help must be [17]")
    h = max(max(e.shape[0] for e in envs), shape[0] if shape else 0)
    w = max(max(e.shape[1] for e in envs), shape[1] if shape else 0)
    k = max(max(e.num_objects for e in envs), 1, num_objects or 0)
    p = max(max(len(x) for x in waypoints), 1)
    counts = [int(e.free.sum()) for e in envs]
    f = max(max(counts), num_free or 0)
    res = [e.resolution for e in envs]
    sizes = static_sizes(field_config, res)

    parts = []
    for n_env, env in enumerate(envs):
        free, _, cell, cls, valid = padded_arrays(env, (h, w), k)
        facing = np.zeros(k, np.float32)
        facing[: env.num_objects] = object_facing(free, env.obj_cell)
        ohelp = help_cls[cls] & valid
        wp = np.asarray(waypoints[n_env], np.int32).reshape(-1, 2)
        wp_cell = np.zeros((p, 2), np.int32)
        wp_valid = np.zeros(p, bool)
        wp_cell[: len(wp)] = wp
        wp_valid[: len(wp)] = True
        cells = np.argwhere(free).astype(np.int32)  # row-major
        index = np.full((h, w), -1, np.int32)
        index[cells[:, 0], cells[:, 1]] = np.arange(len(cells), dtype=np.int32)
        nbrs = np.full((f, 8), -1, np.int32)
        nbrs[: len(cells)] = neighbour_table(free, index, cells)
        free_cells = np.zeros((f, 2), np.int32)
        free_cells[: len(cells)] = cells
        pairs = pair_table(free, cells, env.resolution, f)
        sc = make_scene(free, env.resolution, cell, cls, valid)
        fields = _prepare(sc, field_config, **sizes)
        if q_values is not None and q_values[n_env] is not None:
            qv = np.full((k, h, w), -np.inf, np.float32)
            q = np.asarray(q_values[n_env], np.float32)
            qv[: q.shape[0], : q.shape[1], : q.shape[2]] = q
            qv = jnp.asarray(qv)
        else:
            qv = distance_values(fields.dist)
        qp = np.full(k, -np.inf, np.float32)
        if q_log_prior is not None and q_log_prior[n_env] is not None:
            lp = np.asarray(q_log_prior[n_env], np.float32)
            qp[: len(lp)] = lp
        else:
            qp[: env.num_objects] = -np.log(max(env.num_objects, 1))
        parts.append(
            EnvWorld(
                free=jnp.asarray(free),
                resolution=jnp.asarray(env.resolution, jnp.float32),
                obj_cell=jnp.asarray(cell),
                obj_class=jnp.asarray(cls),
                obj_valid=jnp.asarray(valid),
                obj_help=jnp.asarray(ohelp),
                obj_facing=jnp.asarray(facing),
                fields=fields,
                wp_cell=jnp.asarray(wp_cell),
                wp_valid=jnp.asarray(wp_valid),
                cell_index=jnp.asarray(index),
                free_cells=jnp.asarray(free_cells),
                neighbours=jnp.asarray(nbrs),
                pair_dist=jnp.asarray(pairs),
                q_values=qv,
                q_log_prior=jnp.asarray(qp),
            )
        )
    world = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *parts)
    info = WorldInfo(
        names=tuple(e.name for e in envs),
        shape=(h, w),
        num_objects=k,
        num_free=f,
        num_waypoints=p,
        free_cells=tuple(counts),
        build_seconds=time.perf_counter() - t0,
    )
    return world, info
