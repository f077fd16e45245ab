"""Kalman tracker: smoothing, gap bridging, outlier gating, reset."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.config import TrackerConfig
from needle_gym.localization.tracking import KalmanTracker

DT = 0.05


def _trajectory(n: int, rng: np.random.Generator, noise_mm: float = 0.5):
    t = np.arange(n) * DT
    truth = np.stack([5.0 + 4.0 * t, 8.0 + 2.0 * t], axis=1)  # 4.5 mm/s, constant velocity
    return truth, truth + rng.normal(0.0, noise_mm, truth.shape)


def test_model_matrices_follow_the_paper_with_the_corrected_h():
    tr = KalmanTracker(TrackerConfig(), DT)
    np.testing.assert_allclose(tr.kf.F[:2, 2:], DT * np.eye(2))
    np.testing.assert_allclose(tr.kf.H, [[1, 0, 0, 0], [0, 1, 0, 0]])
    assert tr.kf.Q.shape == (4, 4) and np.all(np.linalg.eigvalsh(tr.kf.Q) >= -1e-15)


def test_filtered_rms_is_below_the_raw_rms():
    truth, meas = _trajectory(200, np.random.default_rng(3))
    tr = KalmanTracker(TrackerConfig(measurement_std_mm=0.5, process_accel_mm_s2=2.0), DT)
    est = np.array([tr.step(z).position_mm for z in meas])
    raw = np.sqrt(np.mean(np.sum((meas[20:] - truth[20:]) ** 2, axis=1)))
    filt = np.sqrt(np.mean(np.sum((est[20:] - truth[20:]) ** 2, axis=1)))
    assert filt < 0.6 * raw
    assert tr.rejected_count == 0


def test_gaps_are_bridged_by_prediction_with_bounded_error():
    truth, meas = _trajectory(120, np.random.default_rng(4), noise_mm=0.2)
    tr = KalmanTracker(TrackerConfig(measurement_std_mm=0.2, process_accel_mm_s2=2.0), DT)
    errors = []
    for k, z in enumerate(meas):
        gap = 60 <= k < 68  # eight missed frames (0.4 s)
        e = tr.step(None if gap else z)
        assert e.updated is (not gap)
        if gap:
            errors.append(np.linalg.norm(e.position_mm - truth[k]))
    assert max(errors) < 0.5  # 0.4 s at 4.5 mm/s would be 1.8 mm without the velocity


def test_a_large_outlier_is_gated_and_counted():
    truth, meas = _trajectory(60, np.random.default_rng(5), noise_mm=0.2)
    tr = KalmanTracker(TrackerConfig(measurement_std_mm=0.2, process_accel_mm_s2=2.0), DT)
    for z in meas[:40]:
        tr.step(z)
    e = tr.step(truth[40] + np.array([6.0, -4.0]))  # the plane-crossing jump
    assert e.gated and not e.updated and e.mahalanobis2 > tr.cfg.gate_chi2
    assert tr.rejected_count == 1
    assert np.linalg.norm(e.position_mm - truth[40]) < 0.5
    e = tr.step(meas[41])
    assert e.updated and not e.gated


def test_persistent_outliers_restart_the_track():
    tr = KalmanTracker(TrackerConfig(measurement_std_mm=0.2, max_rejections_n=3), DT)
    for _ in range(20):
        tr.step(np.array([1.0, 1.0]))
    far = np.array([20.0, 10.0])
    results = [tr.step(far) for _ in range(3)]
    assert [r.updated for r in results] == [False, False, True]
    np.testing.assert_allclose(results[-1].position_mm, far)
    assert tr.rejected_count == 3


def test_reset_and_missing_first_measurement():
    tr = KalmanTracker(TrackerConfig(), DT)
    e = tr.step(None)
    assert e.position_mm is None and not e.updated
    tr.step(np.array([3.0, 4.0]))
    tr.reset(np.array([10.0, 2.0]))
    assert tr.rejected_count == 0
    e = tr.step(None)
    np.testing.assert_allclose(e.position_mm, [10.0, 2.0])
    np.testing.assert_allclose(e.velocity_mm_s, [0.0, 0.0])


@pytest.mark.parametrize("bad", [np.array([np.nan, 1.0]), np.array([1.0, 2.0, 3.0])])
def test_bad_measurements_raise(bad):
    with pytest.raises(ValueError, match="measurement_mm"):
        KalmanTracker(TrackerConfig(), DT).step(bad)
    with pytest.raises(ValueError, match="dt_s"):
        KalmanTracker(TrackerConfig(), 0.0)


def test_velocity_input_bridges_a_start_stop_gap_that_constant_velocity_cannot():
    # the tip rests, then moves at 8 mm/s while unseen for 12 frames, then stops
    dt, speed = 0.05, np.array([8.0, 0.0])
    truth = [np.zeros(2)]
    for k in range(40):
        truth.append(truth[-1] + (speed * dt if 5 <= k < 25 else 0.0))
    seen = [k < 5 or k >= 17 for k in range(40)]
    errors = {}
    for use_input in (False, True):
        tracker = KalmanTracker(TrackerConfig(), dt)
        tracker.reset(initial_mm=truth[0])
        worst = 0.0
        for k in range(40):
            u = (truth[k + 1] - truth[k]) / dt if use_input else None
            est = tracker.step(truth[k + 1] if seen[k] else None, velocity_input_mm_s=u)
            worst = max(worst, float(np.linalg.norm(est.position_mm - truth[k + 1])))
        errors[use_input] = worst
    assert errors[True] < 0.05  # the input explains the motion exactly
    assert errors[False] > 10 * errors[True]


def test_bad_velocity_input_is_a_clear_error():
    tracker = KalmanTracker(TrackerConfig(), 0.05)
    tracker.reset(initial_mm=np.zeros(2))
    with pytest.raises(ValueError, match="velocity_input_mm_s"):
        tracker.step(None, velocity_input_mm_s=np.array([np.nan, 0.0]))
