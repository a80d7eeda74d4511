"""Black-box tuning (``jaxplace tune --method random|cmaes``): the batched exact closed
loop of a population, the searches, and the command.

* A candidate's metrics in a population are those of the exact closed loop of its
  setting alone (``tune.exact_metrics``), to the bit, and its objective is
  ``mean_metrics``'s; a second population of the same size compiles nothing.
* Random search and CMA-ES give the same candidates, scores and result from the same
  seed, and other ones from another seed, in the eight and the full space.
* CMA-ES through the exact closed loop compiles its population's program once; the
  score it selected the returned setting by is that setting's exact validation
  objective; its history and record say what it did.
* A bad ``--method`` combination is refused in one line, exit 2, nothing written.

The closed-loop cases run on the small world and protocol of ``tests/fixtures.py``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.cli import main
from jaxplace.core.next_object import NextObject
from jaxplace.core.planner import default_model
from jaxplace.evaluation import tune
from jaxplace.evaluation.tune import population
from tests.fixtures import PROTO, flat_env, random_trajectories

TRAVEL = 0.01


def _values(rng, n):
    z = tune.encode_array(tune.random_population(rng, n))
    return tune.decode({k: jnp.asarray(v) for k, v in z.items()})


def _split(trajectories, rows):
    return tune.Split("x", (), (), tune.subset(trajectories, rows), "")


@pytest.fixture(scope="module")
def data(world):
    """A tuning run's data on the corridor and the flat: one trajectory of each home
    trains, another validates."""
    from types import SimpleNamespace

    from jaxplace.sim.dynamics import KINEMATIC

    trajs = random_trajectories(seed=1, n_per_env=2)  # rows 0, 1: the corridor; 2, 3: the flat
    setup = SimpleNamespace(protocol=PROTO, world=world, model=default_model(), envs=[flat_env()])
    return SimpleNamespace(
        setup=setup, train=_split(trajs, [0, 2]), validation=_split(trajs, [1, 3]), dynamics=KINEMATIC
    )


def test_population_scores_are_the_exact_closed_loop_of_each_setting(data):
    """Two candidates with their own residuals at once, against each alone through
    ``exact_metrics``; a second population of the same size compiles no new program."""
    rng = np.random.default_rng(3)
    su, trajs = data.setup, data.train.trajectories
    values = _values(rng, 2)
    k = int(su.world.obj_class.shape[-1])
    residual = rng.normal(0.0, 1.0, (2, k, k)).astype(np.float32)
    m = population.population_metrics(values, PROTO, su.world, su.model, trajs, 5, residual=residual)
    objective = population.exact_objective(m, TRAVEL)
    for i in range(2):
        one = tune.host_values({key: v[i] for key, v in values.items()})
        model = su.model._replace(next=NextObject(jnp.asarray(residual[i])))
        r = tune.exact_metrics(one, PROTO, su.world, model, trajs, 5)
        for f in r.metrics._fields:
            np.testing.assert_array_equal(getattr(m, f)[i], getattr(r.metrics, f), err_msg=f)
        means = tune.mean_metrics(r)
        assert objective[i] == means["time_to_assist_s"] + TRAVEL * means["distance_travelled_m"]
    compiled = population.simulate_population._cache_size()
    population.population_metrics(_values(rng, 2), PROTO, su.world, su.model, trajs, 5, residual=residual)
    assert population.simulate_population._cache_size() == compiled


def test_cmaes_selects_on_validation_by_the_exact_objective_compiling_once(data):
    """Separable CMA-ES of the full space (the eight and a residual) through the exact
    closed loop: every generation after the first compiles nothing; the setting
    returned is the one of lowest validation score, and that score is the exact
    validation objective of the setting; the same seed gives the same search."""
    from jaxplace.evaluation.tune.run import search_method

    su = data.setup
    k = int(su.world.obj_class.shape[-1])
    counted = NextObject(jnp.full((k, k), 0.3, jnp.float32))
    models = {"none": None, "counted": counted, "decision": counted}  # as run.next_models gives them
    settings = tune.SearchSettings(population=2, evaluations=2 + 3 * 6)
    config = tune.TuneConfig(trajectories="real", next="decision", method="cmaes", seed=3, search=settings)
    compiled = []
    progress = lambda g, train, val: compiled.append(population.simulate_population._cache_size())  # noqa: E731
    found = search_method(config, data, models, progress)
    assert found.history.generation == [0, 1, 2, 3] and found.evaluations == 20
    assert compiled[1] == compiled[2] == compiled[3]
    assert found.algorithm.startswith("evosax Sep_CMA_ES")
    best = found.history.validation[found.fit.best_step]
    assert best == min(found.history.validation)
    values = tune.host_values(tune.decode({key: v for key, v in found.fit.best.items() if key != "residual"}))
    model = su.model._replace(next=NextObject(found.fit.best["residual"]))
    means = tune.mean_metrics(tune.exact_metrics(values, PROTO, su.world, model, data.validation.trajectories, 3))
    assert best == means["time_to_assist_s"] + config.surrogate.travel_weight * means["distance_travelled_m"]
    again = search_method(config, data, models)
    assert again.history._replace(seconds=None) == found.history._replace(seconds=None)
    assert all(np.array_equal(np.asarray(again.fit.best[key]), np.asarray(v)) for key, v in found.fit.best.items())
    rows = tune.search_csv(found.history).splitlines()
    assert rows[0] == "generation,evaluations,train_best,train_mean,validation" and rows[1].startswith("0,2,,,")
    rec = tune.search_record(config, found)
    assert (rec["method"], rec["population"], rec["seed"], rec["generations"]) == ("cmaes", 2, 3, 3)
    assert rec["dimensions"] == 8 + k * k and rec["best_validation_objective"] == best
    assert rec["budget"] == {"trajectory_evaluations": 20, "seconds": None}


def _quadratic(target):
    """A stub exact objective: squared distance of the coordinates to ``target``."""

    def score(z, split):
        x = np.stack([np.asarray(z[k], np.float64) for k in tune.TUNED], axis=1)
        f = ((x - target) ** 2).sum(axis=1)
        if "residual" in z:
            f = f + (np.asarray(z["residual"], np.float64) ** 2).sum(axis=(1, 2))
        return f + (0.1 if split == "validation" else 0.0)

    return score


@pytest.mark.parametrize("method", ["random", "cmaes"])
@pytest.mark.parametrize("full", [False, True])
def test_searches_are_reproducible_from_their_seed(method, full):
    z0 = tune.encode(tune.default_values(0.25))
    base = np.full((4, 4), 0.5, np.float32) if full else None
    space = tune.space_of(z0, base, 0.25)
    settings = tune.SearchSettings(population=6, evaluations=6 * 10 * 5 + 3 * 6, seconds=None)
    target = np.linspace(-1.0, 1.0, len(tune.TUNED))
    runs = [tune.search(method, _quadratic(target), space, (10, 3), settings, seed) for seed in (4, 4, 5)]
    a, b, c = runs
    same = lambda h: h._replace(seconds=None)  # noqa: E731  (everything but the wall time)
    assert same(a.history) == same(b.history) and a.fit.best_step == b.fit.best_step
    for key in a.fit.best:
        np.testing.assert_array_equal(np.asarray(a.fit.best[key]), np.asarray(b.fit.best[key]))
    assert a.history.train_best != c.history.train_best
    assert a.history.generation == list(range(6)) and a.evaluations == a.history.evaluations[-1] <= settings.evaluations
    assert a.fit.best.keys() == set(tune.TUNED) | ({"residual"} if full else set())
    best = a.history.validation[a.fit.best_step]
    assert best == min(a.history.validation)  # selected on validation
    assert best == pytest.approx(_quadratic(target)({k: v[None] for k, v in a.fit.best.items()}, "validation")[0])
    if method == "cmaes":  # CMA-ES moves towards the minimum
        assert a.history.train_mean[-1] < a.history.train_mean[1]


BAD_METHOD = {
    "an unknown method": (["--method", "annealing"], "--method"),
    "a search cannot resume": (["--method", "random", "--resume"], "--resume"),
    "a search of --next best": (["--trajectories", "real", "--method", "cmaes", "--next", "best"], "--next"),
    "a search of the prediction objective": (["--method", "random", "--objective", "prediction"], "--objective"),
    "a population for the gradient": (["--population", "4"], "--population"),
    "a budget for the gradient": (["--budget-seconds", "60"], "--budget-seconds"),
    "a step size for random search": (["--method", "random", "--sigma", "0.5"], "--sigma"),
    "a population of one": (["--method", "cmaes", "--population", "1"], "--population"),
}


@pytest.mark.parametrize("case", sorted(BAD_METHOD))
def test_bad_method_combination_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    flags, field = BAD_METHOD[case]
    out = tmp_path / "tuned"
    rc = main(["tune", *flags, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and field in err, err
    assert not out.exists()
