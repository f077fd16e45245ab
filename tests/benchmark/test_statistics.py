"""Known-answer tests of needle_gym.benchmark.statistics (Wilson, bootstrap, IQM, PoI, U)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from needle_gym.benchmark.statistics import (
    bootstrap_ci,
    interquartile_mean,
    interquartile_mean_difference,
    mann_whitney_u,
    mean_probability_of_improvement,
    pooled_interquartile_mean,
    probability_of_improvement,
    stratified_bootstrap_ci,
    wilson_interval,
)

Z95 = 1.959963984540054  # the 97.5 % normal quantile


def wilson_by_hand(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson (1927) written out: (p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)."""
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


# --- Wilson -----------------------------------------------------------------------------------


def test_wilson_published_values():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)


@pytest.mark.parametrize("k, n", [(0, 10), (10, 10), (5, 10), (3, 17), (40, 40), (1, 1)])
def test_wilson_matches_formula(k, n):
    low, high = wilson_interval(k, n)
    expected_low, expected_high = wilson_by_hand(k, n)
    assert low == pytest.approx(max(0.0, expected_low), abs=1e-12)
    assert high == pytest.approx(min(1.0, expected_high), abs=1e-12)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_edges_are_exact_and_confidence_widens():
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(10, 10)[1] == 1.0
    low90, high90 = wilson_interval(5, 10, confidence=0.90)
    low99, high99 = wilson_interval(5, 10, confidence=0.99)
    assert low99 < low90 and high90 < high99
    z90 = scipy_stats.norm.ppf(0.95)
    assert (low90, high90) == pytest.approx(wilson_by_hand(5, 10, z90), abs=1e-12)


@pytest.mark.parametrize(
    "k, n, confidence, message",
    [
        (0, 0, 0.95, "n "),
        (1, -3, 0.95, "n "),
        (-1, 10, 0.95, "successes"),
        (11, 10, 0.95, "successes"),
        (2.5, 10, 0.95, "successes"),
        (5, 10, 1.0, "confidence"),
        (5, 10, 0.0, "confidence"),
    ],
)
def test_wilson_bad_input(k, n, confidence, message):
    with pytest.raises(ValueError, match=message):
        wilson_interval(k, n, confidence)


# --- IQM --------------------------------------------------------------------------------------


def test_iqm_known_answers():
    assert interquartile_mean(np.arange(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert interquartile_mean([1, 2, 3, 4, 5, 6, 7, 1000]) == pytest.approx(4.5)  # robust
    assert interquartile_mean([7.0]) == 7.0
    assert interquartile_mean([2.0, 2.0, 2.0, 2.0]) == 2.0


def test_iqm_along_axis():
    rows = np.array([np.arange(1, 9), np.arange(1, 9) * 2.0])
    assert interquartile_mean(rows, axis=1) == pytest.approx([4.5, 9.0])


# --- probability of improvement and Mann-Whitney ----------------------------------------------


def test_probability_of_improvement_known_answers():
    assert probability_of_improvement([4, 5, 6], [1, 2, 3]) == 1.0
    assert probability_of_improvement([1, 2, 3], [4, 5, 6]) == 0.0
    same = [0.3, 1.2, 2.5, 2.5]
    assert probability_of_improvement(same, same) == 0.5
    # one pair of four beaten, one tied: (1 + 0.5) / 4
    assert probability_of_improvement([1, 2], [1, 3]) == pytest.approx(0.375)


def test_probability_of_improvement_is_u_over_nm():
    rng = np.random.default_rng(3)
    x = np.round(rng.normal(0.3, 1.0, 37), 1)  # rounded: ties on purpose
    y = np.round(rng.normal(0.0, 1.0, 23), 1)
    u = scipy_stats.mannwhitneyu(x, y).statistic
    assert probability_of_improvement(x, y) == pytest.approx(u / (x.size * y.size), abs=1e-12)
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == pytest.approx(1)


def test_lower_is_better_by_negation():
    errors_good, errors_bad = [0.4, 0.5, 0.6], [1.0, 2.0, 3.0]
    assert probability_of_improvement(-np.array(errors_good), -np.array(errors_bad)) == 1.0


def test_mann_whitney_u_matches_scipy():
    rng = np.random.default_rng(5)
    x, y = rng.normal(1.0, 1.0, 30), rng.normal(0.0, 1.0, 25)
    expected = scipy_stats.mannwhitneyu(x, y, alternative="two-sided")
    result = mann_whitney_u(x, y)
    assert result["statistic"] == pytest.approx(expected.statistic)
    assert result["p_value"] == pytest.approx(expected.pvalue)
    assert result["probability_of_improvement"] == pytest.approx(probability_of_improvement(x, y))
    assert (result["n_x"], result["n_y"]) == (30, 25)


def test_mann_whitney_u_known_answers():
    # disjoint samples of 3 and 3: U = 9 (or 0); exact two-sided p = 2 / C(6, 3) = 0.1
    assert mann_whitney_u([4, 5, 6], [1, 2, 3])["statistic"] == 9.0
    assert mann_whitney_u([1, 2, 3], [4, 5, 6])["p_value"] == pytest.approx(0.1)
    assert mann_whitney_u([1, 1, 1], [1, 1, 1])["p_value"] == 1.0


# --- bootstrap --------------------------------------------------------------------------------


def test_bootstrap_constant_sample():
    assert bootstrap_ci([2.5] * 20) == (2.5, 2.5)
    assert bootstrap_ci([2.5] * 20, statistic=np.mean) == (2.5, 2.5)


def test_bootstrap_contains_median_and_narrows():
    rng = np.random.default_rng(11)
    widths = []
    for n in (20, 200, 2000):
        sample = rng.normal(1.0, 0.5, n)
        low, high = bootstrap_ci(sample, seed=1)
        assert low <= np.median(sample) <= high
        widths.append(high - low)
    assert widths[0] > widths[1] > widths[2]


def test_bootstrap_seeded():
    sample = np.random.default_rng(0).exponential(1.0, 50)
    assert bootstrap_ci(sample, seed=7) == bootstrap_ci(sample, seed=7)
    assert bootstrap_ci(sample, seed=7) != bootstrap_ci(sample, seed=8)
    from_rng = bootstrap_ci(sample, rng=np.random.default_rng(7))
    assert from_rng == bootstrap_ci(sample, seed=7)


def test_bootstrap_statistic_without_axis_matches_vectorised():
    sample = np.random.default_rng(2).normal(0.0, 1.0, 40)
    vectorised = bootstrap_ci(sample, statistic=np.median, seed=3)
    looped = bootstrap_ci(sample, statistic=lambda v: float(np.median(v)), seed=3)
    assert looped == pytest.approx(vectorised)


@pytest.mark.parametrize(
    "values, kwargs, message",
    [
        ([], {}, "empty"),
        ([1.0, np.nan], {}, "NaN"),
        ([1.0, np.inf], {}, "NaN or infinite"),
        ([[1.0, 2.0]], {}, "1-D"),
        ([1.0, 2.0], {"confidence": 1.5}, "confidence"),
        ([1.0, 2.0], {"n_resamples": 0}, "n_resamples"),
    ],
)
def test_bootstrap_bad_input(values, kwargs, message):
    with pytest.raises(ValueError, match=message):
        bootstrap_ci(values, **kwargs)


def test_other_functions_reject_bad_input():
    with pytest.raises(ValueError, match="empty"):
        interquartile_mean([])
    with pytest.raises(ValueError, match="x is empty"):
        probability_of_improvement([], [1.0])
    with pytest.raises(ValueError, match="y holds 1 NaN"):
        mann_whitney_u([1.0], [np.nan])


# --- stratified bootstrap ---------------------------------------------------------------------


def _two_scenarios(seed: int = 0, n: int = 30) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return {
        "default": (rng.normal(0.6, 0.1, n), rng.normal(0.5, 0.1, n)),
        "moving_target": (rng.normal(0.4, 0.1, n), rng.normal(0.4, 0.1, n + 5)),
    }


def test_stratified_point_estimates():
    strata = _two_scenarios()
    point, low, high = stratified_bootstrap_ci(strata, n_resamples=500)
    expected = np.mean([probability_of_improvement(x, y) for x, y in strata.values()])
    assert point == pytest.approx(expected)
    assert low <= point <= high
    assert mean_probability_of_improvement(strata) == pytest.approx(expected)
    pooled_x = np.concatenate([x for x, _ in strata.values()])
    assert pooled_interquartile_mean(strata) == pytest.approx(scipy_stats.trim_mean(pooled_x, 0.25))
    point, low, high = stratified_bootstrap_ci(
        strata, statistic=pooled_interquartile_mean, n_resamples=500
    )
    assert point == pytest.approx(scipy_stats.trim_mean(pooled_x, 0.25))
    assert low <= point <= high


def test_stratified_disjoint_and_identical():
    disjoint = {"a": ([4.0, 5.0, 6.0], [1.0, 2.0]), "b": ([10.0, 11.0], [0.0, 1.0, 2.0])}
    assert stratified_bootstrap_ci(disjoint, n_resamples=200) == (1.0, 1.0, 1.0)
    constant = {"a": ([1.0] * 4, [1.0] * 4), "b": ([2.0] * 3, [2.0] * 3)}
    assert stratified_bootstrap_ci(constant, n_resamples=200) == (0.5, 0.5, 0.5)
    assert stratified_bootstrap_ci(
        constant, statistic=interquartile_mean_difference, n_resamples=200
    ) == (0.0, 0.0, 0.0)


def test_stratified_resamples_within_strata():
    # x beats y in every resample of "a" and loses in every resample of "b": 0.5 always,
    # which pooled resampling across strata would not give.
    strata = {"a": ([2.0, 3.0], [0.0, 1.0]), "b": ([0.0, 1.0, 1.5], [5.0, 6.0])}
    assert stratified_bootstrap_ci(strata, n_resamples=300) == (0.5, 0.5, 0.5)


def test_stratified_seeded_and_narrows():
    strata = _two_scenarios(seed=1)
    assert stratified_bootstrap_ci(strata, seed=4, n_resamples=300) == stratified_bootstrap_ci(
        strata, seed=4, n_resamples=300
    )
    _, low_small, high_small = stratified_bootstrap_ci(_two_scenarios(2, 20), n_resamples=400)
    _, low_big, high_big = stratified_bootstrap_ci(_two_scenarios(2, 400), n_resamples=400)
    assert high_big - low_big < high_small - low_small


def test_stratified_bad_input():
    with pytest.raises(ValueError, match="per_stratum is empty"):
        stratified_bootstrap_ci({})
    with pytest.raises(ValueError, match="stratum 'a' sample 1 is empty"):
        stratified_bootstrap_ci({"a": ([1.0], [])})
    with pytest.raises(ValueError, match="stratum 'a' holds no sample"):
        stratified_bootstrap_ci({"a": ()})
    with pytest.raises(ValueError, match="confidence"):
        stratified_bootstrap_ci({"a": ([1.0], [2.0])}, confidence=0)
