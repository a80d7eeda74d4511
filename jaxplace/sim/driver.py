"""The host driver of the closed loop: many trajectories in chunks of compiled calls.

``simulate`` groups trajectories (a ``sampling.Trajectories``) by environment and
steps up to ``chunk // E`` trajectories of every environment at once per compiled call
(``loop.simulate_worlds``), the calls balanced and laid out by the batch runner
(``base.batching.group_calls``: groups padded by repeating a trajectory, whose copies
are dropped), so one compilation serves the whole run; with several devices, each
call's trajectories are sharded over them (``jaxplace.base.devices``); ``simulate_trace`` runs one
trajectory with its full record. Both take the settings as a ``settings.Protocol``
and fit the motion loops' static bounds to the data (``settings.fit_bounds``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.base import batching
from jaxplace.base import devices as devices_mod
from jaxplace.core.planner import Model, default_model
from jaxplace.sim import metrics as metrics_mod
from jaxplace.sim import policies as policies_mod
from jaxplace.sim.dynamics import KINEMATIC, Dynamics
from jaxplace.sim.loop import Result, Trace, simulate_batch, simulate_worlds
from jaxplace.sim.person import TrajectoryArrays
from jaxplace.sim.settings import Protocol, SimStatic, fit_bounds
from jaxplace.sim.world import World, env_world


def trajectory_keys(seed: int, n: int, start: int = 0) -> np.ndarray:
    """Raw PRNG keys of trajectories ``start .. start+n-1`` of ``seed`` ([n, 2] uint32)."""
    base = jax.random.PRNGKey(int(seed))
    idx = jnp.arange(start, start + n, dtype=jnp.uint32)
    return np.asarray(jax.vmap(lambda i: jax.random.fold_in(base, i))(idx))


def subset(trajectories, part: slice):
    """The trajectories ``part`` of a ``sampling.Trajectories`` (their keys then need
    ``start=part.start`` in ``simulate``)."""
    return trajectories._replace(
        **{f: np.asarray(getattr(trajectories, f))[part] for f in trajectories._fields if f != "seed"}
    )


def trajectory_arrays(trajectories, index: np.ndarray, keys: np.ndarray) -> TrajectoryArrays:
    """Device arrays for the trajectories ``index`` of a ``sampling.Trajectories``."""
    return TrajectoryArrays(
        jnp.asarray(np.asarray(trajectories.objects)[index], jnp.int32),
        jnp.asarray(np.asarray(trajectories.dwell)[index], jnp.float32),
        jnp.asarray(np.asarray(trajectories.speed)[index], jnp.float32),
        jnp.asarray(np.asarray(trajectories.waypoint)[index], jnp.int32),
        jnp.asarray(np.asarray(trajectories.robot_start)[index], jnp.int32),
        jnp.asarray(keys[index], jnp.uint32),
    )


def check_trajectories(trajectories, num_envs: int, dt: float) -> None:
    """Host-side sanity checks the simulator relies on (``ValueError``)."""
    obj = np.asarray(trajectories.objects)
    if obj.ndim != 2 or obj.shape[0] == 0:
        raise ValueError("trajectories: objects must be [N, L] with N >= 1")
    n_obj = (obj >= 0).sum(axis=1)
    if np.any(n_obj < 2):
        i = int(np.flatnonzero(n_obj < 2)[0])
        raise ValueError(f"trajectory {i} has {int(n_obj[i])} object(s); at least 2 are needed")
    gaps = np.flatnonzero(np.any(np.diff((obj >= 0).astype(np.int8), axis=1) > 0, axis=1))
    if gaps.size:
        raise ValueError(f"trajectory {int(gaps[0])}: objects must be -1 padded at the end only")
    env = np.asarray(trajectories.env)
    if np.any((env < 0) | (env >= num_envs)):
        raise ValueError("trajectories: env index out of range")
    valid = obj >= 0
    dwell = np.asarray(trajectories.dwell)
    if np.any(dwell[valid] < dt - 1e-6) or not np.all(np.isfinite(dwell[valid])):
        raise ValueError(f"trajectories: every dwell must be finite and at least dt = {dt} s")
    speed = np.asarray(trajectories.speed)
    legs = valid.copy()
    legs[:, 0] = False
    if np.any(speed[legs] <= 0) or not np.all(np.isfinite(speed[legs])):
        raise ValueError("trajectories: every leg speed must be finite and > 0")


def fitted_static(protocol: Protocol, world: World, trajectories) -> SimStatic:
    """``protocol.static`` with its motion-loop bounds fitted to the fastest leg of
    ``trajectories``, the largest robot speed and follow distance of ``protocol.sim``
    (which may hold a batch of values) and the finest grid of ``world``."""
    static = protocol.static
    spu = 1.0 / (float(np.max(np.asarray(protocol.planner.f_update))) * static.dt)
    if np.ndim(protocol.planner.f_update) or abs(spu - static.steps_per_update) > 1e-6:
        raise ValueError(
            f"the planner's f_update must be the loop's update rate 1 / (steps_per_update * dt) = "
            f"{1.0 / (static.steps_per_update * static.dt):g} Hz (use settings.protocol)"
        )
    speed = np.asarray(trajectories.speed)
    return fit_bounds(
        static,
        person_speed=float(speed.max()) if speed.size else 0.0,
        robot_speed=protocol.sim.robot_speed,
        follow_distance=protocol.sim.follow_distance,
        resolution=float(np.min(np.asarray(world.resolution))),
    )


def _check_short(result: Result) -> None:
    if np.any(np.asarray(result.short)):
        raise RuntimeError("a motion loop ran out of iterations: SimStatic's bounds are too small for these inputs")


def simulate(
    protocol: Protocol,
    world: World,
    trajectories,
    approaches: Sequence[str] = policies_mod.APPROACHES,
    model: Model | None = None,
    *,
    seed: int | None = None,
    dynamics: Dynamics = KINEMATIC,
    chunk: int = 128,
    progress: Callable[[int], None] | None = None,
    devices: int | None = None,
    start: int = 0,
) -> Result:
    """Every trajectory with every approach (module doc). Returns a ``Result`` of
    numpy arrays, metrics ``[N, A]`` in the order of ``approaches``;
    ``progress(n)`` is called after each compiled call with the number of
    trajectories done. ``seed`` (default the trajectories' seed) seeds the heading
    noise. ``devices``: how many local devices share each call (default all); the
    results are the same for any number. ``start``: the trajectories are items
    ``start, start + 1, ...`` of a larger set (``subset``): their noise follows their
    index in it, so a set split over processes gives the results of the whole."""
    model = default_model() if model is None else model
    static = fitted_static(protocol, world, trajectories)
    params = protocol.planner.as_arrays()
    sim = protocol.sim.as_arrays()
    pol = policies_mod.lookup(approaches)
    n_env = int(world.free.shape[0])  # a shape: no device-to-host copy
    check_trajectories(trajectories, n_env, static.dt)
    n = int(np.asarray(trajectories.env).shape[0])
    keys = trajectory_keys(trajectories.seed if seed is None else seed, n, start)
    env = np.asarray(trajectories.env)
    present = np.unique(env)
    groups = [np.flatnonzero(env == e) for e in present]
    sub = world if len(present) == n_env else jax.tree_util.tree_map(lambda x: x[jnp.asarray(present)], world)
    mesh = devices_mod.local_mesh(devices)
    per_env = batching.balanced(max(len(g) for g in groups), int(chunk) // len(present), mesh.size)
    if mesh.size > 1:
        params, sim, model, sub = devices_mod.replicate((params, sim, model, sub), mesh)

    def inputs(call: batching.Call) -> TrajectoryArrays:  # [E, per_env, ...]
        trajs = trajectory_arrays(trajectories, call.index.reshape(-1), keys)
        return jax.tree_util.tree_map(lambda x: x.reshape(call.index.shape + x.shape[1:]), trajs)

    def step(call, trajs):
        return simulate_worlds(params, sim, model, sub, trajs, None, static=static, policies=pol, dynamics=dynamics)

    calls = batching.group_calls(groups, per_env)
    out = batching.run(calls, step, inputs, n=n, mesh=mesh, shard_axis=1, progress=progress)
    _check_short(out)
    return with_host_metrics(out, static.dt)


def with_host_metrics(result: Result, dt: float) -> Result:
    """``result`` (numpy) with its metrics computed again from its totals on the host
    (``metrics.finalize`` with numpy): the device's value of a metric may differ in
    the last bit with how a batch was compiled (vectorisation, fusion), the host's
    does not, so results are the same for any chunking, sharding or grid."""
    return result._replace(metrics=metrics_mod.finalize(result.totals, dt, xp=np))


def simulate_trace(
    protocol: Protocol,
    world: World,
    trajectories,
    index: int,
    approaches: Sequence[str] = policies_mod.APPROACHES,
    model: Model | None = None,
    *,
    seed: int | None = None,
    dynamics: Dynamics = KINEMATIC,
) -> tuple[Result, Trace]:
    """One trajectory with its full ``Trace`` (numpy), for figures and tests."""
    model = default_model() if model is None else model
    static = fitted_static(protocol, world, trajectories)
    pol = policies_mod.lookup(approaches)
    ids = jnp.arange(len(pol), dtype=jnp.int32)
    n = int(np.asarray(trajectories.env).shape[0])
    keys = trajectory_keys(trajectories.seed if seed is None else seed, n)
    e = int(np.asarray(trajectories.env)[index])
    res, tr = simulate_batch(
        protocol.planner.as_arrays(),
        protocol.sim.as_arrays(),
        model,
        env_world(world, e),
        trajectory_arrays(trajectories, np.array([index]), keys),
        ids,
        static=static,
        policies=pol,
        dynamics=dynamics,
        trace=True,
    )
    squeeze = lambda x: np.asarray(x)[0]  # noqa: E731
    res, tr = jax.tree_util.tree_map(squeeze, res), jax.tree_util.tree_map(squeeze, tr)
    _check_short(res)
    return with_host_metrics(res, static.dt), tr


__all__ = [
    "check_trajectories",
    "fitted_static",
    "simulate",
    "simulate_trace",
    "subset",
    "trajectory_arrays",
    "trajectory_keys",
    "with_host_metrics",
]
