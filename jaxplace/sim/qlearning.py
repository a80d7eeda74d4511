"""The Q-learning baseline (paper ref. [4], Bayoumi and Bennewitz; SPEC 11): infer a
person's navigation goal from the observed path alone, with per-goal values learned
from training trajectories on the map; no object-interaction prior (no ``I``).

What is implemented (in the spirit of ref. [4], not a re-implementation of its code):

- MDP per goal ``g`` (one goal per object cell): state = free cell, actions = the 8
  moves of SPEC 2 (no corner cutting), reaching ``g`` ends the episode. The reward
  of a move ``s -> s'`` is minus its *learned* cost
  ``len(s, s') * (c(s) + c(s')) / 2`` (metres times a per-cell factor).
- Learning from the training trajectories: the 128 training sequences walked on the
  map (``sampling.training_paths``) give a visit count per cell; ``c(s) = 1 + kappa *
  (1 - rho(s))`` with ``rho`` the visit density (smoothed by a Gaussian of
  ``smooth`` cells, divided by its 95th percentile over visited cells, clipped to
  [0, 1]): cells people use cost their length, cells nobody walked cost up to
  ``1 + kappa`` times more. The prior over goals is how often each object was a
  destination in the training trajectories (+1 smoothing).
- Values: ``Q_g(s, a) = -cost(s, s') + V_g(s')`` and ``V_g(s) = max_a Q_g(s, a)``,
  ``V_g(g) = 0``. Tabular Q-learning on this deterministic MDP converges to that
  fixed point; we compute the fixed point directly by value iteration (Bellman
  backups over all cells and goals at once until nothing changes) instead of by
  sampled Q-learning updates, so the result does not depend on an exploration
  schedule. ``V_g(s)`` is minus the learned cost of the best way from ``s`` to ``g``.
- Goal posterior (Boltzmann-rational person, as in maximum-entropy goal inference):
  ``log P(g | x_0..x_t) = log P(g) + beta * (V_g(x_t) - V_g(x_0)) + const``, the
  telescoped sum of per-observation updates ``beta * (V_g(x_t) - V_g(x_{t-1}))``:
  progress towards a goal raises it, moving away lowers it, standing still changes
  nothing. ``update_posterior`` is that step (jit-able, pure), with a floor on the
  log-probabilities so that the posterior can recover after a detour; when the
  person stands on a goal's cell the posterior restarts from the prior over the
  other goals (their next destination).

The robot's target is the cell of the most likely goal (``most_likely_goal``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Array, Bool, Float, Int
from scipy import ndimage

from jaxplace.base.grid import STEP_CELLS, neighbour_values
from jaxplace.base.padding import pad_grid
from jaxplace.base.settings import SETTINGS
from jaxplace.formats.environment import Environment
from jaxplace.sim.settings import Sampling

KAPPA = 1.0  # extra cost factor of cells nobody walked
SMOOTH = 1.0  # cells, Gaussian smoothing of the visit counts
BETA = SETTINGS["q_beta"].default  # 1/m, rationality of the Boltzmann person model (the setting q_beta)
FLOOR = -10.0  # log-probability floor (relative to the most likely goal)


class QModel(NamedTuple):
    """Learned goal values of one map (host arrays)."""

    values: np.ndarray  # float32 [K, H, W]: V_g(s) <= 0, -inf unreachable / blocked
    cost: np.ndarray  # float32 [H, W]: learned per-cell cost factor, >= 1 (1 on blocked cells)
    log_prior: np.ndarray  # float32 [K]: log P(g) from the training destinations


# --------------------------------------------------------------------------- learning


def visit_counts(shape: tuple[int, int], paths: Sequence[np.ndarray]) -> np.ndarray:
    """How often each cell appears on the training paths, float64 [H, W]."""
    counts = np.zeros(shape, np.float64)
    for p in paths:
        np.add.at(counts, (p[:, 0], p[:, 1]), 1.0)
    return counts


def learned_cost(free: np.ndarray, visits: np.ndarray, kappa: float = KAPPA, smooth: float = SMOOTH) -> np.ndarray:
    """``c(s) = 1 + kappa * (1 - rho(s))`` on free cells (module doc), float32 [H, W]."""
    rho = ndimage.gaussian_filter(visits, smooth) if smooth > 0 else visits.astype(np.float64)
    rho = np.where(free, rho, 0.0)
    visited = rho[free & (visits > 0)]
    scale = np.percentile(visited, 95) if visited.size else 1.0
    rho = np.clip(rho / max(scale, 1e-12), 0.0, 1.0)
    return np.where(free, 1.0 + kappa * (1.0 - rho), 1.0).astype(np.float32)


@jax.jit
def goal_values(
    free: Bool[ArrayLike, "H W"],
    cost: Float[ArrayLike, "H W"],
    goals: Int[ArrayLike, "K 2"],
    resolution: Float[ArrayLike, ""] | float,
) -> Float[Array, "K H W"]:
    """``V_g`` for every goal by value iteration to the Bellman fixed point (module
    doc): ``-inf`` where ``g`` is unreachable, on blocked cells, and everywhere for a
    goal outside the grid or on a blocked cell."""
    free = jnp.asarray(free, bool)
    cost = jnp.asarray(cost, jnp.float32)
    goals = jnp.asarray(goals, jnp.int32)
    resolution = jnp.asarray(resolution, jnp.float32)
    h, w = free.shape
    k = goals.shape[0]
    r = jnp.clip(goals[:, 0], 0, h - 1)
    c = jnp.clip(goals[:, 1], 0, w - 1)
    ok = (goals[:, 0] >= 0) & (goals[:, 0] < h) & (goals[:, 1] >= 0) & (goals[:, 1] < w) & free[r, c]
    togo = jnp.full((k, h, w), jnp.inf, jnp.float32)
    togo = togo.at[jnp.arange(k), r, c].set(jnp.where(ok, 0.0, jnp.inf))
    cost_nb, _ = neighbour_values(cost[None], free)  # [8, 1, H, W]: c(s') per move
    steps = jnp.asarray(STEP_CELLS)[:, None, None, None] * resolution
    move = steps * (cost[None, None] + cost_nb) / 2.0  # [8, 1, H, W]

    def backup(d):
        nb, allowed = neighbour_values(d, free)  # [8, K, H, W], [8, H, W]
        best = jnp.min(jnp.where(allowed[:, None], move + nb, jnp.inf), axis=0)
        return jnp.where(free[None], jnp.minimum(d, best), jnp.inf)

    def cond(state):
        d, changed, i = state
        return changed & (i < h * w)

    def body(state):
        d, _, i = state
        new = backup(d)
        return new, jnp.any(new != d), i + 1

    togo, _, _ = jax.lax.while_loop(cond, body, (togo, jnp.array(True), jnp.array(0, jnp.int32)))
    return -togo


def q_values(
    values: Float[ArrayLike, "K H W"],
    cost: Float[ArrayLike, "H W"],
    free: Bool[ArrayLike, "H W"],
    resolution: Float[ArrayLike, ""] | float,
) -> Float[Array, "8 K H W"]:
    """``Q_g(s, a) = -cost(s, s + a) + V_g(s + a)`` for the 8 moves (SPEC order);
    ``-inf`` for moves that are not allowed."""
    values = jnp.asarray(values, jnp.float32)
    cost = jnp.asarray(cost, jnp.float32)
    free = jnp.asarray(free, bool)
    resolution = jnp.asarray(resolution, jnp.float32)
    cost_nb, _ = neighbour_values(cost[None], free)
    move = jnp.asarray(STEP_CELLS)[:, None, None, None] * resolution * (cost[None, None] + cost_nb) / 2.0
    nb, allowed = neighbour_values(-values, free)
    return jnp.where(allowed[:, None], -(move + nb), -jnp.inf)


def destination_prior(paths_objects: Sequence[Sequence[int]], k: int) -> np.ndarray:
    """``log P(g)``: how often each object is a destination (every object after the
    first of a sequence), +1 smoothing. Float32 [K]."""
    counts = np.ones(k, np.float64)
    for objs in paths_objects:
        for o in objs[1:]:
            counts[o] += 1.0
    return np.log(counts / counts.sum()).astype(np.float32)


def learn(
    env: Environment,
    world,
    tables,
    sequences: Sequence[Sequence[str]],
    seed: int = 0,
    sampling: Sampling = Sampling(),
    kappa: float = KAPPA,
    smooth: float = SMOOTH,
) -> QModel:
    """The Q-learning model of one map from the training class sequences walked on it
    (``sampling.training_paths`` on its ``world.EnvWorld`` and ``world.HostTables``).
    Values are computed on the world's padded map (one compilation for many maps)
    and cropped back."""
    from jaxplace.sim.sampling import training_paths

    walked = training_paths(env, world, tables, sequences, seed, sampling)
    free, cost, goals, prior = _inputs(env, tables, walked, kappa, smooth)
    values = goal_values(jnp.asarray(free), jnp.asarray(cost), jnp.asarray(goals), jnp.float32(env.resolution))
    return _model(env, np.asarray(values), cost, prior)


def _inputs(env: Environment, tables, walked, kappa: float, smooth: float, goal_count: int | None = None):
    """``goal_values``'s inputs on the padded map: free mask, learned cost, the goals
    padded with ``(-1, -1)`` to ``goal_count`` (default: the next multiple of 8); and
    the prior over goals."""
    free = pad_grid(env.free, tables.cell_index.shape)
    visits = visit_counts(free.shape, [p.cells for p in walked])
    cost = learned_cost(free, visits, kappa, smooth)
    k = env.num_objects
    size = -(-k // 8) * 8 if goal_count is None else goal_count
    goals = np.concatenate([env.obj_cell, np.full((size - k, 2), -1, np.int32)]).astype(np.int32)
    return free, cost, goals, destination_prior([p.objects for p in walked], k)


def _model(env: Environment, values: np.ndarray, cost: np.ndarray, prior: np.ndarray) -> QModel:
    h, w = env.shape
    return QModel(values[: env.num_objects, :h, :w], cost[:h, :w], prior)


def learn_all(
    envs: Sequence[Environment],
    world,
    sequences: Sequence[Sequence[str]],
    seed: int = 0,
    sampling: Sampling = Sampling(),
) -> list[QModel]:
    """``learn`` on every environment of ``world`` (the same training sequences on each
    map): the world's tables fetched once, each map's shortest-path steps and goal
    values by one compiled program for all maps (the goals padded to one count: a
    goal's values do not depend on the others')."""
    from jaxplace.formats.environment import waypoints_of
    from jaxplace.sim.sampling import training_paths
    from jaxplace.sim.world import all_host_tables, all_step_tables

    tables = all_host_tables(world)
    steps = all_step_tables(world, [np.concatenate([e.obj_cell, waypoints_of(e)]) for e in envs])
    size = max(-(-e.num_objects // 8) * 8 for e in envs)
    parts = [
        _inputs(e, t, training_paths(e, None, t, sequences, seed, sampling, steps=st), KAPPA, SMOOTH, size)
        for e, t, st in zip(envs, tables, steps)
    ]
    return [
        _model(e, np.asarray(goal_values(free, cost, goals, np.float32(e.resolution))), cost, prior)
        for e, (free, cost, goals, prior) in zip(envs, parts)
    ]


def stack_values(models: Sequence[QModel], shape: tuple[int, int], k: int) -> tuple[np.ndarray, np.ndarray]:
    """Values and log-priors padded to ``[B, k, *shape]`` / ``[B, k]`` (``-inf`` padding)."""
    vals = np.full((len(models), k, *shape), -np.inf, np.float32)
    prior = np.full((len(models), k), -np.inf, np.float32)
    for b, m in enumerate(models):
        kk, h, w = m.values.shape
        vals[b, :kk, :h, :w] = m.values
        prior[b, :kk] = m.log_prior
    return vals, prior


# --------------------------------------------------------------------------- inference


def _normalise(log_p: Float[Array, " K"]) -> Float[Array, " K"]:
    top = jnp.max(log_p)
    safe = jnp.where(jnp.isfinite(top), top, 0.0)
    z = safe + jnp.log(jnp.sum(jnp.exp(log_p - safe)))
    return jnp.where(jnp.isfinite(top), log_p - z, log_p)


def initial_log_posterior(log_prior: Float[ArrayLike, " K"]) -> Float[Array, " K"]:
    """The posterior before any motion: the normalised prior (``-inf`` = invalid goal)."""
    return _normalise(jnp.asarray(log_prior, jnp.float32))


def update_posterior(
    log_post: Float[ArrayLike, " K"],
    values: Float[ArrayLike, "K H W"],
    prev_cell: Int[ArrayLike, " 2"],
    cell: Int[ArrayLike, " 2"],
    beta: Float[ArrayLike, ""] | float = BETA,
    goal_cells: Int[ArrayLike, "K 2"] | None = None,
    log_prior: Float[ArrayLike, " K"] | None = None,
    floor: Float[ArrayLike, ""] | float = FLOOR,
) -> Float[Array, " K"]:
    """One observation: ``log_post + beta * (V_g(cell) - V_g(prev_cell))``, floored at
    ``floor`` below the most likely goal, renormalised. A goal for which either cell
    is unreachable gets ``-inf``. With ``goal_cells`` and ``log_prior``: when the
    person stood on a goal's cell at ``prev_cell`` (dwelling there, or leaving it)
    the posterior restarts from the prior over the other goals (plus this step's
    update). Pure and jit-able (vmap over people, maps and betas)."""
    log_post = jnp.asarray(log_post, jnp.float32)
    values = jnp.asarray(values, jnp.float32)
    prev_cell = jnp.asarray(prev_cell, jnp.int32)
    cell = jnp.asarray(cell, jnp.int32)
    beta = jnp.asarray(beta, jnp.float32)
    floor = jnp.asarray(floor, jnp.float32)
    v_now = values[:, cell[0], cell[1]]
    v_prev = values[:, prev_cell[0], prev_cell[1]]
    ok = jnp.isfinite(v_now) & jnp.isfinite(v_prev)
    delta = jnp.where(ok, beta * (v_now - jnp.where(ok, v_prev, 0.0)), -jnp.inf)
    base = log_post
    if goal_cells is not None and log_prior is not None:
        goal_cells = jnp.asarray(goal_cells, jnp.int32)
        log_prior = jnp.asarray(log_prior, jnp.float32)
        here = jnp.all(goal_cells == prev_cell[None, :], axis=1) & jnp.isfinite(log_prior)
        restart = jnp.where(here, -jnp.inf, log_prior)
        base = jnp.where(jnp.any(here) & jnp.any(jnp.isfinite(restart)), _normalise(restart), log_post)
    new = _normalise(jnp.where(ok, base + delta, -jnp.inf))
    new = jnp.where(jnp.isfinite(new), jnp.maximum(new, jnp.max(new) + floor), new)
    new = _normalise(new)
    return jnp.where(jnp.any(jnp.isfinite(new)), new, log_post)


def goal_posterior(
    values: Float[ArrayLike, "K H W"],
    cells: Int[ArrayLike, "T 2"],
    n: Int[ArrayLike, ""] | int,
    log_prior: Float[ArrayLike, " K"],
    beta: Float[ArrayLike, ""] | float = BETA,
) -> Float[Array, " K"]:
    """The posterior from a whole path prefix ``cells[:n]`` at once (no floor, no
    restart): ``log P(g) + beta * (V_g(x_{n-1}) - V_g(x_0))``, normalised."""
    values = jnp.asarray(values, jnp.float32)
    cells = jnp.asarray(cells, jnp.int32)
    log_prior = jnp.asarray(log_prior, jnp.float32)
    beta = jnp.asarray(beta, jnp.float32)
    last = cells[jnp.maximum(jnp.asarray(n) - 1, 0)]
    v_now = values[:, last[0], last[1]]
    v_0 = values[:, cells[0, 0], cells[0, 1]]
    ok = jnp.isfinite(v_now) & jnp.isfinite(v_0)
    return _normalise(jnp.where(ok, log_prior + beta * (v_now - jnp.where(ok, v_0, 0.0)), -jnp.inf))


def most_likely_goal(log_post: Float[ArrayLike, " K"], goal_cells: Int[ArrayLike, "K 2"]) -> Int[Array, " 2"]:
    """Cell of the most likely goal (first index on ties): the robot's target."""
    return jnp.asarray(goal_cells, jnp.int32)[jnp.argmax(jnp.asarray(log_post))]
