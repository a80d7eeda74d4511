"""The exact closed loop of a population of settings as one batched program
(``population_metrics``), and the exact objective of each (``exact_objective``).

A black-box search (``tune.search``) scores every candidate setting of the tuned
parameters, and in the full space the next-object model's residual, by the exact
closed loop on the training trajectories. The candidates differ in dynamic leaves
only: the planner's ``Params``, the utility's ``eps_d`` (the world's inverse distances,
``world.with_eps_d``, computed inside the program) and the residual ``R`` of
``core.next_object.NextObject``. So a population is ``vmap``-ed over candidates around
``loop.simulate_worlds``, the trajectories shared by every candidate, and cut into calls
by the batch runner (``base.batching``) as a sweep's combinations are
(``sweep.run.layout``): one compiled program serves every generation of a search of
fixed population size. Each candidate's metrics are those ``run.exact_metrics`` gives
for its setting alone.

Static: ``static`` (the loop's bounds), the policies, the dynamics backend, whether a
residual is searched; dynamic: the candidates' values ``[P]`` and residuals ``[P, K, K]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.base import devices as devices_mod
from jaxplace.core.next_object import NextObject
from jaxplace.core.params import Params
from jaxplace.core.planner import Model
from jaxplace.evaluation.sweep.run import place, run_blocks
from jaxplace.evaluation.tune.space import TUNED
from jaxplace.sim import policies as policies_mod
from jaxplace.sim.driver import fitted_static
from jaxplace.sim.dynamics import KINEMATIC, Dynamics
from jaxplace.sim.loop import simulate_worlds
from jaxplace.sim.settings import Protocol
from jaxplace.sim.world import World, with_eps_d

#: (candidate, trajectory) pairs per compiled call by default.
DEFAULT_CHUNK = 2048


def _population_program(params, eps_d, residual, sim, model, world, trajs, *, static, policies, dynamics):
    def one(p, e, r):
        m = model if r is None else model._replace(next=NextObject(r))
        return simulate_worlds(
            p, sim, m, with_eps_d(world, e), trajs, None, static=static, policies=policies, dynamics=dynamics
        )

    return jax.vmap(one)(params, eps_d, residual)


#: Every candidate of a block in one compiled call: ``(params [C], eps_d [C], residual
#: [C, K, K] | None, sim, model, world [E, ...], trajectories [E, B, ...])`` ->
#: ``loop.Result [C, E, B, A]``.
simulate_population = jax.jit(_population_program, static_argnames=("static", "policies", "dynamics"))


def stacked_params(protocol: Protocol, values: dict) -> tuple[Params, jnp.ndarray]:
    """The planner's ``Params`` of every candidate (``[P]`` leaves: the tuned ones from
    ``values``, the others ``protocol``'s) and their ``eps_d`` ``[P]``; ``values``: the
    ``TUNED`` keys, each ``[P]`` (host or device floats)."""
    p = int(np.asarray(values["eps_d"]).shape[0])
    base = protocol.planner.as_arrays()
    leaves = {
        k: jnp.asarray(values[k], jnp.float32) if k in TUNED else jnp.broadcast_to(getattr(base, k), (p,))
        for k in Params._fields
    }
    return Params(**leaves), jnp.asarray(values["eps_d"], jnp.float32)


def population_metrics(
    values: dict,
    protocol: Protocol,
    world: World,
    model: Model,
    trajectories,
    seed: int,
    *,
    residual=None,
    approaches: Sequence[str] = ("jaxplace",),
    dynamics: Dynamics = KINEMATIC,
    chunk: int = DEFAULT_CHUNK,
    devices: int | None = None,
):
    """The exact closed loop of every candidate (module doc) on ``trajectories``:
    ``sim.metrics`` of numpy arrays ``[P, N, A]``. ``values``: the ``TUNED`` keys, each
    ``[P]``; ``residual``: ``[P, K, K]`` (the candidates' ``NextObject`` residuals, no
    context terms) or None (``model`` as it is for every candidate)."""
    params, eps_d = stacked_params(protocol, values)
    n_cand = int(eps_d.shape[0])
    res = None if residual is None else jnp.asarray(residual, jnp.float32)
    static = fitted_static(protocol, world, trajectories)
    sim = protocol.sim.as_arrays()
    pol = policies_mod.lookup(tuple(approaches))
    pl = place(n_cand, world, trajectories, seed, static.dt, chunk, devices)
    sub, placed = pl.sub, pl.placed
    if pl.mesh.size > 1:
        sim, model, sub = devices_mod.replicate((sim, model, sub), pl.mesh)
    taken = {}  # the candidates of the block in flight (gathered once per block)

    def step(call, _):
        block, t = call.tag
        if t == 0:
            take = jnp.asarray(block.index)
            taken["block"] = (
                jax.tree_util.tree_map(lambda x: x[take], params), eps_d[take], None if res is None else res[take]
            )
        p_blk, e_blk, r_blk = taken["block"]
        return simulate_population(p_blk, e_blk, r_blk, sim, model, sub, placed[t], static=static, policies=pol, dynamics=dynamics)

    full = None  # metrics [P, N, A]
    for block, out in run_blocks(pl, pl.blocks, step, static.dt, ahead=1):
        if full is None:
            full = jax.tree_util.tree_map(lambda x: np.empty((n_cand,) + x.shape[1:], x.dtype), out)
        jax.tree_util.tree_map(lambda o, x, i=block.items: o.__setitem__(i, x), full, out)
    return full


def exact_objective(metrics, travel_weight: float, a: int = 0) -> np.ndarray:
    """The exact objective of every candidate ``[P]`` (float64): mean time until
    assistance over the trajectories with a call plus ``travel_weight`` times the mean
    distance travelled, of approach ``a`` (``run.mean_metrics``'s means, per row)."""
    tta = np.asarray(metrics.time_to_assist_s)[..., a]
    travel = np.asarray(metrics.distance_travelled_m)[..., a]
    missing = np.isnan(tta)  # as np.nanmean counts them
    total = np.where(missing, 0.0, tta).sum(axis=-1)
    # np.nanmean's rounding: the float64 quotient of the float32 sum, stored as float32
    mean_tta = (total / np.maximum((~missing).sum(axis=-1), 1)).astype(tta.dtype).astype(np.float64)
    mean_tta = np.where(np.isfinite(tta).any(axis=-1), mean_tta, np.nan)
    return mean_tta + float(travel_weight) * travel.mean(axis=-1).astype(np.float64)


__all__ = ["DEFAULT_CHUNK", "exact_objective", "population_metrics", "simulate_population", "stacked_params"]
