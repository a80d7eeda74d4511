"""The approaches compared in the closed-loop evaluation (SPEC 11), one interface.

A policy is a pure function called at every planner update (``f_update``)::

    policy(params, obs, state, world, info, static) -> (Decision, state)

* ``params``: the planner's ``Params``;
* ``obs``: the ``planner.Observation`` of the person (cell, noisy heading, speed,
  last object used) with the robot's own cell;
* ``state``: a ``PolicyState`` the policy may carry between updates (the same
  structure for every policy, so that policies can be selected by an integer under
  ``vmap`` with ``lax.switch``);
* ``world``: the environment's ``EnvWorld`` (maps, objects, distance tables);
* ``info``: a ``PolicyInfo`` with what the simulator computed once for all
  approaches (the paper's planner output for this observation) and ground truth
  only references may read (the person's next object with ``h = 1``);
* ``static``: the loop's ``settings.SimStatic`` (static bounds of any loop a policy runs).

It returns a ``Decision``: a target cell and whether to move at all (``move =
False``: stand still where it is, even between cells). Between updates the robot
keeps driving to its last target at top speed; during assistance the simulator
overrides the decision (SPEC 10).

Built in (``APPROACHES``, in Table I order): ``jaxplace`` (SPEC 9 target),
``predictive`` (cell of ``argmax bel^1``), ``qlearning`` (most likely navigation
goal from the observed path, Bayoumi and Bennewitz), ``follower`` (keep
``follow_distance`` behind the person along the path), ``static`` (never moves
on its own) and ``oracle`` (waits at the person's next object with ``h = 1``).
``register(name, fn)`` adds a user's own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base.grid import NEIGHBOURS, STEP_CELLS
from jaxplace.core.params import Params
from jaxplace.core.planner import Observation, Plan
from jaxplace.sim import qlearning
from jaxplace.sim.bounded import bounded_while
from jaxplace.sim.settings import SimParams
from jaxplace.sim.world import EnvWorld, cell_dist, step_towards


class PolicyInfo(NamedTuple):
    """What the simulator hands every policy at an update."""

    plan: Plan  # the paper's planner on this observation (robot cell not given)
    person_pos: Float[Array, "2"]  # continuous position, cells
    robot_pos: Float[Array, "2"]  # continuous position, cells
    oracle_object: Int[Array, ""]  # ground truth: the person's next object with h = 1; -1 none
    sim: SimParams  # the closed loop's dynamic settings (follow_distance, q_beta, ...)
    time: Float[Array, ""]  # s since the start of the trajectory


class PolicyState(NamedTuple):
    """State carried between updates (shared structure across policies)."""

    log_post: Float[Array, " K"]  # Q-learning: log goal posterior over the objects
    prev_cell: Int[Array, "2"]  # Q-learning: the person's cell at the last update; -1 none


class Decision(NamedTuple):
    target: Int[Array, "2"]  # cell to drive to
    move: Bool[Array, ""]  # False: stand still


Policy = Callable[[Params, Observation, PolicyState, EnvWorld, PolicyInfo, object], tuple[Decision, PolicyState]]


def init_state(world: EnvWorld) -> PolicyState:
    """The state before the first update (Q-learning: its goal prior)."""
    return PolicyState(qlearning.initial_log_posterior(world.q_log_prior), jnp.full((2,), -1, jnp.int32))


def _stay(obs: Observation) -> Decision:
    return Decision(obs.robot_cell, jnp.array(False))


# --------------------------------------------------------------------------- the approaches


def jaxplace_policy(params, obs, state, world, info, static):
    """The paper's approach: the SPEC 9 target (stay if no help is expected)."""
    p = info.plan
    go = p.valid & (p.utility_max > 0)
    return Decision(jnp.where(go, p.target, obs.robot_cell), go), state


def predictive_policy(params, obs, state, world, info, static):
    """Bruckschen et al. 2019 [2]: the cell of the most likely next object, whatever h."""
    p = info.plan
    j = jnp.argmax(p.belief[0])
    return Decision(jnp.where(p.valid, world.obj_cell[j], obs.robot_cell), p.valid), state


def qlearning_policy(params, obs, state, world, info, static):
    """Bayoumi and Bennewitz [4]: goal inference from the observed path alone.

    Each update scores the person's move from the cell observed at the previous
    update with the goals' learned values (``qlearning.update_posterior``; standing
    on a goal restarts the posterior from the prior over the other goals); the robot
    drives to the most likely goal.
    """
    have_prev = state.prev_cell[0] >= 0
    upd = qlearning.update_posterior(
        state.log_post,
        world.q_values,
        jnp.where(have_prev, state.prev_cell, obs.cell),
        obs.cell,
        info.sim.q_beta,
        goal_cells=world.obj_cell,
        log_prior=world.q_log_prior,
    )
    log_post = jnp.where(world.obj_valid, upd, -jnp.inf)
    target = qlearning.most_likely_goal(log_post, world.obj_cell)
    return Decision(target, jnp.array(True)), PolicyState(log_post, obs.cell)


def follow_cell(
    world: EnvWorld, person: Int[Array, "2"], robot: Int[Array, "2"], distance: Float[Array, ""], max_steps: int
) -> Int[Array, "2"]:
    """The cell on the shortest path from the person to the robot, as far from the
    person as possible without exceeding ``distance`` metres of path (at most
    ``max_steps`` steps, static)."""
    nb = jnp.asarray(NEIGHBOURS)
    step_len = jnp.asarray(STEP_CELLS) * world.resolution

    def cond(c):
        cell, walked, done = c
        return ~done

    def body(c):
        cell, walked, _ = c
        k = step_towards(world, cell, robot)
        kk = jnp.maximum(k, 0)
        ok = (k >= 0) & (walked + step_len[kk] <= distance + 1e-6)
        return jnp.where(ok, cell + nb[kk], cell), walked + jnp.where(ok, step_len[kk], 0.0), ~ok

    (cell, _, _), _ = bounded_while(cond, body, (person, jnp.zeros((), jnp.float32), jnp.array(False)), max_steps)
    return cell


def follower_policy(params, obs, state, world, info, static):
    """Tee et al. [3]: no prediction; keep ``follow_distance`` behind the person along
    the path (stand still while within it)."""
    d = cell_dist(world, obs.robot_cell, obs.cell)
    far = d > info.sim.follow_distance
    target = follow_cell(world, obs.cell, obs.robot_cell, info.sim.follow_distance, static.follow_steps)
    return Decision(jnp.where(far, target, obs.robot_cell), far), state


def static_policy(params, obs, state, world, info, static):
    """Reference: never moves on its own (it only answers calls, then stays there)."""
    return _stay(obs), state


def oracle_policy(params, obs, state, world, info, static):
    """Reference: knows the person's next object with h = 1 and waits there."""
    k = info.oracle_object
    go = k >= 0
    return Decision(jnp.where(go, world.obj_cell[jnp.maximum(k, 0)], obs.robot_cell), go), state


# --------------------------------------------------------------------------- registry

#: Built-in approaches in Table I order.
APPROACHES: tuple[str, ...] = ("jaxplace", "predictive", "qlearning", "follower", "static", "oracle")
#: Labels for tables and figures.
LABELS: dict[str, str] = {
    "jaxplace": "jaxplace (ours, paper's approach)",
    "predictive": "Predictive [2]",
    "qlearning": "Q-learning [4]",
    "follower": "Follower [3]",
    "static": "Static (reference)",
    "oracle": "Oracle (reference)",
}

POLICIES: dict[str, Policy] = {
    "jaxplace": jaxplace_policy,
    "predictive": predictive_policy,
    "qlearning": qlearning_policy,
    "follower": follower_policy,
    "static": static_policy,
    "oracle": oracle_policy,
}


def register(name: str, fn: Policy, label: str | None = None) -> None:
    """Add a policy under ``name`` (usable in ``simulate`` and ``--approaches``)."""
    if not name or "," in name:
        raise ValueError(f"register: bad policy name {name!r}")
    POLICIES[name] = fn
    LABELS[name] = label or name


def lookup(names) -> tuple[Policy, ...]:
    """The policy functions for ``names``; ``KeyError`` naming the known ones."""
    out = []
    for n in names:
        if n not in POLICIES:
            raise KeyError(f"unknown approach {n!r} (known: {', '.join(POLICIES)})")
        out.append(POLICIES[n])
    return tuple(out)


def decide(
    policies: tuple[Policy, ...],
    index: Int[Array, ""],
    params: Params,
    obs: Observation,
    state: PolicyState,
    world: EnvWorld,
    info: PolicyInfo,
    static,
) -> tuple[Decision, PolicyState]:
    """Run policy ``policies[index]`` (``lax.switch``: vmappable over ``index``)."""
    branches = [lambda op, f=f: f(*op, static) for f in policies]
    return jax.lax.switch(index, branches, (params, obs, state, world, info))
