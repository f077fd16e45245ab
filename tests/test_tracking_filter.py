"""The tracker's lean Kalman filter against filterpy's KalmanFilter: bit for bit."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from needle_gym.config import TrackerConfig
from needle_gym.localization.tracking import ConstantVelocityKF, KalmanTracker


def _pair(dt: float, cfg: TrackerConfig) -> tuple[ConstantVelocityKF, KalmanFilter]:
    ours = KalmanTracker(cfg, dt).kf
    ref = KalmanFilter(dim_x=4, dim_z=2)
    ref.F, ref.H, ref.Q, ref.R = (m.copy() for m in (ours.F, ours.H, ours.Q, ours.R))
    return ours, ref


@pytest.mark.parametrize("seed", range(5))
def test_filter_matches_filterpy_bit_for_bit(seed: int) -> None:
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
        assert np.array_equal(ours.x, ref.x) and np.array_equal(ours.P, ref.P)
        if rng.uniform() < 0.8:  # a detection (else a miss: predict only)
            z = ours.x[:2] + rng.standard_t(3, 2) * cfg.measurement_std_mm
            ours.update(z.copy())
            ref.update(z.copy())
            assert np.array_equal(ours.x, ref.x) and np.array_equal(ours.P, ref.P)
