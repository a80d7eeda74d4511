"""Running a sweep: every group of combinations through one compiled program
(``run_group``, ``simulate_grid``; its calls laid out and run by the batch runner,
``base.batching``) and the whole sweep into its folder (``run_sweep``).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.base import batching
from jaxplace.base import devices as devices_mod
from jaxplace.base.errors import InputError
from jaxplace.evaluation.sweep.config import Config, combinations, describe_combo, kind
from jaxplace.evaluation.sweep.folder import RESULTS_CSV, RESULTS_JSON, append, check_out, start
from jaxplace.evaluation.sweep.report import Table, csv_text, read_results, record, summary_rows
from jaxplace.formats.files import write_file
from jaxplace.sim import policies as policies_mod
from jaxplace.sim import settings as settings_mod
from jaxplace.sim.driver import check_trajectories, fitted_static, trajectory_arrays, trajectory_keys, with_host_metrics
from jaxplace.sim.loop import simulate_worlds
from jaxplace.sim.metrics import METRICS
from jaxplace.sim.settings import without_bounds

#: (combination, trajectory) pairs per compiled call by default.
DEFAULT_CHUNK = 512


def _grid_program(params, sim, model, world, trajs, *, static, policies, dynamics):
    def one(p, s):
        return simulate_worlds(p, s, model, world, trajs, None, static=static, policies=policies, dynamics=dynamics)

    return jax.vmap(one)(params, sim)


#: Every combination of a block in one compiled call: ``(params [G], sim [G], model,
#: world [E, ...], trajectories [E, B, ...])`` -> ``loop.Result [G, E, B, A]``; the
#: trajectories are shared by every combination; ``static``, ``policies`` and
#: ``dynamics`` are static (as ``loop.simulate_worlds``).
simulate_grid = jax.jit(_grid_program, static_argnames=("static", "policies", "dynamics"))


def stack(trees):
    """Pytrees of scalars stacked leaf by leaf into one pytree of ``[G]`` arrays."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


class Layout(NamedTuple):
    """How a group's combinations and trajectories are cut into compiled calls."""

    per_call: int  # combinations per call (the last call padded by repeating one)
    per_env: int  # trajectories of each environment per call
    trajectory_calls: int  # calls per block of combinations


def layout(n_combinations: int, group_sizes: Sequence[int], chunk: int) -> Layout:
    """At most ``chunk`` (combination, trajectory) pairs per call, as few calls and as
    little padding as possible: every trajectory in one call and as many combinations
    as fit, or one combination and its trajectories in chunks (as ``driver.simulate``)."""
    n_env, largest = len(group_sizes), max(group_sizes)
    chunk = max(1, int(chunk))
    if n_env * largest <= chunk:
        fit = min(n_combinations, chunk // (n_env * largest))
        blocks = math.ceil(n_combinations / fit)
        return Layout(math.ceil(n_combinations / blocks), largest, 1)
    calls = math.ceil(largest / max(1, chunk // n_env))
    return Layout(1, math.ceil(largest / calls), calls)


class Placement(NamedTuple):
    """The trajectories of a batch of settings cut into compiled calls (``place``)."""

    n: int  # trajectories
    sub: object  # sim.world.World of the environments the trajectories use [E', ...] (not replicated)
    mesh: object  # the local devices each call's trajectories are sharded over
    layout: Layout
    trajectory_calls: list  # batching calls of trajectory indices [E', per_env]
    placed: list  # each trajectory call's inputs [E', per_env, ...], on the devices, shared by every block
    blocks: list  # batching calls of setting indices, layout.per_call each (the last filled by repeating)


def place(n_settings: int, world, trajectories, seed: int, dt: float, chunk: int, devices: int | None) -> Placement:
    """Check ``trajectories`` against ``world``, keep the environments they use, and cut
    ``n_settings`` settings x the trajectories into calls of at most ``chunk`` pairs
    (``layout``), each call's trajectories grouped by environment, padded and sharded
    over ``devices`` local devices: the batching that ``run_group`` (a sweep's
    combinations) and ``tune.population`` (a population of candidates) share."""
    n_env = int(world.free.shape[0])
    check_trajectories(trajectories, n_env, dt)
    env = np.asarray(trajectories.env)
    n = int(env.shape[0])
    keys = trajectory_keys(seed, n)
    present = np.unique(env)
    groups = [np.flatnonzero(env == e) for e in present]
    sub = world if len(present) == n_env else jax.tree_util.tree_map(lambda x: x[jnp.asarray(present)], world)
    mesh = devices_mod.local_mesh(devices)
    lay = layout(n_settings, [len(g) for g in groups], chunk)
    traj_calls = batching.group_calls(groups, devices_mod.padded_size(lay.per_env, mesh))
    placed = []
    for c in traj_calls:
        trajs = trajectory_arrays(trajectories, c.index.reshape(-1), keys)
        trajs = jax.tree_util.tree_map(lambda x, s=c.index.shape: x.reshape(s + x.shape[1:]), trajs)
        placed.append(devices_mod.shard(trajs, mesh, axis=1) if mesh.size > 1 else trajs)
    blocks = batching.chunk_calls(np.arange(n_settings), lay.per_call, fill="last")
    return Placement(n, sub, mesh, lay, traj_calls, placed, blocks)


def run_blocks(pl: Placement, blocks: list, step: Callable, dt: float, ahead: int):
    """Run every (block of settings, trajectory call) of ``pl`` through ``step(call, _)``
    (``batching.dispatch``; ``call.tag`` is ``(block, t)``), ``ahead`` calls in flight,
    and yield ``(block, metrics)`` once a block's last trajectory call is in: the
    block's ``sim.metrics`` of numpy arrays ``[len(block), N, A]``, padding dropped."""
    n_calls = len(pl.trajectory_calls)
    calls = [c._replace(tag=(b, t)) for b in blocks for t, c in enumerate(pl.trajectory_calls)]
    out = None
    for call, res in batching.dispatch(calls, step, ahead=ahead):
        block, t = call.tag
        res = with_host_metrics(res, dt)
        if np.any(res.short):
            raise RuntimeError("a motion loop ran out of iterations: SimStatic's bounds are too small for these inputs")
        real = jax.tree_util.tree_map(lambda x, k=block.count: x[:k], res.metrics)  # [len(block), E, per_env, A]
        out = batching.scatter(out, call, real, pl.n, axis=1)
        if t == n_calls - 1:
            yield block, out
            out = None


def run_group(
    protocols: Sequence,
    world,
    trajectories,
    approaches: Sequence[str],
    model,
    *,
    seed: int,
    dynamics,
    chunk: int = DEFAULT_CHUNK,
    skip: Callable[[int], bool] | None = None,
    devices: int | None = None,
):
    """Simulate every protocol of one group (they differ only in dynamic settings) on
    the same trajectories. Yields ``(indices, metrics)`` per block of combinations as
    it finishes: ``metrics[name]`` is ``[len(indices), N, A]`` (numpy, ``METRICS``
    order of ``approaches``). Blocks whose every index ``skip`` says is done are not
    simulated. Each call's trajectories are sharded over ``devices`` local devices
    (default all; ``jaxplace.base.devices``): the results do not depend on it."""
    base = protocols[0]
    for p in protocols:  # the motion loops' bounds are refitted to the whole group below
        if without_bounds(p.static) != without_bounds(base.static) or p.fields != base.fields or p.sampling != base.sampling:
            raise ValueError("run_group: the protocols of a group may differ only in dynamic settings")
    params = stack([p.planner.as_arrays() for p in protocols])
    sim = stack([p.sim.as_arrays() for p in protocols])
    static = fitted_static(base._replace(sim=sim), world, trajectories)
    pol = policies_mod.lookup(approaches)
    pl = place(len(protocols), world, trajectories, seed, static.dt, chunk, devices)
    sub, traj_calls, placed = pl.sub, pl.trajectory_calls, pl.placed
    if pl.mesh.size > 1:
        params, sim, model, sub = devices_mod.replicate((params, sim, model, sub), pl.mesh)
    blocks = [b for b in pl.blocks if skip is None or not all(skip(int(i)) for i in b.items)]
    # one call per (block, trajectory call), in block order; the tag names both
    taken = {}  # the settings of the block in flight (gathered once per block)

    def step(call, _):
        block, t = call.tag
        if t == 0:
            take = jnp.asarray(block.index)
            taken["block"] = jax.tree_util.tree_map(lambda x: x[take], (params, sim))
        p_blk, s_blk = taken["block"]
        return simulate_grid(p_blk, s_blk, model, sub, placed[t], static=static, policies=pol, dynamics=dynamics)

    # one block in flight while the previous one is collected and written
    for block, out in run_blocks(pl, blocks, step, static.dt, ahead=len(traj_calls)):
        yield [int(i) for i in block.items], {m: getattr(out, m) for m in METRICS}


class Sweep(NamedTuple):
    """What ``run_sweep`` did."""

    record: dict  # results.json
    table: Table
    simulated: int  # combinations simulated by this call
    skipped: int  # combinations found finished
    files: list  # every file written at the end


def run_sweep(
    cfg: Config,
    out,
    *,
    chunk: int = DEFAULT_CHUNK,
    progress: bool = False,
    figures: Callable[[Table, Path], list] | None = None,
    devices: int | None = None,
) -> Sweep:
    """Run (or resume) the sweep ``cfg`` into ``out`` (module doc). ``figures(table,
    out)`` draws the plots and returns their paths (default: none); ``devices``: local
    devices each call's trajectories are sharded over (default all)."""

    from jaxplace.evaluation.pipeline import setup, training_data
    from jaxplace.evaluation.report import json_safe
    from jaxplace.sim.dynamics import BACKENDS

    resume = check_out(cfg, out)
    mesh = devices_mod.mesh_for(devices)
    if cfg.dynamics not in BACKENDS:
        raise InputError(f"unknown dynamics backend {cfg.dynamics!r}", file=cfg.file, field="dynamics")
    dynamics = BACKENDS[cfg.dynamics]
    csv_path = None  # the folder is written only once the first combination is done
    combos = combinations(cfg.grid)
    resolution = min(e.resolution for e in cfg.envs)
    protocols = [settings_mod.protocol({**cfg.fixed, **c}, resolution=resolution) for c in combos]
    groups: dict[tuple, list[int]] = {}  # the outside-grouped values -> their combinations
    for i, c in enumerate(combos):
        groups.setdefault(tuple((k, v) for k, v in c.items() if kind(k) != "dynamic"), []).append(i)
    done = set(resume.done)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(combos), initial=len(done), desc="sweep", unit="comb", file=sys.stderr)
    simulated, t0 = 0, time.perf_counter()
    try:
        for g, (key, members) in enumerate(groups.items()):
            if all(i in done for i in members):
                continue
            if bar is not None:
                bar.set_postfix_str(f"group {g + 1}/{len(groups)}" + (f" {describe_combo(dict(key))}" if key else ""))
            su = setup(
                list(zip(cfg.envs, cfg.labels)),
                cfg.trajectories,
                cfg.seed,
                protocol=protocols[members[0]],
                training=cfg.interaction,
                next_model=cfg.next_model,
            )
            blocks = run_group(
                [protocols[i] for i in members],
                su.world,
                su.trajectories,
                cfg.approaches,
                su.model,
                seed=cfg.seed,
                dynamics=dynamics,
                chunk=chunk,
                skip=lambda j, members=members: members[j] in done,
                devices=mesh.size,
            )
            for block, metrics in blocks:
                for j, local in enumerate(block):
                    i = members[local]
                    if i in done:
                        continue
                    rows = summary_rows(combos[i], cfg.approaches, {m: v[j] for m, v in metrics.items()})
                    if csv_path is None:
                        csv_path = start(cfg, out, resume)
                    append(csv_path, csv_text(rows))
                    done.add(i)
                    simulated += 1
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    if csv_path is None:
        csv_path = start(cfg, out, resume)
    table = read_results(out, cfg)
    training = cfg.interaction or ("mitlab1" if cfg.trajectories == "real" else "generated")
    this_run = {"simulated": simulated, "skipped": len(resume.done), "seconds": round(time.perf_counter() - t0, 3)}
    rec = record(
        cfg, combos, protocols, table, devices_mod.describe(mesh), training_data(training, cfg.seed)[1], this_run
    )
    path = Path(out)
    write_file(path / RESULTS_JSON, json.dumps(json_safe(rec), indent=1, allow_nan=False) + "\n")
    files = [str(path / RESULTS_CSV), str(path / RESULTS_JSON)]
    if figures is not None:
        files += [str(f) for f in figures(table, path)]
    return Sweep(rec, table, simulated, len(resume.done), files)


__all__ = ["DEFAULT_CHUNK", "Layout", "Placement", "Sweep", "layout", "place", "run_blocks", "run_group", "run_sweep", "simulate_grid", "stack"]
