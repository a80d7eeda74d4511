"""The differentiable objectives of tuning (``jaxplace tune``): what the planner sees
along trajectories, the relaxed planner on all of it, and the two objectives.

The observations along a trajectory do not depend on the planner (the person does not
react to the robot), so they are simulated once (``person_records``, the exact
simulator's person, heading noise included) and packed into one stream of planner
updates per environment (``build_streams``); an objective then plans every
observation with the relaxed planner (``jaxplace.core.relaxed``, SPEC 12) and is
differentiable in the planner's parameters:

* ``prediction``: the negative log-likelihood of the object the person actually
  uses next under ``bel^1`` (and of the n-th next under ``bel^n``, n up to
  ``n_max``), averaged over n; top-1 and top-3 accuracy of ``bel^1`` beside it.
* ``assistance``: a surrogate of Table I's time until assistance plus
  ``travel_weight`` times the distance travelled. A *soft robot* (``soft_robot``) is
  driven by the relaxed target: at each planner update its aim is the
  probability-weighted mean of the candidate cells in an embedding of the home's
  geodesic metric (classical MDS of the candidate cells' geodesic distances,
  ``mds``), and it moves towards it by at most ``robot_speed / f_update`` (a smooth
  minimum); while the person dwells at an object that called for help the robot is
  there. At a call the surrogate time until assistance is the robot's embedded
  distance to the called object over its speed, 0 within the assist radius (a
  smooth step); the distance travelled is the sum of the robot's moves (and its
  drive to each call). Per trajectory the calls are averaged, then the
  trajectories, as Table I does.

The candidate cells are the dominance-pruned ones (``candidates.prune`` with
``Pruning(hull=False)``): that rule keeps the exact target for every belief and every
``eps_d``, so the relaxed target tends to the exact one as its temperature goes to 0
whatever the tuned ``eps_d``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base import batching
from jaxplace.core.candidates import Candidates, Pruning, prune
from jaxplace.core.params import Params, Temperatures
from jaxplace.core.planner import Fields, Model, Observation, Scene, plan
from jaxplace.core.relaxed import soft_plan
from jaxplace.sim.driver import fitted_static, trajectory_arrays, trajectory_keys
from jaxplace.sim.person import DONE, DWELL, TrajectoryArrays, person_trace
from jaxplace.sim.settings import Protocol, SimParams, SimStatic
from jaxplace.sim.world import EnvWorld, World, env_world, scene

OBJECTIVES = ("assistance", "prediction")


def planner_params(values: dict, base: Params = Params()) -> Params:
    """``Params`` with the tuned likelihood and weighting values (the rest from ``base``)."""
    p = base.as_arrays()
    return p._replace(**{k: jnp.asarray(values[k], jnp.float32) for k in values if k in Params._fields})


# --------------------------------------------------------------------------- what the planner sees


class Records(NamedTuple):
    """Per planner update of each trajectory ``[B, U]``: what the planner observes and
    where the person is in its trajectory."""

    obs: Observation  # [B, U, ...]
    active: Bool[Array, "B U"]
    leg: Int[Array, "B U"]  # index of the object dwelt at or walked to
    phase: Int[Array, "B U"]  # person.DWELL, TO_WAYPOINT, TO_OBJECT or DONE


def _records_one(sim: SimParams, world: EnvWorld, traj: TrajectoryArrays, static: SimStatic) -> Records:
    _, rec = person_trace(traj, world, sim, static)
    return Records(rec.obs, rec.active, rec.leg, rec.phase)


#: ``(sim, env_world, trajectories [B, ...])`` -> ``Records [B, U]``: the same person,
#: observations and heading noise as the closed loop (``sim.person.person_trace``, the
#: person's updates the closed loop runs), without a robot.
person_records = jax.jit(
    lambda sim, world, trajs, *, static: jax.vmap(lambda tr: _records_one(sim, world, tr, static))(trajs),
    static_argnames=("static",),
)


# --------------------------------------------------------------------------- per environment


class EnvData(NamedTuple):
    """One environment for the relaxed planner (leading axis ``[E]`` when stacked)."""

    scene: Scene
    fields: Fields
    cand: Candidates  # dominance-pruned candidate cells (valid for every eps_d), padded
    embed: Float[Array, "P M"]  # candidate cells in the MDS embedding of the geodesic metric (m)
    obj_cand: Int[Array, " K"]  # candidate row of each helpable object's cell; -1 otherwise
    resolution: Float[Array, ""]


class EmbeddingInfo(NamedTuple):
    candidates: int
    dims: int
    stress: float  # relative error of the embedded distances (RMS over RMS)


def mds(d: np.ndarray, dims: int) -> np.ndarray:
    """Classical multidimensional scaling of a distance matrix: points [N, dims] whose
    Euclidean distances approximate ``d`` (the top positive eigenvectors; fewer than
    ``dims`` points need fewer coordinates, the others are 0)."""
    n = d.shape[0]
    j = np.eye(n) - 1.0 / n
    b = -0.5 * j @ (d.astype(np.float64) ** 2) @ j
    vals, vecs = np.linalg.eigh(b)
    order = np.argsort(vals)[::-1][:dims]
    lam = np.maximum(vals[order], 0.0)
    out = np.zeros((n, dims), np.float32)
    out[:, : len(order)] = vecs[:, order] * np.sqrt(lam)[None, :]
    return out


def tuning_candidates(we: EnvWorld, model: Model, size: int | None = None) -> Candidates:
    """The candidate cells of one environment (``EnvWorld``) for tuning: those the
    dominance rule keeps (``Pruning(hull=False)``: its cells hold the target for every
    ``eps_d`` and every belief) in the component of the objects, padded to ``size``
    (default: their count). A component without objects keeps a cell of its own (the
    target of a robot stranded there); the person never enters it, so the relaxed
    planner, whose travel costs embed the distances between candidates, leaves it out.
    Raises ``ValueError`` if the objects are not all in one component."""
    label = np.asarray(we.fields.label)
    cells, valid = np.asarray(we.obj_cell), np.asarray(we.obj_valid)
    labels = np.unique(label[cells[valid, 0], cells[valid, 1]])
    if len(labels) > 1:
        raise ValueError("tune: the objects are in more than one component of the free space")
    c = prune(scene(we), we.fields, model, settings=Pruning(hull=False))
    idx = np.asarray(c.index)
    keep = idx >= 0
    if len(labels) == 1:
        keep &= label.reshape(-1)[np.maximum(idx, 0)] == labels[0]
    n = int(keep.sum())
    p = n if size is None else size
    if n > p:
        raise ValueError(f"tune: {n} candidate cells do not fit size={p}")
    order = np.flatnonzero(keep)
    index = np.full(p, -1, np.int32)
    index[:n] = idx[order]
    inv = np.zeros((c.inv_dist.shape[0], p), np.float32)
    inv[:, :n] = np.asarray(c.inv_dist)[:, order]
    return Candidates(jnp.asarray(index), c.obj, jnp.asarray(inv))


def env_data(world: World, e: int, model: Model, *, num_candidates: int, dims: int) -> tuple[EnvData, EmbeddingInfo]:
    """Environment ``e`` of ``world`` for tuning: its candidates (``tuning_candidates``)
    padded to ``num_candidates``, and their MDS embedding."""
    we = env_world(world, e)
    sc = scene(we)
    cand = tuning_candidates(we, model, num_candidates)
    k_all = np.asarray(we.obj_cell).shape[0]  # pad the helpable objects to K (stackable over envs)
    kh = int(cand.obj.shape[0])
    cand = Candidates(
        cand.index,
        jnp.asarray(np.concatenate([np.asarray(cand.obj), np.full(k_all - kh, -1, np.int32)])),
        jnp.asarray(np.concatenate([np.asarray(cand.inv_dist), np.zeros((k_all - kh, num_candidates), np.float32)])),
    )
    idx = np.asarray(cand.index)
    ok = idx >= 0
    h, w = np.asarray(we.free).shape
    rows = np.asarray(we.cell_index).reshape(-1)[idx[ok]]
    pair = np.asarray(we.pair_dist)[np.ix_(rows, rows)]
    if not np.all(np.isfinite(pair)):
        raise ValueError("tune: candidate cells in more than one component")
    emb = np.zeros((len(idx), dims), np.float32)
    emb[ok] = mds(pair, dims)
    diff = np.sqrt(((emb[ok][:, None, :] - emb[ok][None, :, :]) ** 2).sum(-1))
    stress = float(np.sqrt(((diff - pair) ** 2).mean()) / max(np.sqrt((pair**2).mean()), 1e-9))
    k = np.asarray(we.obj_cell).shape[0]
    cells = np.asarray(we.obj_cell)
    flat = cells[:, 0] * w + cells[:, 1]
    pos = {int(c): i for i, c in enumerate(idx) if c >= 0}
    helpable = np.asarray(we.obj_help) & np.asarray(we.obj_valid)
    obj_cand = np.array([pos.get(int(flat[j]), -1) if helpable[j] else -1 for j in range(k)], np.int32)
    if np.any(helpable & (obj_cand < 0)):
        raise ValueError("tune: a helpable object's cell is not a candidate")
    data = EnvData(
        sc, we.fields, cand, jnp.asarray(emb), jnp.asarray(obj_cand), jnp.asarray(we.resolution, jnp.float32)
    )
    return data, EmbeddingInfo(int(ok.sum()), dims, stress)


def candidate_count(world: World, model: Model, envs: Sequence[int]) -> int:
    """The largest number of tuning candidates (``tuning_candidates``) over ``envs``,
    rounded up to 32."""
    most = 1
    for e in envs:
        most = max(most, int((np.asarray(tuning_candidates(env_world(world, e), model).index) >= 0).sum()))
    return int(math.ceil(most / 32.0)) * 32


# --------------------------------------------------------------------------- streams


class Stream(NamedTuple):
    """The active planner updates of many trajectories in one environment, end to end
    (``[S]``; ``[E, S]`` stacked, padded with inactive updates)."""

    obs: Observation  # [S, ...]
    active: Bool[Array, " S"]
    start: Bool[Array, " S"]  # the first update of a trajectory (the robot starts at start_cand)
    start_cand: Int[Array, " S"]  # candidate row nearest to the robot's start (where start)
    assist_cand: Int[Array, " S"]  # the robot is at this called object (person dwelling there); -1 not
    call_cand: Int[Array, " S"]  # a call for help at this object ends the update; -1 none
    next_obj: Int[Array, "S N"]  # the person's n-th next object; -1 none
    traj: Int[Array, " S"]  # trajectory of the update (global index over the stacked streams)


def _host_stream(rec, objects: np.ndarray, help_obj: np.ndarray, obj_cand, start_cand, n_max: int, offset: int):
    """One trajectory's records (numpy) as its active stream entries."""
    active = np.asarray(rec.active)
    u_n = int(active.sum())
    leg = np.asarray(rec.leg)[:u_n]
    phase = np.asarray(rec.phase)[:u_n]
    length = int((objects >= 0).sum())
    walking = (phase != DWELL) & (phase != DONE)
    base = np.where(walking, leg, leg + 1)
    nxt = np.full((u_n, n_max), -1, np.int32)
    for n in range(n_max):
        i = base + n
        ok = i < length
        nxt[ok, n] = objects[i[ok]]
    cur = objects[np.clip(leg, 0, length - 1)]
    dwell_help = (phase == DWELL) & (leg >= 1) & help_obj[cur]
    arrive = np.zeros(u_n, bool)
    arrive[:-1] = walking[:-1] & (phase[1:] == DWELL)
    call = arrive & help_obj[objects[np.clip(leg, 0, length - 1)]]
    start = np.zeros(u_n, bool)
    start[0] = True
    return {
        "active": np.ones(u_n, bool),
        "start": start,
        "start_cand": np.where(start, start_cand, -1).astype(np.int32),
        "assist_cand": np.where(dwell_help, obj_cand[cur], -1).astype(np.int32),
        "call_cand": np.where(call, obj_cand[cur], -1).astype(np.int32),
        "next_obj": nxt,
        "traj": np.full(u_n, offset, np.int32),
        "calls": int(call.sum()),
        "u_n": u_n,
    }


def nearest_candidates(we: EnvWorld, cand: Candidates, cells: np.ndarray) -> np.ndarray:
    """The candidate row geodesically nearest to each of ``cells`` [N, 2]."""
    ci = np.asarray(we.cell_index)
    idx = np.asarray(cand.index)
    rows = ci.reshape(-1)[idx[idx >= 0]]
    cells = np.asarray(cells).reshape(-1, 2)
    d = np.asarray(we.pair_dist)[ci[cells[:, 0], cells[:, 1]]][:, rows]
    return np.argmin(d, axis=1).astype(np.int32)


class StreamSet(NamedTuple):
    """Streams of one split, stacked over its lanes (``E`` = environments x lanes)."""

    data: EnvData  # [E, ...]: each lane's environment
    stream: Stream  # [E, S, ...]
    num_trajectories: int
    calls: np.ndarray  # calls per trajectory, in trajectory order of the streams (host)
    env_index: tuple[int, ...]  # the world's environment of each lane
    embedding: tuple[EmbeddingInfo, ...]  # per environment


def build_streams(
    protocol: Protocol,
    world: World,
    model: Model,
    trajectories,
    seed: int,
    envs: Sequence[int],
    *,
    num_candidates: int,
    dims: int = 8,
    chunk: int = 64,
    lanes: int = 1,
    lane_multiple: int = 1,
) -> StreamSet:
    """Every active update of the ``trajectories`` of environments ``envs`` (the person
    simulated once, as the closed loop does with ``seed``'s heading noise), in
    ``lanes`` streams per environment: each lane holds whole trajectories end to end
    (balanced by length), so the soft robot runs the lanes in parallel and each one
    in sequence. One lane is the least padding (CPUs); accelerators want many. Empty
    lanes pad the count to a multiple of ``lane_multiple`` (the devices the lanes are
    sharded over); they change no objective."""
    static = fitted_static(protocol, world, trajectories)
    sim = protocol.sim.as_arrays()
    n = int(np.asarray(trajectories.env).shape[0])
    keys = trajectory_keys(seed, n)
    n_max = static.n_max
    infos, parts, calls, lane_data, lane_env = [], [], [], [], []
    offset = 0
    for e in envs:
        data, info = env_data(world, e, model, num_candidates=num_candidates, dims=dims)
        infos.append(info)
        idx = np.flatnonzero(np.asarray(trajectories.env) == e)
        we = env_world(world, e)
        help_obj = np.asarray(we.obj_help) & np.asarray(we.obj_valid)
        obj_cand = np.asarray(data.obj_cand)
        starts = nearest_candidates(we, data.cand, np.asarray(trajectories.robot_start)[idx])
        entries, obs_parts = [], []
        runs = batching.dispatch(  # the environment's trajectories (positions in idx) in calls of chunk
            batching.chunk_calls(np.arange(len(idx)), chunk, pad=False),
            lambda call, trajs, we=we: person_records(sim, we, trajs, static=static),
            lambda call, idx=idx: trajectory_arrays(trajectories, idx[call.index], keys),
        )
        for call, rec in runs:
            for b, j in enumerate(call.items):
                one = jax.tree_util.tree_map(lambda x, b=b: x[b], rec)
                objects = np.asarray(trajectories.objects)[idx[j]]
                ent = _host_stream(one, objects, help_obj, obj_cand, starts[j], n_max, offset)
                offset += 1
                calls.append(ent["calls"])
                entries.append(ent)
                obs_parts.append(jax.tree_util.tree_map(lambda x, u=ent["u_n"]: x[:u], one.obs))
        keys_ = ("active", "start", "start_cand", "assist_cand", "call_cand", "next_obj", "traj")
        load = np.zeros(max(1, min(int(lanes), len(entries))))
        members = [[] for _ in load]
        for j in np.argsort([-en["u_n"] for en in entries], kind="stable"):  # longest first, to the lightest lane
            lane = int(np.argmin(load))
            members[lane].append(int(j))
            load[lane] += entries[j]["u_n"]
        for mem in members:
            mem.sort()
            cat = {k: np.concatenate([entries[j][k] for j in mem]) for k in keys_}
            cat["obs"] = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *[obs_parts[j] for j in mem])
            parts.append(cat)
            lane_data.append(data)
            lane_env.append(int(e))
    while len(parts) % max(1, int(lane_multiple)):
        empty = {k: v[:0] for k, v in parts[-1].items() if k != "obs"}
        empty["obs"] = jax.tree_util.tree_map(lambda x: x[:0], parts[-1]["obs"])
        parts.append(empty)
        lane_data.append(lane_data[-1])
        lane_env.append(lane_env[-1])
    s_max = max(len(p["active"]) for p in parts)

    def pad(x, fill):
        extra = s_max - x.shape[0]
        return np.concatenate([x, np.full((extra,) + x.shape[1:], fill, x.dtype)]) if extra else x

    streams = []
    for p in parts:
        obs = jax.tree_util.tree_map(lambda x: pad(x, 0), p["obs"])
        obs = obs._replace(
            last_object=pad(p["obs"].last_object, -1),
            last_class=pad(p["obs"].last_class, -1),
            robot_cell=pad(p["obs"].robot_cell, -1),
        )
        streams.append(
            Stream(
                obs,
                pad(p["active"], False),
                pad(p["start"], False),
                pad(p["start_cand"], -1),
                pad(p["assist_cand"], -1),
                pad(p["call_cand"], -1),
                pad(p["next_obj"], -1),
                pad(p["traj"], 0),
            )
        )
    stack = lambda *xs: jnp.stack([jnp.asarray(x) for x in xs])  # noqa: E731
    return StreamSet(
        jax.tree_util.tree_map(stack, *lane_data),
        jax.tree_util.tree_map(stack, *streams),
        offset,
        np.asarray(calls, np.int32),
        tuple(lane_env),
        tuple(infos),
    )


# --------------------------------------------------------------------------- objectives


class AssistanceSettings(NamedTuple):
    """The assistance surrogate's own settings (dynamic floats); the robot's speed and
    assist radius are the closed loop's (``SimParams``), one move per planner update
    (``Params.f_update``)."""

    travel_weight: float = 0.01  # s per metre travelled, added to the time until assistance
    smooth_m: float = 0.05  # m, width of the smooth step at the assist radius and of the smooth minima

    def as_arrays(self) -> AssistanceSettings:
        return AssistanceSettings(*(jnp.asarray(x, jnp.float32) for x in self))


def _plans(values, data: EnvData, stream: Stream, model: Model, temps: Temperatures, n_max: int, base: Params):
    params = planner_params(values, base)
    if "next" in values:  # a fitted next-object model (core.next_object) in place of the inputs'
        model = model._replace(next=values["next"])

    def one(o):
        return soft_plan(params, data.scene, data.fields, model, o, temps, data.cand, values["eps_d"], n_max)

    return jax.vmap(one)(stream.obs)


def _smooth_norm(x: Array, eps: Array) -> Array:
    return jnp.sqrt(jnp.sum(x * x) + eps * eps) - eps


def soft_robot(
    target: Float[Array, "S M"],
    go: Bool[Array, " S"],
    data: EnvData,
    stream: Stream,
    settings: AssistanceSettings,
    sim: SimParams,
    f_update: Float[Array, ""],
) -> tuple[Float[Array, " S"], Float[Array, " S"]]:
    """Drive the soft robot through one stream at ``sim.robot_speed``, one move per
    planner update (``f_update``): returns, per update, the distance it moved (m) and
    the surrogate time until assistance of a call ending the update (s; 0 where none)."""
    step = sim.robot_speed / f_update
    eps = settings.smooth_m
    emb = data.embed

    def body(r, x):
        t, g, active, start, s_c, a_c, c_c = x
        r = jnp.where(start, emb[jnp.maximum(s_c, 0)], r)
        aim = jnp.where(g & active, t, r)
        gap = aim - r
        n = _smooth_norm(gap, eps)
        # move min(n, step) along the gap, smoothly: frac = step / smooth max(n, step) <= 1
        frac = step / (0.5 * (n + step + jnp.sqrt((n - step) ** 2 + (eps * step) ** 2)))
        moved = r + gap * frac
        r_new = jnp.where(a_c >= 0, emb[jnp.maximum(a_c, 0)], moved)
        travel = jnp.where(active, _smooth_norm(r_new - r, eps), 0.0)
        obj = emb[jnp.maximum(c_c, 0)]
        d = _smooth_norm(obj - r_new, eps)
        tta = d * jax.nn.sigmoid((d - sim.assist_radius) / eps) / sim.robot_speed
        called = (c_c >= 0) & active
        # after a call the robot drives to the object: that way counts as travelled
        travel = travel + jnp.where(called, d, 0.0)
        r_new = jnp.where(called, obj, r_new)
        return r_new, (travel, jnp.where(called, tta, 0.0))

    xs = (target, go, stream.active, stream.start, stream.start_cand, stream.assist_cand, stream.call_cand)
    _, (travel, tta) = jax.lax.scan(body, emb[0], xs)
    return travel, tta


class Objective(NamedTuple):
    """One evaluation of an objective on a split (scalars)."""

    loss: Float[Array, ""]
    time_to_assist_s: Float[Array, ""]  # surrogate (assistance) or NaN
    travelled_m: Float[Array, ""]  # surrogate (assistance) or NaN
    nll: Float[Array, ""]  # mean over n of the NLL of the n-th next object
    top1: Float[Array, ""]  # of bel^1
    top3: Float[Array, ""]


def _prediction_terms(belief: Float[Array, "E S N K"], stream: Stream):
    nxt = stream.next_obj  # [E, S, N]
    ok = (nxt >= 0) & stream.active[..., None]
    p = jnp.take_along_axis(belief, jnp.maximum(nxt, 0)[..., None], axis=-1)[..., 0]  # [E, S, N]
    nll = -jnp.log(jnp.maximum(p, 1e-12))
    count = ok.sum((0, 1)).astype(jnp.float32)  # [N]
    per_n = jnp.where(ok, nll, 0.0).sum((0, 1)) / jnp.maximum(count, 1.0)
    has_n = count > 0  # average over the horizons that have a next object at all
    b1 = belief[:, :, 0, :]
    true1 = jnp.maximum(nxt[..., 0], 0)
    p1 = jnp.take_along_axis(b1, true1[..., None], axis=-1)[..., 0]
    rank = (b1 > p1[..., None]).sum(-1)  # objects strictly more likely than the true one
    ok1 = ok[..., 0]
    cnt = jnp.maximum(ok1.sum().astype(jnp.float32), 1.0)
    top1 = jnp.where(ok1, rank < 1, False).sum().astype(jnp.float32) / cnt
    top3 = jnp.where(ok1, rank < 3, False).sum().astype(jnp.float32) / cnt
    nll_mean = jnp.where(has_n, per_n, 0.0).sum() / jnp.maximum(has_n.sum().astype(jnp.float32), 1.0)
    return nll_mean, top1, top3


class Inputs(NamedTuple):
    """The dynamic inputs of an objective on one split (a pytree: pass it to jitted
    functions as an argument, not as a constant)."""

    data: EnvData  # [E, ...]
    stream: Stream  # [E, S, ...]
    model: Model
    temps: Temperatures
    settings: AssistanceSettings
    base: Params  # the untuned planner parameters (f_update)
    sim: SimParams  # the closed loop's dynamic settings (robot_speed, assist_radius)
    trajectories: Bool[Array, " T"]  # one entry per trajectory of the split (its length is static)


def inputs_of(
    ss: StreamSet,
    model: Model,
    temps: Temperatures = Temperatures(),
    settings: AssistanceSettings = AssistanceSettings(),
    base: Params = Params(),
    sim: SimParams = SimParams(),
) -> Inputs:
    """The inputs of an objective on the streams ``ss``: ``base`` and ``sim`` are the
    protocol's planner parameters and closed-loop settings."""
    return Inputs(
        ss.data,
        ss.stream,
        model,
        temps.as_arrays(),
        settings.as_arrays(),
        base.as_arrays(),
        sim.as_arrays(),
        jnp.ones((ss.num_trajectories,), bool),
    )


def objective(values: dict, inp: Inputs, *, kind: str, n_max: int) -> Objective:
    """The objective ``kind`` of a setting (``{key: scalar}``: ``Params`` fields and
    ``eps_d``; and optionally ``"next"``, a ``core.next_object.NextObject`` planned
    with instead of the inputs' model) on a split; differentiable in the values
    (``kind``, ``n_max`` static)."""
    num_trajectories = inp.trajectories.shape[0]
    plans = jax.vmap(lambda d, s: _plans(values, d, s, inp.model, inp.temps, n_max, inp.base))(inp.data, inp.stream)
    nll, top1, top3 = _prediction_terms(plans.belief, inp.stream)
    nan = jnp.full((), jnp.nan, jnp.float32)
    if kind == "prediction":
        return Objective(nll, nan, nan, nll, top1, top3)
    target = jnp.einsum("esp,epm->esm", plans.prob, inp.data.embed, precision=jax.lax.Precision.HIGHEST)
    travel, tta = jax.vmap(lambda t, g, d, s: soft_robot(t, g, d, s, inp.settings, inp.sim, inp.base.f_update))(
        target, plans.go, inp.data, inp.stream
    )
    seg = inp.stream.traj.reshape(-1)
    called = (inp.stream.call_cand >= 0) & inp.stream.active
    tta_sum = jax.ops.segment_sum(tta.reshape(-1), seg, num_trajectories)
    n_calls = jax.ops.segment_sum(called.reshape(-1).astype(jnp.float32), seg, num_trajectories)
    travel_sum = jax.ops.segment_sum(travel.reshape(-1), seg, num_trajectories)
    has = n_calls > 0
    per_traj = jnp.where(has, tta_sum / jnp.maximum(n_calls, 1.0), 0.0)
    tta_mean = per_traj.sum() / jnp.maximum(has.sum().astype(jnp.float32), 1.0)
    travel_mean = travel_sum.mean()
    loss = tta_mean + inp.settings.travel_weight * travel_mean
    return Objective(loss, tta_mean, travel_mean, nll, top1, top3)


#: ``objective`` compiled (``kind`` and ``n_max`` static).
objective_jit = jax.jit(objective, static_argnames=("kind", "n_max"))


def exact_prediction(values: dict, inp: Inputs, *, n_max: int) -> tuple[Array, Array, Array]:
    """The prediction terms (mean NLL over n, top-1, top-3 of ``bel^1``) of the
    *exact* planner's belief (``planner.plan``; with ``values["next"]``, a
    ``NextObject``, where given) on a split."""
    params = planner_params(values, inp.base)
    model = inp.model if "next" not in values else inp.model._replace(next=values["next"])

    def env(d: EnvData, s: Stream):
        return jax.vmap(lambda o: plan(params, d.scene, d.fields, model, o, n_max, d.cand).belief)(s.obs)

    return _prediction_terms(jax.vmap(env)(inp.data, inp.stream), inp.stream)


exact_prediction_jit = jax.jit(exact_prediction, static_argnames=("n_max",))


__all__ = [
    "OBJECTIVES",
    "AssistanceSettings",
    "EmbeddingInfo",
    "EnvData",
    "Inputs",
    "Objective",
    "Records",
    "Stream",
    "StreamSet",
    "build_streams",
    "candidate_count",
    "env_data",
    "tuning_candidates",
    "exact_prediction",
    "exact_prediction_jit",
    "inputs_of",
    "mds",
    "nearest_candidates",
    "objective",
    "objective_jit",
    "person_records",
    "planner_params",
    "soft_robot",
]
