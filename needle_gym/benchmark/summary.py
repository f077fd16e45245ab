"""Benchmark figures from episode records: per scenario and agent, and agents compared.

Definitions (docs/benchmark.md says the same for users):

- ``success_rate`` with ``success_ci95``, the Wilson 95 % score interval.
- ``final_error_mm_median`` with ``final_error_mm_ci95``, the percentile bootstrap interval of
  the median (2,000 resamples, seeded).
- The **normalised score** of an episode, in [0, 1]: half for success, half for accuracy,
  ``0.5 * success + 0.5 * max(0, 1 - final_error_mm / 5 mm)`` (5 mm is the overshoot limit).
- Comparisons of an agent with a reference (``pd``) per scenario: the probability of improvement
  ``P(score_a > score_ref) + 0.5 P(=)`` with a bootstrap interval (episodes resampled within
  each agent), the IQM of each agent's scores, and a two-sided Mann-Whitney U test on the final
  errors. Over all scenarios: the mean probability of improvement and the IQM difference, with
  stratified bootstrap intervals (Agarwal et al., NeurIPS 2021).

Episodes that raised (``error`` set) are left out of every figure and counted in ``errors``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from needle_gym.benchmark.jobs import EpisodeRecord
from needle_gym.benchmark.statistics import (
    bootstrap_ci,
    interquartile_mean,
    interquartile_mean_difference,
    mann_whitney_u,
    mean_probability_of_improvement,
    probability_of_improvement,
    stratified_bootstrap_ci,
    wilson_interval,
)

SCORE_ERROR_SCALE_MM = 5.0
# The figures of one scenario and agent, in the report's column order.
FIGURES = (
    "success_rate", "success_ci95", "final_error_mm_median", "final_error_mm_ci95",
    "time_to_target_s_median", "peak_force_n_median", "tracking_rmse_mm_median",
    "detection_rate_mean", "score_iqm", "episodes", "errors",
)  # fmt: skip


def normalised_score(record: EpisodeRecord) -> float:
    """The episode's score in [0, 1] (see the module docstring)."""
    accuracy = max(0.0, 1.0 - record.final_error_mm / SCORE_ERROR_SCALE_MM)
    return 0.5 * float(record.success) + 0.5 * accuracy


def _finite(values: Sequence[float]) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    return a[np.isfinite(a)]


def _median(values: Sequence[float]) -> float | None:
    a = _finite(values)
    return float(np.median(a)) if a.size else None


def summarize_records(records: Sequence[EpisodeRecord], seed: int = 0) -> dict[str, Any]:
    """:data:`FIGURES` over one scenario and agent's records (plus ``error_seeds``)."""
    valid = [r for r in records if not r.error]
    errors = [r.seed for r in records if r.error]
    if not valid:
        return {**dict.fromkeys(FIGURES), "episodes": 0, "errors": len(errors),
                "error_seeds": errors}  # fmt: skip
    wins = sum(r.success for r in valid)
    final = _finite([r.final_error_mm for r in valid])
    return {
        "success_rate": wins / len(valid),
        "success_ci95": list(wilson_interval(wins, len(valid))),
        "final_error_mm_median": float(np.median(final)),
        "final_error_mm_ci95": list(bootstrap_ci(final, np.median, seed=seed)),
        "time_to_target_s_median": _median([r.time_to_target_s for r in valid]),
        "peak_force_n_median": _median([r.peak_force_n for r in valid]),
        "tracking_rmse_mm_median": _median([r.tracking_rmse_mm for r in valid]),
        "detection_rate_mean": float(np.mean([r.detection_rate for r in valid])),
        "score_iqm": float(interquartile_mean([normalised_score(r) for r in valid])),
        "episodes": len(valid),
        "errors": len(errors),
        "error_seeds": errors,
    }


def _paired_samples(
    records: Sequence[EpisodeRecord], agent: str, reference: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    mine = [r for r in records if r.agent == agent and not r.error]
    ref = [r for r in records if r.agent == reference and not r.error]
    score = np.array([normalised_score(r) for r in mine]), np.array([normalised_score(r)
                                                                     for r in ref])  # fmt: skip
    errs = _finite([r.final_error_mm for r in mine]), _finite([r.final_error_mm for r in ref])
    return score[0], score[1], errs[0], errs[1]


def compare_agents(
    records_by_scenario: Mapping[str, Sequence[EpisodeRecord]],
    agent: str,
    reference: str = "pd",
    seed: int = 0,
) -> dict[str, Any]:
    """``agent`` against ``reference``: per scenario, and over all scenarios (stratified).

    Returns:
        ``{"per_scenario": {name: {probability_of_improvement, probability_of_improvement_ci95,
        score_iqm, reference_score_iqm, mann_whitney_p_value}}, "overall":
        {mean_probability_of_improvement, ..._ci95, iqm_difference, iqm_difference_ci95}}``.
    """
    per, strata = {}, {}
    for name, records in records_by_scenario.items():
        x, y, ex, ey = _paired_samples(records, agent, reference)
        if not (x.size and y.size):
            continue
        strata[name] = (x, y)
        _, lo, hi = stratified_bootstrap_ci({name: (x, y)}, mean_probability_of_improvement,
                                            seed=seed)  # fmt: skip
        per[name] = {
            "probability_of_improvement": probability_of_improvement(x, y),
            "probability_of_improvement_ci95": [lo, hi],
            "score_iqm": float(interquartile_mean(x)),
            "reference_score_iqm": float(interquartile_mean(y)),
            "mann_whitney_p_value": mann_whitney_u(ex, ey)["p_value"] if ex.size and ey.size
            else None,
        }  # fmt: skip
    if not strata:
        return {"per_scenario": {}, "overall": None}
    poi, poi_lo, poi_hi = stratified_bootstrap_ci(strata, mean_probability_of_improvement,
                                                  seed=seed)  # fmt: skip
    iqm, iqm_lo, iqm_hi = stratified_bootstrap_ci(strata, interquartile_mean_difference, seed=seed)
    overall = {"mean_probability_of_improvement": poi,
               "mean_probability_of_improvement_ci95": [poi_lo, poi_hi],
               "iqm_difference": iqm, "iqm_difference_ci95": [iqm_lo, iqm_hi]}  # fmt: skip
    return {"per_scenario": per, "overall": overall}


def performance_profile(scores: Sequence[float], taus: np.ndarray) -> np.ndarray:
    """Fraction of episodes whose normalised score exceeds each threshold ``tau``."""
    s = np.asarray(scores, dtype=float)
    return (s[None, :] > np.asarray(taus, dtype=float)[:, None]).mean(axis=1)
