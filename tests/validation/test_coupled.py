"""The coupled physics checks and the judging of every physics check against its limit."""

from __future__ import annotations

import pytest

from needle_gym.validation.coupled import (
    LIMITS,
    coupled_stability,
    insertion_figures,
    verdict,
)


@pytest.mark.parametrize(("key", "value", "expected"), [
    ("patch_test_max_err_mm", 1e-12, "pass"),
    ("patch_test_max_err_mm", 1e-9, "FAIL"),  # strictly below
    ("step_ms_11x24", 0.5, "pass"),  # at most
    ("step_ms_11x24", 0.51, "FAIL"),
    ("stable", True, "pass"),
    ("stable", False, "FAIL"),
    ("puncture_peak_n", 1e6, "-"),  # reported, not judged
])
def test_verdict_of_known_values(key, value, expected):
    assert verdict(key, value) == expected


def test_verdict_of_an_unknown_key_raises():
    with pytest.raises(KeyError):
        verdict("no_such_check", 0.0)


def test_every_limit_is_a_known_comparison():
    assert {op for op, _ in LIMITS.values()} <= {"<", "<=", "==", "info"}
    assert all((limit is None) == (op == "info") for op, limit in LIMITS.values())


def test_short_coupled_run_is_stable():
    assert coupled_stability(steps=30, seed=1) is True


def test_insertion_figures_are_seeded_and_physical():
    peak, shift = insertion_figures(seed=0)
    assert (peak, shift) == insertion_figures(seed=0)
    # a puncture needs a positive force; the target moves, by less than the ROI is long
    assert peak > 0.0 and 0.0 < shift < 10.0
