"""Environments as one batched world of cached arrays, for the closed-loop simulator.

``build_world`` pads a list of environments (maps of different sizes, different
object and waypoint counts) to common static shapes and caches, per environment:

* the planner's fields (``planner.prepare``: distance and path heading from every
  object, inverse distances, components, snapping);
* an **all-pairs** geodesic table ``pair_dist[F, F]`` over the free cells (metres,
  ``inf`` between components), computed exactly with ``geodesic.distance_cells`` in
  batches of source cells. It is the one source of distances between cells for the
  simulator and for everything computed on the host before it (trajectory
  durations, the Q-learning baseline's training paths, replays): the robot's target
  is an arbitrary cell that changes at ``f_update``, and the table gives
  ``d_target(Y)`` for every target without a new distance transform (a 50 x 50 home
  with 2,000 free cells is 16 MB of float32);
* the neighbour table ``neighbours[F, 8]`` (``grid.allowed_moves``), so a
  shortest-path step towards any target is 8 table look-ups (``step_towards``,
  ``grid.shortest_step``);
* waypoint cells (detours), the direction each object is faced from, which objects
  call for help, and the goal values of the Q-learning baseline (``with_goal_values``).

A ``World`` is the same NamedTuple as ``EnvWorld`` with a leading environment axis;
``env_world(world, e)`` takes one out. Everything is a plain array, so the
simulator can ``vmap`` over trajectories with one ``EnvWorld`` shared.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base import grid
from jaxplace.base.padding import pad_axis, pad_grid
from jaxplace.core import geodesic
from jaxplace.core.interaction import NUM_CLASSES, default_help
from jaxplace.core.params import FieldConfig
from jaxplace.core.planner import Fields, Scene, prepare, static_sizes
from jaxplace.core.utility import inverse_distance
from jaxplace.formats.environment import Environment, padded_arrays, waypoints_of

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
    """The planner's ``Scene`` of an environment (help flags resolved per object)."""
    return Scene(w.free, w.resolution, w.obj_cell, w.obj_class, w.obj_valid, w.obj_help.astype(jnp.int32))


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
    """SPEC 2 shortest-path step from ``cell`` towards ``target`` (``grid.shortest_step``
    on the table's distances): the neighbour index (0..7, SPEC order); -1 at the
    target or if none exists."""
    i = index_of(w, cell)
    t = index_of(w, target)
    f = w.pair_dist.shape[0]
    nb = w.neighbours[jnp.clip(i, 0, f - 1)]  # [8]
    first, best = grid.shortest_step(table_dist(w, nb, jnp.broadcast_to(t, nb.shape)), nb >= 0, w.resolution)
    here = table_dist(w, i, t)
    ok = (i >= 0) & jnp.isfinite(here) & (here > 0) & jnp.isfinite(best)
    return jnp.where(ok, first, -1)


@jax.jit
def _step_tables(w: EnvWorld, targets: Int[Array, "S 2"]) -> Int[Array, "S F"]:
    return jax.vmap(lambda t: jax.vmap(lambda c: step_towards(w, c, t))(w.free_cells))(targets)


def step_tables(w: EnvWorld, targets) -> np.ndarray:
    """``step_towards`` from every table row towards each of ``targets`` (host
    numpy, int32 [S, F]): a whole path to a target is then one look-up per step."""
    return np.asarray(_step_tables(w, jnp.asarray(targets, jnp.int32).reshape(-1, 2)))


def all_step_tables(world: World, targets: list) -> list[np.ndarray]:
    """``step_tables`` of every environment ``e`` of ``world`` towards its
    ``targets[e]`` [S_e, 2]: the leaves ``step_towards`` reads fetched once, then one
    compiled call per environment (the targets padded to one count with a cell off the
    grid, whose rows are dropped: one program for all)."""
    targets = [np.asarray(t, np.int32).reshape(-1, 2) for t in targets]
    size = max(1, max(len(t) for t in targets))
    leaves = {k: np.asarray(getattr(world, k)) for k in ("resolution", "cell_index", "free_cells", "neighbours", "pair_dist")}
    out = []
    for e, t in enumerate(targets):
        w = EnvWorld(*([None] * len(EnvWorld._fields)))._replace(**{k: v[e] for k, v in leaves.items()})
        padded = np.full((size, 2), -1, np.int32)
        padded[: len(t)] = t
        out.append(np.asarray(_step_tables(w, padded))[: len(t)])
    return out


class HostTables(NamedTuple):
    """One environment's tables as numpy arrays, for host-side code (sampling)."""

    cell_index: np.ndarray  # int32 [H, W]
    pair_dist: np.ndarray  # float32 [F, F]
    resolution: float

    def dist(self, a, b) -> np.ndarray:
        """Metres between cells ``a`` [..., 2] and ``b`` [..., 2] (inf apart or blocked)."""
        a, b = np.asarray(a), np.asarray(b)
        i = self.cell_index[a[..., 0], a[..., 1]]
        j = self.cell_index[b[..., 0], b[..., 1]]
        d = self.pair_dist[np.maximum(i, 0), np.maximum(j, 0)]
        return np.where((i >= 0) & (j >= 0), d, np.inf)


def host_tables(world: World, e: int) -> HostTables:
    """Environment ``e``'s distance tables on the host."""
    return HostTables(
        np.asarray(world.cell_index[e]), np.asarray(world.pair_dist[e]), float(np.asarray(world.resolution[e]))
    )


def all_host_tables(world: World) -> list[HostTables]:
    """Every environment's distance tables on the host (``host_tables`` of each), each
    array fetched from the device once."""
    index, pair, res = np.asarray(world.cell_index), np.asarray(world.pair_dist), np.asarray(world.resolution)
    return [HostTables(index[e], pair[e], float(res[e])) for e in range(len(res))]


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


_allowed_moves = jax.jit(jax.vmap(grid.allowed_moves))


def neighbour_table(
    free: np.ndarray, index: np.ndarray, cells: np.ndarray, allowed: np.ndarray | None = None
) -> np.ndarray:
    """Table row of each allowed move from each free cell (``grid.allowed_moves``,
    ``allowed`` [8, H, W] if already computed), -1 where not allowed. Int32 [F, 8]."""
    h, w = free.shape
    if allowed is None:
        allowed = np.asarray(_allowed_moves(jnp.asarray(free)[None]))[0]
    allowed = allowed[:, cells[:, 0], cells[:, 1]].T  # [F, 8]
    rr = cells[:, 0:1] + grid.NEIGHBOURS[None, :, 0]
    cc = cells[:, 1:2] + grid.NEIGHBOURS[None, :, 1]
    target = index[np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1)]
    return np.where(allowed, target, -1).astype(np.int32)


_prepare = jax.jit(prepare, static_argnames=("max_steps", "snap_cells", "how"))


def _pair_chunks(free: Array, sources: Array, cells: Array) -> Array:
    """Cells [C*B, N]: fields from ``sources`` [C, B, 2], read at ``cells`` [N, 2],
    the chunks one after another on the device."""

    def chunk(src):
        d, _ = geodesic.distance_cells(free, src)
        return d[:, cells[:, 0], cells[:, 1]]

    rows = jax.lax.map(chunk, sources)
    return rows.reshape((-1, cells.shape[0]))


@jax.jit
def _pair_table(free: Array, sources: Array, cells: Array, count: Array, resolution: Array) -> Array:
    """One map's table [N, N] (metres; inf beyond its ``count`` cells) from ``free``
    [H, W], ``sources`` [C, B, 2] and ``cells`` [N, 2] (``_pair_chunks``)."""
    n = cells.shape[0]
    d = _pair_chunks(free, sources, cells)[:n]
    inside = jnp.arange(n) < count
    return jnp.where(inside[:, None] & inside[None, :], d * resolution, jnp.inf)


def pair_tables(frees: list[np.ndarray], cells: list[np.ndarray], resolutions, size: int) -> np.ndarray:
    """All-pairs geodesic metres between each map's ``cells`` (free), each padded to
    ``[size, size]`` with inf: float32 [E, size, size] (host). Exact: one distance
    transform per source, ``PAIR_BATCH`` at a time, one compiled call per map (one
    program for maps of one shape, however many)."""
    n_chunks = max(1, -(-size // PAIR_BATCH))  # static per world size: one compilation
    out = np.empty((len(frees), size, size), np.float32)
    for e, (free, c, r) in enumerate(zip(frees, cells, resolutions)):
        src = np.full((n_chunks * PAIR_BATCH, 2), -1, np.int32)
        src[: len(c)] = c
        at = np.zeros((size, 2), np.int32)
        at[: len(c)] = c
        out[e] = np.asarray(_pair_table(free, src.reshape(n_chunks, PAIR_BATCH, 2), at, len(c), np.float32(r)))
    return out


def _cells_and_index(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cells = np.argwhere(free).astype(np.int32)  # row-major
    index = np.full(free.shape, -1, np.int32)
    index[cells[:, 0], cells[:, 1]] = np.arange(len(cells), dtype=np.int32)
    return cells, index


def distance_tables(envs: list[Environment], shape: tuple[int, int] | None = None) -> list[HostTables]:
    """Each environment's distance tables (host) on the maps padded to one shape, as
    ``build_world`` computes them (without the rest of the world)."""
    h = max(max(e.shape[0] for e in envs), shape[0] if shape else 0)
    w = max(max(e.shape[1] for e in envs), shape[1] if shape else 0)
    frees = [pad_grid(env.free, (h, w)) for env in envs]
    cells, index = zip(*(_cells_and_index(f) for f in frees))
    size = max(len(c) for c in cells)
    pairs = pair_tables(frees, list(cells), [e.resolution for e in envs], size)
    return [HostTables(i, p[: len(c), : len(c)], float(e.resolution)) for e, c, i, p in zip(envs, cells, index, pairs)]


def distance_values(fields_dist: Array) -> Array:
    """Goal values ``-d_j(X)`` (the optimal values of a unit-speed walker with step
    cost = length), used for the Q-learning baseline until learned values are set."""
    return jnp.where(jnp.isfinite(fields_dist), -fields_dist, -jnp.inf)


_distance_values = jax.jit(distance_values)


def build_world(
    envs: list[Environment],
    *,
    help: np.ndarray | None = None,
    field_config: FieldConfig = FieldConfig(),
    shape: tuple[int, int] | None = None,
    num_objects: int | None = None,
    num_free: int | None = None,
    how: geodesic.Relaxation = geodesic.DEFAULT_RELAXATION,
) -> tuple[World, WorldInfo]:
    """Pad ``envs`` (with their waypoints, ``formats.environment.waypoints_of``) into
    one batched ``World``: each map's fields and all-pairs table by one compiled call
    (the same program for every map of these padded shapes), the rest on the host, the
    world put on the device at once.

    ``help``: h per class (default SPEC 3) for objects whose environment gives no
    flag of their own; ``shape`` / ``num_objects`` / ``num_free`` force larger
    padding (so that worlds built apart share one compiled simulator); ``how``: the
    distance transform's settings. The Q-learning goal values start as ``-distance``
    with a uniform prior (``with_goal_values`` sets learned ones).
    """
    t0 = time.perf_counter()
    if not envs:
        raise ValueError("build_world: no environments")
    waypoints = [waypoints_of(e) for e in envs]
    help_cls = default_help() if help is None else np.asarray(help, bool)
    if help_cls.shape != (NUM_CLASSES,):
        raise ValueError("build_world: help must be [17]")
    h = max(max(e.shape[0] for e in envs), shape[0] if shape else 0)
    w = max(max(e.shape[1] for e in envs), shape[1] if shape else 0)
    k = max(max(e.num_objects for e in envs), 1, num_objects or 0)
    p = max(max(len(x) for x in waypoints), 1)
    counts = [int(e.free.sum()) for e in envs]
    f = max(max(counts), num_free or 0)
    sizes = static_sizes(field_config, [e.resolution for e in envs])

    scenes, facing, ohelp, wp_cell, wp_valid, q_prior = [], [], [], [], [], []
    for env, wp in zip(envs, waypoints):
        free, _, cell, cls, valid, _ = padded_arrays(env, (h, w), k)
        facing.append(pad_axis(object_facing(free, env.obj_cell), 0, k, 0.0))
        ohelp.append(pad_axis(env.help_flags(help_cls), 0, k, False))
        scenes.append((free, np.float32(env.resolution), cell, cls, valid, ohelp[-1].astype(np.int32)))
        wp_cell.append(pad_axis(np.asarray(wp, np.int32).reshape(-1, 2), 0, p, 0))
        wp_valid.append(pad_axis(np.ones(len(wp), bool), 0, p, False))
        qp = np.full(k, -np.inf, np.float32)
        qp[: env.num_objects] = -np.log(max(env.num_objects, 1))
        q_prior.append(qp)
    scenes = Scene(*(np.stack(x) for x in zip(*scenes)))
    per_map = [_prepare(Scene(*(x[e] for x in scenes)), field_config, how=how, **sizes) for e in range(len(envs))]
    fields = Fields(*(np.stack([np.asarray(x) for x in leaf]) for leaf in zip(*per_map)))
    frees = list(scenes.free)
    cells, index = zip(*(_cells_and_index(fr) for fr in frees))
    allowed = np.asarray(_allowed_moves(scenes.free))  # [E, 8, H, W]
    pairs = pair_tables(frees, list(cells), [e.resolution for e in envs], f)
    host = EnvWorld(
        free=scenes.free,
        resolution=scenes.resolution,
        obj_cell=scenes.obj_cell,
        obj_class=scenes.obj_class,
        obj_valid=scenes.obj_valid,
        obj_help=np.stack(ohelp),
        obj_facing=np.stack(facing).astype(np.float32),
        fields=None,
        wp_cell=np.stack(wp_cell),
        wp_valid=np.stack(wp_valid),
        cell_index=np.stack(index),
        free_cells=np.stack([pad_axis(c, 0, f, 0) for c in cells]),
        neighbours=np.stack(
            [pad_axis(neighbour_table(fr, i, c, a), 0, f, -1) for fr, i, c, a in zip(frees, index, cells, allowed)]
        ),
        pair_dist=pairs,
        q_values=None,  # set below, from the fields on the device
        q_log_prior=np.stack(q_prior),
    )
    world = jax.device_put(host._replace(fields=fields))
    world = world._replace(q_values=_distance_values(world.fields.dist))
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


def with_eps_d(world: World, eps_d) -> World:
    """``world`` with the utility's inverse distances for ``eps_d`` (what ``build_world``
    with ``FieldConfig(eps_d=eps_d)`` computes), its distance fields reused."""
    inv = jax.vmap(inverse_distance, in_axes=(0, None))(world.fields.dist, jnp.asarray(eps_d, jnp.float32))
    return world._replace(fields=world.fields._replace(inv_dist=inv))


def with_goal_values(world: World, values: list[np.ndarray], log_prior: list[np.ndarray]) -> World:
    """The world with the Q-learning baseline's learned goal values ``[K_e, H_e, W_e]``
    and log goal priors ``[K_e]`` per environment (``-inf`` padding)."""
    e, k, h, w = world.q_values.shape
    qv = np.full((e, k, h, w), -np.inf, np.float32)
    qp = np.full((e, k), -np.inf, np.float32)
    for i, (v, lp) in enumerate(zip(values, log_prior)):
        v = np.asarray(v, np.float32)
        qv[i, : v.shape[0], : v.shape[1], : v.shape[2]] = v
        qp[i, : len(lp)] = lp
    return world._replace(q_values=jnp.asarray(qv), q_log_prior=jnp.asarray(qp))


__all__ = [
    "with_eps_d",
    "EnvWorld",
    "HostTables",
    "World",
    "WorldInfo",
    "build_world",
    "cell_dist",
    "distance_tables",
    "env_world",
    "host_tables",
    "all_host_tables",
    "index_of",
    "scene",
    "step_tables",
    "all_step_tables",
    "step_towards",
    "table_dist",
    "with_goal_values",
]
