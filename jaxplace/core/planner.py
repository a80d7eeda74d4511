"""The planner: one observation of a person in a known map -> where the robot waits.

Data flow (paper Sec. III, SPEC 5-9), one stage per line in ``plan``:
snap the observation -> distances and path headings to every object -> reachable
objects and ``T`` -> likelihood and prior -> ``bel^1..bel^n_max`` -> ``w(n)`` ->
utility map -> target.

Static vs dynamic (the MJX rule): array shapes (``H, W`` of the padded grid, the
object count ``K``, the horizon ``n_max``) and the bounds ``max_steps`` /
``snap_cells`` are static; everything else (maps, objects, resolutions, the
interaction model, parameters, observations) is a dynamic array, so one compiled
function serves every scenario of one padded shape. Write for one scenario, vmap at
the edge: ``plan_batch`` maps over scenarios, ``plan_states`` over many
observations in one shared map.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base import grid
from jaxplace.base.entry import entry_point
from jaxplace.core import geodesic
from jaxplace.core.belief import belief_sequence, first_belief_log, help_weights, log_likelihood, prior
from jaxplace.core.candidates import Candidates, select_candidate
from jaxplace.core.interaction import NUM_CLASSES, default_help, transition_operator, uniform_interaction
from jaxplace.core.next_object import NextObject, transition_and_prior
from jaxplace.core.params import N_MAX, FieldConfig, Params, Temperatures
from jaxplace.core.utility import inverse_distance, object_weights, select_target, utility_map


class Scene(NamedTuple):
    """A map and its objects, padded to static sizes."""

    free: Bool[Array, "H W"]  # True where a person or robot can stand
    resolution: Float[Array, ""]  # metres per cell
    obj_cell: Int[Array, "K 2"]  # (row, col) where a person stands to use the object
    obj_class: Int[Array, " K"]  # class index (interaction.CLASSES)
    obj_valid: Bool[Array, " K"]  # False for padding
    obj_help: Int[Array, " K"]  # h of each object: 1 or 0, or -1 for its class's flag in Model.help


class Model(NamedTuple):
    """Prior knowledge: the interaction model and which classes need help; and, when
    given, the object-level next-object model (``core.next_object``, docs/model.md
    section 13) that replaces SPEC 4's class-level ``T``."""

    interaction: Float[Array, "17 17"]  # I[a, b] = I(class b | class a)
    help: Bool[Array, " 17"]  # h per class
    next: NextObject | None = None  # object-level terms over T; None: SPEC's T (the default path)


class Fields(NamedTuple):
    """Per-scene caches, computed once by ``prepare`` and reused for every observation."""

    dist: Float[Array, "K H W"]  # geodesic distance (m) from each object; inf unreachable
    heading: Float[Array, "K H W"]  # theta_opt(X, j); NaN where undefined
    inv_dist: Float[Array, "K H W"]  # 1 / (dist + eps_d); 0 where unreachable
    label: Int[Array, "H W"]  # connected component of each free cell; -1 blocked
    snap: Int[Array, "H W"]  # flat index of the free cell a position snaps to; -1 none


class Observation(NamedTuple):
    """What the robot observed of the person (and where it is itself)."""

    cell: Int[Array, "2"]  # person (row, col)
    theta: Float[Array, ""]  # torso heading, rad, index frame (SPEC 1)
    speed: Float[Array, ""]  # m/s
    last_object: Int[Array, ""]  # index of the last object used; -1 unknown
    last_class: Int[Array, ""]  # class of the last object if only that is known; -1
    robot_cell: Int[Array, "2"]  # robot (row, col); (-1, -1) if not given
    prev_object: Int[Array, ""] | None = None  # the object used before the last one (-1 unknown); None: not observed
    clock: Float[Array, ""] | None = None  # time of day, s since midnight (NaN unknown); None: not observed


#: ``Plan.status`` codes: why a plan is invalid (the first reason that applies).
VALID, PERSON_NOT_SNAPPED, ROBOT_NOT_SNAPPED, NOTHING_REACHABLE = 0, 1, 2, 3


class Plan(NamedTuple):
    """The planner's answer for one observation."""

    valid: Bool[Array, ""]  # False: invalid observation; belief, w, utility 0 and target -1
    belief: Float[Array, "N K"]  # bel^1 .. bel^n_max
    w: Float[Array, " N"]  # w(1) .. w(n_max)
    target: Int[Array, "2"]  # (row, col) where the robot goes
    utility_max: Float[Array, ""]  # U at the target (0 if no help is expected)
    status: Int[Array, ""]  # VALID, or why not: PERSON_NOT_SNAPPED, ROBOT_NOT_SNAPPED, NOTHING_REACHABLE


# --------------------------------------------------------------------------- builders


def default_model() -> Model:
    """Uniform interaction model and the paper's help flags."""
    return Model(jnp.asarray(uniform_interaction(), jnp.float32), jnp.asarray(default_help()))


def make_model(interaction=None, help=None, next=None) -> Model:
    """A ``Model``: ``I`` (default uniform), help flags per class (default SPEC 3's)
    and, optionally, a ``NextObject`` (``core.next_object``)."""
    i = uniform_interaction() if interaction is None else np.asarray(interaction)
    h = default_help() if help is None else np.asarray(help, bool)
    if i.shape != (NUM_CLASSES, NUM_CLASSES) or h.shape != (NUM_CLASSES,):
        raise ValueError("make_model: interaction must be 17x17 and help [17]")
    return Model(jnp.asarray(i, jnp.float32), jnp.asarray(h), next)


def make_scene(free, resolution, obj_cell, obj_class, obj_valid=None, obj_help=None) -> Scene:
    """A ``Scene`` from host or device arrays; ``obj_valid`` defaults to all objects,
    ``obj_help`` to the class flags (-1)."""
    free = jnp.asarray(free, bool)
    obj_cell = jnp.asarray(obj_cell, jnp.int32).reshape(-1, 2)
    obj_class = jnp.asarray(obj_class, jnp.int32).reshape(-1)
    if obj_valid is None:
        obj_valid = jnp.ones(obj_class.shape, bool)
    if obj_help is None:
        obj_help = jnp.full(obj_class.shape, -1, jnp.int32)
    return Scene(
        free,
        jnp.asarray(resolution, jnp.float32),
        obj_cell,
        obj_class,
        jnp.asarray(obj_valid, bool),
        jnp.asarray(obj_help, jnp.int32).reshape(-1),
    )


def object_help(scene: Scene, model: Model) -> Bool[Array, " K"]:
    """``h`` of each valid object: its own flag where the scene gives one, else its
    class's in ``model.help``."""
    by_class = model.help[jnp.clip(scene.obj_class, 0, NUM_CLASSES - 1)]
    return jnp.where(scene.obj_help >= 0, scene.obj_help > 0, by_class) & scene.obj_valid


def make_observation(
    cell, theta, speed, last_object=-1, last_class=-1, robot_cell=None, prev_object=None, clock=None
) -> Observation:
    """An ``Observation`` from host or device values; ``prev_object`` and ``clock``
    (the context of a ``NextObject`` model) stay ``None`` unless given."""
    rc = (-1, -1) if robot_cell is None else robot_cell
    return Observation(
        jnp.asarray(cell, jnp.int32),
        jnp.asarray(theta, jnp.float32),
        jnp.asarray(speed, jnp.float32),
        jnp.asarray(last_object, jnp.int32),
        jnp.asarray(last_class, jnp.int32),
        jnp.asarray(rc, jnp.int32),
        None if prev_object is None else jnp.asarray(prev_object, jnp.int32),
        None if clock is None else jnp.asarray(clock, jnp.float32),
    )


def static_sizes(config: FieldConfig, resolutions, shape: tuple[int, int] | None = None) -> dict:
    """Static bounds for ``prepare`` from host-side resolutions (one or many) and the
    largest lookahead and snap radius of ``config`` (scalars or arrays).

    With ``shape`` (the grid's ``H, W``) the bounds are also capped by what a grid of
    that shape can use, which changes no result: the lookahead walk reaches its source
    within ``H * W`` steps, and a snapped cell lies within ``max(H, W) - 1`` rows and
    columns. So any lookahead or snap radius costs at most that much."""
    r_min = float(np.min(np.asarray(resolutions, np.float64)))
    look = float(np.max(np.asarray(config.lookahead, np.float64)))
    radius = float(np.max(np.asarray(config.snap_radius, np.float64)))
    if not (math.isfinite(r_min) and r_min > 0):
        raise ValueError(f"static_sizes: resolutions must be finite and > 0, got {r_min}")
    if not (math.isfinite(radius) and radius >= 0):
        raise ValueError(f"static_sizes: snap_radius must be finite and >= 0, got {radius}")
    snap_cap = float(2**15) if shape is None else float(max(int(shape[0]), int(shape[1])) - 1)
    return {
        "max_steps": geodesic.max_lookahead_steps(look, r_min, shape),
        "snap_cells": max(0, int(math.floor(min(radius / r_min + 1e-9, snap_cap)))),
    }


# --------------------------------------------------------------------------- fields


def snap_index(
    free: Bool[Array, "H W"], resolution: Float[Array, ""] | float, radius: Float[Array, ""] | float, *, snap_cells: int
) -> Int[Array, "H W"]:
    """For every cell, the flat index of the nearest free cell within ``radius`` metres
    (Euclidean; ties by row-major order; a free cell maps to itself); -1 if none.
    Offsets are searched within ``snap_cells`` rows and columns (static).

    Separable, in ``O(snap_cells * H * W)``: first the nearest free column of every
    row seen from each column (two cumulative scans; ties to the left, i.e. row-major),
    then for every cell the best of the ``2 * snap_cells + 1`` rows around it, taken
    in increasing row order and replaced only by a strictly nearer one, so that ties
    go to the earlier row: the first nearest cell in row-major order."""
    h, w = free.shape
    s = max(0, min(int(snap_cells), max(h, w) - 1))  # farther offsets lie off the grid
    big = jnp.int32(1 << 30)  # "none": above any squared offset on a 4096-cell grid
    cols = jnp.broadcast_to(jnp.arange(w, dtype=jnp.int32)[None, :], (h, w))
    left = jax.lax.cummax(jnp.where(free, cols, -1), axis=1)  # nearest free column <= c
    right = jax.lax.cummin(jnp.where(free, cols, 2 * w), axis=1, reverse=True)  # nearest free column >= c
    take_left = (left >= 0) & ((right >= w) | (cols - left <= right - cols))
    near = jnp.where(take_left, left, right)  # [H, W] nearest free column of the row (any, if the row has one)
    dc2 = (near - cols) ** 2
    row_d2 = jnp.where((near < w) & (near >= 0) & (dc2 <= s * s), dc2, big)
    row_d2 = jnp.pad(row_d2, ((s, s), (0, 0)), constant_values=big)
    near = jnp.pad(near, ((s, s), (0, 0)))
    rows = jnp.arange(h, dtype=jnp.int32)[:, None]

    def best_of_row(k, carry):  # source row r + (k - s) for every target row r
        best_d2, best_idx = carry
        dr = k - s
        d2 = jax.lax.dynamic_slice_in_dim(row_d2, k, h, axis=0) + dr * dr
        col = jax.lax.dynamic_slice_in_dim(near, k, h, axis=0)
        better = d2 < best_d2
        return jnp.where(better, d2, best_d2), jnp.where(better, (rows + dr) * w + col, best_idx)

    init = (jnp.full((h, w), big, jnp.int32), jnp.full((h, w), -1, jnp.int32))
    n = 2 * s + 1
    best_d2, best_idx = jax.lax.fori_loop(0, n, best_of_row, init, unroll=min(n, 9))
    r2 = (jnp.asarray(radius, jnp.float32) / resolution) ** 2 + 1e-6
    return jnp.where((best_d2 < big) & (best_d2.astype(jnp.float32) <= r2), best_idx, -1)


def _fill_sizes(args: tuple, kwargs: dict) -> tuple[tuple, dict]:
    """``prepare``'s static sizes, where a plain call leaves them out, from its
    concrete scene and settings (``static_sizes``)."""
    if kwargs.get("max_steps") is not None and kwargs.get("snap_cells") is not None:
        return args, kwargs
    scene = args[0] if args else kwargs["scene"]
    config = args[1] if len(args) > 1 else kwargs.get("config", FieldConfig())
    sizes = static_sizes(config, np.asarray(scene.resolution), np.shape(scene.free)[-2:])
    return args, {**kwargs, **{k: v for k, v in sizes.items() if kwargs.get(k) is None}}


@entry_point(static_argnames=("max_steps", "snap_cells", "how"), fill=_fill_sizes)
def prepare(
    scene: Scene,
    config: FieldConfig = FieldConfig(),
    *,
    max_steps: int | None = None,
    snap_cells: int | None = None,
    how: geodesic.Relaxation = geodesic.DEFAULT_RELAXATION,
) -> Fields:
    """All per-scene fields. ``max_steps`` and ``snap_cells`` (static) come from
    ``static_sizes``; a plain call may leave them out (they are then derived from the
    concrete scene and ``config``), a call under ``jit``/``vmap``/``grad`` must give
    them. ``how`` (static) says how the distance transform runs."""
    if max_steps is None or snap_cells is None:
        raise ValueError(
            "prepare: under jit/vmap/grad pass max_steps and snap_cells (static), "
            "e.g. **static_sizes(config, resolution, free.shape)"
        )
    sources = jnp.where(scene.obj_valid[:, None], scene.obj_cell, -1)
    cells, _ = geodesic.distance_cells(scene.free, sources, how=how)
    dist = cells * scene.resolution
    heading = geodesic.heading_field(dist, scene.free, scene.resolution, config.lookahead, max_steps=max_steps)
    eps_d = scene.resolution if config.eps_d is None else jnp.asarray(config.eps_d, jnp.float32)
    inv = inverse_distance(dist, eps_d)
    label = grid.components(scene.free)
    snap = snap_index(scene.free, scene.resolution, config.snap_radius, snap_cells=snap_cells)
    return Fields(dist, heading, inv, label, snap)


# --------------------------------------------------------------------------- planner


def snap_cell(fields: Fields, cell: Int[Array, "2"]) -> tuple[Int[Array, "2"], Bool[Array, ""]]:
    """The free cell a position snaps to (SPEC 5, ``Fields.snap``), and whether it snaps."""
    h, w = fields.snap.shape
    inside = (cell[0] >= 0) & (cell[0] < h) & (cell[1] >= 0) & (cell[1] < w)
    idx = fields.snap[jnp.clip(cell[0], 0, h - 1), jnp.clip(cell[1], 0, w - 1)]
    ok = inside & (idx >= 0)
    idx = jnp.maximum(idx, 0)
    return jnp.stack([idx // w, idx % w]).astype(jnp.int32), ok


class Weighed(NamedTuple):
    """The planner's stages up to the object weights, for one observation (shared by
    ``plan`` and the relaxed ``relaxed.soft_plan``)."""

    person_ok: Bool[Array, ""]  # the person's position snapped to a free cell
    robot: Int[Array, "2"]  # the robot's (snapped) cell; the person's if not given
    robot_ok: Bool[Array, ""]  # the robot's position snapped (True if not given)
    reach: Bool[Array, " K"]  # objects reachable from the person
    belief: Float[Array, "N K"]  # bel^1 .. bel^n_max
    w: Float[Array, " N"]  # w(1) .. w(n_max)
    a: Float[Array, " K"]  # object weights: U(X) = sum_j a_j / (d_j(X) + eps_d)


def weigh(
    params: Params,
    scene: Scene,
    fields: Fields,
    model: Model,
    obs: Observation,
    n_max: int,
    temps: Temperatures | None = None,
) -> Weighed:
    """Snapping (SPEC 5), the belief over the next ``n_max`` objects (SPEC 6-7),
    ``w(n)`` (SPEC 8) and the object weights of the utility (SPEC 9). ``temps``:
    ``None`` for the exact rules, ``Temperatures`` for SPEC 12's relaxed likelihood
    and significance test."""
    person, person_ok = snap_cell(fields, obs.cell)
    has_robot = obs.robot_cell[0] >= 0
    robot_snapped, robot_ok = snap_cell(fields, obs.robot_cell)
    robot = jnp.where(has_robot, robot_snapped, person)
    robot_ok = robot_ok | ~has_robot

    d_h = fields.dist[:, person[0], person[1]]
    theta_opt = fields.heading[:, person[0], person[1]]
    reach = scene.obj_valid & jnp.isfinite(d_h) & person_ok
    obj_help = object_help(scene, model)
    log_lik = log_likelihood(params, d_h, theta_opt, obs.theta, obs.speed, reach, temps)
    if model.next is None:  # SPEC 4's class-level T
        transition = transition_operator(model.interaction, scene.obj_class, scene.obj_valid, reach)
        pri = prior(transition, model.interaction, scene.obj_class, scene.obj_valid, reach, obs.last_object, obs.last_class)
    else:  # the object-level model (docs/model.md section 13)
        transition, pri = transition_and_prior(
            model.next, model.interaction, scene.obj_class, scene.obj_valid, reach,
            obs.last_object, obs.last_class, obs.prev_object, obs.clock, prior,
        )
    bel = belief_sequence(first_belief_log(log_lik, pri, reach), transition, n_max)
    w = help_weights(bel, reach, obj_help, params.sig_k, None if temps is None else temps.tau_w)
    return Weighed(person_ok, robot, robot_ok, reach, bel, w, object_weights(bel, w, obj_help))


def decide(
    scene: Scene,
    fields: Fields,
    weighed: Weighed,
    candidates: Candidates | None = None,
    with_map: bool = True,
) -> tuple[Plan, Float[Array, "H W"] | None]:
    """The target from the object weights (SPEC 9): the utility's maximum over the
    cells of the robot's component (over ``candidates`` only, when given: the same
    answer), the plan's status, and the utility map over those cells (0 elsewhere)
    when ``with_map`` (static), else ``None``."""
    person_ok, robot, robot_ok, reach, bel, w, a = weighed
    if candidates is None or with_map:
        u = utility_map(a, fields.inv_dist)
        in_reach = scene.free & (fields.label == fields.label[robot[0], robot[1]])
    if candidates is None:
        target, umax = select_target(u, in_reach, robot)
    else:
        target, umax = select_candidate(a, candidates, fields.label, robot)

    status = jnp.where(
        ~person_ok,
        PERSON_NOT_SNAPPED,
        jnp.where(~robot_ok, ROBOT_NOT_SNAPPED, jnp.where(reach.any(), VALID, NOTHING_REACHABLE)),
    ).astype(jnp.int32)
    valid = status == VALID
    out = Plan(
        valid,
        jnp.where(valid, bel, 0.0),
        jnp.where(valid, w, 0.0),
        jnp.where(valid, target, -1),
        jnp.where(valid, umax, 0.0),
        status,
    )
    if not with_map:
        return out, None
    return out, jnp.where(valid & in_reach, u, 0.0)


def _plan(
    params: Params,
    scene: Scene,
    fields: Fields,
    model: Model,
    obs: Observation,
    n_max: int,
    candidates: Candidates | None = None,
    with_map: bool = True,
):
    return decide(scene, fields, weigh(params, scene, fields, model, obs, n_max), candidates, with_map)


@entry_point(static_argnames=("n_max",))
def plan(
    params: Params,
    scene: Scene,
    fields: Fields,
    model: Model,
    obs: Observation,
    n_max: int = N_MAX,
    candidates: Candidates | None = None,
) -> Plan:
    """Plan for one observation (pure; jit and vmap it as you need: a plain call runs
    one compiled program per shape and ``n_max``, see ``entry.entry_point``).

    ``candidates`` (from ``jaxplace.core.candidates.prune``) restricts the utility to the
    cells that can be the target: the same answer, much faster on a shared map.
    """
    return _plan(params, scene, fields, model, obs, n_max, candidates, with_map=False)[0]


@entry_point(static_argnames=("n_max",))
def plan_with_utility(
    params: Params, scene: Scene, fields: Fields, model: Model, obs: Observation, n_max: int = N_MAX
) -> tuple[Plan, Float[Array, "H W"]]:
    """``plan`` plus the utility map over the candidate cells (0 elsewhere)."""
    return _plan(params, scene, fields, model, obs, n_max)


_plan_batch = jax.vmap(plan.plain, in_axes=(0, 0, 0, 0, 0, None, 0))
_plan_states = jax.vmap(plan.plain, in_axes=(None, None, None, None, 0, None, None))


@entry_point(static_argnames=("n_max",))
def plan_batch(
    params: Params,
    scene: Scene,
    fields: Fields,
    model: Model,
    obs: Observation,
    n_max: int = N_MAX,
    candidates: Candidates | None = None,
) -> Plan:
    """Many scenarios at once, each with its own map, objects, model, parameters and
    observation (every argument has a leading batch axis; see
    ``environment.stack_scenes`` for maps of different sizes)."""
    return _plan_batch(params, scene, fields, model, obs, n_max, candidates)


@entry_point(static_argnames=("n_max",))
def plan_states(
    params: Params,
    scene: Scene,
    fields: Fields,
    model: Model,
    obs: Observation,
    n_max: int = N_MAX,
    candidates: Candidates | None = None,
) -> Plan:
    """Many observations (leading batch axis on ``obs``) in one shared scene. Pass
    ``candidates`` (``jaxplace.prune``) for the fast path: same targets."""
    return _plan_states(params, scene, fields, model, obs, n_max, candidates)
