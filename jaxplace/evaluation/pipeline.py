"""The evaluation pipeline: environments, training data and settings in, Table I's
metrics per trajectory and approach out, nothing written (``evaluate``).

Stages, one per line of ``evaluate``: check the environments -> the data
(``inputs.data``: test trajectories, training sequences, the interaction model
``I``) -> the world's tables -> the Q-learning baseline's goal values -> test
trajectories (sampled, or recorded and replayed) -> the closed loop -> summaries
and the record of every setting and seed.

Defaults reproduce the paper's protocol (IV-A): the 8 built-in homes, ``I`` learned
from 128 training sequences of the routine model, 540 test trajectories, the six
approaches of SPEC 11, the settings of ``jaxplace.sim.settings``.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from jaxplace.base import memo
from jaxplace.base.errors import InputError
from jaxplace.evaluation import inputs, provenance
from jaxplace.evaluation.report import PAPER_TABLE1, summarise
from jaxplace.sim.dynamics import KINEMATIC, Dynamics
from jaxplace.sim.settings import Protocol, setting_value

DEFAULT_TRAJECTORIES = 540
#: Named sources of training sequences (``--train``, ``--interaction``).
INTERACTIONS = inputs.INTERACTIONS


class Evaluation(NamedTuple):
    """Everything one evaluation computed (``evaluate``)."""

    summary: dict  # per approach and metric: mean, std, n, t, p
    result: object  # sim.loop.Result, numpy, metrics [N, A]
    trajectories: object  # sim.sampling.Trajectories
    record: dict  # every setting and seed (table1.json)
    env_names: list
    envs: list  # formats.environment.Environment
    world: object  # sim.world.World
    model: object  # planner.Model (I learned from the training sequences)
    protocol: Protocol
    approaches: tuple
    starts: tuple = ()  # per trajectory: when the recorded one began (ISO time) or None


def training_data(source: str | None, seed: int) -> tuple[list[list[str]], str]:
    """Class sequences by name (``INTERACTIONS``) and a description of them."""
    t = inputs.named_training(source or "generated", seed)
    return t.sequences, t.source


class Setup(NamedTuple):
    """Everything an evaluation needs before the closed loop runs (``setup``)."""

    envs: list  # formats.environment.Environment, checked
    labels: list  # where each environment came from
    protocol: Protocol
    world: object  # sim.world.World, with the Q-learning goal values
    tables: list  # sim.world.HostTables per environment
    training: list  # class sequences I and the Q-learning baseline learn from
    training_source: str
    interaction_source: str  # learned: "generated", "mitlab1", "training file", "sequences"; or "given", "matrix file"
    interaction: np.ndarray  # I, float64 [17, 17]
    model: object  # planner.Model
    trajectories: object  # sim.sampling.Trajectories
    trajectory_source: str
    timing_s: dict
    starts: tuple = ()  # per trajectory: when the recorded one began (ISO time) or None
    recorded: dict | None = None  # recorded trajectories: counts of what the replay changed (table1.json)
    interaction_given: str | None = None  # where a given I came from ("given", "matrix file PATH")
    next_model: object = None  # formats.next_model.ModelFile the planner plans with (model.next); None: SPEC's T


#: The world tables and Q-learning baselines of the last few evaluations in this
#: process, by the content of their inputs (``base.memo``): evaluating the same homes
#: again (other trajectories, approaches or parameters) reuses them; ``TABLES.clear()``
#: frees them.
TABLES = memo.Memo(4)


def _world_and_baseline(env_list, protocol: Protocol, training_seqs, seed: int):
    """The world's tables with the Q-learning baseline's goal values, each home's host
    tables, and the seconds the two stages took."""
    import jax

    from jaxplace.sim import qlearning
    from jaxplace.sim.world import all_host_tables, build_world, with_goal_values

    t0 = time.perf_counter()
    world, _ = build_world(env_list, field_config=protocol.fields)
    tables = all_host_tables(world)
    jax.block_until_ready(world)
    t_world = time.perf_counter()
    qms = qlearning.learn_all(env_list, world, training_seqs, seed, protocol.sampling)
    world = with_goal_values(world, [q.values for q in qms], [q.log_prior for q in qms])
    jax.block_until_ready(world)
    return world, tables, (t_world - t0, time.perf_counter() - t_world)


def setup(
    envs=None,
    trajectories=DEFAULT_TRAJECTORIES,
    seed: int = 0,
    *,
    protocol: Protocol | None = None,
    training=None,
    interaction=None,
    next_model=None,
) -> Setup:
    """The stages of an evaluation before the closed loop (arguments as ``evaluate``):
    checked environments, training sequences and ``I``, the world's tables, the
    Q-learning baseline's goal values, the test trajectories."""
    from jaxplace.core.interaction import learn_interaction
    from jaxplace.core.planner import make_model

    t0 = time.perf_counter()
    env_list, labels = inputs.environments(envs)
    protocol = inputs.protocol(None, env_list) if protocol is None else protocol
    data = inputs.data(trajectories, training, interaction, env_list, protocol, seed)
    training_seqs, training_source = data.training.sequences, data.training.source
    if data.interaction is None:
        source, i_matrix = data.training.name, learn_interaction(training_seqs)
    else:
        source = "given" if data.interaction.source == "given" else "matrix file"
        i_matrix = data.interaction.matrix
    model = make_model(i_matrix)
    t_setup = time.perf_counter()
    next_file = inputs.next_model(next_model)
    if next_file is not None:  # checked before the world is built
        inputs.check_next_model(next_file, env_list)
    try:
        (world, tables, t_stages), reused = TABLES.get_or_compute(
            memo.key(env_list, protocol.fields, protocol.sampling, training_seqs, seed),
            lambda: _world_and_baseline(env_list, protocol, training_seqs, seed),
        )
    except ValueError as e:
        raise _as_input_error(e, env_list, labels) from None
    if next_file is not None:  # the object-level model of its home (docs/model.md section 13)
        model = model._replace(next=inputs.next_model_for(next_file, env_list, int(np.asarray(world.obj_class).shape[-1])))
    t_world_s, t_q_s = (0.0, 0.0) if reused else t_stages
    t_q = time.perf_counter()
    try:
        trajs, trajectory_source, starts, recorded = _trajectories(data.trajectories, env_list, tables, seed, protocol)
    except ValueError as e:
        raise _as_input_error(e, env_list, labels) from None
    n_obj = trajs.num_objects
    if np.any(n_obj < 2):
        i = int(np.flatnonzero(n_obj < 2)[0])
        raise InputError(f"trajectory {i} has fewer than 2 objects", file=labels[int(trajs.env[i])], field="objects")
    timing = {
        "setup": round(t_setup - t0, 3),
        "world": round(t_world_s, 3),
        "qlearning": round(t_q_s, 3),
        "trajectories": round(time.perf_counter() - t_q, 3),
        "tables_reused": reused,  # the world and the baseline from an earlier call in this process (TABLES)
    }
    return Setup(
        env_list,
        labels,
        protocol,
        world,
        tables,
        training_seqs,
        training_source,
        source,
        i_matrix,
        model,
        trajs,
        trajectory_source,
        timing,
        starts,
        recorded,
        None if data.interaction is None else data.interaction.source,
        next_file,
    )


def run_loop(
    su: Setup,
    approaches: tuple[str, ...],
    seed: int,
    *,
    dynamics: Dynamics = KINEMATIC,
    chunk: int = 128,
    progress: bool = False,
    devices: int | None = None,
    part: slice | None = None,
):
    """The closed loop over the setup's trajectories (``part``: only those, with the
    noise they have in the whole set), on ``devices`` local devices (default all).
    Returns ``sim.loop.Result`` (numpy)."""
    from jaxplace.sim.driver import simulate, subset

    trajs = su.trajectories if part is None else subset(su.trajectories, part)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=len(trajs.env), desc="simulating", unit="traj", file=sys.stderr)
    try:
        return simulate(
            su.protocol,
            su.world,
            trajs,
            approaches,
            su.model,
            seed=seed,
            dynamics=dynamics,
            chunk=chunk,
            progress=None if bar is None else bar.update,
            devices=devices,
            start=0 if part is None else part.start,
        )
    finally:
        if bar is not None:
            bar.close()


def evaluation(
    su: Setup,
    result,
    approaches: tuple[str, ...],
    seed: int,
    *,
    dynamics: Dynamics = KINEMATIC,
    devices: list[str] | None = None,
    processes: int = 1,
    timing_s: dict | None = None,
) -> Evaluation:
    """Summaries and the record of every setting and seed, from a setup and the
    closed loop's ``result`` over all of its trajectories."""
    from jaxplace.sim import qlearning
    from jaxplace.sim.metrics import METRICS

    reference = "jaxplace" if "jaxplace" in approaches else approaches[0]
    protocol, world, trajs = su.protocol, su.world, su.trajectories
    n_obj = trajs.num_objects
    per = {m: np.asarray(getattr(result.metrics, m)) for m in METRICS}
    summary = summarise(per, approaches, reference)
    record = {
        **provenance.header("jaxplace evaluate", devices),
        "processes": processes,
        "seed": seed,
        "seeds": provenance.seeds(seed, su.training_source, su.trajectory_source),
        "trajectories": int(len(n_obj)),
        "environments": [
            provenance.environment(
                e,
                lab,
                free_area_m2=float(e.free.sum()) * e.resolution**2,
                waypoints=int(np.asarray(world.wp_valid[i]).sum()),
            )
            for i, (e, lab) in enumerate(zip(su.envs, su.labels))
        ],
        "approaches": list(approaches),
        "reference": reference,
        "dynamics": dynamics.name,
        "dynamics_settings": {k: setting_value(protocol, k) for k in dynamics.settings},
        "settings": protocol.to_dict(),
        "settings_by_kind": {
            "dynamic": {**protocol.planner._asdict(), **protocol.sim._asdict()},
            "fields": dict(protocol.fields._asdict()),
            "static": protocol.static._asdict(),
            "host": protocol.sampling._asdict(),
        },
        "interaction": {
            "name": su.interaction_source,
            "learned_from": None
            if su.interaction_source in ("given", "matrix file")
            else f"{len(su.training)} sequences: {su.training_source}",
            "given": su.interaction_given,
            "alpha": 1.0,
            "matrix": np.round(su.interaction, 6).tolist(),
        },
        "qlearning": {
            "kappa": qlearning.KAPPA,
            "smooth": qlearning.SMOOTH,
            "beta": protocol.sim.q_beta,
            "floor": qlearning.FLOOR,
            "learned_from": f"{len(su.training)} sequences: {su.training_source}",
        },
        "counts": {
            "calls": int(np.asarray(result.metrics.calls)[:, 0].sum()),
            "trajectories_with_calls": int((np.asarray(result.metrics.calls)[:, 0] > 0).sum()),
            "completed": int(np.asarray(result.completed).sum()),
            "objects_visited": int(n_obj.sum()),
        },
        "timing_s": {**su.timing_s, **(timing_s or {})},
        "results": summary,
        "paper_table1": PAPER_TABLE1,
    }
    if su.recorded is not None:
        record["recorded"] = su.recorded
    if su.next_model is not None:
        from jaxplace.formats.next_model import record as model_record

        record["next_model"] = model_record(su.next_model)
    return Evaluation(
        summary,
        result,
        trajs,
        record,
        [e.name for e in su.envs],
        su.envs,
        world,
        su.model,
        protocol,
        approaches,
        su.starts,
    )


def evaluate(
    envs=None,
    trajectories=DEFAULT_TRAJECTORIES,
    seed: int = 0,
    approaches: tuple[str, ...] | None = None,
    *,
    protocol: Protocol | None = None,
    training=None,
    interaction=None,
    dynamics: Dynamics = KINEMATIC,
    chunk: int = 128,
    progress: bool = False,
    devices: int | None = None,
    next_model=None,
) -> Evaluation:
    """Run the evaluation without writing anything. Raises ``InputError`` for bad input.

    ``envs``: an ``--envs`` spec (folder, names, files; default the 8 built-in
    homes) or a list of ``Environment``s (or of ``(environment, label)`` pairs).
    ``trajectories``: how many to sample; recorded trajectories to replay (a list of
    ``formats.trajectories.Recorded`` on ``envs``, an ``inputs.Recordings``, or the
    path of a trajectory file); or ``"real"``: the MIT activity data, subject 1's second week
    (on the environment named ``mitlab1``). ``training``: the class sequences ``I``
    and the Q-learning baseline learn from, a trajectory file (its objects' classes)
    or a name of ``INTERACTIONS`` (default ``"mitlab1"`` for ``"real"``, else
    ``"generated"``). ``interaction``: a 17x17 ``I`` (or the path of a file holding
    one) to use instead of learning it. ``protocol``: every setting (default
    ``settings.protocol()``). ``inputs.data`` resolves the command line's
    ``--trajectories``/``--train``/``--interaction`` into these arguments.
    ``devices``: local devices the trajectories are sharded over (default all; the
    results do not depend on it). ``next_model``: the next-object model the planner
    plans with (docs/next-object.md): a model file's path, a
    ``formats.next_model.ModelFile`` or a ``NextObject`` (``inputs.next_model``); every
    environment must be its home (its objects, by name and class, in order), and
    ``table1.json`` records it (path and digest) under ``next_model``.
    """
    from jaxplace.base import devices as devices_mod

    t0 = time.perf_counter()
    approaches = inputs.approaches(None) if approaches is None else tuple(approaches)
    su = setup(envs, trajectories, seed, protocol=protocol, training=training, interaction=interaction, next_model=next_model)
    mesh = devices_mod.local_mesh(devices)
    t_sim0 = time.perf_counter()
    result = run_loop(su, approaches, seed, dynamics=dynamics, chunk=chunk, progress=progress, devices=mesh.size)
    t_sim = time.perf_counter()
    timing = {"simulation": round(t_sim - t_sim0, 3), "total": round(t_sim - t0, 3)}
    return evaluation(
        su, result, approaches, seed, dynamics=dynamics, devices=devices_mod.describe(mesh), timing_s=timing
    )


def _trajectories(spec, envs, tables, seed: int, protocol: Protocol):
    """Test trajectories: ``spec`` sampled ones, or recorded ones (``inputs.Recordings``)
    replayed; with their sources, starts and (recorded) the counts of the replay."""
    from jaxplace.sim import sampling

    if isinstance(spec, inputs.Recordings):
        s = protocol.sampling
        recorded, counts = sampling.recorded_dwells(spec.trajectories, s, protocol.static.dt)
        trajs = sampling.replay(recorded, envs, seed, s, protocol.max_time, tables=tables)
        kept = trajs.num_objects
        lengths = np.array([len(r.objects) for r in recorded])
        summary = {
            "source": spec.source,
            "trajectories": len(recorded),
            "record_dwell_min": s.record_dwell_min,
            "record_dwell_max": s.record_dwell_max,
            **counts,
            "trajectories_cut": int((kept < lengths).sum()),
            "objects_cut": int((lengths - kept).sum()),
            "cut_rule": f"at most max_objects = {s.max_objects} objects and max_time - time_margin = "
            f"{protocol.max_time - s.time_margin:g} s (never below 2 objects)",
        }
        starts = tuple(r.start for r in recorded)
        return trajs, f"{spec.source}, replayed with seed {seed} (stream 'test')", starts, summary
    trajs = sampling.make_trajectories(envs, int(spec), seed, protocol.sampling, protocol.max_time, tables=tables)
    return trajs, f"sampling.make_trajectories(seed={seed}) (stream 'test')", (None,) * int(spec), None


def _as_input_error(e: ValueError, envs, labels) -> InputError:
    msg = str(e)
    for env, lab in zip(envs, labels):
        if f"{env.name!r}" in msg:
            return InputError(msg, file=lab, field="objects")
    return InputError(msg)


__all__ = [
    "DEFAULT_TRAJECTORIES",
    "INTERACTIONS",
    "Evaluation",
    "Setup",
    "evaluate",
    "evaluation",
    "run_loop",
    "setup",
    "training_data",
]
