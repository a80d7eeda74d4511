"""How sharp the prediction of the n-th next object is along the closed loop (the
data of the paper's Fig. 2): the standard deviation of ``bel^n`` over the reachable
objects for ``n = 1 .. n_max``, averaged over every planner update of the test
trajectories (the observations the planner really gets, ``loop.person_observations``).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.core.belief import significance_stats
from jaxplace.core.planner import Model, plan
from jaxplace.sim.driver import fitted_static, trajectory_arrays, trajectory_keys
from jaxplace.sim.loop import person_observations
from jaxplace.sim.settings import Protocol
from jaxplace.sim.world import World, env_world, scene


def _belief_std(params, model, world, obs, active, n_max):
    """Mean over active observations of std_j(bel^n_j), for one environment."""
    sc = scene(world)

    def one(o):
        p = plan(params, sc, world.fields, model, o, n_max)
        reach = sc.obj_valid & jnp.isfinite(world.fields.dist[:, o.cell[0], o.cell[1]])
        _, sigma = significance_stats(p.belief, reach)
        return sigma, p.valid

    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), obs)
    sigma, valid = jax.lax.map(one, flat, batch_size=256)
    ok = (active.reshape(-1) & valid).astype(jnp.float32)
    return (sigma * ok[:, None]).sum(0), ok.sum()


_belief_std_jit = jax.jit(_belief_std, static_argnames=("n_max",))


def belief_std_curve(
    protocol: Protocol,
    world: World,
    trajectories,
    model: Model,
    n_max: int = 8,
    max_trajectories: int | None = 128,
    seed: int | None = None,
    index: Sequence[int] | None = None,
) -> np.ndarray:
    """Fig. 2's curve: mean over planner updates of ``std_j bel^n_j`` (reachable
    objects, population std), ``n = 1 .. n_max``, over the first
    ``max_trajectories`` trajectories (or those in ``index``); float64 [n_max]."""
    static = fitted_static(protocol, world, trajectories)
    sp = protocol.sim.as_arrays()
    params = protocol.planner.as_arrays()
    n = int(np.asarray(trajectories.env).shape[0])
    if index is not None:
        use = np.asarray(index, np.int64)
    else:
        use = np.arange(n if max_trajectories is None else min(n, max_trajectories))
    keys = trajectory_keys(trajectories.seed if seed is None else seed, n)
    total = np.zeros(n_max)
    count = 0.0
    env = np.asarray(trajectories.env)
    for e in np.unique(env[use]):
        idx = use[env[use] == e]
        we = env_world(world, int(e))
        obs, active = person_observations(sp, we, trajectory_arrays(trajectories, idx, keys), static=static)
        s, c = _belief_std_jit(params, model, we, obs, active, n_max)
        total += np.asarray(s, np.float64)
        count += float(c)
    return total / max(count, 1.0)


__all__ = ["belief_std_curve"]
