"""A slow, plain numpy/scipy reference of SPEC sections 2 to 9 (float64).

Written from the model specification alone (``docs/model.md``, whose sections
follow the spec's numbering), as an oracle for the tests: no JAX and
nothing from ``jaxplace`` is imported here. Everything is straightforward on
purpose: distance fields from ``scipy.sparse.csgraph.dijkstra`` on the explicit
graph, the step rule and ``theta_opt`` cell by cell, the planner object by object.

Two readings of SPEC that its text leaves implicit, taken here:

* SPEC 4: after the unreachable objects are removed from ``T``, a row left with no
  mass becomes uniform over the other *remaining* (valid and reachable) objects:
  the "row with no mass" rule applied to ``T`` with those objects removed.
* SPEC 5: a position outside the grid is not a cell of the map; callers validate
  cells (the file format rejects them), so ``snap`` refuses them with ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

#: SPEC 1 neighbour order (first wins on ties): E, SE, S, SW, W, NW, N, NE as (d_row, d_col).
MOVES = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
NUM_CLASSES = 17
#: SPEC 3 classes in order; the first 9 (resting and food processing) need help.
CLASSES = (
    "bed",
    "wardrobe",
    "sofa",
    "bottle",
    "cup",
    "microwave",
    "workbench",
    "refrigerator",
    "coffee machine",
    "chair",
    "table",
    "laptop",
    "whiteboard",
    "cupboard",
    "toilet",
    "washbasin",
    "bathtub",
)
DEFAULT_HELP = np.array([i < 9 for i in range(NUM_CLASSES)])


# --------------------------------------------------------------------------- SPEC 2: graph


def move_cost(move: tuple[int, int], r: float) -> float:
    """Length in metres of one move: ``r`` orthogonal, ``r*sqrt(2)`` diagonal."""
    return r * (math.sqrt(2.0) if move[0] != 0 and move[1] != 0 else 1.0)


def move_allowed(free: np.ndarray, cell: tuple[int, int], move: tuple[int, int]) -> bool:
    """Both cells inside and free; a diagonal move also needs both orthogonally
    adjacent cells free (no corner cutting)."""
    h, w = free.shape
    (i, j), (di, dj) = cell, move
    ti, tj = i + di, j + dj
    if not (0 <= i < h and 0 <= j < w and 0 <= ti < h and 0 <= tj < w):
        return False
    if not (free[i, j] and free[ti, tj]):
        return False
    if di != 0 and dj != 0:
        return bool(free[i + di, j] and free[i, j + dj])
    return True


def grid_graph(free: np.ndarray, r: float = 1.0) -> csr_matrix:
    """The SPEC 2 move graph over all ``H*W`` cells (node ``i*W + j``), weights in metres.

    Built by slicing the map once per move direction (the per-cell ``move_allowed``
    is the same rule; this form is fast enough for 512x512 maps)."""
    free = np.asarray(free, bool)
    h, w = free.shape
    node = np.arange(h * w).reshape(h, w)
    src, dst, cost = [], [], []
    for di, dj in MOVES:
        # X = (i, j) ranges over the cells whose target (i+di, j+dj) is inside.
        i0, i1 = max(0, -di), h - max(0, di)
        j0, j1 = max(0, -dj), w - max(0, dj)
        if i1 <= i0 or j1 <= j0:
            continue
        ok = free[i0:i1, j0:j1] & free[i0 + di : i1 + di, j0 + dj : j1 + dj]
        if di != 0 and dj != 0:
            ok &= free[i0 + di : i1 + di, j0:j1] & free[i0:i1, j0 + dj : j1 + dj]
        src.append(node[i0:i1, j0:j1][ok])
        dst.append(node[i0 + di : i1 + di, j0 + dj : j1 + dj][ok])
        cost.append(np.full(int(ok.sum()), move_cost((di, dj), r)))
    src, dst, cost = (np.concatenate(x) if x else np.zeros(0) for x in (src, dst, cost))
    return csr_matrix((cost, (src.astype(np.int64), dst.astype(np.int64))), shape=(h * w, h * w))


def dijkstra_fields(free: np.ndarray, sources, r: float = 1.0) -> np.ndarray:
    """``d_j(X)`` in metres, [K, H, W] float64; ``inf`` unreachable or blocked; a
    source on a blocked cell or outside the grid gives an all-``inf`` field."""
    free = np.asarray(free, bool)
    h, w = free.shape
    sources = np.asarray(sources, np.int64).reshape(-1, 2)
    out = np.full((len(sources), h, w), np.inf)
    ok = [k for k, (i, j) in enumerate(sources) if 0 <= i < h and 0 <= j < w and free[i, j]]
    if ok:
        g = grid_graph(free, r)
        nodes = [int(sources[k, 0] * w + sources[k, 1]) for k in ok]
        d = dijkstra(g, directed=True, indices=nodes).reshape(len(ok), h, w)
        out[ok] = d
    out[:, ~free] = np.inf
    return out


def component_partition(free: np.ndarray) -> np.ndarray:
    """Component id of every free cell under the SPEC 2 moves (scipy's numbering), -1 blocked."""
    free = np.asarray(free, bool)
    _, lab = connected_components(grid_graph(free, 1.0), directed=False)
    lab = lab.reshape(free.shape)
    return np.where(free, lab, -1)


# --------------------------------------------------------------------------- SPEC 2: steps, theta_opt


def step_index(dist: np.ndarray, free: np.ndarray, r: float, cell: tuple[int, int]) -> int:
    """Index into ``MOVES`` of the shortest-path step from ``cell`` towards the
    field's source, -1 at the source itself or where ``cell`` cannot reach it.

    SPEC 2: the first allowed ``Y`` (in ``MOVES`` order) with
    ``cost(X,Y) + d(Y) <= min_Y(cost(X,Y) + d(Y)) + 1e-4*r``."""
    i, j = cell
    if not free[i, j] or not np.isfinite(dist[i, j]) or dist[i, j] == 0:
        return -1
    totals = []
    for m in MOVES:
        if move_allowed(free, cell, m):
            totals.append(move_cost(m, r) + float(dist[i + m[0], j + m[1]]))
        else:
            totals.append(math.inf)
    best = min(totals)
    if not math.isfinite(best):
        return -1
    for k, t in enumerate(totals):
        if t <= best + 1e-4 * r:
            return k
    raise AssertionError("unreachable")


def step_field(dist: np.ndarray, free: np.ndarray, r: float) -> np.ndarray:
    """``step_index`` of every cell for every field, [K, H, W] int."""
    k, h, w = dist.shape
    out = np.full((k, h, w), -1, np.int64)
    for s in range(k):
        for i in range(h):
            for j in range(w):
                out[s, i, j] = step_index(dist[s], free, r, (i, j))
    return out


def walk(dist: np.ndarray, free: np.ndarray, r: float, start, max_steps: int = 10**9):
    """Cells visited following ``step_index`` from ``start`` until the source."""
    cells = [tuple(int(x) for x in start)]
    for _ in range(max_steps):
        k = step_index(dist, free, r, cells[-1])
        if k < 0:
            break
        cells.append((cells[-1][0] + MOVES[k][0], cells[-1][1] + MOVES[k][1]))
    return cells


def theta_opt(dist: np.ndarray, free: np.ndarray, r: float, cell, lookahead: float) -> float:
    """SPEC 2 path heading from ``cell`` towards the source of ``dist``: shortest-path
    steps until at least ``lookahead`` metres are walked (0: exactly one step) or the
    source is reached; the heading ``atan2(d_row, d_col)`` to the cell reached.
    NaN where undefined (at the source, unreachable, blocked)."""
    i0, j0 = cell
    if step_index(dist, free, r, cell) < 0:
        return math.nan
    cur, walked = (i0, j0), 0.0
    while True:
        k = step_index(dist, free, r, cur)
        if k < 0:
            break
        cur = (cur[0] + MOVES[k][0], cur[1] + MOVES[k][1])
        walked += move_cost(MOVES[k], r)
        if walked >= lookahead - 1e-9:
            break
    return math.atan2(cur[0] - i0, cur[1] - j0)


def heading_field(dist: np.ndarray, free: np.ndarray, r: float, lookahead: float) -> np.ndarray:
    k, h, w = dist.shape
    out = np.full((k, h, w), np.nan)
    for s in range(k):
        for i in range(h):
            for j in range(w):
                out[s, i, j] = theta_opt(dist[s], free, r, (i, j), lookahead)
    return out


# --------------------------------------------------------------------------- SPEC 5: snapping


def snap(free: np.ndarray, r: float, cell, radius: float):
    """The cell itself if free; else the nearest free cell (Euclidean, ties by
    row-major order) within ``radius`` metres; ``None`` if there is none."""
    h, w = free.shape
    i, j = int(cell[0]), int(cell[1])
    if not (0 <= i < h and 0 <= j < w):
        raise ValueError(f"cell {cell} outside the {h}x{w} grid")
    if free[i, j]:
        return (i, j)
    best, best_d2 = None, None
    for a in range(h):  # row-major: a strictly nearer cell replaces, a tie does not
        for b in range(w):
            if free[a, b]:
                d2 = (a - i) ** 2 + (b - j) ** 2
                if best_d2 is None or d2 < best_d2:
                    best, best_d2 = (a, b), d2
    if best is None or r * math.sqrt(best_d2) > radius + 1e-9:
        return None
    return best


# --------------------------------------------------------------------------- SPEC 3-9: planner


@dataclass
class Scenario:
    """One planning problem, all host values (float64 where real)."""

    free: np.ndarray  # bool [H, W]
    resolution: float
    obj_cell: np.ndarray  # int [K, 2]
    obj_class: np.ndarray  # int [K]
    interaction: np.ndarray  # [17, 17] row-stochastic
    person: tuple[int, int]
    theta: float
    speed: float
    last_object: int = -1  # index, or -1
    last_class: int = -1  # class, or -1 (used when last_object is -1)
    robot: tuple[int, int] | None = None
    help: np.ndarray = field(default_factory=lambda: DEFAULT_HELP.copy())  # bool [17]
    eps_a: float = 0.1
    eps_t: float = 0.1
    alpha_a: float = 1.0
    alpha_t: float = 1.0
    away_angle: float = math.pi / 2
    f_update: float = 2.0
    min_speed: float = 0.2
    sig_k: float = 1.0  # significance threshold mu + sig_k * sigma (SPEC 8: 1)
    lookahead: float = 1.0
    snap_radius: float = 1.0
    eps_d: float | None = None  # None: the resolution
    n_max: int = 4


@dataclass
class Result:
    valid: bool
    reason: str = ""
    person: tuple[int, int] | None = None
    robot: tuple[int, int] | None = None
    dist: np.ndarray | None = None  # [K, H, W] metres
    reach: np.ndarray | None = None  # [K]
    transition: np.ndarray | None = None  # [K, K]
    prior: np.ndarray | None = None  # [K]
    lik: np.ndarray | None = None  # [K]
    da: np.ndarray | None = None
    dt: np.ndarray | None = None
    belief: np.ndarray | None = None  # [n_max, K]
    w: np.ndarray | None = None  # [n_max]
    w_options: list | None = None  # per n: the w values a float32 rounding of the significance test may give
    candidates: np.ndarray | None = None  # bool [H, W]
    utility: np.ndarray | None = None  # [H, W], 0 off the candidates
    target: tuple[int, int] | None = None
    utility_max: float = 0.0


def class_counts(obj_class: np.ndarray) -> np.ndarray:
    m = np.zeros(NUM_CLASSES)
    for c in obj_class:
        m[int(c)] += 1
    return m


def transition(interaction: np.ndarray, obj_class: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """SPEC 4 ``T`` among the K (valid) objects, unreachable objects removed."""
    k = len(obj_class)
    m = class_counts(obj_class)
    t = np.zeros((k, k))
    for j in range(k):
        for i in range(k):
            if i != j:
                t[j, i] = interaction[obj_class[j], obj_class[i]] / m[obj_class[i]]
        s = t[j].sum()
        if s > 0:
            t[j] /= s
        else:  # no mass: uniform over the other valid objects
            for i in range(k):
                if i != j:
                    t[j, i] = 1.0 / (k - 1)
    # remove the unreachable objects: columns zeroed, rows renormalised
    for j in range(k):
        for i in range(k):
            if not reach[i]:
                t[j, i] = 0.0
        s = t[j].sum()
        if s > 0:
            t[j] /= s
        else:
            others = [i for i in range(k) if i != j and reach[i]]
            for i in others:
                t[j, i] = 1.0 / len(others)
    return t


def prior(sc: Scenario, t: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """SPEC 7 prior over the next object (normalised where it has mass), 0 off ``reach``."""
    k = len(sc.obj_class)
    if sc.last_object >= 0:
        p = t[sc.last_object].copy()
    elif sc.last_class >= 0:
        m = class_counts(sc.obj_class)
        p = np.array([sc.interaction[sc.last_class, sc.obj_class[i]] / m[sc.obj_class[i]] for i in range(k)])
    else:
        p = np.array([np.mean(t[:, i]) for i in range(k)])
    p = np.where(reach, p, 0.0)
    return p / p.sum() if p.sum() > 0 else p


def wrap_abs(x: float) -> float:
    """``|wrap(x)|`` in [0, pi]."""
    return abs(math.remainder(x, 2.0 * math.pi))


def likelihood(sc: Scenario, dist: np.ndarray, person, reach: np.ndarray):
    """SPEC 6: ``P(S | o_j)``, and ``da``, ``dt`` per object."""
    k = len(sc.obj_class)
    lik, das, dts = np.zeros(k), np.full(k, np.nan), np.full(k, np.nan)
    v = max(sc.speed, sc.min_speed)
    for j in range(k):
        if not reach[j]:
            continue
        d = float(dist[j][person])
        if d == 0:
            da = 0.0
        else:
            da = wrap_abs(sc.theta - theta_opt(dist[j], sc.free, sc.resolution, person, sc.lookahead))
        dt = d / v + (1.0 / sc.f_update if da > sc.away_angle else 0.0)
        lik[j] = (da + sc.eps_a) ** (-sc.alpha_a) * (dt + sc.eps_t) ** (-sc.alpha_t)
        das[j], dts[j] = da, dt
    return lik, das, dts


def _w_from(sig: np.ndarray, reach: np.ndarray, helps: np.ndarray) -> float:
    if not sig.any():
        sig = reach
    return float((sig & helps).sum()) / float(sig.sum())


def weights(belief: np.ndarray, reach: np.ndarray, helps: np.ndarray, band: float = 1e-5, sig_k: float = 1.0):
    """SPEC 8 ``w(n)``; plus, per n, the set of values ``w(n)`` can take when the
    objects within ``band`` (relative) of the threshold fall on either side of it,
    as float32 rounding may put them: almost always just ``{w(n)}``.

    The test ``bel > mu + sigma`` has structural exact ties (with two reachable
    objects the larger belief equals ``mu + sigma``), which float64 rounding would
    also decide at random; a relative margin of 1e-12 decides them as exact
    arithmetic does (not significant)."""
    w, options = [], []
    for b in belief:
        vals = b[reach]
        mu, sigma = vals.mean(), vals.std()
        thr = mu + sig_k * sigma
        sig = reach & (b > thr * (1 + 1e-12))
        w.append(_w_from(sig, reach, helps))
        sure = reach & (b > thr * (1 + band) + 1e-9)
        edge = reach & ~sure & (b > thr * (1 - band) - 1e-9)
        options.append(sorted({_w_from(sure, reach, helps), _w_from(sure | edge, reach, helps), w[-1]}))
    return np.array(w), options


def horizon_coefficients(w: np.ndarray) -> np.ndarray:
    """``c_1 = w(1)``, ``c_n = w(n) * prod_{m<n}(1 - w(m))`` (Eqs. 10-11 unrolled)."""
    c = np.zeros(len(w))
    keep = 1.0
    for n in range(len(w)):
        c[n] = w[n] * keep
        keep *= 1.0 - w[n]
    return c


def utility_map(sc: Scenario, dist: np.ndarray, belief: np.ndarray, w: np.ndarray) -> np.ndarray:
    """SPEC 9 ``U(X)`` over the whole grid; infinite distances contribute 0."""
    eps_d = sc.resolution if sc.eps_d is None else sc.eps_d
    helps = sc.help[np.asarray(sc.obj_class)]
    c = horizon_coefficients(w)
    u = np.zeros(sc.free.shape)
    for n in range(len(w)):
        for j in range(len(sc.obj_class)):
            if helps[j] and belief[n, j] != 0 and c[n] != 0:
                fin = np.isfinite(dist[j])
                term = np.zeros(sc.free.shape)
                term[fin] = 1.0 / (dist[j][fin] + eps_d)
                u += c[n] * belief[n, j] * term
    return u


def select_target(u: np.ndarray, candidates: np.ndarray, robot) -> tuple[tuple[int, int], float]:
    """Largest ``U`` over the candidates, first in row-major order on ties; the
    robot's cell if that maximum is not above 0."""
    best, best_u = None, -math.inf
    h, w = u.shape
    for i in range(h):
        for j in range(w):
            if candidates[i, j] and u[i, j] > best_u:
                best, best_u = (i, j), float(u[i, j])
    if best is None or best_u <= 0:
        return tuple(robot), 0.0
    return best, best_u


def plan(sc: Scenario) -> Result:
    """SPEC 5-9 for one scenario."""
    free = np.asarray(sc.free, bool)
    k = len(sc.obj_class)
    cells = np.asarray(sc.obj_cell, np.int64).reshape(-1, 2)
    for c in cells:
        if not free[tuple(c)]:
            raise ValueError(f"object on a blocked cell {tuple(c)} (invalid input, SPEC 3)")
    person = snap(free, sc.resolution, sc.person, sc.snap_radius)
    if person is None:
        return Result(False, "person cannot be snapped")
    if sc.robot is None:
        robot = person
    else:
        robot = snap(free, sc.resolution, sc.robot, sc.snap_radius)
        if robot is None:
            return Result(False, "robot cannot be snapped", person=person)
    dist = dijkstra_fields(free, cells, sc.resolution)
    reach = np.array([np.isfinite(dist[j][person]) for j in range(k)], bool)
    if not reach.any():
        return Result(False, "no object reachable", person=person, robot=robot, dist=dist, reach=reach)
    t = transition(sc.interaction, np.asarray(sc.obj_class), reach)
    pri = prior(sc, t, reach)
    lik, da, dt = likelihood(sc, dist, person, reach)
    post = lik * pri
    if post.sum() > 0:
        bel1 = post / post.sum()
    elif pri.sum() > 0:
        bel1 = pri / pri.sum()
    else:
        bel1 = reach / reach.sum()
    belief = [bel1]
    for _ in range(1, sc.n_max):
        belief.append(belief[-1] @ t)
    belief = np.array(belief)
    helps = sc.help[np.asarray(sc.obj_class)].astype(bool)
    w, w_options = weights(belief, reach, helps, sig_k=sc.sig_k)
    u = utility_map(sc, dist, belief, w)
    lab = component_partition(free)
    candidates = free & (lab == lab[robot])
    u = np.where(candidates, u, 0.0)
    target, umax = select_target(u, candidates, robot)
    return Result(
        True,
        person=person,
        robot=robot,
        dist=dist,
        reach=reach,
        transition=t,
        prior=pri,
        lik=lik,
        da=da,
        dt=dt,
        belief=belief,
        w=w,
        w_options=w_options,
        candidates=candidates,
        utility=u,
        target=target,
        utility_max=umax,
    )


# --------------------------------------------------------------------------- MovingAI files


def load_movingai_map(path) -> np.ndarray:
    """A MovingAI ``.map``: passable ``.``, ``G``, ``S``; anything else blocked."""
    lines = Path(path).read_text().splitlines()
    h = int(lines[1].split()[1])
    w = int(lines[2].split()[1])
    assert lines[0].startswith("type") and lines[3] == "map"
    rows = lines[4 : 4 + h]
    assert len(rows) == h and all(len(r) == w for r in rows)
    return np.array([[ch in ".GS" for ch in row] for row in rows], bool)


def load_movingai_scen(path) -> list[tuple[int, tuple[int, int], tuple[int, int], float]]:
    """``(bucket, start (row, col), goal (row, col), optimal length in cells)`` per line."""
    out = []
    for line in Path(path).read_text().splitlines()[1:]:
        p = line.split("\t")
        if len(p) < 9:
            continue
        sx, sy, gx, gy = (int(p[i]) for i in (4, 5, 6, 7))
        out.append((int(p[0]), (sy, sx), (gy, gx), float(p[8])))
    return out


# --------------------------------------------------------------------------- test trajectories (SPEC 10)


def sequential_trajectories(rng, homes, n: int, cum0, cum_rows, s, budget: float, num_classes: int = 17):
    """The test trajectories of ``sampling.make_trajectories`` as it drew them one
    trajectory at a time, one generator call per draw: trajectory ``i`` in home
    ``homes[i % len(homes)]``, a dict with ``obj_class`` [K], ``d`` (metres between the
    objects, then the waypoints), ``n_waypoints`` and ``start_cells`` [C, 2]; ``cum0``
    and ``cum_rows`` the routine's cumulative start and transition probabilities; ``s``
    the ``Sampling`` settings. Returns the padded arrays (env, objects, dwell, speed,
    waypoint, robot_start)."""
    import bisect

    length_max = s.max_objects
    env_of = np.zeros(n, np.int32)
    objects = np.full((n, length_max), -1, np.int32)
    dwell_out = np.zeros((n, length_max), np.float32)
    speed_out = np.zeros((n, length_max), np.float32)
    way_out = np.full((n, length_max), -1, np.int32)
    start_out = np.zeros((n, 2), np.int32)
    sigma2 = np.log1p((s.dwell_std / s.dwell_mean) ** 2)
    mu = np.log(s.dwell_mean) - sigma2 / 2
    for i in range(n):
        e = i % len(homes)
        h = homes[e]
        by_class = [np.flatnonzero(h["obj_class"] == c).tolist() for c in range(num_classes)]
        length = int(rng.integers(s.min_objects, s.max_objects + 1))
        cls = bisect.bisect_right(cum0, rng.random())
        objs: list[int] = []
        while len(objs) < length:
            cls = min(cls, num_classes - 1)
            cands = by_class[cls]
            if len(cands):
                o = int(cands[rng.integers(len(cands))])
                if not objs or o != objs[-1]:
                    objs.append(o)
                    if len(objs) == length:
                        break
            row = cum_rows[cls]
            cls = bisect.bisect_right(row, rng.random() * row[-1])
        speed = np.clip(rng.normal(s.speed_mean, s.speed_std, length), s.speed_min, s.speed_max).astype(np.float32)
        dwell = np.clip(rng.lognormal(mu, np.sqrt(sigma2), length), s.dwell_min, s.dwell_max).astype(np.float32)
        nwp = h["n_waypoints"]
        detour = (rng.random(length) < s.detour_prob) & (nwp > 0)
        which = rng.integers(max(nwp, 1), size=length)
        way = np.where(detour, which, -1)
        speed[0], way[0] = 0.0, -1
        d, k = h["d"], len(h["obj_class"])
        total = float(dwell[0])
        durations = [total]
        for l_ in range(1, length):
            a, b, w = objs[l_ - 1], objs[l_], way[l_]
            leg = d[a, b] if w < 0 else d[a, k + w] + d[k + w, b]
            total += float(leg) / float(speed[l_]) + float(dwell[l_])
            durations.append(total)
        keep = 1
        for t in durations[1:]:
            if t > budget and keep >= 2:
                break
            keep += 1
        cells = h["start_cells"]
        start = cells[rng.integers(len(cells))]
        env_of[i] = e
        objects[i, :keep] = objs[:keep]
        dwell_out[i, :keep] = dwell[:keep]
        speed_out[i, :keep] = speed[:keep]
        way_out[i, :keep] = way[:keep]
        start_out[i] = start
    return env_of, objects, dwell_out, speed_out, way_out, start_out
