"""Planning scenarios in batches (``jaxplace plan``): any list of parsed scenarios
(``formats.scenario``) through ``planner.plan``, results in input order.

The fields of each distinct map, resolution, object cells and field settings are
computed once (scenarios that share a map share them); scenarios are planned in
chunks whose memory stays under ``CHUNK_BYTES`` and a quarter of the device's free
memory (``formats.memory.device_free_bytes``), and a map whose fields alone do not
fit that memory is refused before anything is computed. The calls are laid out and
run by the batch runner (``base.batching``: ``memory_chunk`` sizes them, ``chunk_calls``
pads them by repeating a scenario, ``dispatch`` places and runs them); with a mesh,
every batch is padded to a multiple of its device count and sharded along the batch
axis.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import numpy as np

from jaxplace.base import grid
from jaxplace.base.batching import Call, bucketed_size, chunk_calls, dispatch, memory_chunk
from jaxplace.base.devices import replicate
from jaxplace.base.errors import InputError
from jaxplace.base.padding import MAP_BUCKET, OBJECT_BUCKET, round_up
from jaxplace.core.next_object import NextObject, pad
from jaxplace.core.params import PARAM_NAMES, FieldConfig, Params
from jaxplace.core.planner import (
    NOTHING_REACHABLE,
    PERSON_NOT_SNAPPED,
    ROBOT_NOT_SNAPPED,
    Fields,
    Model,
    Observation,
    Plan,
    Scene,
    plan,
    prepare,
    static_sizes,
)
from jaxplace.evaluation import inputs
from jaxplace.formats.environment import Environment, padded_arrays
from jaxplace.formats.memory import device_free_bytes, gib
from jaxplace.formats.next_model import record
from jaxplace.formats.scenario import Scenario, load_scenarios, with_next_model

#: Memory one batch of ``plan_scenarios`` may take (bytes): fields and intermediates.
CHUNK_BYTES = 512 * 1024**2
#: Most scenes prepared, and most scenarios planned, in one compiled call.
MAX_PREPARE_CHUNK, MAX_PLAN_CHUNK = 256, 1024


def _stack_params(scenarios: list[Scenario]) -> Params:
    return Params(*(np.array([getattr(s.params, f) for s in scenarios], np.float32) for f in PARAM_NAMES))


def _stack_config(scenarios: list[Scenario]) -> FieldConfig:
    # eps_d = None means one cell: resolved per scenario so every leaf is a float.
    eps_d = [s.env.resolution if s.config.eps_d is None else s.config.eps_d for s in scenarios]
    return FieldConfig(
        lookahead=np.array([s.config.lookahead for s in scenarios], np.float32),
        snap_radius=np.array([s.config.snap_radius for s in scenarios], np.float32),
        eps_d=np.array(eps_d, np.float32),
    )


def _stack_model(scenarios: list[Scenario]) -> Model:
    return Model(
        np.stack([s.interaction for s in scenarios]).astype(np.float32),
        np.stack([np.asarray(s.help, bool) for s in scenarios]),
    )


def _model_kind(s: Scenario) -> tuple | None:
    """What the shapes of a scenario's next-object model depend on (beyond its padded
    ``K``): ``None`` for none (SPEC's ``T``), else whether it has the second-order term
    and its clock bins. Scenarios of one kind are planned in one compiled call."""
    m = None if s.next_model is None else s.next_model.model
    return None if m is None else (m.second is not None, 0 if m.clock is None else int(np.asarray(m.clock).shape[0]))


def _stack_next(files: list, k: int) -> NextObject:
    """Distinct models, each padded to ``k`` objects, stacked leaf by leaf: ``[M, ...]``."""
    padded = [pad(f.model, k) for f in files]
    return NextObject(*(None if x[0] is None else np.stack([np.asarray(v) for v in x]) for x in zip(*padded)))


def next_models(scenarios: list[Scenario]) -> list:
    """The distinct next-object models the scenarios plan with (``ModelFile``), in order
    of first use; a result's ``next_model`` is an index into this list."""
    out: dict[tuple, object] = {}
    for s in scenarios:
        if s.next_model is not None:
            out.setdefault((s.next_model.source, s.next_model.sha256), s.next_model)
    return list(out.values())


def _stack_observation(scenarios: list[Scenario]) -> Observation:
    return Observation(
        np.array([s.person_cell for s in scenarios], np.int32).reshape(-1, 2),
        np.array([s.theta for s in scenarios], np.float32),
        np.array([s.speed for s in scenarios], np.float32),
        np.array([s.last_object for s in scenarios], np.int32),
        np.array([s.last_class for s in scenarios], np.int32),
        np.array([(-1, -1) if s.robot_cell is None else s.robot_cell for s in scenarios], np.int32).reshape(-1, 2),
    )


def _static_bounds(scenarios: list[Scenario], shape: tuple[int, int]) -> dict:
    """``prepare``'s static bounds covering every scenario (larger bounds change
    nothing), capped by what a grid of ``shape`` can use (``static_sizes``)."""
    sizes = [static_sizes(s.config, [s.env.resolution], shape) for s in scenarios]
    return {k: max(sz[k] for sz in sizes) for k in ("max_steps", "snap_cells")}


@partial(jax.jit, static_argnames=("max_steps", "snap_cells"))
def prepare_batch(scene: Scene, config: FieldConfig, *, max_steps: int, snap_cells: int) -> Fields:
    """``prepare`` vmapped over scenes and their (array-valued) ``FieldConfig``."""
    return jax.vmap(lambda s, c: prepare(s, c, max_steps=max_steps, snap_cells=snap_cells))(scene, config)


@partial(jax.jit, static_argnames=("n_max",))
def _plan_indexed(
    params: Params,
    scenes: Scene,
    fields: Fields,
    obj_class,
    obj_help,
    model: Model,
    obs: Observation,
    which,
    nexts: NextObject | None = None,
    next_which=None,
    *,
    n_max: int,
) -> Plan:
    """``planner.plan`` for a batch of scenarios that share prepared scenes: scenario
    ``b`` uses scene and fields ``which[b]`` with its own object classes and help
    flags (the fields depend on neither), parameters, model and observation, and
    next-object model ``next_which[b]`` of the stacked ``nexts`` (``None``: SPEC's ``T``)."""

    def one(p, i, cls, helps, m, o, j):
        scene = jax.tree.map(lambda x: x[i], scenes)._replace(obj_class=cls, obj_help=helps)
        if nexts is not None:
            m = m._replace(next=jax.tree.map(lambda x: x[j], nexts))
        return plan(p, scene, jax.tree.map(lambda x: x[i], fields), m, o, n_max=n_max)

    j = which if next_which is None else next_which
    return jax.vmap(one)(params, which, obj_class, obj_help, model, obs, j)


def _reason(s: Scenario, status: int) -> str:
    r, c = s.person_cell
    if status == PERSON_NOT_SNAPPED:
        return f"person cell [{r}, {c}] is blocked and no free cell lies within snap_radius {s.config.snap_radius:g} m"
    if status == ROBOT_NOT_SNAPPED:
        rr, rc = s.robot_cell
        return f"robot cell [{rr}, {rc}] is blocked and no free cell lies within snap_radius {s.config.snap_radius:g} m"
    if status == NOTHING_REACHABLE:
        return "no object is reachable from the person's cell"
    return "invalid observation"


def _bucket(env: Environment) -> tuple[int, int, int]:
    """The padded ``(H, W, K)`` an environment is planned at (``padding`` buckets)."""
    h, w = env.shape
    return round_up(h, MAP_BUCKET), round_up(w, MAP_BUCKET), round_up(max(env.num_objects, 1), OBJECT_BUCKET)


def field_bytes(h: int, w: int, k: int) -> int:
    """Bytes of one scene's ``Fields``: three float32 ``[K, H, W]`` fields and two
    int32 ``[H, W]`` maps."""
    return 12 * k * h * w + 8 * h * w


#: Peak memory of preparing one scene, and of planning one scenario, in units of its
#: ``field_bytes`` (the distance transform's state and the heading walk's carry; the
#: gathered fields and the utility map). Measured with ``experiments/plan_large_map.py``
#: (BENCHMARKS.md, section 8).
PREPARE_FACTOR, PLAN_FACTOR = 17, 2


def _field_key(s: Scenario) -> tuple:
    """What a scenario's fields depend on: map, resolution, object cells and field
    settings (not classes, help flags, parameters or the observation)."""
    c = s.config
    eps_d = s.env.resolution if c.eps_d is None else c.eps_d
    f32 = np.float32
    return (
        s.env.shape,
        np.packbits(s.env.free).tobytes(),
        float(f32(s.env.resolution)),
        np.asarray(s.env.obj_cell, np.int32).tobytes(),
        float(f32(c.lookahead)),
        float(f32(c.snap_radius)),
        float(f32(eps_d)),
    )


def _check_memory(scenarios: list[Scenario], shape: tuple[int, int, int], budget: int) -> None:
    """Refuse a map whose fields alone would not fit the device's memory."""
    need = PREPARE_FACTOR * field_bytes(*shape)
    free = device_free_bytes()
    if free is not None and need > free:
        s = scenarios[0]
        h, w, k = shape
        raise InputError(
            f"planning this map needs about {gib(need)} of memory ({k} objects x {h} x {w} cells), "
            f"more than the {gib(free)} available",
            file=s.file,
            scenario=s.index,
            field="map",
        )


def chunk_budget(mesh=None) -> int:
    """Bytes one batch of ``plan_scenarios`` may take: ``CHUNK_BYTES`` or a quarter of
    the free memory of a device of ``mesh``, whichever is less, on each device."""
    devs = list(mesh.devices.flat) if mesh is not None else jax.devices()[:1]
    free = device_free_bytes(devs[0])
    per = CHUNK_BYTES if free is None else max(1, min(CHUNK_BYTES, free // 4))
    return per * len(devs)


def plan_scenarios(
    scenarios: list[Scenario], *, next_model=None, chunk_bytes: int | None = None, mesh=None, progress=None
) -> list[dict]:
    """Plan every scenario; results in input order.

    Each result: ``valid``, ``belief`` (``n_max`` lists of the scenario's own ``K``
    objects), ``w`` (``n_max``), ``target`` ``[row, col]``, ``utility_max``; an invalid
    scenario has ``null`` for these and a ``reason``. ``next_model`` (a model file's
    path, a ``formats.next_model.ModelFile`` or a ``NextObject``: ``inputs.next_model``)
    is planned with by every scenario that carries no ``next_model`` of its own, and
    must be the model of each one's environment (``scenario.with_next_model``). Where
    any scenario plans with a model, every result also has ``next_model``: the index
    of its model in ``next_models(scenarios)`` (``None``: SPEC's ``T``). Scenarios are grouped by padded
    map size; within a group the fields of each distinct map, resolution, object
    cells and field settings are computed once, in chunks of at most
    ``MAX_PREPARE_CHUNK`` scenes, and the scenarios using them are planned in chunks of
    at most ``MAX_PLAN_CHUNK``, each chunk sized to take at most ``chunk_bytes``
    (default ``chunk_budget(mesh)``, from the device's free memory). So memory is flat
    in the number of scenarios that share a map. ``progress(done, total)`` is called
    with the number of scenarios planned after each chunk of a map size whose
    scenarios do not fit one batch. ``InputError`` for a
    map too large for the machine's memory and for a result that is not finite.

    ``mesh`` (``devices.local_mesh``; None: one device): every batch, of scenes and of
    scenarios, is padded to a multiple of its device count and sharded over it along
    the batch axis (the fields a scenario needs are gathered by the compiled program).
    """
    if not scenarios:
        return []
    scenarios = with_next_model(scenarios, inputs.next_model(next_model))
    chunk_bytes = chunk_budget(mesh) if chunk_bytes is None else chunk_bytes
    results: list[dict | None] = [None] * len(scenarios)
    planned = 0  # scenarios planned so far, every group's, for ``progress``

    def report(n: int, show: bool) -> None:
        nonlocal planned
        planned += n
        if show:
            progress(planned, len(scenarios))

    groups: dict[tuple, dict[tuple, list[int]]] = {}
    for i, s in enumerate(scenarios):
        groups.setdefault(_bucket(s.env), {}).setdefault(_field_key(s), []).append(i)
    multiple = 1 if mesh is None else mesh.size
    for shape, by_key in groups.items():
        members = list(by_key.values())  # per distinct fields: its scenarios
        _check_memory([scenarios[m[0]] for m in members], shape, chunk_bytes)
        per = field_bytes(*shape)
        prep_chunk = memory_chunk(chunk_bytes, PREPARE_FACTOR * per, MAX_PREPARE_CHUNK)
        plan_chunk = memory_chunk(chunk_bytes, PLAN_FACTOR * per, MAX_PLAN_CHUNK)
        chunked = len(members) > prep_chunk or sum(map(len, members)) > plan_chunk
        size = bucketed_size(len(members), prep_chunk, multiple)
        for part in chunk_calls(np.arange(len(members)), prep_chunk, size):
            _plan_part(
                scenarios,
                [members[u] for u in part.index],
                part.count,
                shape,
                plan_chunk,
                results,
                mesh,
                partial(report, show=chunked) if progress else None,
            )
    used = next_models(scenarios)
    if used:
        index = {(f.source, f.sha256): i for i, f in enumerate(used)}
        for s, r in zip(scenarios, results):
            r["next_model"] = None if s.next_model is None else index[(s.next_model.source, s.next_model.sha256)]
    return results


def _plan_part(
    scenarios, part: list[list[int]], real: int, shape, plan_chunk: int, results, mesh=None, report=None
) -> None:
    """Prepare the distinct scenes of ``part`` (one list of scenario indices each, the
    first ``real`` of them real, the others padding) in one call and plan all their
    scenarios into ``results``, in calls of at most ``plan_chunk``."""
    h, w, k = shape
    unique = [scenarios[m[0]] for m in part]

    def scene_inputs(call):
        scenes = Scene(*(np.stack(x) for x in zip(*(padded_arrays(s.env, (h, w), k) for s in unique))))
        return scenes, _stack_config(unique)

    def prepare_call(call, batch):  # the scenes as placed on the devices, and their fields
        scenes, config = batch
        return scenes, prepare_batch(scenes, config, **_static_bounds(unique[:real], (h, w)))

    call = Call(np.arange(len(part)), np.arange(len(part)) < real)
    ((_, (scenes, fields)),) = dispatch([call], prepare_call, scene_inputs, mesh=mesh, host=None)
    which = {i: u for u, m in enumerate(part[:real]) for i in m}
    by_program: dict[tuple, list[int]] = {}  # (n_max, kind of next-object model) -> scenarios
    for i in sorted(which):
        by_program.setdefault((scenarios[i].n_max, _model_kind(scenarios[i])), []).append(i)
    for (n_max, kind), idx in by_program.items():
        files = [] if kind is None else next_models([scenarios[i] for i in idx])
        nexts = None if kind is None else _stack_next(files, k)
        if nexts is not None and mesh is not None and mesh.size > 1:
            nexts = replicate(nexts, mesh)
        slot = {(f.source, f.sha256): j for j, f in enumerate(files)}

        def scenario_inputs(call, slot=slot):
            group = [scenarios[i] for i in call.index]
            arrays = [padded_arrays(s.env, (h, w), k) for s in group]
            own = None
            if slot:
                own = np.array([slot[(s.next_model.source, s.next_model.sha256)] for s in group], np.int32)
            return (
                _stack_params(group),
                np.stack([a[3] for a in arrays]),
                np.stack([a[5] for a in arrays]),
                _stack_model(group),
                _stack_observation(group),
                np.array([which[int(i)] for i in call.index], np.int32),
                own,
            )

        def plan_call(call, batch, n_max=n_max, nexts=nexts):
            params, obj_class, obj_help, model, obs, index, own = batch
            return _plan_indexed(
                params, scenes, fields, obj_class, obj_help, model, obs, index, nexts, own, n_max=n_max
            )

        calls = chunk_calls(idx, plan_chunk, bucketed_size(len(idx), plan_chunk, 1 if mesh is None else mesh.size))
        for call, plans in dispatch(calls, plan_call, scenario_inputs, mesh=mesh, host=jax.device_get):
            for row, i in zip(np.flatnonzero(call.real), call.items):
                results[i] = _result(scenarios[i], plans, row)
            if report is not None:
                report(call.count)


def _result(s: Scenario, plans: Plan, row: int) -> dict:
    if not bool(plans.valid[row]):
        return {
            "valid": False,
            "belief": None,
            "w": None,
            "target": None,
            "utility_max": None,
            "reason": _reason(s, int(plans.status[row])),
        }
    k = s.env.num_objects
    belief = np.asarray(plans.belief[row, :, :k], np.float64)
    w = np.asarray(plans.w[row], np.float64)
    umax = float(plans.utility_max[row])
    if not (np.isfinite(belief).all() and np.isfinite(w).all() and math.isfinite(umax)):
        raise InputError(
            "the plan is not finite (NaN or infinite belief, w or utility): the parameters take float32 out of range",
            file=s.file,
            scenario=s.index,
            field="params",
        )
    target = [int(v) for v in plans.target[row]]
    out = {"valid": True, "belief": belief.tolist(), "w": w.tolist(), "target": target, "utility_max": umax}
    note = _cut_off(s, target) if umax == 0.0 else None
    return out if note is None else out | {"note": note}


def _cut_off(s: Scenario, target: list[int]) -> str | None:
    """Why a valid plan helps nowhere, when the robot's part of the free space holds
    no object (a room of its own, a cell walled in): the planner keeps to the robot's
    component (SPEC 9), so the robot stays. None otherwise."""
    comp = grid.component_of(s.env.free, target)
    if any(comp[int(r), int(c)] for r, c in s.env.obj_cell):
        return None
    r, c = target
    return f"no object is reachable from the robot's cell [{r}, {c}]: no cell it can reach helps, so it stays"


def plan_file(path, *, next_model=None, allow_outside: bool = False) -> dict:
    """``{"results": [...]}`` for a scenario file (what ``jaxplace plan`` writes), and
    ``next_models`` (``formats.next_model.record`` of each) where any scenario plans
    with one (``plan_scenarios``'s ``next_model``)."""
    scenarios = with_next_model(load_scenarios(path, allow_outside=allow_outside), inputs.next_model(next_model))
    out = {"results": plan_scenarios(scenarios)}
    used = next_models(scenarios)
    if used:
        out["next_models"] = [record(f) for f in used]
    return out


__all__ = [
    "CHUNK_BYTES",
    "MAX_PLAN_CHUNK",
    "MAX_PREPARE_CHUNK",
    "chunk_budget",
    "field_bytes",
    "next_models",
    "plan_file",
    "plan_scenarios",
    "prepare_batch",
]
