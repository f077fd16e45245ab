"""The Kalman tracker replayed over many recorded runs at once (batched numpy).

:func:`replay_batch` gives the same per-frame errors as
:func:`needle_gym.paper.tracking_grid.replay` (which steps :class:`KalmanTracker` frame by frame;
a test holds the two together), about a hundred times faster: an optimizer tuning Q and R calls
it for every candidate. Same model matrices (taken from a :class:`KalmanTracker`), same Joseph
form update, same chi-square gate and restart after ``max_rejections_n`` gated measurements.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from needle_gym.config import TrackerConfig
from needle_gym.localization.tracking import KalmanTracker
from needle_gym.paper.tracking_grid import RecordedRun


def _stack(runs: Sequence[RecordedRun], n: int) -> tuple[np.ndarray, ...]:
    b = len(runs)
    z, truth, u = np.full((b, n, 2), np.nan), np.zeros((b, n, 2)), np.zeros((b, n, 2))
    for i, r in enumerate(runs):
        z[i, : r.frames], truth[i, : r.frames], u[i, : r.frames] = (
            r.measured, r.truth, r.velocity_input)  # fmt: skip
    start = np.array([r.truth[0] if r.start_mm is None else r.start_mm for r in runs], float)
    return z, truth, u, start


def _model(cfg: TrackerConfig, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, B, Q) of the prediction: the tracker's filter's, or its velocity-input model's."""
    if cfg.robot_velocity_input:  # x' = [p + u dt, u]; Q covers what the input does not explain
        eye, zero = np.eye(2), np.zeros((2, 2))
        q = np.diag([cfg.input_position_std_mm**2] * 2 + [cfg.input_velocity_std_mm_s**2] * 2)
        return np.block([[eye, zero], [zero, zero]]), np.vstack([dt_s * eye, eye]), q
    kf = KalmanTracker(cfg, dt_s).kf
    return kf.F, np.zeros((4, 2)), kf.Q


def _update(x: np.ndarray, p: np.ndarray, y: np.ndarray, s_inv: np.ndarray,
            r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The Kalman update with H = [I 0] (Joseph form, as filterpy)."""
    k = p[:, :, :2] @ s_inv
    ikh = np.broadcast_to(np.eye(4), p.shape).copy()
    ikh[:, :, :2] -= k
    x = x + np.einsum("bij,bj->bi", k, y)
    p = ikh @ p @ ikh.transpose(0, 2, 1) + k @ r @ k.transpose(0, 2, 1)
    return x, p


def replay_batch(runs: Sequence[RecordedRun], cfg: TrackerConfig) -> list[np.ndarray]:
    """Per-frame Kalman error (mm) of each run under ``cfg``, as ``replay`` computes it.

    Raises:
        ValueError: If the runs have different frame periods.
    """
    if len({r.dt_s for r in runs}) > 1:
        raise ValueError("replay_batch needs runs of one frame period")
    n = max(r.frames for r in runs)
    z, truth, u, start = _stack(runs, n)
    f, b_in, q = _model(cfg, runs[0].dt_s)
    r = np.eye(2) * cfg.measurement_std_mm**2
    p0 = np.diag([cfg.measurement_std_mm**2] * 2 + [cfg.initial_velocity_std_mm_s**2] * 2)
    x = np.hstack([start, np.zeros_like(start)])
    p = np.repeat(p0[None], len(runs), axis=0)
    rejections = np.zeros(len(runs), int)
    errors = np.empty((len(runs), n))
    for k in range(n):
        x = x @ f.T + u[:, k] @ b_in.T
        p = f @ p @ f.T + q
        zk = z[:, k]
        has = np.isfinite(zk[:, 0])
        y = np.where(has[:, None], zk - x[:, :2], 0.0)
        s_inv = np.linalg.inv(p[:, :2, :2] + r)
        d2 = np.einsum("bi,bij,bj->b", y, s_inv, y)
        gated = has & (d2 > cfg.gate_chi2)
        ok = has & ~gated
        rejections = np.where(gated, rejections + 1, np.where(ok, 0, rejections))
        restart = gated & (rejections >= cfg.max_rejections_n)
        rejections[restart] = 0
        xu, pu = _update(x, p, y, s_inv, r)
        x, p = np.where(ok[:, None], xu, x), np.where(ok[:, None, None], pu, p)
        x[restart] = np.hstack([zk[restart], np.zeros((restart.sum(), 2))])
        p[restart] = p0
        errors[:, k] = np.linalg.norm(x[:, :2] - truth[:, k], axis=1)
    return [errors[i, : run.frames] for i, run in enumerate(runs)]
