"""The prediction-fitted next-object model (``tune.predict``, ``tune --next predicted``):
on a tiny log the fit raises the training log-likelihood above the counted model's it
starts from, never lowers the validation one it is early-stopped on, and gives the
same floats twice."""

from __future__ import annotations

import numpy as np
import pytest

from jaxplace.core import next_object as no
from jaxplace.core.interaction import learn_interaction
from jaxplace.evaluation.tune.fit import FitSettings
from jaxplace.evaluation.tune.predict import fit_predicted

CLASSES = np.array([0, 3, 3, 4, 10, 15], np.int32)  # bed, two bottles, a cup, a chair, a washbasin
INTERACTION = learn_interaction([["bed", "bottle", "cup", "chair"], ["cup", "bottle", "washbasin", "bed"]], alpha=0.5)
#: A person who always takes the second bottle (2) after the bed and the cup after it,
#: which SPEC's class-level rows (the bottles shared evenly) cannot say.
TRAIN = [[0, 2, 3, 4], [0, 2, 3, 5, 0, 2], [4, 0, 2, 3], [5, 1, 3, 0, 2]]
VALIDATION = [[0, 2, 3, 4, 0, 2, 3], [5, 0, 2]]
SETTINGS = FitSettings(steps=60, learning_rate=0.1, warmup=5, clip=1.0, eval_every=5, patience=4)


@pytest.fixture(scope="module")
def fitted():
    counted = no.count_model(TRAIN, INTERACTION, CLASSES, strength=5.0)
    run = lambda: fit_predicted(  # noqa: E731
        counted, INTERACTION, CLASSES, TRAIN, VALIDATION, penalty=0.01, settings=SETTINGS
    )
    return counted, run(), run()


def test_the_fit_improves_the_training_log_likelihood_from_the_counted_start(fitted):
    counted, p, _ = fitted
    ll = p.log_likelihood
    assert p.events == {"train": 3 + 5 + 3 + 4, "validation": 6 + 2}
    assert ll["train"]["fitted"] > ll["train"]["counted"] + 0.05, ll
    assert ll["validation"]["fitted"] >= ll["validation"]["counted"], ll  # early-stopped on it
    assert p.fit.best_step > 0
    moved = np.asarray(p.model.residual) - np.asarray(counted.residual)
    assert moved[0, 2] > 0 and np.abs(moved).max() > 0.05  # the bed's row towards the bottle it is left for
    assert p.model.second is None and p.model.clock is None  # the counted model's terms, no others


def test_the_fit_is_reproducible(fitted):
    _, a, b = fitted
    np.testing.assert_array_equal(np.asarray(a.model.residual), np.asarray(b.model.residual))
    assert a.log_likelihood == b.log_likelihood and a.fit.history.train == b.fit.history.train
