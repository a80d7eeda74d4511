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
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from jaxplace.base.grid import NEIGHBOURS
from jaxplace.core.interaction import CLASS_INDEX, CLASSES, NUM_CLASSES
from jaxplace.formats.environment import Environment, main_component, waypoints_of
from jaxplace.formats.trajectories import Recorded
from jaxplace.sim import draws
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
    x = rng.lognormal(*lognormal_params(sampling), size)
    return np.clip(x, sampling.dwell_min, sampling.dwell_max).astype(np.float32)


def lognormal_params(sampling: Sampling) -> tuple[float, float]:
    """``(mu, sigma)`` of the dwell's lognormal: mean ``dwell_mean``, std ``dwell_std``."""
    mean, std = sampling.dwell_mean, sampling.dwell_std
    sigma2 = np.log1p((std / mean) ** 2)
    return np.log(mean) - sigma2 / 2, np.sqrt(sigma2)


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


class _Home(NamedTuple):
    """What drawing a trajectory in one environment needs (host)."""

    env: Environment
    d: np.ndarray  # float32 [K + P, K + P]: ``source_distances``
    n_waypoints: int
    start_cells: np.ndarray  # int32 [C, 2]: the main component's cells
    by_class: list[list[int]]  # object indices of each class


def draw_trajectory(rng: np.random.Generator, home: _Home, cum0, cum_rows, sampling: Sampling):
    """One test trajectory's draws, in the order that defines them (module doc):
    objects (list), speed, dwell (float32 [n]), detour waypoint (int [n], -1 none)
    and the robot's start cell; ``speed[0]`` and the first waypoint are still drawn
    values here (``make_trajectories`` clears them)."""
    length = int(rng.integers(sampling.min_objects, sampling.max_objects + 1))
    objs = _object_chain(home.env, cum0, length, rng, home.by_class, cum_rows)
    speed = sample_speed(rng, sampling, length)
    dwell = sample_dwell(rng, sampling, length)
    detour = (rng.random(length) < sampling.detour_prob) & (home.n_waypoints > 0)
    which = rng.integers(max(home.n_waypoints, 1), size=length)
    way = np.where(detour, which, -1)
    start = home.start_cells[rng.integers(len(home.start_cells))]
    return objs, speed, dwell, way, start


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
    that has fewer than 2 objects.

    The draws are those of ``draw_trajectory`` called for ``i = 0 .. n - 1`` on one
    generator, without calling it per trajectory: one host pass finds where each
    trajectory's draws fall in the generator's raw words (``draws.Words``; the class
    chain and the 32-bit draws are walked there), then every value is computed for all
    trajectories at once. A trajectory whose draws leave the generator's common paths
    (a normal off the ziggurat's fast path: about one in five; a rejected 32-bit draw)
    has those draws made by a generator positioned at its words."""
    homes, cum0, cum_rows = _homes(envs, n, sampling, tables, model)
    walk = _walk(homes, n, seed, sampling, cum0, cum_rows)
    return _assemble(walk, homes, n, seed, sampling, horizon_s - sampling.time_margin)


def _homes(envs, n, sampling, tables, model):
    if not envs:
        raise ValueError("make_trajectories: no environment")
    if not 2 <= sampling.min_objects <= sampling.max_objects:
        raise ValueError("make_trajectories: need 2 <= min_objects <= max_objects")
    tables = distance_tables(list(envs)) if tables is None else tables
    model = model or default_routine()
    cum0 = np.cumsum(stationary(model))
    cum0 = (cum0 / cum0[-1]).tolist()
    cum_rows = np.cumsum(class_transition(model), axis=1).tolist()
    homes = []
    for e, t in zip(envs, tables):
        wp = waypoints_of(e)
        d = source_distances(e, t, wp)
        check_reachable(e, d)
        homes.append(_Home(e, d, len(wp), np.argwhere(main_component(e)), _objects_by_class(e)))
    for h in homes[: max(n, 0)]:  # the environments in the order trajectories first use them
        if h.env.num_objects < 2:
            raise ValueError(f"environment {h.env.name!r}: needs at least 2 objects for a trajectory")
    return homes, cum0, cum_rows


class _Walk(NamedTuple):
    """Where each trajectory's draws fall (``_walk``): word positions, 32-bit draws
    as sources (a half ``>= 0`` of ``words``, or ``-1 - j`` for ``extra[j]``)."""

    words: draws.Words
    length: np.ndarray  # int64 [N]: objects drawn
    objects: list  # every trajectory's objects, one after another
    normal_at: np.ndarray  # int64 [N]: word of the first speed; -1: ``drawn`` gives speed and dwell
    detour_at: np.ndarray  # int64 [N]: word of the first detour draw; -1: ``drawn`` gives all
    which_buffered: np.ndarray  # int64 [N]: source of the first waypoint draw if a half was held, else -1
    which_at: np.ndarray  # int64 [N]: half of the first waypoint draw from a new word
    start_src: np.ndarray  # int64 [N]: source of the start cell's draw (-1 - len(extra): none)
    extra: list  # 32-bit halves held by a generator after it drew for a trajectory
    drawn: dict  # trajectory -> its values drawn by a generator (speed, dwell[, way, start])


def _walk(homes: list[_Home], n: int, seed: int, sampling: Sampling, cum0, cum_rows) -> _Walk:
    """The one sequential pass (``make_trajectories``): trajectory ``i``'s draws begin
    where trajectory ``i - 1``'s ended, so it walks them in order, reading the raw
    words instead of calling the generator. It evaluates what decides how many words
    follow (the number of objects, the class chain and its object choices, whether a
    normal leaves the fast path, a 32-bit rejection) and records positions only."""
    words = draws.Words(rng_for(seed, "test"), size_hint=48 * n + 4096)  # about 40 words a trajectory
    lo, n_len = sampling.min_objects, sampling.max_objects - sampling.min_objects + 1
    thr_len = draws.rejection_threshold(n_len)
    # per home and class (``bisect`` gives 0 .. NUM_CLASSES; the last is taken as NUM_CLASSES - 1):
    # its objects, their count and rejection threshold, the transition's cumulative row and total
    chains = [
        [
            (h.by_class[c], len(h.by_class[c]), draws.rejection_threshold(len(h.by_class[c])), cum_rows[c], cum_rows[c][-1])
            for c in [*range(NUM_CLASSES), NUM_CLASSES - 1]
        ]
        for h in homes
    ]
    n_env = len(homes)
    n_wp = [h.n_waypoints for h in homes]
    thr_wp = [draws.rejection_threshold(k) for k in n_wp]
    n_start = [len(h.start_cells) for h in homes]
    thr_start = [draws.rejection_threshold(k) for k in n_start]
    mu, sigma = lognormal_params(sampling)
    margin = 8 * sampling.max_objects * 201 + 16  # words a trajectory can use without leaving the common paths
    length = np.zeros(n, np.int64)
    normal_at = np.full(n, -1, np.int64)
    detour_at = np.full(n, -1, np.int64)
    which_buffered = np.full(n, -1, np.int64)
    which_at = np.zeros(n, np.int64)
    start_src = np.zeros(n, np.int64)
    objects: list[int] = []
    extra: list[int] = []
    drawn: dict = {}
    p, hv, hs = 0, -1, 0  # word position; the 32-bit half held (-1 none) and its source
    dbl = half = slow = None

    def generator_draws(i, p0, hv0):
        """Trajectory ``i`` drawn by a generator at its words (``draw_trajectory``)."""
        g, s = words.generator_at(p0, hv0)
        values = draw_trajectory(g, homes[i % n_env], cum0, cum_rows, sampling)
        p1, hv1 = words.position_after(g, p0, s)
        return values, p1, hv1

    for i in range(n):
        e = i % n_env
        if p + margin > words.size:
            words.grow(p + margin)
            dbl, half, slow = memoryview(words.double), memoryview(words.half), memoryview(words.slow_before)
        p0, hv0 = p, hv
        ok = True
        # the number of objects: integers(min, max + 1)
        if n_len > 1:
            if hv >= 0:
                u, hv = hv, -1
            else:
                u, hv, hs, p = half[2 * p], half[2 * p + 1], 2 * p + 1, p + 1
            m = u * n_len
            ok = (m & draws.MASK32) >= thr_len
            n_obj = lo + (m >> 32)
        else:
            n_obj = lo
        # the class chain (_object_chain)
        objs: list[int] = []
        if ok:
            cls = bisect.bisect_right(cum0, dbl[p])
            p += 1
            chain = chains[e]
            last = -1
            for _ in range(200 * n_obj):
                cands, nc, th, row, total = chain[cls]
                if nc:
                    if nc > 1:
                        if hv >= 0:
                            u, hv = hv, -1
                        else:
                            u, hv, hs, p = half[2 * p], half[2 * p + 1], 2 * p + 1, p + 1
                        m = u * nc
                        if (m & draws.MASK32) < th:
                            ok = False
                            break
                        o = cands[m >> 32]
                    else:
                        o = cands[0]
                    if o != last:
                        objs.append(o)
                        last = o
                        if len(objs) == n_obj:
                            break
                cls = bisect.bisect_right(row, dbl[p] * total)
                p += 1
            else:
                raise ValueError(
                    f"environment {homes[e].env.name!r}: its object classes do not let the routine move between objects"
                )
        if ok:
            # speed and dwell: 2 n normals; then n detour doubles
            normal_at[i] = p
            if slow[p + 2 * n_obj] != slow[p]:
                g, s = words.generator_at(p)
                drawn[i] = (g.normal(sampling.speed_mean, sampling.speed_std, n_obj), g.lognormal(mu, sigma, n_obj))
                p, _ = words.position_after(g, p, s, least=2 * n_obj)
                normal_at[i] = -1
                if p + margin > words.size:
                    words.grow(p + margin)
                    dbl, half, slow = memoryview(words.double), memoryview(words.half), memoryview(words.slow_before)
            else:
                p += 2 * n_obj
            detour_at[i] = p
            p += n_obj
            # the waypoint draws: integers(P, size=n)
            k = n_wp[e]
            if k > 1:
                new = n_obj
                if hv >= 0:
                    which_buffered[i] = hs
                    ok = ((hv * k) & draws.MASK32) >= thr_wp[e]
                    hv, new = -1, n_obj - 1
                which_at[i] = 2 * p
                if thr_wp[e]:
                    ok = ok and all(((half[2 * p + j] * k) & draws.MASK32) >= thr_wp[e] for j in range(new))
                p += (new + 1) // 2
                if new % 2:
                    hv, hs = half[2 * p - 1], 2 * p - 1
            # the robot's start: integers(C)
            k = n_start[e]
            if k > 1:
                if hv >= 0:
                    u, hv, start_src[i] = hv, -1, hs
                else:
                    u, hv, hs, start_src[i], p = half[2 * p], half[2 * p + 1], 2 * p + 1, 2 * p, p + 1
                ok = ok and ((u * k) & draws.MASK32) >= thr_start[e]
            else:
                start_src[i] = 0  # integers(1) draws nothing: (u * 1) >> 32 is 0 for any half
        if not ok:
            drawn[i], p, hv = generator_draws(i, p0, hv0)
            normal_at[i] = detour_at[i] = -1
            objs = drawn[i][0]
            drawn[i] = drawn[i][1:]
            if hv >= 0:
                extra.append(hv)
                hs = -len(extra)
            if p + margin > words.size:
                words.grow(p + margin)
                dbl, half, slow = memoryview(words.double), memoryview(words.half), memoryview(words.slow_before)
        length[i] = len(objs)
        objects.extend(objs)
    return _Walk(words, length, objects, normal_at, detour_at, which_buffered, which_at, start_src, extra, drawn)


def _assemble(walk: _Walk, homes: list[_Home], n: int, seed: int, sampling: Sampling, budget: float) -> Trajectories:
    """Every value of every trajectory from the positions of ``walk``, at once: the
    same arithmetic as ``draw_trajectory`` and ``kept_objects`` on the same words."""
    words, length, length_max = walk.words, walk.length, sampling.max_objects
    env = np.arange(n) % len(homes)
    col = np.arange(length_max)
    valid = col < length[:, None]
    objects = np.full((n, length_max), -1, np.int64)
    objects[valid] = walk.objects

    def word(at):  # word positions -> indices into ``words`` (unread entries clipped)
        return np.clip(at, 0, words.size - 1)

    at = np.maximum(walk.normal_at, 0)[:, None]
    speed = sampling.speed_mean + sampling.speed_std * words.normal(word(at + col))
    mu, sigma = lognormal_params(sampling)
    z = mu + sigma * words.normal(word(at + length[:, None] + col))
    dwell = np.ones_like(z)
    dwell[valid] = list(map(math.exp, z[valid].tolist()))  # libm's exp, as numpy's lognormal
    for i, values in walk.drawn.items():  # normals a positioned generator drew
        if len(values) == 2:
            speed[i, : len(values[0])], dwell[i, : len(values[1])] = values
    speed = np.clip(speed, sampling.speed_min, sampling.speed_max).astype(np.float32)
    dwell = np.clip(dwell, sampling.dwell_min, sampling.dwell_max).astype(np.float32)
    n_wp = np.array([h.n_waypoints for h in homes])[env]
    detour = (words.double[word(np.maximum(walk.detour_at, 0)[:, None] + col)] < sampling.detour_prob) & (
        n_wp[:, None] > 0
    )
    buffered = (walk.which_buffered >= 0)[:, None]
    src = walk.which_at[:, None] + col - buffered
    src = np.where(buffered & (col == 0), walk.which_buffered[:, None], src)
    which = (_halves(walk, src) * np.maximum(n_wp, 1)[:, None].astype(np.uint64)) >> np.uint64(32)
    way = np.where(detour, which.astype(np.int64), -1)
    start = np.zeros((n, 2), np.int32)
    u = _halves(walk, walk.start_src)
    for e, h in enumerate(homes):
        rows = env == e
        idx = (u[rows] * np.uint64(len(h.start_cells))) >> np.uint64(32)
        start[rows] = h.start_cells[idx.astype(np.intp)]
    for i, values in walk.drawn.items():  # whole trajectories a positioned generator drew
        if len(values) == 4:
            k = int(length[i])
            speed[i, :k], dwell[i, :k], way[i, :k], start[i] = values
    speed[:, 0], way[:, 0] = 0.0, -1
    keep = np.zeros(n, np.int64)
    for e, h in enumerate(homes):
        rows = np.flatnonzero(env == e)
        keep[rows] = _kept(h, objects[rows], way[rows], speed[rows], dwell[rows], length[rows], budget)
    kept = col < keep[:, None]
    return Trajectories(
        env=env.astype(np.int32),
        objects=np.where(kept, objects, -1).astype(np.int32),
        dwell=np.where(kept, dwell, 0.0).astype(np.float32),
        speed=np.where(kept, speed, 0.0).astype(np.float32),
        waypoint=np.where(kept, way, -1).astype(np.int32),
        robot_start=start,
        seed=int(seed),
    )


def _halves(walk: _Walk, src: np.ndarray) -> np.ndarray:
    """The 32-bit draws of sources ``src`` (``_Walk``), uint64."""
    half = walk.words.half[np.clip(src, 0, len(walk.words.half) - 1)].astype(np.uint64)
    extra = np.asarray(walk.extra + [0], np.uint64)
    return np.where(src >= 0, half, extra[np.clip(-1 - src, 0, len(extra) - 1)])


def _kept(home: _Home, objects, way, speed, dwell, length, budget: float) -> np.ndarray:
    """``kept_objects(leg_durations(...))`` of trajectories of one home, at once: the
    legs in float32 as ``d`` holds them, the durations summed in float64 in order."""
    d, k = home.d, home.env.num_objects
    a, b, w = np.maximum(objects[:, :-1], 0), np.maximum(objects[:, 1:], 0), way[:, 1:]
    via = np.minimum(k + np.maximum(w, 0), len(d) - 1)  # (any row where there is no waypoint: not read)
    leg = np.where(w < 0, d[a, b], d[a, via] + d[via, b])
    col = np.arange(objects.shape[1])
    valid = col < length[:, None]
    v = np.where(valid[:, 1:], speed[:, 1:], 1.0).astype(np.float64)
    t = np.cumsum(np.concatenate([dwell[:, :1].astype(np.float64), leg / v + dwell[:, 1:]], axis=1), axis=1)
    over = (t > budget) & (col >= 2) & valid
    return np.where(over.any(axis=1), over.argmax(axis=1), length)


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
    world: EnvWorld | None,
    tables: HostTables,
    sequences: Sequence[Sequence[str]],
    seed: int = 0,
    sampling: Sampling = Sampling(),
    max_steps: int = 4096,
    *,
    steps: np.ndarray | None = None,
) -> list[WalkedPath]:
    """The training sequences walked on ``env`` (``world``, ``tables``: its entry of
    the evaluation's world, ``world.env_world`` and ``world.host_tables``): each class
    mapped onto an object of that class (uniform among several, classes the env lacks
    skipped, no object twice in a row), each leg a shortest path (SPEC 2 step rule),
    through a detour waypoint with ``detour_prob``; draws from stream ``"qlearning"``.
    One ``WalkedPath`` per sequence that has at least 2 objects in this env.
    ``steps``: ``world.step_tables`` towards the objects, then the waypoints, if
    already computed (``world`` is then not read). Every leg is walked at once, one
    table look-up per step (each leg starts where the one before it ended: at its
    target, which ``check_reachable`` makes reachable)."""
    wp = waypoints_of(env)
    k = env.num_objects
    check_reachable(env, source_distances(env, tables, wp))
    src = np.concatenate([env.obj_cell, wp]).astype(np.int32)
    steps = step_tables(world, src) if steps is None else steps  # [S, F]
    rng = rng_for(seed, "qlearning")
    by_class = [np.flatnonzero(env.obj_class == c) for c in range(NUM_CLASSES)]
    walked_objects, leg_from, leg_to = [], [], []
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
        walked_objects.append(objs)
        leg_from.append([objs[0]] + targets[:-1])
        leg_to.append(targets)
    legs = np.array([len(t) for t in leg_to], np.int64)
    if not len(legs):
        return []
    target = np.concatenate(leg_to)
    cur = src[np.concatenate(leg_from)]  # [legs, 2]
    trace, active = [], np.ones(len(target), bool)
    for _ in range(max_steps):
        s = steps[target, tables.cell_index[cur[:, 0], cur[:, 1]]]
        active &= s >= 0
        if not active.any():
            break
        cur = np.where(active[:, None], cur + NEIGHBOURS[np.maximum(s, 0)], cur)
        trace.append(np.where(active[:, None], cur, -1))
    trace = np.stack(trace, axis=1) if trace else np.zeros((len(target), 0, 2), np.int32)  # [legs, steps, 2]
    per_leg = (trace[:, :, 0] >= 0).sum(axis=1)
    cells = trace[trace[:, :, 0] >= 0].astype(np.int32)  # every leg's cells, leg after leg
    ends = np.cumsum(per_leg)
    path_end = ends[np.cumsum(legs) - 1]
    path_start = np.concatenate([[0], path_end[:-1]])
    return [
        WalkedPath(objs, np.concatenate([src[objs[0]][None], cells[a:b]]))
        for objs, a, b in zip(walked_objects, path_start, path_end)
    ]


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
