"""The tracker's lean Kalman filter against filterpy's KalmanFilter: the same numbers to
rounding (it inverts the 2x2 innovation covariance by its adjugate, filterpy by LAPACK)."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from needle_gym.config import TrackerConfig
from needle_gym.localization.tracking import (
    ConstantVelocityKF,
    KalmanTracker,
    inverse_2x2,
    white_noise_acceleration_q,
)


def _pair(dt: float, cfg: TrackerConfig) -> tuple[ConstantVelocityKF, KalmanFilter]:
    ours = KalmanTracker(cfg, dt).kf
    ref = KalmanFilter(dim_x=4, dim_z=2)
    ref.F, ref.H, ref.Q, ref.R = (m.copy() for m in (ours.F, ours.H, ours.Q, ours.R))
    return ours, ref


def _assert_same(ours: ConstantVelocityKF, ref: KalmanFilter) -> None:
    np.testing.assert_allclose(ours.x, ref.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ours.P, ref.P, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("seed", range(5))
def test_filter_matches_filterpy_to_rounding(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cfg = TrackerConfig(measurement_std_mm=float(rng.uniform(0.1, 2.0)),
                        process_accel_mm_s2=float(rng.uniform(1.0, 200.0)))  # fmt: skip
    dt = float(rng.uniform(0.01, 0.2))
    ours, ref = _pair(dt, cfg)
    x0 = np.array([*rng.uniform(-50, 50, 2), 0.0, 0.0])
    p0 = np.diag(rng.uniform(0.01, 10.0, 4))
    ours.x, ours.P, ref.x, ref.P = x0.copy(), p0.copy(), x0.copy(), p0.copy()
    b = np.vstack([dt * np.eye(2), np.eye(2)])
    f_u = np.block([[np.eye(2), np.zeros((2, 2))], [np.zeros((2, 2)), np.zeros((2, 2))]])
    q_u = np.diag(rng.uniform(0.01, 1.0, 4))
    for _ in range(300):
        if rng.uniform() < 0.3:  # the velocity-input model
            u = rng.normal(0.0, 10.0, 2)
            ours.predict(u=u, B=b, F=f_u, Q=q_u)
            ref.predict(u=u, B=b, F=f_u, Q=q_u)
        else:
            ours.predict()
            ref.predict()
        _assert_same(ours, ref)
        if rng.uniform() < 0.8:  # a detection (else a miss: predict only)
            z = ours.x[:2] + rng.standard_t(3, 2) * cfg.measurement_std_mm
            ours.update(z.copy())
            ref.update(z.copy())
            _assert_same(ours, ref)


def test_inverse_2x2_matches_numpy() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        m = rng.normal(size=(2, 2)) + np.diag(rng.uniform(0.5, 3.0, 2))
        np.testing.assert_allclose(inverse_2x2(m), np.linalg.inv(m), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(inverse_2x2(m) @ m, np.eye(2), atol=1e-12)


def test_mahalanobis2_matches_the_solve() -> None:
    rng = np.random.default_rng(3)
    tracker = KalmanTracker(TrackerConfig(), 0.05)
    tracker.reset(np.zeros(2))
    for _ in range(50):
        tracker.step(rng.normal(0.0, 0.3, 2), rng.normal(0.0, 5.0, 2))
        z = rng.normal(0.0, 1.0, 2)
        kf = tracker.kf
        y = z - kf.x[:2]
        s = kf.P[:2, :2] + kf.R
        assert tracker.mahalanobis2(z) == pytest.approx(float(y @ np.linalg.solve(s, y)), rel=1e-10)


@pytest.mark.parametrize("dt", [0.01, 0.05, 1.0 / 30.0, 0.2])
def test_process_noise_is_filterpy_s_bit_for_bit(dt: float) -> None:
    from filterpy.common import Q_discrete_white_noise

    for var in (1.0, 35.0**2, 0.3):
        ours = white_noise_acceleration_q(dt, var)
        ref = Q_discrete_white_noise(2, dt=dt, var=var, block_size=2, order_by_dim=False)
        assert np.array_equal(ours, ref)


def test_the_tracker_s_written_out_predict_and_update_are_the_filter_s_bit_for_bit() -> None:
    """With H selecting the position the tracker writes the products out; an equal H that is
    not its own takes the filter's general predict and update: the same numbers."""
    rng = np.random.default_rng(11)
    fast, general = KalmanTracker(TrackerConfig(), 0.05), KalmanTracker(TrackerConfig(), 0.05)
    general.kf.H = general.kf.H.copy()  # equal, but not the tracker's selection
    for tracker in (fast, general):
        tracker.reset(np.zeros(2))
    for _ in range(2000):
        z = rng.normal(0.0, 0.5, 2) if rng.uniform() < 0.8 else None
        u = rng.normal(0.0, 5.0, 2)
        a, b = fast.step(z, u), general.step(z, u)
        assert np.array_equal(fast.kf.x, general.kf.x) and np.array_equal(fast.kf.P, general.kf.P)
        assert a.gated == b.gated and a.mahalanobis2 == b.mahalanobis2
