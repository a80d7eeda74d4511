"""Tuning, stage by stage (``tune``), and the exact closed loop that checks a setting
(``exact_metrics``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplace.core.planner import Model
from jaxplace.evaluation.tune import predict, report
from jaxplace.evaluation.tune.config import (
    Split,
    TuneConfig,
    check_config,
    env_splits,
    order_splits,
    week_splits,
)
from jaxplace.evaluation.tune.fit import Fit, FitState, fit
from jaxplace.evaluation.tune.report import TUNED_NAME, summary
from jaxplace.evaluation.tune.space import (
    decode,
    default_values,
    encode,
    host_values,
    protocol_with,
    world_with_eps_d,
)
from jaxplace.sim.driver import simulate
from jaxplace.sim.dynamics import KINEMATIC, Dynamics
from jaxplace.sim.settings import Protocol
from jaxplace.sim.world import World


def exact_metrics(
    values: dict,
    protocol: Protocol,
    world: World,
    model: Model,
    trajectories,
    seed: int,
    approaches: Sequence[str] = ("jaxplace",),
    chunk: int = 128,
    dynamics: Dynamics = KINEMATIC,
):
    """The exact closed loop (``sim.driver.simulate``) with a setting of the tuned
    parameters: a ``Result`` of numpy arrays, metrics ``[N, A]``. ``dynamics``: a
    backend of ``sim.dynamics.BACKENDS``."""
    p = protocol_with(protocol, values)
    w = world_with_eps_d(world, p.fields.eps_d)
    return simulate(p, w, trajectories, tuple(approaches), model, seed=seed, chunk=chunk, dynamics=dynamics)


def mean_metrics(result, a: int = 0) -> dict[str, float]:
    """Table I's means of approach ``a`` (time until assistance over trajectories with calls)."""
    m = result.metrics
    tta = np.asarray(m.time_to_assist_s)[:, a]
    return {
        "time_to_assist_s": float(np.nanmean(tta)) if np.isfinite(tta).any() else float("nan"),
        "distance_to_person_m": float(np.nanmean(np.asarray(m.distance_to_person_m)[:, a])),
        "distance_travelled_m": float(np.mean(np.asarray(m.distance_travelled_m)[:, a])),
        "calls": int(np.asarray(m.calls)[:, a].sum()),
    }


class TuneResult(NamedTuple):
    values: dict  # tuned setting (host floats, TUNED keys)
    defaults: dict
    fit: Fit
    record: dict  # report.json
    table_markdown: str  # the exact Table I on the held-out data
    next_model: dict | None = None  # the fitted next-object model's file (formats.next_model), if any
    search: object = None  # search.Search of a black-box method (--method random|cmaes); None: gradient


def counted_model(config: TuneConfig, data: TuneData, padded: bool = True):
    """The counted next-object model of the training split's trajectories (padded to
    the world's objects, unless ``padded`` is false)."""
    from jaxplace.core.next_object import count_model, pad

    su = data.setup
    nxt = count_model(predict.sequences(data.train.trajectories), su.interaction, su.envs[0].obj_class, strength=config.next_strength)
    return pad(nxt, int(np.asarray(su.world.obj_class).shape[-1])) if padded else nxt


def predicted_model(config: TuneConfig, data: TuneData):
    """The prediction-fitted model (``tune.predict``): the counted model's terms
    fitted on the training split's next objects, early-stopped on the validation
    split's; ``(model padded to the world's objects, Predicted)``."""
    from jaxplace.core.next_object import pad

    su = data.setup
    p = predict.fit_predicted(
        counted_model(config, data, padded=False),
        su.interaction,
        su.envs[0].obj_class,
        predict.sequences(data.train.trajectories),
        predict.sequences(data.validation.trajectories),
        penalty=config.next_penalty,
    )
    return pad(p.model, int(np.asarray(su.world.obj_class).shape[-1])), p


def with_next(values: dict, z: dict, model) -> dict:
    """A decoded setting with the next-object model it plans with: the fitted
    residual in ``z`` (``decision``), else ``model`` (the fixed model of ``counted`` or
    ``predicted``; ``None``: SPEC's ``T``)."""
    from jaxplace.core.next_object import NextObject

    if "residual" in z:
        return {**values, "next": NextObject(z["residual"])}
    return values if model is None else {**values, "next": model}


class TuneData(NamedTuple):
    """The data of a tuning run (``prepare``): the tuning setup and its splits, and
    the held-out setup Table I runs on."""

    setup: object  # pipeline.Setup of the tuning environments
    train: Split
    validation: Split
    test: object  # pipeline.Setup of the held-out data (the tuning setup for 'real')
    dynamics: object  # sim.dynamics.Dynamics of the exact checks
    mesh: object  # the devices the lanes are sharded over


class TuneStreams(NamedTuple):
    """The relaxed planner's inputs of each split (``streams``)."""

    streams: dict  # split name -> surrogate.Streams
    inputs: dict  # split name -> surrogate.Inputs (sharded over the mesh)
    candidates: int  # candidate cells each environment is padded to
    lanes: int  # streams per environment


def prepare(config: TuneConfig, say: Callable[[str], None]) -> TuneData:
    """Check the config, set up the tuning and held-out data, split the tuning data."""
    from jaxplace.base import devices
    from jaxplace.evaluation import inputs, pipeline

    env_list, test_list = check_config(config)
    dynamics = inputs.dynamics(config.dynamics)
    mesh = devices.mesh_for(config.devices)
    seed = int(config.seed)
    real = config.trajectories == "real"
    say("setting up the tuning environments")
    data = dict(training=config.train, interaction=config.interaction)
    su = pipeline.setup(env_list, config.trajectories, seed, **data)
    if real:
        train, val = week_splits(su, seed, config.train_days)
    elif not isinstance(config.trajectories, int) and len(su.envs) == 1:
        train, val = order_splits(su)
    else:
        train, val = env_splits(su)
    if real:
        su_test = su
    else:
        say("setting up the held-out data")
        su_test = pipeline.setup(test_list, config.test_trajectories, seed, **data)
    return TuneData(su, train, val, su_test, dynamics, mesh)


def streams(config: TuneConfig, data: TuneData, say: Callable[[str], None]) -> TuneStreams:
    """What the planner sees along every trajectory of both splits, packed into the
    relaxed planner's inputs (``surrogate.build_streams``, ``surrogate.inputs_of``)."""
    from jaxplace.base import devices
    from jaxplace.evaluation.surrogate import build_streams, candidate_count, inputs_of

    su, mesh = data.setup, data.mesh
    say("simulating the person along every trajectory")
    n_cand = candidate_count(su.world, su.model, range(len(su.envs)))
    lanes = config.lanes or (1 if jax.default_backend() == "cpu" else 16)
    ss = {
        sp.name: build_streams(
            su.protocol,
            su.world,
            su.model,
            sp.trajectories,
            int(config.seed),
            sp.env_index,
            num_candidates=n_cand,
            dims=config.dims,
            lanes=lanes,
            lane_multiple=mesh.size,
        )
        for sp in (data.train, data.validation)
    }
    inp = {k: inputs_of(v, su.model, config.temps, config.surrogate, su.protocol.planner, su.protocol.sim) for k, v in ss.items()}
    if mesh.size > 1:  # data parallel: each device plans its lanes, the mean over lanes is reduced across them
        inp = {
            k: v._replace(data=devices.shard(v.data, mesh), stream=devices.shard(v.stream, mesh))
            for k, v in inp.items()
        }
    return TuneStreams(ss, inp, n_cand, lanes)


def objectives(values: dict, inp: dict, n_max: int) -> dict:
    """Both objectives and the exact planner's belief at each setting of ``values``
    (name -> setting; a setting's ``"next"``, a ``NextObject``, is planned with), on
    each split of ``inp``."""
    from jaxplace.evaluation.surrogate import exact_prediction_jit, objective_jit

    out = {}
    for name, vals in values.items():
        jv = {k: v if k == "next" else jnp.asarray(v, jnp.float32) for k, v in vals.items()}
        out[name] = {}
        for split in ("train", "validation"):
            o = report.objective_record(objective_jit(jv, inp[split], kind="assistance", n_max=n_max))
            nll, top1, top3 = exact_prediction_jit(jv, inp[split], n_max=n_max)
            o["exact_belief"] = {"nll": float(nll), "top1": float(top1), "top3": float(top3)}
            out[name][split] = o
    return out


def exact_checks(
    config: TuneConfig, data: TuneData, defaults: dict, tuned: dict, say: Callable[[str], None], tuned_model: Model | None = None
):
    """The exact closed loop at both settings: means on the validation split, and
    Table I on the held-out data (tuned jaxplace beside every approach at the
    defaults). ``tuned_model``: the model the tuned setting plans with (default the
    setup's). Returns ``(validation means, Table I summary, its approach names)``."""
    su, su_test, seed = data.setup, data.test, int(config.seed)
    say("exact closed loop on the validation split")
    exact_val = {}
    models = {"default": su.model, "tuned": su.model if tuned_model is None else tuned_model}
    for name, vals in (("default", defaults), ("tuned", tuned)):
        r = exact_metrics(
            vals, su.protocol, su.world, models[name], data.validation.trajectories, seed, chunk=config.chunk,
            dynamics=data.dynamics,
        )
        exact_val[name] = mean_metrics(r)
    say("exact closed loop on the held-out data (Table I)")
    approaches = tuple(config.approaches)
    args = (su_test.protocol, su_test.world, su_test.model, su_test.trajectories, seed)
    base_res = exact_metrics(defaults, *args, approaches, config.chunk, data.dynamics)
    tuned_args = (su_test.protocol, su_test.world, models["tuned"], su_test.trajectories, seed)
    tuned_res = exact_metrics(tuned, *tuned_args, ("jaxplace",), config.chunk, data.dynamics)
    merged = jax.tree_util.tree_map(
        lambda a, b: np.concatenate([b, a], axis=1) if np.ndim(a) == 2 else a, base_res, tuned_res
    )
    names = (TUNED_NAME, *approaches)
    return exact_val, summary(merged, names), names


#: The methods ``--next best`` fits, in this order.
BEST_OF = ("none", "counted", "predicted", "decision")


def fit_method(method: str, config: TuneConfig, data: TuneData, st: TuneStreams, model, progress=None, **kw) -> Fit:
    """The fit of the eight parameters with next-object method ``method``: ``none``
    (``model`` None), ``counted`` or ``predicted`` (with ``model`` fixed), ``decision``
    (jointly with the residual, from ``model``, the counted one, and drawn towards
    it). ``kw``: ``fit``'s ``resume`` and ``checkpoint``."""
    from jaxplace.evaluation.surrogate import objective

    n_max, kind = data.setup.protocol.static.n_max, config.objective
    model = None if method == "none" else model
    z0 = encode(default_values(float(data.setup.envs[0].resolution)))
    if method == "decision":
        z0 = {**z0, "residual": model.residual}

    def loss(z, i):
        value = objective(with_next(decode(z), z, model), i, kind=kind, n_max=n_max).loss
        if "residual" in z:  # drawn towards the counted model
            value = value + config.next_penalty * predict.penalty_distance({"residual": z["residual"]}, {"residual": model.residual})
        return value

    return fit(loss, st.inputs["train"], st.inputs["validation"], z0, config.fit, progress, **kw)


def exact_scorer(config: TuneConfig, data: TuneData, models: dict) -> Callable[[dict, str], np.ndarray]:
    """``score(z, split)``: the exact objective (``population.exact_objective``) of a
    batch of candidates ``z`` (each ``TUNED`` key ``[P]``, and ``"residual"`` ``[P, K,
    K]`` in the full space) on the ``"train"`` or ``"validation"`` split, one batched
    exact closed loop (``population.population_metrics``). The model is the setup's,
    with the fixed one of ``--next counted|predicted`` (``models``, as ``next_models``
    gives them) and each candidate's residual for ``--next decision``."""
    from jaxplace.evaluation.tune.population import exact_objective, population_metrics

    su, seed = data.setup, int(config.seed)
    fixed = models.get(config.next) if config.next in ("counted", "predicted") else None
    model = su.model if fixed is None else su.model._replace(next=fixed)
    trajectories = {"train": data.train.trajectories, "validation": data.validation.trajectories}

    def score(z: dict, split: str) -> np.ndarray:
        values = decode({k: z[k] for k in z if k != "residual"})
        m = population_metrics(
            values, su.protocol, su.world, model, trajectories[split], seed, residual=z.get("residual"),
            dynamics=data.dynamics, devices=config.devices,
        )  # fmt: skip
        return exact_objective(m, config.surrogate.travel_weight)

    return score


def search_method(config: TuneConfig, data: TuneData, models: dict, progress=None):
    """A black-box search (``--method random|cmaes``, ``search.search``) of the eight
    parameters, with the residual for ``--next decision`` (the full space), every
    candidate scored by the exact closed loop; returns a ``search.Search``."""
    from jaxplace.evaluation.tune.search import search, space_of

    z0 = encode(default_values(float(data.setup.envs[0].resolution)))
    base = models["decision"].residual if config.next == "decision" else None
    space = space_of(z0, base, config.search.residual_scale)
    sizes = tuple(int(np.asarray(sp.trajectories.env).shape[0]) for sp in (data.train, data.validation))
    score = exact_scorer(config, data, models)
    return search(config.method, score, space, sizes, config.search, int(config.seed), progress)


def choose_method(config: TuneConfig, data: TuneData, fits: dict, models: dict, say) -> tuple[str, dict]:
    """The method whose tuned setting has the lowest exact validation objective (the
    exact closed loop's time until assistance plus ``travel_weight`` times the
    distance travelled, the surrogate's objective made exact), and the record of why.
    ``models``: method -> the model ``fit_method`` was given."""
    su, seed = data.setup, int(config.seed)
    scores = {}
    for method, f in fits.items():
        say(f"exact closed loop on the validation split: --next {method}")
        nxt = with_next({}, f.best, models.get(method)).get("next")
        model = su.model if nxt is None else su.model._replace(next=nxt)
        m = mean_metrics(exact_metrics(
            host_values(decode(f.best)), su.protocol, su.world, model, data.validation.trajectories, seed,
            chunk=config.chunk, dynamics=data.dynamics,
        ))  # fmt: skip
        m["objective"] = m["time_to_assist_s"] + config.surrogate.travel_weight * m["distance_travelled_m"]
        scores[method] = m
    chosen = min(scores, key=lambda k: scores[k]["objective"])
    why = (
        f"lowest exact validation objective (time until assistance + {config.surrogate.travel_weight:g} s/m x "
        f"distance travelled): {scores[chosen]['objective']:.4g}"
    )
    return chosen, {"chosen": chosen, "why": why, "validation": scores}


def next_models(config: TuneConfig, data: TuneData, say) -> tuple[dict, object]:
    """The model each method plans with (method -> ``NextObject`` or ``None``; for
    ``decision`` the counted model it starts from), for the methods ``config.next``
    fits, and the prediction fit (``tune.predict.Predicted``) if one of them is
    ``predicted``, else ``None``."""
    models: dict = {"none": None}
    if config.next == "none":
        return models, None
    models["counted"] = models["decision"] = counted_model(config, data)
    predicted = None
    if config.next in ("predicted", "best"):
        say("fitting the next-object model on the training days' next objects")
        models["predicted"], predicted = predicted_model(config, data)
    return models, predicted


def tune(
    config: TuneConfig = TuneConfig(),
    *,
    progress: Callable[[int, float, float], None] | None = None,
    log: Callable[[str], None] | None = None,
    resume: FitState | None = None,
    checkpoint: Callable[[FitState], None] | None = None,
) -> TuneResult:
    """Tune, check with the exact closed loop, and report (nothing written). Raises
    ``InputError`` for bad input before anything is compiled. ``progress(step, train,
    validation)`` after each optimiser step; ``log(message)`` at each stage;
    ``checkpoint(state)`` after each validation step and ``resume`` (a state it was
    given by a run of the same ``config``) as in ``fit`` (``--next best`` fits four
    times and keeps no checkpoint). ``config.method`` ``random`` or ``cmaes``: a
    black-box search instead of the gradient (``search_method``; no checkpoint),
    ``progress(generation, train, validation)`` after each generation."""
    say = log or (lambda msg: None)
    t0 = time.perf_counter()
    data = prepare(config, say)
    timing = {"setup": round(time.perf_counter() - t0, 3)}
    t1 = time.perf_counter()
    st = streams(config, data, say) if config.method == "gradient" else None  # a search never uses the surrogate
    timing["streams"] = round(time.perf_counter() - t1, 3)
    n_max = data.setup.protocol.static.n_max
    defaults = default_values(float(data.setup.envs[0].resolution))
    models, predicted = next_models(config, data, say)
    timing["next_model"] = round(predicted.fit.seconds, 3) if predicted is not None else 0.0
    if resume is not None:
        say(f"resuming after step {resume.step}")
    found = None  # the black-box search, if one ran
    if config.next == "best":  # each method fitted, the one best on the validation days kept
        fits = {}
        for method in BEST_OF:
            say(f"tuning with --next {method} ({config.objective}, at most {config.fit.steps} steps)")
            fits[method] = fit_method(method, config, data, st, models[method], progress)
        chosen, choice = choose_method(config, data, fits, models, say)
    elif config.method != "gradient":  # a black-box search scored by the exact closed loop
        ss = config.search
        budget = ", ".join(
            x for x in (f"{ss.evaluations:,} trajectory evaluations" if ss.evaluations is not None else "",
                        f"{ss.seconds:g} s" if ss.seconds is not None else "") if x
        )  # fmt: skip
        say(f"searching (--method {config.method}, population {ss.population}, at most {budget})")
        chosen, choice = config.next, None
        found = search_method(config, data, models, progress)
        fits = {chosen: found.fit}
    else:
        say(f"tuning ({config.objective}, at most {config.fit.steps} steps)")
        chosen, choice = config.next, None
        fits = {
            chosen: fit_method(chosen, config, data, st, models[chosen], progress, resume=resume, checkpoint=checkpoint)
        }
    result = fits[chosen]
    tuned = host_values(decode(result.best))
    timing["fit"] = round(sum(f.seconds for f in fits.values()), 3)
    tuned_next = with_next({}, result.best, models[chosen]).get("next")
    tuned_model = None if tuned_next is None else data.setup.model._replace(next=tuned_next)
    objs = None
    if st is not None:  # the surrogate's objectives at both settings
        tuned_vals = tuned if tuned_next is None else {**tuned, "next": tuned_next}
        objs = objectives({"default": defaults, "tuned": tuned_vals}, st.inputs, n_max)
    t2 = time.perf_counter()
    exact_val, table, names = exact_checks(config, data, defaults, tuned, say, tuned_model)
    timing["exact"] = round(time.perf_counter() - t2, 3)
    timing["total"] = round(time.perf_counter() - t0, 3)
    md = report.table(table, names, data.test, int(config.seed))
    rec = report.record(config, data, st, defaults, tuned, result, objs, exact_val, table, names, timing)
    model_file = None
    if tuned_next is not None:
        from jaxplace.formats import next_model

        how = {"method": chosen, "strength": config.next_strength}
        if chosen in ("decision", "predicted"):
            how["penalty"] = config.next_penalty
        if chosen == "predicted":
            how["prediction_fit"] = predict.record(predicted)
        how["training"] = data.train.description
        model_file = next_model.to_json(tuned_next, data.setup.envs[0], how)
        rec["next_model"] = {**how, "file": report.NEXT_MODEL_FILE}
    if choice is not None:
        rec["next_model_choice"] = choice
    if predicted is not None:
        rec["prediction_fit"] = predict.record(predicted)
    rec["method"] = config.method
    if found is not None:
        rec["search"] = report.search_record(config, found)
        gradient_only = ("steps", "learning_rate", "warmup", "clip", "eval_every", "patience")
        rec["fit"] = {k: v for k, v in rec["fit"].items() if k not in gradient_only}
        rec["fit"]["optimizer"] = found.algorithm  # its steps are the search's generations
    return TuneResult(tuned, defaults, result, rec, md, model_file, found)


__all__ = [
    "BEST_OF",
    "choose_method",
    "counted_model",
    "exact_scorer",
    "search_method",
    "fit_method",
    "next_models",
    "predicted_model",
    "with_next",
    "TuneData",
    "TuneResult",
    "TuneStreams",
    "exact_checks",
    "exact_metrics",
    "mean_metrics",
    "objectives",
    "prepare",
    "streams",
    "tune",
]
