"""The relaxed planner (SPEC 12): ``planner.plan``'s stages with every discrete rule
replaced by its smooth relaxation, for gradient-based tuning only.

Stage by stage, each relaxation lives beside its exact rule:

* the moving-away switch and the speed floor of the likelihood
  (``belief.log_likelihood`` with ``Temperatures``: ``tau_away``, ``tau_v``);
* the significance test of ``w(n)`` (``belief.soft_significant``: ``tau_w``, the
  exact rule's tie margin kept);
* the argmax over candidate cells (``utility.soft_argmax`` /
  ``candidates.soft_select_candidate``: ``tau_u``), which gives the *probability*
  of each cell being the target instead of one cell.

Snapping, the reachable objects, ``T``, the prior and the belief recursion are
smooth already (or do not depend on the parameters) and are the exact model's.
As every temperature goes to 0, ``soft_plan`` tends to ``plan``: the same belief
and ``w(n)``, and all the target probability on ``plan``'s target (tests/core/test_relaxed.py).

``eps_d`` may be given as a dynamic scalar: the inverse distances of the utility are
then recomputed from ``Fields.dist`` (so ``eps_d`` can be tuned); by default they are
the cached ones.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxplace.core.candidates import Candidates, soft_select_candidate
from jaxplace.core.params import N_MAX, Params, Temperatures
from jaxplace.core.planner import Fields, Model, Observation, Scene, weigh
from jaxplace.core.utility import inverse_distance, soft_select_target, utility_map


class SoftPlan(NamedTuple):
    """The relaxed planner's answer for one observation."""

    valid: Bool[Array, ""]  # as Plan.valid; the other fields are 0 where False
    belief: Float[Array, "N K"]  # bel^1 .. bel^n_max
    w: Float[Array, " N"]  # relaxed w(1) .. w(n_max)
    a: Float[Array, " K"]  # object weights: U(X) = sum_j a_j / (d_j(X) + eps_d)
    prob: Float[Array, "..."]  # probability of each candidate [P] (or each cell [H, W]) being the target
    go: Bool[Array, ""]  # some candidate has U > 0; else the robot stays (prob: 0 over candidates,
    #                      the one-hot of the robot's cell over the grid)


def candidate_inverse_distance(fields: Fields, cand: Candidates, eps_d: Float[Array, ""]) -> Float[Array, "Kh P"]:
    """``1 / (d_j(X) + eps_d)`` of the candidates' objects at the candidate cells
    (0 at padding and where unreachable), from ``Fields.dist``."""
    k, h, w = fields.dist.shape
    d = fields.dist.reshape(k, h * w)[jnp.maximum(cand.obj, 0)][:, jnp.maximum(cand.index, 0)]
    pad = (cand.obj[:, None] < 0) | (cand.index[None, :] < 0)
    return jnp.where(pad, 0.0, inverse_distance(d, eps_d))


def soft_plan(
    params: Params,
    scene: Scene,
    fields: Fields,
    model: Model,
    obs: Observation,
    temps: Temperatures,
    candidates: Candidates | None = None,
    eps_d: Float[Array, ""] | None = None,
    n_max: int = N_MAX,
) -> SoftPlan:
    """The relaxed plan for one observation (pure; jit, vmap and grad it).

    ``candidates`` (``candidates.prune``; with ``Pruning(hull=False)`` if ``eps_d``
    is tuned, since only the dominance rule holds for every ``eps_d``): ``prob`` is
    over them ``[P]``; without, over the whole grid ``[H, W]``. ``eps_d``: recompute
    the utility's inverse distances with this regulariser (default: the cached ones).
    """
    person_ok, robot, robot_ok, reach, bel, w, a = weigh(params, scene, fields, model, obs, n_max, temps)
    if candidates is None:
        inv = fields.inv_dist if eps_d is None else inverse_distance(fields.dist, eps_d)
        u = utility_map(a, inv)
        in_reach = scene.free & (fields.label == fields.label[robot[0], robot[1]])
        prob = soft_select_target(u, in_reach, robot, temps.tau_u)
        go = jnp.any(in_reach & (u > 0))
    else:
        cand = (
            candidates
            if eps_d is None
            else candidates._replace(inv_dist=candidate_inverse_distance(fields, candidates, eps_d))
        )
        prob, go = soft_select_candidate(a, cand, fields.label, robot, temps.tau_u)
    valid = person_ok & robot_ok & reach.any()
    return SoftPlan(
        valid,
        jnp.where(valid, bel, 0.0),
        jnp.where(valid, w, 0.0),
        jnp.where(valid, a, 0.0),
        jnp.where(valid, prob, 0.0),
        valid & go,
    )


__all__ = ["SoftPlan", "candidate_inverse_distance", "soft_plan"]
