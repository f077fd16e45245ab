"""Kalman tracker of the needle tip (paper, section III): constant velocity, state [x, y, vx, vy].

``F`` is the paper's A (constant velocity over ``dt``); ``H = [[1,0,0,0],[0,1,0,0]]`` (the paper
prints H as a 4x1 column, which cannot map the state to a 2D measurement). ``Q`` is the discrete
white-noise-acceleration model (``filterpy.common.Q_discrete_white_noise``'s, see
:func:`white_noise_acceleration_q`), ``R = std^2 I``.
Every step predicts; a measurement updates unless its squared Mahalanobis distance exceeds the
chi-square gate (the jump to the plane-crossing point during a misalignment is such an outlier).
After ``max_rejections_n`` consecutive gated measurements the track restarts at the measurement,
so that a real change (e.g. a re-inserted needle) is not rejected for ever.

A known velocity input (an addition to the paper): a robot knows how fast it drives the needle.
``step(z, velocity_input_mm_s=u)`` predicts with ``x' = F_u x + B u``: the tip moves by ``u dt``
and the velocity state becomes ``u`` (``F_u`` keeps the position, drops the velocity;
``B = [dt I; I]``), with ``Q_u`` covering only what the input does not explain (tissue motion,
encoder error). Without it, missed frames are bridged by the estimated velocity, which is
stale when the needle starts, stops or is not yet visible (the first millimetres of an
insertion, shorter than the localizer's minimum line length).

``cfg.mode`` says how much of this runs (to measure what each layer buys): ``gated`` (the
default) all of it; ``kalman`` the filter without the gate (every measurement updates);
``raw`` no filter: the estimate is the last measurement, held while none comes, its velocity
the change of the estimate over the frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from needle_gym.config import TrackerConfig


def white_noise_acceleration_q(dt_s: float, var: float) -> np.ndarray:
    """The discrete white-noise-acceleration process noise of the state [x, y, vx, vy]:
    ``filterpy.common.Q_discrete_white_noise(2, dt, var, block_size=2, order_by_dim=False)``,
    the same numbers, without importing filterpy (which imports scipy.stats, a heavy import for
    every process's first env); tests/test_tracking_filter.py::
    test_process_noise_is_filterpy_s_bit_for_bit checks it."""
    per_axis = np.array([[0.25 * dt_s**4, 0.5 * dt_s**3], [0.5 * dt_s**3, dt_s**2]])
    return np.kron(per_axis, np.eye(2)) * var


def inverse_2x2(m: np.ndarray) -> np.ndarray:
    """The inverse of a 2x2 matrix by its adjugate: ``np.linalg.inv(m)`` to rounding, without
    its per-call setup, which dominates a 2x2 (the filter inverts one a frame);
    tests/test_tracking_filter.py::test_inverse_2x2_matches_numpy checks it."""
    (a, b), (c, d) = m.tolist()
    det = a * d - b * c
    return np.array([[d / det, -b / det], [-c / det, a / det]])


class ConstantVelocityKF:
    """The linear Kalman filter the tracker runs: ``filterpy.kalman.KalmanFilter``'s predict
    and update, the same products in the same order (so the same numbers to rounding: the
    innovation covariance is inverted by :func:`inverse_2x2`; a test holds the two together),
    without its bookkeeping (prior and posterior copies, a deep copy of every measurement, the
    likelihood's state) that nothing here reads.

    Attributes (as filterpy names them): ``x`` the state, ``P`` its covariance, ``F`` the
    transition, ``H`` the measurement matrix, ``Q`` the process and ``R`` the measurement noise.
    """

    def __init__(self, dim_x: int, dim_z: int) -> None:
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self.F = np.eye(dim_x)
        self.H = np.zeros((dim_z, dim_x))
        self.Q = np.eye(dim_x)
        self.R = np.eye(dim_z)
        self._I = np.eye(dim_x)

    def predict(
        self,
        u: np.ndarray | None = None,
        B: np.ndarray | None = None,  # (filterpy's names)
        F: np.ndarray | None = None,
        Q: np.ndarray | None = None,
    ) -> None:
        """``x = F x + B u``, ``P = F P F' + Q`` (the filter's own F and Q unless given)."""
        F = self.F if F is None else F
        Q = self.Q if Q is None else Q
        if B is not None and u is not None:
            self.x = np.dot(F, self.x) + np.dot(B, u)
        else:
            self.x = np.dot(F, self.x)
        self.P = np.dot(np.dot(F, self.P), F.T) + Q  # (filterpy: times alpha^2, 1 here)

    def update(self, z: np.ndarray) -> None:
        """The update with the measurement ``z`` (dim_z,), covariance in Joseph form."""
        H, R = self.H, self.R
        y = z - np.dot(H, self.x)
        pht = np.dot(self.P, H.T)
        s = np.dot(H, pht) + R
        k = np.dot(pht, inverse_2x2(s) if s.shape == (2, 2) else np.linalg.inv(s))
        self.x = self.x + np.dot(k, y)
        i_kh = self._I - np.dot(k, H)
        self.P = np.dot(np.dot(i_kh, self.P), i_kh.T) + np.dot(np.dot(k, R), k.T)


@dataclass(frozen=True)
class TrackerEstimate:
    """One tracker step: the filtered tip, whether the measurement was used or gated."""

    position_mm: np.ndarray | None  # None until the first measurement
    velocity_mm_s: np.ndarray | None
    updated: bool
    gated: bool
    mahalanobis2: float | None


class KalmanTracker:
    """Tip tracker on :class:`ConstantVelocityKF` (filterpy's ``KalmanFilter``, lean).

    Args:
        cfg: noise, gate and restart settings (defaults if None).
        dt_s: frame interval (the paper's dt).
    """

    def __init__(self, cfg: TrackerConfig | None = None, dt_s: float = 0.05) -> None:
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s={dt_s!r}: expected a positive number")
        self.cfg = cfg or TrackerConfig()
        self.dt_s = float(dt_s)
        kf = ConstantVelocityKF(dim_x=4, dim_z=2)
        dt = self.dt_s
        kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
        kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=float)
        kf.Q = white_noise_acceleration_q(dt, self.cfg.process_accel_mm_s2**2)
        kf.R = np.eye(2) * self.cfg.measurement_std_mm**2
        self._h_selection = kf.H  # selects the position: the written-out predict, gate, update
        self.kf = kf
        self._f_input = np.diag([1.0, 1.0, 0.0, 0.0])  # [[I, 0], [0, 0]]
        self._b_input = np.array([[dt, 0.0], [0.0, dt], [1.0, 0.0], [0.0, 1.0]])  # [dt I; I]
        self._q_input = np.diag(
            [self.cfg.input_position_std_mm**2] * 2 + [self.cfg.input_velocity_std_mm_s**2] * 2
        )
        self.rejected_count = 0
        self._consecutive_rejections = 0
        self._initialized = False

    def reset(
        self, initial_mm: np.ndarray | None = None, initial_std_mm: np.ndarray | None = None
    ) -> None:
        """Forget the track; start at ``initial_mm`` (at rest) if given, else at the next fix.

        ``initial_std_mm`` (x, y): how uncertain that start is (default: the measurement std);
        a start known only through an uncertain calibration must say so, or the gate rejects
        the first true fixes.
        """
        self.rejected_count = 0
        self._consecutive_rejections = 0
        self._initialized = False
        if initial_mm is not None:
            self._start(self._check(initial_mm), initial_std_mm)

    @staticmethod
    def _check(z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape != (2,) or not all(map(math.isfinite, z.tolist())):
            raise ValueError(f"measurement_mm={z!r}: expected 2 finite numbers (x, y in mm)")
        return z

    def _start(self, z: np.ndarray, std_mm: np.ndarray | None = None) -> None:
        self.kf.x = np.array([z[0], z[1], 0.0, 0.0])
        v = self.cfg.initial_velocity_std_mm_s**2
        pos = np.full(2, self.cfg.measurement_std_mm) if std_mm is None else np.asarray(std_mm)
        self.kf.P = np.diag([*(pos.astype(float) ** 2), v, v])
        self._initialized = True

    def _estimate(self, updated: bool, gated: bool, d2: float | None) -> TrackerEstimate:
        if not self._initialized:
            return TrackerEstimate(None, None, updated, gated, d2)
        x = self.kf.x.reshape(-1)
        return TrackerEstimate(x[:2].copy(), x[2:].copy(), updated, gated, d2)

    @property
    def _selects_position(self) -> bool:
        """H is still the tracker's own position selection: the written-out predict, gate and
        update hold (an H set from outside takes the filter's general form). Both give the same
        numbers: tests/test_tracking_filter.py::
        test_the_tracker_s_written_out_predict_and_update_are_the_filter_s_bit_for_bit."""
        return self.kf.H is self._h_selection

    def mahalanobis2(self, z: np.ndarray) -> float:
        """Squared Mahalanobis distance of ``z`` from the current prediction."""
        kf = self.kf
        if self._selects_position:  # the products' own numbers, written out
            (x_x, x_y), (z_x, z_y) = kf.x.reshape(-1)[:2].tolist(), np.asarray(z).tolist()
            y0, y1 = z_x - x_x, z_y - x_y
            (a, b), (c, d) = (kf.P[:2, :2] + kf.R).tolist()
        else:
            y0, y1 = (z - kf.H @ kf.x.reshape(-1)).tolist()
            (a, b), (c, d) = (kf.H @ kf.P @ kf.H.T + kf.R).tolist()
        # y' S^-1 y through the adjugate of the 2x2 S: y @ np.linalg.solve(S, y) without the
        # solve's per-call setup; tests/test_tracking_filter.py::
        # test_mahalanobis2_matches_the_solve checks it
        return (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / (a * d - b * c)

    def _predict(self, velocity_input_mm_s: np.ndarray | None) -> None:
        if velocity_input_mm_s is None:
            self.kf.predict()
            return
        u = np.asarray(velocity_input_mm_s, dtype=float).reshape(-1)
        if u.shape != (2,) or not all(map(math.isfinite, values := u.tolist())):
            raise ValueError(f"velocity_input_mm_s={velocity_input_mm_s!r}: expected 2 numbers")
        if not self._selects_position:  # someone changed the filter: its general form
            self.kf.predict(u=u, B=self._b_input, F=self._f_input, Q=self._q_input)
            return
        # kf.predict(u, B, F_u, Q_u) written out: F_u and B only select and scale, so
        # x = (x + dt u, u) and P = [[P_pos, 0], [0, 0]] + Q_u, the products' own numbers
        kf, (u_x, u_y) = self.kf, values
        x_x, x_y = kf.x.reshape(-1)[:2].tolist()
        dt = self.dt_s
        kf.x = np.array([x_x + dt * u_x, x_y + dt * u_y, u_x, u_y])
        p = self._q_input.copy()
        p[:2, :2] += kf.P[:2, :2]
        kf.P = p

    def step(
        self,
        measurement_mm: np.ndarray | None,
        velocity_input_mm_s: np.ndarray | None = None,
    ) -> TrackerEstimate:
        """Predict one dt, then update with the measurement (None: a missed detection).

        Args:
            measurement_mm: the localizer's tip (x, y) in mm, or None when not detected.
            velocity_input_mm_s: a known tip velocity (x, y) in mm/s over this frame, e.g. the
                robot's encoder speed along the insertion axis; None: constant velocity.
        """
        if measurement_mm is None:
            if self.cfg.mode == "raw":
                if self._initialized:
                    self.kf.x = np.array([*self.kf.x.reshape(-1)[:2], 0.0, 0.0])
                return self._estimate(False, False, None)
            if self._initialized:
                self._predict(velocity_input_mm_s)
            return self._estimate(False, False, None)
        z = self._check(measurement_mm)
        if self.cfg.mode == "raw":
            return self._pass_through(z)
        if not self._initialized:
            self._start(z)
            return self._estimate(True, False, 0.0)
        self._predict(velocity_input_mm_s)
        d2 = self.mahalanobis2(z)
        if d2 > self.cfg.gate_chi2 and self.cfg.mode == "gated":
            self.rejected_count += 1
            self._consecutive_rejections += 1
            if self._consecutive_rejections >= self.cfg.max_rejections_n:
                self._consecutive_rejections = 0
                self._start(z)  # the outliers persist: they are the truth now
                return self._estimate(True, True, d2)
            return self._estimate(False, True, d2)
        self._consecutive_rejections = 0
        self._update(z)
        return self._estimate(True, False, d2)

    def _update(self, z: np.ndarray) -> None:
        """``kf.update(z)``; with H selecting the position, written out: ``H x``, ``P H'`` and
        ``K H`` are selections (four products fewer, the same gain and Joseph form)."""
        kf = self.kf
        if not self._selects_position:
            kf.update(z)
            return
        x, p, r = kf.x.reshape(-1), kf.P, kf.R
        pht = p[:, :2]
        k = np.dot(pht, inverse_2x2(p[:2, :2] + r))
        kf.x = x + np.dot(k, z - x[:2])
        i_kh = kf._I.copy()
        i_kh[:, :2] -= k
        kf.P = np.dot(np.dot(i_kh, p), i_kh.T) + np.dot(np.dot(k, r), k.T)

    def _pass_through(self, z: np.ndarray) -> TrackerEstimate:
        """``mode="raw"``: the measurement is the estimate (no filter, no gate)."""
        if not self._initialized:
            self._start(z)
            return self._estimate(True, False, None)
        previous = self.kf.x.reshape(-1)[:2]
        self.kf.x = np.array([z[0], z[1], *((z - previous) / self.dt_s)])
        return self._estimate(True, False, None)
