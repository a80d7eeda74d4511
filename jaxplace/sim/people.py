"""People: the ground-truth daily routine, the training sequences the planner learns
``I`` from, and the test trajectories of the closed-loop evaluation (issue 3, SPEC 10).

Ground truth (``RoutineModel``, ``default_routine``): a Markov chain over the 17
classes built from an activity-level chain (paper III-A's four activities) and a
class choice inside activities:

- from class ``a`` of activity ``A`` the person stays in ``A`` with probability
  ``P[A, A]`` and then uses another class ``b`` of ``A`` with probability
  ``W[a, b]`` (``W[a, a] = 0``: take the cup *then* the coffee machine);
- or switches to activity ``B != A`` with probability ``P[A, B]`` and enters it at
  class ``b`` with probability ``E[b]`` (the entry distribution of ``B``).

So ``M[a, b] = P[A, A] W[a, b]`` inside an activity and ``P[A, B] E[b]`` across,
rows summing to 1, no self-transitions. A sequence starts from the chain's
stationary distribution (the person is met at a random moment of the day). The
numbers (``ACTIVITY_TRANSITION``, ``ENTRY``, ``WITHIN``) are hand-set to plausible
habits and fixed before any evaluation was run.

Data, all numpy, every draw from ``np.random.default_rng`` on a named stream of the
seed (``rng_for(seed, stream)``), so training and test data never share draws even
with the same seed:

- ``training_sequences(seed)``: 128 class sequences of 8 to 16 interactions from
  the routine (stream ``"training"``); the planner learns ``I`` from them with
  ``interaction.learn_interaction``.
- ``make_trajectories(envs, n, seed, config)``: ``n`` test trajectories (stream
  ``"test"``), environment ``i % len(envs)`` for trajectory ``i``. Each walks the
  routine chain and maps every class onto an object of that class in its
  environment (uniformly among several; a class the environment lacks is skipped,
  the chain goes on from it; an object is never used twice in a row) until it has
  ``U{min_objects, max_objects}`` objects; then per leg a walking speed, a dwell, and
  with ``detour_prob`` a detour waypoint (``SimConfig``). Trailing objects are
  dropped while the trajectory's duration would exceed ``max_time - time_margin``
  (never below 2 objects). Trajectory ``i`` only depends on the draws before it, so
  the first ``m`` of ``n`` trajectories are the ``m`` trajectories of the same seed.
- ``training_paths``: the training sequences walked on one map (the same mapping,
  speed-free): the cells people were seen on, from which the Q-learning baseline
  learns (``jaxplace.sim.qlearning``).
"""

from __future__ import annotations

import bisect
import json
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from jaxplace.environment import Environment
from jaxplace.interaction import ACTIVITIES, ACTIVITY_OF, CLASS_INDEX, CLASSES, NUM_CLASSES
from jaxplace.sim.config import SimConfig

ACTIVITY_NAMES: tuple[str, ...] = tuple(ACTIVITIES)

#: ``P[A, B]``: activity after activity (rows: from; order of ``ACTIVITY_NAMES``:
#: resting, food processing, office work, hygiene).
ACTIVITY_TRANSITION = np.array(
    [
        [0.25, 0.35, 0.15, 0.25],
        [0.25, 0.35, 0.25, 0.15],
        [0.15, 0.30, 0.45, 0.10],
        [0.40, 0.30, 0.20, 0.10],
    ]
)
#: ``E``: the class at which an activity is entered.
ENTRY: dict[str, float] = {
    "bed": 0.40,
    "wardrobe": 0.25,
    "sofa": 0.35,
    "bottle": 0.15,
    "cup": 0.20,
    "microwave": 0.10,
    "workbench": 0.10,
    "refrigerator": 0.30,
    "coffee machine": 0.15,
    "chair": 0.30,
    "table": 0.20,
    "laptop": 0.25,
    "whiteboard": 0.10,
    "cupboard": 0.15,
    "toilet": 0.45,
    "washbasin": 0.40,
    "bathtub": 0.15,
}
#: ``W[a, b]``: the next class inside the same activity.
WITHIN: dict[str, dict[str, float]] = {
    "bed": {"wardrobe": 0.6, "sofa": 0.4},
    "wardrobe": {"bed": 0.6, "sofa": 0.4},
    "sofa": {"bed": 0.5, "wardrobe": 0.5},
    "refrigerator": {"bottle": 0.25, "cup": 0.10, "microwave": 0.35, "workbench": 0.25, "coffee machine": 0.05},
    "microwave": {"cup": 0.20, "workbench": 0.30, "refrigerator": 0.30, "bottle": 0.10, "coffee machine": 0.10},
    "workbench": {"refrigerator": 0.30, "microwave": 0.30, "cup": 0.20, "bottle": 0.10, "coffee machine": 0.10},
    "cup": {"coffee machine": 0.50, "refrigerator": 0.20, "bottle": 0.10, "workbench": 0.10, "microwave": 0.10},
    "coffee machine": {"cup": 0.60, "refrigerator": 0.20, "workbench": 0.10, "bottle": 0.05, "microwave": 0.05},
    "bottle": {"cup": 0.40, "refrigerator": 0.30, "workbench": 0.15, "microwave": 0.05, "coffee machine": 0.10},
    "chair": {"laptop": 0.40, "table": 0.30, "whiteboard": 0.15, "cupboard": 0.15},
    "table": {"chair": 0.40, "laptop": 0.30, "cupboard": 0.20, "whiteboard": 0.10},
    "laptop": {"chair": 0.35, "whiteboard": 0.25, "table": 0.25, "cupboard": 0.15},
    "whiteboard": {"laptop": 0.40, "chair": 0.30, "table": 0.20, "cupboard": 0.10},
    "cupboard": {"table": 0.35, "chair": 0.25, "laptop": 0.25, "whiteboard": 0.15},
    "toilet": {"washbasin": 0.85, "bathtub": 0.15},
    "washbasin": {"toilet": 0.50, "bathtub": 0.50},
    "bathtub": {"washbasin": 0.70, "toilet": 0.30},
}

TRAINING_SEQUENCES = 128
TRAINING_LENGTHS = (8, 16)  # interactions per training sequence, inclusive
TEST_TRAJECTORIES = 540
NUM_WAYPOINTS = 16
STREAMS = {"training": 1, "test": 2, "qlearning": 3}


class RoutineModel(NamedTuple):
    """Ground-truth routine: activity chain ``P[4, 4]``, entry ``E[17]`` (sums to 1
    within each activity), within-activity choice ``W[17, 17]`` (zero outside the
    class's activity and on the diagonal), activity of each class ``[17]``."""

    activity_transition: np.ndarray
    entry: np.ndarray
    within: np.ndarray
    activity: np.ndarray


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


# --------------------------------------------------------------------------- routine


def rng_for(seed: int, stream: str) -> np.random.Generator:
    """The generator of one named stream (``"training"``, ``"test"``, ...) of a seed."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(STREAMS[stream],)))


def default_routine() -> RoutineModel:
    """The documented ground truth (module doc)."""
    activity = np.array([ACTIVITY_NAMES.index(ACTIVITY_OF[c]) for c in CLASSES], np.int32)
    entry = np.array([ENTRY[c] for c in CLASSES])
    within = np.zeros((NUM_CLASSES, NUM_CLASSES))
    for a, row in WITHIN.items():
        for b, p in row.items():
            within[CLASS_INDEX[a], CLASS_INDEX[b]] = p
    return RoutineModel(ACTIVITY_TRANSITION.copy(), entry, within, activity)


def check_routine(model: RoutineModel, atol: float = 1e-9) -> None:
    """Raise ``ValueError`` unless the model is a valid routine."""
    p, e, w, act = model
    if p.shape != (4, 4) or np.any(p < 0) or not np.allclose(p.sum(1), 1, atol=atol):
        raise ValueError("activity_transition must be a row-stochastic 4x4 matrix")
    for k in range(4):
        if not np.isclose(e[act == k].sum(), 1, atol=atol):
            raise ValueError(f"entry probabilities of activity {ACTIVITY_NAMES[k]!r} must sum to 1")
    same = act[:, None] == act[None, :]
    if np.any(w < 0) or np.any(w[~same] != 0) or np.any(np.diag(w) != 0):
        raise ValueError("within must be zero across activities and on the diagonal")
    if not np.allclose(w.sum(1), 1, atol=atol):
        raise ValueError("within rows must sum to 1")


def class_transition(model: RoutineModel) -> np.ndarray:
    """``M[a, b]``: probability of class ``b`` right after class ``a``. Float64 [17, 17]."""
    p, e, w, act = model
    same = act[:, None] == act[None, :]
    stay = p[act, act][:, None]
    switch = p[act[:, None], act[None, :]] * e[None, :]
    return np.where(same, stay * w, switch)


def stationary(model: RoutineModel) -> np.ndarray:
    """Stationary distribution of the class chain, float64 [17]."""
    m = class_transition(model)
    vals, vecs = np.linalg.eig(m.T)
    v = np.real(vecs[:, np.argmin(np.abs(vals - 1.0))])
    v = np.abs(v)
    return v / v.sum()


def _sample_chain(m: np.ndarray, cum0: np.ndarray, length: int, rng: np.random.Generator) -> list[int]:
    cum = np.cumsum(m, axis=1)
    seq = [int(np.searchsorted(cum0, rng.random(), side="right"))]
    for _ in range(length - 1):
        seq.append(int(np.searchsorted(cum[seq[-1]], rng.random() * cum[seq[-1], -1], side="right")))
    return [min(s, NUM_CLASSES - 1) for s in seq]


def sample_class_sequences(
    model: RoutineModel, n: int, length: int | tuple[int, int], rng: np.random.Generator
) -> list[list[str]]:
    """``n`` class-name sequences from the routine; ``length`` fixed or ``(lo, hi)``
    inclusive (uniform per sequence)."""
    m = class_transition(model)
    cum0 = np.cumsum(stationary(model))
    cum0 = cum0 / cum0[-1]
    lo, hi = (length, length) if isinstance(length, int) else length
    if lo < 1 or hi < lo:
        raise ValueError(f"sample_class_sequences: bad length {length}")
    out = []
    for _ in range(n):
        k = int(rng.integers(lo, hi + 1))
        out.append([CLASSES[c] for c in _sample_chain(m, cum0, k, rng)])
    return out


def training_sequences(
    seed: int = 0, n: int = TRAINING_SEQUENCES, model: RoutineModel | None = None
) -> list[list[str]]:
    """The planner's training data: ``n`` class sequences of 8 to 16 interactions."""
    return sample_class_sequences(model or default_routine(), n, TRAINING_LENGTHS, rng_for(seed, "training"))


# --------------------------------------------------------------------------- waypoints


def _main_component(env: Environment) -> np.ndarray:
    """Free cells connected to object 0 (or the largest component without objects).
    4-connectivity equals SPEC 2's 8 moves without corner cutting."""
    lab, n = ndimage.label(env.free)
    if n == 0:
        raise ValueError(f"environment {env.name!r}: no free cell")
    if env.num_objects:
        r, c = env.obj_cell[0]
        return lab == lab[r, c]
    sizes = ndimage.sum(np.ones_like(lab), lab, index=np.arange(1, n + 1))
    return lab == 1 + int(np.argmax(sizes))


def environment_waypoints(env: Environment, n: int = NUM_WAYPOINTS) -> np.ndarray:
    """``n`` detour waypoints, deterministic in the environment: free cells reachable
    from the objects, preferring cells 2 cells or more from any obstacle (5 x 5 free;
    else 3 x 3; else any: the first kind with at least ``n`` cells), spread out by farthest-point sampling (Euclidean, from the
    candidate nearest the candidates' centroid; ties by row-major order). Int32 [n, 2];
    cells repeat if there are fewer candidates than ``n``."""
    comp = _main_component(env)
    cand = comp
    for size in (5, 3):
        c = comp & ndimage.binary_erosion(env.free, structure=np.ones((size, size), bool), border_value=0)
        if c.sum() >= n:
            cand = c
            break
    pts = np.argwhere(cand).astype(np.float64)  # row-major order
    first = int(np.argmin(((pts - pts.mean(0)) ** 2).sum(1)))
    chosen = [first]
    d2 = ((pts - pts[first]) ** 2).sum(1)
    while len(chosen) < min(n, len(pts)):
        k = int(np.argmax(d2))
        chosen.append(k)
        d2 = np.minimum(d2, ((pts - pts[k]) ** 2).sum(1))
    idx = np.array([chosen[i % len(chosen)] for i in range(n)])
    return pts[idx].astype(np.int32).reshape(n, 2)


def load_waypoints(source, env: Environment, n: int = NUM_WAYPOINTS) -> np.ndarray:
    """The ``"waypoints"`` stored in an environment JSON (a path or the parsed object),
    validated as free cells of ``env``; ``environment_waypoints(env, n)`` if absent."""
    obj = json.loads(Path(source).read_text()) if isinstance(source, (str, Path)) else source
    wp = obj.get("waypoints") if isinstance(obj, dict) else None
    if wp is None:
        return environment_waypoints(env, n)
    arr = np.asarray(wp)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"environment {env.name!r}: 'waypoints' must be a list of [row, col] cells")
    h, w = env.shape
    inside = (arr[:, 0] >= 0) & (arr[:, 0] < h) & (arr[:, 1] >= 0) & (arr[:, 1] < w)
    if not inside.all() or not env.free[arr[:, 0], arr[:, 1]].all():
        raise ValueError(f"environment {env.name!r}: every waypoint must be a free cell")
    return arr.astype(np.int32)


# --------------------------------------------------------------------------- distances


def source_fields(env: Environment, waypoints: np.ndarray, shape=None, n_sources: int | None = None) -> np.ndarray:
    """Geodesic distance (m) from every object, then every waypoint, to every cell:
    float32 [K + W, H, W] (jaxplace.geodesic, SPEC 2). ``shape`` pads the map
    (blocked) and the sources are padded (repeats) to ``n_sources`` or the next
    multiple of 16, so that one compilation serves many environments; the result
    is cropped back."""
    src = np.concatenate([env.obj_cell, waypoints]).astype(np.int32)
    s = max(n_sources or 0, -(-len(src) // 16) * 16)
    src_p = np.concatenate([src, np.repeat(src[:1], s - len(src), axis=0)])
    d = np.asarray(_jitted("geodesic_distance")(pad_free(env.free, shape), src_p, np.float32(env.resolution)))
    return d[: len(src), : env.shape[0], : env.shape[1]]


def pad_free(free: np.ndarray, shape=None) -> np.ndarray:
    """``free`` padded with blocked cells to ``shape`` (bottom and right)."""
    h, w = shape or free.shape
    out = np.zeros((h, w), bool)
    out[: free.shape[0], : free.shape[1]] = free
    return out


_JITTED: dict = {}


def _jitted(name: str):
    """A jitted function of ``jaxplace.geodesic``, compiled once per shape."""
    if name not in _JITTED:
        import jax

        from jaxplace import geodesic

        _JITTED[name] = jax.jit(getattr(geodesic, name))
    return _JITTED[name]


def all_source_fields(envs: Sequence[Environment], waypoints: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``source_fields`` of every environment, padded to one shape (one compilation)."""
    shape = (max(e.shape[0] for e in envs), max(e.shape[1] for e in envs))
    n = max(e.num_objects + len(wp) for e, wp in zip(envs, waypoints))
    return [source_fields(e, wp, shape, n) for e, wp in zip(envs, waypoints)]


def pair_distances(fields: np.ndarray, env: Environment, waypoints: np.ndarray) -> np.ndarray:
    """``D[s, t]``: metres between the source cells of ``source_fields`` (objects then
    waypoints), [S, S]."""
    src = np.concatenate([env.obj_cell, waypoints])
    return fields[:, src[:, 0], src[:, 1]]


# --------------------------------------------------------------------------- mapping


def _objects_by_class(env: Environment) -> list[list[int]]:
    return [np.flatnonzero(env.obj_class == c).tolist() for c in range(NUM_CLASSES)]


def _object_chain(
    env: Environment,
    m: np.ndarray,
    cum0: np.ndarray,
    n_objects: int,
    rng: np.random.Generator,
    by_class: list[list[int]] | None = None,
    cum_rows: list[list[float]] | None = None,
) -> list[int]:
    """Walk the class chain, mapping classes onto this env's objects (module doc).

    ``by_class`` and ``cum_rows`` (row-wise cumulative ``m``) may be passed in
    precomputed; ``bisect`` on plain lists is ``np.searchsorted(side="right")``
    on the same float values, so the draws and results are the same either way.
    """
    if by_class is None:
        by_class = _objects_by_class(env)
    if env.num_objects < 2:
        raise ValueError(f"environment {env.name!r}: needs at least 2 objects for a trajectory")
    if cum_rows is None:
        cum_rows = np.cumsum(m, axis=1).tolist()
    cls = bisect.bisect_right(np.asarray(cum0).tolist(), rng.random())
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


def _check_reachable(env: Environment, d: np.ndarray, k: int) -> None:
    """Every object and waypoint reachable from every object."""
    bad = np.argwhere(~np.isfinite(d[:k]))
    if bad.size:
        i, j = bad[0]
        what = f"object {j}" if j < k else f"waypoint {j - k}"
        raise ValueError(f"environment {env.name!r}: {what} cannot be reached from object {i}")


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


def make_trajectories(
    envs: Sequence[Environment],
    n: int = TEST_TRAJECTORIES,
    seed: int = 0,
    config: SimConfig = SimConfig(),
    model: RoutineModel | None = None,
    waypoints: Sequence[np.ndarray] | None = None,
) -> Trajectories:
    """``n`` test trajectories over ``envs`` (module doc), from stream ``"test"``.

    ``waypoints[e]``: env ``e``'s detour cells (default ``environment_waypoints``).
    Raises ``ValueError`` for an environment whose objects are not mutually
    reachable or that has fewer than 2 objects.
    """
    if not envs:
        raise ValueError("make_trajectories: no environment")
    if not 2 <= config.min_objects <= config.max_objects:
        raise ValueError("make_trajectories: need 2 <= min_objects <= max_objects")
    model = model or default_routine()
    m = class_transition(model)
    cum0 = np.cumsum(stationary(model))
    cum0 = cum0 / cum0[-1]
    wps = [environment_waypoints(e) if waypoints is None else np.asarray(waypoints[i]) for i, e in enumerate(envs)]
    pair = []
    for e, wp, f in zip(envs, wps, all_source_fields(envs, wps)):
        d = pair_distances(f, e, wp)
        _check_reachable(e, d, e.num_objects)
        pair.append(d)
    comps = [np.argwhere(_main_component(e)) for e in envs]
    rng = rng_for(seed, "test")
    big_l = config.max_objects
    out = trajectory_buffers(n, big_l)
    budget = config.max_time - config.time_margin
    by_class = [_objects_by_class(e) for e in envs]
    cum_rows = np.cumsum(m, axis=1).tolist()
    for i in range(n):
        e = i % len(envs)
        env, d, wp = envs[e], pair[e], wps[e]
        k = env.num_objects
        length = int(rng.integers(config.min_objects, config.max_objects + 1))
        objs = _object_chain(env, m, cum0, length, rng, by_class[e], cum_rows)
        speed = sample_speed(rng, config, length)
        dwell = sample_dwell(rng, config, length)
        detour = (rng.random(length) < config.detour_prob) & (len(wp) > 0)
        which = rng.integers(max(len(wp), 1), size=length)
        way = np.where(detour, which, -1)
        speed[0], way[0] = 0.0, -1
        # duration, leg by leg; drop trailing objects beyond the horizon
        total = float(dwell[0])
        keep = 1
        for l_ in range(1, length):
            a, b = objs[l_ - 1], objs[l_]
            leg = d[a, b] if way[l_] < 0 else d[a, k + way[l_]] + d[k + way[l_], b]
            total += float(leg) / float(speed[l_]) + float(dwell[l_])
            if total > budget and keep >= 2:
                break
            keep += 1
        start = comps[e][rng.integers(len(comps[e]))]
        out["env"][i] = e
        out["objects"][i, :keep] = objs[:keep]
        out["dwell"][i, :keep] = dwell[:keep]
        out["speed"][i, :keep] = speed[:keep]
        out["waypoint"][i, :keep] = way[:keep]
        out["robot_start"][i] = start
    return Trajectories(**out, seed=int(seed))


def sample_speed(rng: np.random.Generator, config: SimConfig, size: int) -> np.ndarray:
    """Walking speeds: ``N(speed_mean, speed_std)`` clipped to ``[speed_min, speed_max]``."""
    v = rng.normal(config.speed_mean, config.speed_std, size)
    return np.clip(v, config.speed_min, config.speed_max).astype(np.float32)


def sample_dwell(rng: np.random.Generator, config: SimConfig, size: int) -> np.ndarray:
    """Dwell times: lognormal with mean ``dwell_mean`` and std ``dwell_std``, clipped
    to ``[dwell_min, dwell_max]``."""
    mean, std = config.dwell_mean, config.dwell_std
    sigma2 = np.log1p((std / mean) ** 2)
    mu = np.log(mean) - sigma2 / 2
    x = rng.lognormal(mu, np.sqrt(sigma2), size)
    return np.clip(x, config.dwell_min, config.dwell_max).astype(np.float32)


def trajectory_classes(traj: Trajectories, envs: Sequence[Environment]) -> list[list[str]]:
    """Class names of each trajectory's objects (for checks and reports)."""
    out = []
    for e, objs in zip(traj.env, traj.objects):
        out.append([CLASSES[int(envs[int(e)].obj_class[o])] for o in objs if o >= 0])
    return out


# --------------------------------------------------------------------------- training paths


class WalkedPath(NamedTuple):
    """One training sequence walked on a map."""

    objects: list[int]  # object indices visited, in order
    cells: np.ndarray  # int32 [n, 2]: consecutive cells walked (8-neighbours)


def training_paths(
    env: Environment,
    sequences: Sequence[Sequence[str]],
    seed: int = 0,
    config: SimConfig = SimConfig(),
    waypoints: np.ndarray | None = None,
    max_steps: int = 4096,
    shape: tuple[int, int] | None = None,
) -> list[WalkedPath]:
    """The training sequences walked on ``env``: each class mapped onto an object of
    that class (uniform among several, classes the env lacks skipped, no object twice
    in a row), each leg a shortest path (SPEC 2 step rule), through a detour waypoint
    with ``detour_prob``; draws from stream ``"qlearning"``. One ``WalkedPath`` per
    sequence that has at least 2 objects in this env. ``shape``: compute on the map
    padded to it (one compilation for many maps)."""
    from jaxplace.geodesic import NEIGHBOURS

    wp = environment_waypoints(env) if waypoints is None else np.asarray(waypoints, np.int32)
    fields = source_fields(env, wp, shape)
    k = env.num_objects
    _check_reachable(env, pair_distances(fields, env, wp), k)
    free = pad_free(env.free, shape)
    padded = np.full((-(-fields.shape[0] // 16) * 16, *free.shape), np.inf, np.float32)  # one compilation
    padded[: fields.shape[0], : env.shape[0], : env.shape[1]] = fields
    steps = np.asarray(_jitted("step_field")(padded, free, np.float32(env.resolution)))
    rng = rng_for(seed, "qlearning")
    by_class = [np.flatnonzero(env.obj_class == c) for c in range(NUM_CLASSES)]
    src = np.concatenate([env.obj_cell, wp]).astype(np.int32)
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
            if rng.random() < config.detour_prob and len(wp):
                targets.append(k + int(rng.integers(len(wp))))
            targets.append(b)
        cells = [src[objs[0]]]
        cur = src[objs[0]].copy()
        for t in targets:
            for _ in range(max_steps):
                s = steps[t, cur[0], cur[1]]
                if s < 0:
                    break
                cur = cur + NEIGHBOURS[s]
                cells.append(cur.copy())
        paths.append(WalkedPath(objs, np.array(cells, np.int32)))
    return paths
