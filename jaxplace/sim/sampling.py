"""Test trajectories and training paths of the closed-loop evaluation (SPEC 10),
sampled on the host (numpy) from the routine (``routines``) and the settings of
``settings.Sampling``.

- ``make_trajectories(envs, tables, n, seed, sampling, horizon_s)``: ``n`` test
  trajectories (stream ``"test"``), environment ``i % len(envs)`` for trajectory
  ``i``. Each walks the routine chain and maps every class onto an object of that
  class in its environment (uniformly among several; a class the environment lacks
  is skipped, the chain goes on from it; an object is never used twice in a row)
  until it has ``U{min_objects, max_objects}`` objects; then per leg a walking
  speed, a dwell, and with ``detour_prob`` a detour waypoint. Trailing objects are
  dropped while the trajectory's duration would exceed ``horizon_s - time_margin``
  (never below 2 objects). Trajectory ``i`` only depends on the draws before it, so
  the first ``m`` of ``n`` trajectories are the ``m`` trajectories of the same seed.
- ``replay``: recorded trajectories (``formats.trajectories.Recorded``) as test
  trajectories; ``recorded_dwells``: the clip of their dwells that the user asked
  for and the raise of dwells shorter than one step.
- ``training_paths``: the training sequences walked on one map (the same mapping,
  speed-free): the cells people were seen on, from which the Q-learning baseline
  learns (``qlearning``).

Distances and shortest-path steps come from the world's tables (``world``), the one
source of distances of the evaluation.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from jaxplace.base.grid import NEIGHBOURS
from jaxplace.core.interaction import CLASS_INDEX, CLASSES, NUM_CLASSES
from jaxplace.formats.environment import Environment, main_component, waypoints_of
from jaxplace.formats.trajectories import Recorded
from jaxplace.sim.routines import RoutineModel, class_transition, default_routine, rng_for, stationary
from jaxplace.sim.settings import Sampling
from jaxplace.sim.world import EnvWorld, HostTables, distance_tables, step_tables

TEST_TRAJECTORIES = 540


class Trajectories(NamedTuple):
    """Test trajectories (host arrays, leading axis = trajectory; ``L = max_objects``)."""

    env: np.ndarray  # int32 [N]: index into the list of environments
    objects: np.ndarray  # int32 [N, L]: object indices in that env, -1 padded; >= 2 valid
    dwell: np.ndarray  # float32 [N, L]: s at each object, 0 padded
    speed: np.ndarray  # float32 [N, L]: m/s on the leg ending at object l; 0 at l = 0 and padded
    waypoint: np.ndarray  # int32 [N, L]: waypoint index of a detour on leg l, -1 none
    robot_start: np.ndarray  # int32 [N, 2]: a free cell reachable from the objects
    seed: int

    @property
    def num_objects(self) -> np.ndarray:
        """Valid objects per trajectory, int32 [N]."""
        return (self.objects >= 0).sum(axis=1).astype(np.int32)


def trajectory_buffers(n: int, length: int, env_index: int = 0) -> dict[str, np.ndarray]:
    """Padded, empty ``Trajectories`` fields for ``n`` trajectories of ``length`` objects."""
    return {
        "env": np.full(n, env_index, np.int32),
        "objects": np.full((n, length), -1, np.int32),
        "dwell": np.zeros((n, length), np.float32),
        "speed": np.zeros((n, length), np.float32),
        "waypoint": np.full((n, length), -1, np.int32),
        "robot_start": np.zeros((n, 2), np.int32),
    }


def sample_speed(rng: np.random.Generator, sampling: Sampling, size: int) -> np.ndarray:
    """Walking speeds: ``N(speed_mean, speed_std)`` clipped to ``[speed_min, speed_max]``."""
    v = rng.normal(sampling.speed_mean, sampling.speed_std, size)
    return np.clip(v, sampling.speed_min, sampling.speed_max).astype(np.float32)


def sample_dwell(rng: np.random.Generator, sampling: Sampling, size: int) -> np.ndarray:
    """Dwell times: lognormal with mean ``dwell_mean`` and std ``dwell_std``, clipped
    to ``[dwell_min, dwell_max]``."""
    mean, std = sampling.dwell_mean, sampling.dwell_std
    sigma2 = np.log1p((std / mean) ** 2)
    mu = np.log(mean) - sigma2 / 2
    x = rng.lognormal(mu, np.sqrt(sigma2), size)
    return np.clip(x, sampling.dwell_min, sampling.dwell_max).astype(np.float32)


def source_distances(env: Environment, tables: HostTables, waypoints: np.ndarray | None = None) -> np.ndarray:
    """``D[s, t]``: metres between the objects, then the waypoints, of ``env``
    (the world's table), float32 [K + P, K + P]."""
    wp = waypoints_of(env) if waypoints is None else np.asarray(waypoints, np.int32).reshape(-1, 2)
    src = np.concatenate([env.obj_cell, wp]).astype(np.int32)
    return tables.dist(src[:, None, :], src[None, :, :]).astype(np.float32)


def check_reachable(env: Environment, d: np.ndarray) -> None:
    """Every object and waypoint reachable from every object (``ValueError``)."""
    k = env.num_objects
    bad = np.argwhere(~np.isfinite(d[:k]))
    if bad.size:
        i, j = bad[0]
        what = f"object {j}" if j < k else f"waypoint {j - k}"
        raise ValueError(f"environment {env.name!r}: {what} cannot be reached from object {i}")


def leg_durations(d: np.ndarray, k: int, objects: Sequence[int], waypoints: Sequence[int], speed, dwell):
    """Cumulative duration (s) after each object of a trajectory: dwell at the first,
    then per leg the path (through its waypoint if any) at its speed plus the dwell."""
    total = float(dwell[0])
    out = [total]
    for l_ in range(1, len(objects)):
        a, b, w = objects[l_ - 1], objects[l_], waypoints[l_]
        leg = d[a, b] if w < 0 else d[a, k + w] + d[k + w, b]
        total += float(leg) / float(speed[l_]) + float(dwell[l_])
        out.append(total)
    return out


def kept_objects(durations: Sequence[float], budget: float) -> int:
    """How many leading objects fit ``budget`` seconds (at least 2)."""
    keep = 1
    for t in durations[1:]:
        if t > budget and keep >= 2:
            break
        keep += 1
    return keep


def _objects_by_class(env: Environment) -> list[list[int]]:
    return [np.flatnonzero(env.obj_class == c).tolist() for c in range(NUM_CLASSES)]


def _object_chain(
    env: Environment,
    cum0: list[float],
    n_objects: int,
    rng: np.random.Generator,
    by_class: list[list[int]],
    cum_rows: list[list[float]],
) -> list[int]:
    """Walk the class chain, mapping classes onto this env's objects (module doc)."""
    if env.num_objects < 2:
        raise ValueError(f"environment {env.name!r}: needs at least 2 objects for a trajectory")
    cls = bisect.bisect_right(cum0, rng.random())
    objs: list[int] = []
    for _ in range(200 * n_objects):
        cls = min(cls, NUM_CLASSES - 1)
        cands = by_class[cls]
        if len(cands):
            o = int(cands[rng.integers(len(cands))])
            if not objs or o != objs[-1]:
                objs.append(o)
                if len(objs) == n_objects:
                    return objs
        row = cum_rows[cls]
        cls = bisect.bisect_right(row, rng.random() * row[-1])
    raise ValueError(f"environment {env.name!r}: its object classes do not let the routine move between objects")


def make_trajectories(
    envs: Sequence[Environment],
    n: int = TEST_TRAJECTORIES,
    seed: int = 0,
    sampling: Sampling = Sampling(),
    horizon_s: float = 600.0,
    model: RoutineModel | None = None,
    *,
    tables: Sequence[HostTables] | None = None,
) -> Trajectories:
    """``n`` test trajectories over ``envs`` (module doc), from stream ``"test"``;
    ``tables[e]``: env ``e``'s distance tables (``world.host_tables`` of the
    evaluation's world; computed with ``world.distance_tables`` if not given). Raises
    ``ValueError`` for an environment whose objects are not mutually reachable or
    that has fewer than 2 objects."""
    if not envs:
        raise ValueError("make_trajectories: no environment")
    if not 2 <= sampling.min_objects <= sampling.max_objects:
        raise ValueError("make_trajectories: need 2 <= min_objects <= max_objects")
    tables = distance_tables(list(envs)) if tables is None else tables
    model = model or default_routine()
    m = class_transition(model)
    cum0 = np.cumsum(stationary(model))
    cum0 = (cum0 / cum0[-1]).tolist()
    wps = [waypoints_of(e) for e in envs]
    pair = []
    for e, t, wp in zip(envs, tables, wps):
        d = source_distances(e, t, wp)
        check_reachable(e, d)
        pair.append(d)
    comps = [np.argwhere(main_component(e)) for e in envs]
    rng = rng_for(seed, "test")
    out = trajectory_buffers(n, sampling.max_objects)
    budget = horizon_s - sampling.time_margin
    by_class = [_objects_by_class(e) for e in envs]
    cum_rows = np.cumsum(m, axis=1).tolist()
    for i in range(n):
        e = i % len(envs)
        env, d, wp = envs[e], pair[e], wps[e]
        length = int(rng.integers(sampling.min_objects, sampling.max_objects + 1))
        objs = _object_chain(env, cum0, length, rng, by_class[e], cum_rows)
        speed = sample_speed(rng, sampling, length)
        dwell = sample_dwell(rng, sampling, length)
        detour = (rng.random(length) < sampling.detour_prob) & (len(wp) > 0)
        which = rng.integers(max(len(wp), 1), size=length)
        way = np.where(detour, which, -1)
        speed[0], way[0] = 0.0, -1
        keep = kept_objects(leg_durations(d, env.num_objects, objs, way, speed, dwell), budget)
        start = comps[e][rng.integers(len(comps[e]))]
        out["env"][i] = e
        out["objects"][i, :keep] = objs[:keep]
        out["dwell"][i, :keep] = dwell[:keep]
        out["speed"][i, :keep] = speed[:keep]
        out["waypoint"][i, :keep] = way[:keep]
        out["robot_start"][i] = start
    return Trajectories(**out, seed=int(seed))


def trajectory_classes(traj: Trajectories, envs: Sequence[Environment]) -> list[list[str]]:
    """Class names of each trajectory's objects (for checks and reports)."""
    out = []
    for e, objs in zip(traj.env, traj.objects):
        out.append([CLASSES[int(envs[int(e)].obj_class[o])] for o in objs if o >= 0])
    return out


# --------------------------------------------------------------------------- recorded trajectories


def recorded_dwells(
    recorded: Sequence[Recorded], sampling: Sampling, dt: float
) -> tuple[list[Recorded], dict[str, int]]:
    """The dwells a replay uses: as recorded, clipped to ``sampling.record_dwell_min``
    / ``record_dwell_max`` where those are set (not ``None``), then any dwell shorter
    than one step ``dt`` raised to ``dt`` (the simulated person dwells at least one
    step). Returns the trajectories and how many dwells each rule changed."""
    lo, hi = sampling.record_dwell_min, sampling.record_dwell_max
    counts = {"dwells": 0, "raised_to_record_dwell_min": 0, "cut_to_record_dwell_max": 0, "raised_to_dt": 0}
    out = []
    for r in recorded:
        dwell = []
        for d in r.dwell:
            d = float(d)
            if lo is not None and d < lo:
                d, counts["raised_to_record_dwell_min"] = float(lo), counts["raised_to_record_dwell_min"] + 1
            if hi is not None and d > hi:
                d, counts["cut_to_record_dwell_max"] = float(hi), counts["cut_to_record_dwell_max"] + 1
            if np.float32(d) < np.float32(dt):
                d, counts["raised_to_dt"] = float(dt), counts["raised_to_dt"] + 1
            dwell.append(d)
        counts["dwells"] += len(dwell)
        out.append(r._replace(dwell=tuple(dwell)))
    return out, counts


def replay(
    recorded: Sequence[Recorded],
    envs: Sequence[Environment],
    seed: int = 0,
    sampling: Sampling = Sampling(),
    horizon_s: float = 600.0,
    *,
    tables: Sequence[HostTables] | None = None,
) -> Trajectories:
    """Recorded trajectories as ``Trajectories``: objects and dwells as recorded,
    walking speed per leg sampled as ``sample_speed``, no detours, the robot's start a
    uniform free cell of the environment's main component; a trajectory longer than
    ``max_objects`` or than the horizon ``horizon_s - time_margin`` is cut (as
    ``make_trajectories`` does; never below 2 objects). Draws from stream ``"test"``
    of ``seed``, in the order of ``recorded``. ``tables``: as for ``make_trajectories``."""
    tables = distance_tables(list(envs)) if tables is None else tables
    rng = rng_for(seed, "test")
    comps = [np.argwhere(main_component(e)) for e in envs]
    dists = [source_distances(e, t, np.zeros((0, 2), np.int32)) for e, t in zip(envs, tables)]
    out = trajectory_buffers(len(recorded), sampling.max_objects)
    budget = horizon_s - sampling.time_margin
    for i, r in enumerate(recorded):
        objs, dwell = list(r.objects[: sampling.max_objects]), list(r.dwell[: sampling.max_objects])
        speed = sample_speed(rng, sampling, len(objs))
        speed[0] = 0.0
        keep = kept_objects(
            leg_durations(dists[r.env], envs[r.env].num_objects, objs, [-1] * len(objs), speed, dwell), budget
        )
        out["env"][i] = r.env
        out["objects"][i, :keep] = objs[:keep]
        out["dwell"][i, :keep] = dwell[:keep]
        out["speed"][i, :keep] = speed[:keep]
        out["robot_start"][i] = comps[r.env][rng.integers(len(comps[r.env]))]
    return Trajectories(**out, seed=int(seed))


# --------------------------------------------------------------------------- training paths


class WalkedPath(NamedTuple):
    """One training sequence walked on a map."""

    objects: list[int]  # object indices visited, in order
    cells: np.ndarray  # int32 [n, 2]: consecutive cells walked (8-neighbours)


def training_paths(
    env: Environment,
    world: EnvWorld,
    tables: HostTables,
    sequences: Sequence[Sequence[str]],
    seed: int = 0,
    sampling: Sampling = Sampling(),
    max_steps: int = 4096,
) -> list[WalkedPath]:
    """The training sequences walked on ``env`` (``world``, ``tables``: its entry of
    the evaluation's world, ``world.env_world`` and ``world.host_tables``): each class mapped onto an object of that class (uniform
    among several, classes the env lacks skipped, no object twice in a row), each leg
    a shortest path (SPEC 2 step rule), through a detour waypoint with
    ``detour_prob``; draws from stream ``"qlearning"``. One ``WalkedPath`` per
    sequence that has at least 2 objects in this env."""
    wp = waypoints_of(env)
    k = env.num_objects
    check_reachable(env, source_distances(env, tables, wp))
    src = np.concatenate([env.obj_cell, wp]).astype(np.int32)
    steps = step_tables(world, src)  # [S, F]
    rng = rng_for(seed, "qlearning")
    by_class = [np.flatnonzero(env.obj_class == c) for c in range(NUM_CLASSES)]
    paths = []
    for seq in sequences:
        objs: list[int] = []
        for name in seq:
            cands = by_class[CLASS_INDEX[name]]
            if len(cands):
                o = int(cands[rng.integers(len(cands))])
                if not objs or o != objs[-1]:
                    objs.append(o)
        if len(objs) < 2:
            continue
        targets = []
        for b in objs[1:]:
            if rng.random() < sampling.detour_prob and len(wp):
                targets.append(k + int(rng.integers(len(wp))))
            targets.append(b)
        cells = [src[objs[0]]]
        cur = src[objs[0]].copy()
        for t in targets:
            for _ in range(max_steps):
                s = steps[t, tables.cell_index[cur[0], cur[1]]]
                if s < 0:
                    break
                cur = cur + NEIGHBOURS[s]
                cells.append(cur.copy())
        paths.append(WalkedPath(objs, np.array(cells, np.int32)))
    return paths


__all__ = [
    "TEST_TRAJECTORIES",
    "Trajectories",
    "WalkedPath",
    "check_reachable",
    "kept_objects",
    "leg_durations",
    "make_trajectories",
    "recorded_dwells",
    "replay",
    "sample_dwell",
    "sample_speed",
    "source_distances",
    "trajectory_buffers",
    "trajectory_classes",
    "training_paths",
]
