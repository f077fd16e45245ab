"""The grid tracking study: the env's insert-retract episodes, the Kalman Q and R on a grid.

The paper's own protocol (222-frame runs, a tip noise model, Q and R tuned by an optimizer,
held-out runs) is :mod:`.protocol` and :mod:`.kalman_study`; this module keeps the
recorded-run type and the frame-by-frame replay they build on.

    result = tracking_study("gelatin", runs=50, seed=0)
    result["best_process_accel_mm_s2"], result["best_measurement_std_mm"], result["best_rmse_mm"]

A PD-controlled insertion, the dwell on the target, then a retraction until the tip is back
(``task="insert_retract"``: phases as long as the task makes them, about 112 frames a run),
dt = 50 ms, repeated with misalignments and tissue deformation. Every frame's localizer
measurement and true tip are recorded once (:func:`record_run`); the Kalman tracker is then
replayed offline (:func:`replay`) over a grid of process noise (white-noise acceleration std, Q)
and measurement noise (std, R), and each setting's RMS error against the true tip is reported
(:func:`study`). The replay is open loop: the controller saw the tracker of the default config
while the runs were recorded.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from needle_gym.config import TrackerConfig
from needle_gym.envs.needle_insert import NeedleInsertEnv
from needle_gym.localization.tracking import KalmanTracker
from needle_gym.progress import with_progress
from needle_gym.registry import make_agent

ACCEL_GRID = (1.0, 3.0, 10.0, 30.0, 100.0)
STD_GRID = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)


@dataclass(frozen=True)
class RecordedRun:
    """One recorded insert-retract episode, one row per frame (the reset's frame first).

    Attributes:
        measured: (n, 2) localizer tip in mm, NaN where the needle was not detected.
        truth: (n, 2) true tip in mm.
        misaligned: (n,) whether the needle was out of the image plane.
        velocity_input: (n, 2) the tip velocity from the robot's encoder, mm/s.
        success: Whether the episode ended in success.
        dt_s: The frame period.
        start_mm: Where the track starts (the true entry point); None: ``truth[0]``.
        visible_length_mm: (n,) the length of shaft the frame shows (in the image plane);
            None when not recorded.
    """

    measured: np.ndarray
    truth: np.ndarray
    misaligned: np.ndarray
    velocity_input: np.ndarray
    success: bool
    dt_s: float
    start_mm: np.ndarray | None = None
    visible_length_mm: np.ndarray | None = None

    @property
    def frames(self) -> int:
        """The number of frames."""
        return len(self.truth)


def record_run(medium: str, seed: int) -> RecordedRun:
    """Record one PD insert-retract episode of the env in ``medium`` from ``reset(seed=seed)``."""
    env = NeedleInsertEnv(task="insert_retract", medium=medium)
    agent = make_agent("pd", "velocity")
    obs, info = env.reset(seed=seed)
    measured, truth, misaligned, inputs = [], [], [], []
    angle = np.deg2rad(info["params"]["insertion_angle_deg"])
    axis = np.array([np.cos(angle), np.sin(angle)])

    def log(i: dict[str, Any]) -> None:
        loc = i["localizer"]
        measured.append(loc["tip_mm"] if loc["detected"] else np.full(2, np.nan))
        truth.append(i["true_tip_mm"])
        misaligned.append(i["misaligned"])
        inputs.append(i["speed_mm_s"] * axis)  # the encoder's tip velocity

    log(info)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(agent.predict(obs)[0])
        log(info)
        done = term or trunc
    env.close()
    return RecordedRun(
        measured=np.array(measured, dtype=float),
        truth=np.array(truth, dtype=float),
        misaligned=np.array(misaligned, dtype=bool),
        velocity_input=np.array(inputs, dtype=float),
        success=bool(info["is_success"]),
        dt_s=env.base_config.dt_s,
    )


def record_runs(medium: str, runs: int, seed: int = 0, progress: bool = True) -> list[RecordedRun]:
    """:func:`record_run` for seeds ``seed``, ``seed + 1``, ..., ``seed + runs - 1``."""
    seeds = with_progress(range(runs), desc="runs", disable=not progress)
    return [record_run(medium, seed + k) for k in seeds]


def replay(run: RecordedRun, cfg: TrackerConfig) -> np.ndarray:
    """Per-frame Kalman error (mm) of one recorded run under a tracker config.

    With ``cfg.robot_velocity_input`` the encoder's velocity is the known input, as in the env;
    without it, the paper's constant-velocity model. The tracker starts at the true entry point
    (the robot knows it): ``run.start_mm``, or the first frame's.
    """
    tracker = KalmanTracker(cfg, run.dt_s)
    tracker.reset(initial_mm=run.truth[0] if run.start_mm is None else run.start_mm)
    errors = np.empty(len(run.truth))
    rows = zip(run.measured, run.truth, run.velocity_input, strict=True)
    for k, (z, true, u) in enumerate(rows):
        u = u if cfg.robot_velocity_input else None
        est = tracker.step(None if np.isnan(z[0]) else z, velocity_input_mm_s=u)
        errors[k] = np.linalg.norm(np.asarray(est.position_mm) - true)
    return errors


def rms(x: np.ndarray) -> float:
    """Root mean square of ``x``."""
    return float(np.sqrt(np.mean(np.square(x))))


def study(
    runs: Sequence[RecordedRun],
    base: TrackerConfig,
    accel_grid: Sequence[float] = ACCEL_GRID,
    std_grid: Sequence[float] = STD_GRID,
    progress: bool = True,
) -> dict[str, Any]:
    """Replay ``runs`` over the Q/R grid with the paper's constant-velocity model.

    Args:
        runs: The recorded runs.
        base: The env's tracker config; the grid replaces its Q and R and drops the velocity
            input. ``env_tracker_rmse_mm`` replays ``base`` itself.
        accel_grid: Process noise values (white-noise acceleration std, mm/s²), the grid's rows.
        std_grid: Measurement noise values (std, mm), the grid's columns.
        progress: Show a progress bar on stderr.

    Returns:
        The best setting and its RMS (pooled over all frames; ``best_run_rmse_*`` per run), the
        env tracker's RMS, the raw localizer's RMS over detected frames, the detected fraction
        and the whole grid (``grid_rmse_mm[i][j]`` for ``accel_grid[i]``, ``std_grid[j]``).
    """
    grid = np.full((len(accel_grid), len(std_grid)), np.nan)
    per_run: dict[tuple[int, int], list[float]] = {}
    cells = [(i, j) for i in range(len(accel_grid)) for j in range(len(std_grid))]
    for i, j in with_progress(cells, desc="Q/R grid", disable=not progress):
        cfg = dataclasses.replace(  # the paper's model: constant velocity, tuned Q and R
            base,
            process_accel_mm_s2=accel_grid[i],
            measurement_std_mm=std_grid[j],
            robot_velocity_input=False,
        )
        errs = [replay(r, cfg) for r in runs]
        grid[i, j] = rms(np.concatenate(errs))
        per_run[(i, j)] = [rms(e) for e in errs]
    bi, bj = np.unravel_index(np.nanargmin(grid), grid.shape)
    best_runs = per_run[(bi, bj)]
    raw = np.concatenate([np.linalg.norm(r.measured - r.truth, axis=1) for r in runs])
    return {
        "frames": int(sum(r.frames for r in runs)),
        "runs": len(runs),
        "success_rate": float(np.mean([r.success for r in runs])),
        "best_process_accel_mm_s2": accel_grid[bi],
        "best_measurement_std_mm": std_grid[bj],
        "best_rmse_mm": float(grid[bi, bj]),
        "best_run_rmse_min_mm": float(min(best_runs)),
        "best_run_rmse_max_mm": float(max(best_runs)),
        "env_tracker_rmse_mm": rms(np.concatenate([replay(r, base) for r in runs])),
        "env_tracker_uses_robot_velocity": bool(base.robot_velocity_input),
        "raw_localizer_rmse_mm": rms(raw[np.isfinite(raw)]),
        "detected_fraction": float(np.mean(np.isfinite(raw))),
        "grid_rmse_mm": grid.tolist(),
        "grid_accel_mm_s2": list(accel_grid),
        "grid_std_mm": list(std_grid),
    }


def env_tracker_config(medium: str) -> TrackerConfig:
    """The tracker config of the env in ``medium`` (what the controller sees through)."""
    return NeedleInsertEnv(medium=medium).base_config.tracker


def tracking_study(
    medium: str = "gelatin", runs: int = 50, seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Record ``runs`` episodes in ``medium`` and run :func:`study` with the env's tracker.

    Returns:
        ``{"medium": medium, **study(...)}``.

    Raises:
        ValueError: If ``runs`` is less than 1.
    """
    if runs < 1:
        raise ValueError(f"runs must be at least 1, got {runs}")
    base = env_tracker_config(medium)
    recorded = record_runs(medium, runs, seed, progress)
    return {"medium": medium, **study(recorded, base, progress=progress)}


def tuned_tracker(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """The best Q and R of a study as a config override (``{"tracker": {...}}``)."""
    return {
        "tracker": {
            "process_accel_mm_s2": result["best_process_accel_mm_s2"],
            "measurement_std_mm": result["best_measurement_std_mm"],
        }
    }
