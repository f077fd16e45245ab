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


# ----------------------------------------------------------------------------- NumPy oracle


class _NumpyKalman:
    """An independent Kalman filter written from the textbook equations (no filterpy).

    Paper's model: state [x, y, vx, vy], ``A`` constant velocity over ``dt``,
    ``H = [[1,0,0,0],[0,1,0,0]]``; ``Q`` from a white acceleration ``a ~ N(0, s^2)`` held over
    each frame, which moves the state by ``G a`` with ``G = [dt^2/2, dt]`` per axis, so
    ``Q = s^2 G G^T`` (Bar-Shalom, Estimation with Applications to Tracking and Navigation,
    2001, p. 274); ``R = std^2 I``. Velocity-input model (the project's addition, tracking.py's
    docstring): ``x = A_u x + B u`` with ``A_u`` keeping the position and dropping the velocity,
    ``B = [dt I; I]`` and ``Q_u = diag(pos_std^2, pos_std^2, vel_std^2, vel_std^2)``.
    Gate: a measurement whose squared Mahalanobis distance from the prediction exceeds
    ``gate_chi2`` is not used; after ``max_rejections_n`` gated measurements in a row the track
    restarts there. A missed frame (None) predicts only. A track starts at the first fix, at
    rest, with ``P0 = diag(std^2, std^2, v0^2, v0^2)``.
    """

    def __init__(self, cfg: TrackerConfig, dt: float) -> None:
        i2, z2 = np.eye(2), np.zeros((2, 2))
        self.cfg = cfg
        self.A = np.block([[i2, dt * i2], [z2, i2]])
        self.H = np.hstack([i2, z2])
        g = np.vstack([0.5 * dt**2 * i2, dt * i2])
        self.Q = cfg.process_accel_mm_s2**2 * g @ g.T
        self.R = cfg.measurement_std_mm**2 * i2
        self.A_u = np.block([[i2, z2], [z2, z2]])
        self.B_u = np.vstack([dt * i2, i2])
        self.Q_u = np.diag(
            [cfg.input_position_std_mm**2] * 2 + [cfg.input_velocity_std_mm_s**2] * 2
        )
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.in_a_row = 0
        self.gated_total = 0

    def _start(self, z: np.ndarray) -> None:
        self.x = np.array([z[0], z[1], 0.0, 0.0])
        v0 = self.cfg.initial_velocity_std_mm_s**2
        self.P = np.diag([self.cfg.measurement_std_mm**2] * 2 + [v0, v0])

    def _predict(self, u: np.ndarray | None) -> None:
        if u is None:
            self.x = self.A @ self.x
            self.P = self.A @ self.P @ self.A.T + self.Q
        else:
            self.x = self.A_u @ self.x + self.B_u @ u
            self.P = self.A_u @ self.P @ self.A_u.T + self.Q_u

    def step(self, z: np.ndarray | None, u: np.ndarray | None):
        """Returns (position, velocity, updated, gated, mahalanobis2)."""
        if self.x is None:
            if z is None:
                return None, None, False, False, None
            self._start(z)
            return self.x[:2], self.x[2:], True, False, 0.0
        self._predict(u)
        if z is None:
            return self.x[:2], self.x[2:], False, False, None
        y = z - self.H @ self.x
        S = self.H @ self.P @ self.H.T + self.R
        d2 = float(y @ np.linalg.inv(S) @ y)
        if d2 > self.cfg.gate_chi2:
            self.gated_total += 1
            self.in_a_row += 1
            if self.in_a_row >= self.cfg.max_rejections_n:
                self.in_a_row = 0
                self._start(z)
                return self.x[:2], self.x[2:], True, True, d2
            return self.x[:2], self.x[2:], False, True, d2
        self.in_a_row = 0
        K = self.P @ self.H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        # Joseph form, as filterpy uses; equal to (I - K H) P for the optimal gain
        i_kh = np.eye(4) - K @ self.H
        self.P = i_kh @ self.P @ i_kh.T + K @ self.R @ K.T
        return self.x[:2], self.x[2:], True, False, d2


def _oracle_scenario(model: str, seed: int = 21, n: int = 120):
    """Measurements (None when missed, one gross outlier, one persistent jump) and inputs."""
    rng = np.random.default_rng(seed)
    speed = np.zeros((n, 2))  # rest, 8 mm/s along a 30 deg axis, rest, then back at 4 mm/s
    axis = np.array([np.cos(np.radians(30)), np.sin(np.radians(30))])
    speed[10:50] = 8.0 * axis
    speed[80:110] = -4.0 * axis
    truth = np.array([5.0, 8.0]) + np.cumsum(speed * DT, axis=0)
    meas = [truth[k] + rng.normal(0.0, 0.3, 2) for k in range(n)]
    for k in (0, 1, 12, 13, 14, 15, 16, 40, 41, 90):
        meas[k] = None  # missed detections, including before the first fix
    meas[30] = truth[30] + np.array([6.0, -4.0])  # one plane-crossing jump: gated
    for k in range(60, 63):  # a persistent jump: three gated in a row restart the track
        meas[k] = truth[k] + np.array([-9.0, 7.0])
    truth[63:] += np.array([-9.0, 7.0])  # and it stays: the truth has moved there
    for k in range(63, n):
        if meas[k] is not None:
            meas[k] = truth[k] + rng.normal(0.0, 0.3, 2)
    encoder = speed + rng.normal(0.0, 0.2, speed.shape)  # encoder velocity, a little noisy
    if model == "constant_velocity":
        inputs = [None] * n
    elif model == "velocity_input":
        inputs = list(encoder)
    else:  # "mixed": the input on some frames only
        inputs = [encoder[k] if k % 3 else None for k in range(n)]
    return meas, inputs


@pytest.mark.parametrize("model", ["constant_velocity", "velocity_input", "mixed"])
def test_tracker_agrees_with_an_independent_numpy_kalman(model):
    cfg = TrackerConfig(measurement_std_mm=0.3, max_rejections_n=3)
    meas, inputs = _oracle_scenario(model)
    tracker, oracle = KalmanTracker(cfg, DT), _NumpyKalman(cfg, DT)
    flags = []
    for k, (z, u) in enumerate(zip(meas, inputs, strict=True)):
        e = tracker.step(z, velocity_input_mm_s=u)
        pos, vel, updated, gated, d2 = oracle.step(z, u)
        flags.append((updated, gated))
        assert (e.updated, e.gated) == (updated, gated), k
        if pos is None:
            assert e.position_mm is None and e.velocity_mm_s is None
            continue
        np.testing.assert_allclose(e.position_mm, pos, rtol=0, atol=1e-9, err_msg=str(k))
        np.testing.assert_allclose(e.velocity_mm_s, vel, rtol=0, atol=1e-9, err_msg=str(k))
        np.testing.assert_allclose(tracker.kf.P, oracle.P, rtol=0, atol=1e-9, err_msg=str(k))
        if d2 is None:
            assert e.mahalanobis2 is None
        else:
            assert e.mahalanobis2 == pytest.approx(d2, rel=1e-9, abs=1e-12)
    # the scenario exercises every branch: missed frames, a gated outlier, a restart
    assert flags[30] == (False, True)
    assert flags[60:63] == [(False, True), (False, True), (True, True)]
    # ... and, without the input, the stop at frame 50 seen after the gap (frame 52) is gated
    # too: the constant-velocity prediction overshoots it
    expected = {30, 60, 61, 62} | ({52} if model == "constant_velocity" else set())
    assert {k for k, (_, g) in enumerate(flags) if g} == expected
    assert tracker.rejected_count == oracle.gated_total == len(expected)
    if model == "velocity_input":  # with the input the velocity state is the input itself
        np.testing.assert_allclose(e.velocity_mm_s, inputs[-1], atol=1e-12)


def test_one_constant_velocity_step_by_hand():
    # dt = 1 s, std = 1 mm, v0 = 1 mm/s, a = 2 mm/s^2, so per axis:
    # P0 = diag(1, 1); A P0 A^T = [[2, 1], [1, 1]]; Q = a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]
    # = [[1, 2], [2, 4]]; prior P = [[3, 3], [3, 5]]; S = 3 + 1 = 4; K = [3/4, 3/4];
    # P+ = P - K [3, 3] = [[3/4, 3/4], [3/4, 11/4]].
    cfg = TrackerConfig(measurement_std_mm=1.0, initial_velocity_std_mm_s=1.0,
                        process_accel_mm_s2=2.0)
    tr = KalmanTracker(cfg, dt_s=1.0)
    tr.reset(initial_mm=np.zeros(2))
    e = tr.step(np.array([4.0, 2.0]))
    # prediction (0, 0) at rest; innovation (4, 2); d2 = (16 + 4) / 4 = 5
    assert e.updated and not e.gated and e.mahalanobis2 == pytest.approx(5.0, rel=1e-12)
    np.testing.assert_allclose(e.position_mm, [3.0, 1.5], rtol=1e-12)  # 0 + 3/4 * (4, 2)
    np.testing.assert_allclose(e.velocity_mm_s, [3.0, 1.5], rtol=1e-12)  # 0 + 3/4 * (4, 2)
    per_axis = np.array([[0.75, 0.75], [0.75, 2.75]])
    expected_p = np.zeros((4, 4))
    for i in range(2):  # state order [x, y, vx, vy]: axis i holds entries i and i + 2
        expected_p[np.ix_([i, i + 2], [i, i + 2])] = per_axis
    np.testing.assert_allclose(tr.kf.P, expected_p, rtol=0, atol=1e-12)
    # the same step with a measurement at (4, 8): d2 = (16 + 64) / 4 = 20 > 13.8, gated;
    # the estimate stays the prediction
    tr.reset(initial_mm=np.zeros(2))
    e = tr.step(np.array([4.0, 8.0]))
    assert e.gated and not e.updated and e.mahalanobis2 == pytest.approx(20.0, rel=1e-12)
    np.testing.assert_allclose(e.position_mm, [0.0, 0.0], atol=1e-12)


def test_one_velocity_input_step_by_hand():
    # dt = 1 s, std = 1 mm, v0 = 1 mm/s, input noise std 1 mm and 1 mm/s, u = (2, 0) mm/s:
    # prediction x = (0 + 2 * 1, 0), v = u = (2, 0); P = diag(1, 1, 0, 0) + diag(1, 1, 1, 1)
    # = diag(2, 2, 1, 1); S = 2 + 1 = 3; K = [2/3 on the position, 0 on the velocity].
    cfg = TrackerConfig(measurement_std_mm=1.0, initial_velocity_std_mm_s=1.0,
                        input_position_std_mm=1.0, input_velocity_std_mm_s=1.0)
    tr = KalmanTracker(cfg, dt_s=1.0)
    tr.reset(initial_mm=np.zeros(2))
    e = tr.step(np.array([3.0, 1.0]), velocity_input_mm_s=np.array([2.0, 0.0]))
    # innovation (1, 1): d2 = (1 + 1) / 3; x = (2, 0) + 2/3 (1, 1) = (8/3, 2/3)
    assert e.updated and e.mahalanobis2 == pytest.approx(2.0 / 3.0, rel=1e-12)
    np.testing.assert_allclose(e.position_mm, [8.0 / 3.0, 2.0 / 3.0], rtol=1e-12)
    np.testing.assert_allclose(e.velocity_mm_s, [2.0, 0.0], atol=1e-12)
    # P+ = diag(2 - 4/3, 2 - 4/3, 1, 1)
    np.testing.assert_allclose(tr.kf.P, np.diag([2 / 3, 2 / 3, 1.0, 1.0]), rtol=0, atol=1e-12)
    # a missed frame predicts only: x += u dt, P = diag(2/3 + 1, ..., 0 + 1, ...)
    e = tr.step(None, velocity_input_mm_s=np.array([0.0, -1.0]))
    assert not e.updated
    np.testing.assert_allclose(e.position_mm, [8.0 / 3.0, 2.0 / 3.0 - 1.0], rtol=1e-12)
    np.testing.assert_allclose(e.velocity_mm_s, [0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(tr.kf.P, np.diag([5 / 3, 5 / 3, 1.0, 1.0]), rtol=0, atol=1e-12)
