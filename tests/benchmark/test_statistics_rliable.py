"""Our statistics against rliable's own (the optional extra ``stats``; ``make venv`` installs it,
so CI runs this): the same definitions give the same numbers.

Only ``rliable.metrics``: its ``library`` (the bootstrap) imports ``arch``, whose releases that
rliable admits (``arch<8``) fail to import with pandas 3 here; our intervals use numpy/scipy.
"""

from __future__ import annotations

import numpy as np
import pytest
from rliable import metrics

from needle_gym.benchmark.statistics import (
    interquartile_mean,
    mean_probability_of_improvement,
    pooled_interquartile_mean,
)

RNG = np.random.default_rng(11)
X = RNG.uniform(0.2, 1.0, size=(40, 3))  # runs x tasks (scenarios)
Y = RNG.uniform(0.0, 0.9, size=(40, 3))


def test_iqm_is_rliables():
    assert interquartile_mean(X.ravel()) == pytest.approx(metrics.aggregate_iqm(X))
    per = {str(t): (X[:, t],) for t in range(3)}
    assert pooled_interquartile_mean(per) == pytest.approx(metrics.aggregate_iqm(X))


def test_probability_of_improvement_is_rliables():
    per = {str(t): (X[:, t], Y[:, t]) for t in range(3)}
    assert mean_probability_of_improvement(per) == pytest.approx(
        metrics.probability_of_improvement(X, Y))
