"""The paper's Kalman study on its protocol: Q and R tuned by an optimizer, held-out RMS per run.

    runs = record_paper_runs("gelatin", 50)                       # paper_protocol
    study = paper_study(runs, env_tracker_config("gelatin"), "oracle", TipNoise())
    study.summary["run_rmse_min_mm"], study.summary["run_rmse_max_mm"]

For each state model (:data:`MODELS`: the paper's constant velocity; with ``sensing="image"``
also this project's encoder-velocity input) Q's and R's scalar are tuned by
:func:`~needle_gym.paper.tuning.minimize_log` on the pooled RMS of training runs.
The runs are split in two folds (even and odd seeds); each fold is evaluated with the Q and R
tuned on the other, so every run's RMS (``run_rmse_min_mm`` .. ``run_rmse_max_mm``, and the pooled
``rmse_mm``) is held out. ``best_q`` and ``best_r`` are tuned on all runs (what a user would
ship). Errors are Euclidean, in mm, over every frame (a frame without a measurement is bridged
by prediction). The raw measurement is scored on the same frames: on the frames that have one
(``..._detected``), and on all frames with the last measurement held (the entry before the
first: where the robot starts the track).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from needle_gym.config import TrackerConfig
from needle_gym.paper.protocol import (
    PAPER_RMSE_RANGE_MM,
    TipNoise,
    detection_by_visible_length,
    noisy_measurements,
    record_paper_runs,
    with_measurements,
)
from needle_gym.paper.replay import replay_batch
from needle_gym.paper.tracking_grid import RecordedRun, env_tracker_config, rms
from needle_gym.paper.tuning import TuneResult, minimize_log, surface
from needle_gym.progress import with_progress

R_BOUNDS_LOG10 = (-2.0, 1.0)  # measurement std 0.01 .. 10 mm
MAX_LAG_FRAMES = 5


@dataclass(frozen=True)
class ModelSpec:
    """A Kalman state model and the config field its Q scalar sets.

    Attributes:
        q_field: The TrackerConfig field tuned as Q.
        velocity_input: Whether the encoder's velocity drives the prediction.
        q_bounds_log10: The initial search range of Q's scalar (log10).
    """

    q_field: str
    velocity_input: bool
    q_bounds_log10: tuple[float, float]


MODELS = {
    # the paper's: Q = white-noise acceleration of this std (mm/s^2)
    "constant_velocity": ModelSpec("process_accel_mm_s2", False, (-1.0, 3.0)),
    # this project's: the encoder's velocity as input, Q = per-frame position std (mm)
    "encoder_velocity": ModelSpec("input_position_std_mm", True, (-3.0, 1.0)),
}


@dataclass(frozen=True)
class PaperStudy:
    """A study's JSON summary, and what its figures need.

    Attributes:
        summary: The figures (JSON-ready).
        surface: The constant-velocity model's RMS around its optimum (:func:`surface`).
        series: Per plotted run: ``time_s``, ``raw_error_mm``, ``kalman_error_mm``,
            ``misaligned``, ``label`` (the paper's Fig. 4).
    """

    summary: dict[str, Any]
    surface: dict[str, list]
    series: list[dict[str, Any]]


def model_config(base: TrackerConfig, model: str, q: float, r: float) -> TrackerConfig:
    """``base`` with the model's Q scalar ``q``, measurement std ``r`` and its velocity input."""
    spec = MODELS[model]
    return dataclasses.replace(base, **{spec.q_field: q}, measurement_std_mm=r,
                               robot_velocity_input=spec.velocity_input)  # fmt: skip


def pooled_rms(errors: Sequence[np.ndarray]) -> float:
    """RMS over all frames of all runs."""
    return rms(np.concatenate(list(errors)))


def tune(runs: Sequence[RecordedRun], base: TrackerConfig, model: str) -> TuneResult:
    """Q and R of ``model`` minimizing the pooled RMS over ``runs``."""
    return minimize_log(objective(runs, base, model),
                        (MODELS[model].q_bounds_log10, R_BOUNDS_LOG10))  # fmt: skip


def objective(
    runs: Sequence[RecordedRun], base: TrackerConfig, model: str
) -> Callable[[float, float], float]:
    """``(q, r) -> pooled RMS`` of ``model`` over ``runs``."""

    def rmse(q: float, r: float) -> float:
        return pooled_rms(replay_batch(runs, model_config(base, model, q, r)))

    return rmse


def held_measurements(run: RecordedRun) -> np.ndarray:
    """The measurements with the last one held over frames without one (the start before)."""
    held = np.empty_like(run.truth)
    last = run.truth[0] if run.start_mm is None else run.start_mm
    for k, z in enumerate(run.measured):
        last = last if np.isnan(z[0]) else z
        held[k] = last
    return held


def raw_errors(run: RecordedRun) -> np.ndarray:
    """Per-frame error of the raw measurement, the last one held (see :func:`held_measurements`)."""
    return np.linalg.norm(held_measurements(run) - run.truth, axis=1)


def _masked_rms(errors: Sequence[np.ndarray], masks: Sequence[np.ndarray]) -> float | None:
    picked = np.concatenate([e[m] for e, m in zip(errors, masks, strict=True)])
    return rms(picked) if picked.size else None


def _fold_report(res: TuneResult, test_errors: list[np.ndarray], seeds: list[int]) -> dict:
    return {"test_runs": seeds, "best_q": res.q, "best_r": res.r, "train_rmse_mm": res.value,
            "test_rmse_mm": pooled_rms(test_errors),
            "optimum_inside_range": res.inside}  # fmt: skip


def cross_fit(
    runs: Sequence[RecordedRun], base: TrackerConfig, model: str, folds: int = 2
) -> tuple[list[np.ndarray], list[dict[str, Any]]]:
    """Per-run errors, each run replayed with the Q and R tuned on the other folds."""
    errors: list[np.ndarray | None] = [None] * len(runs)
    reports = []
    for f in range(folds):
        test = list(range(f, len(runs), folds))
        train = [runs[i] for i in range(len(runs)) if i not in test] or list(runs)
        res = tune(train, base, model)
        cfg = model_config(base, model, res.q, res.r)
        for i, e in zip(test, replay_batch([runs[i] for i in test], cfg), strict=True):
            errors[i] = e
        reports.append(_fold_report(res, [errors[i] for i in test], test))
    return errors, reports  # type: ignore[return-value]


def model_report(runs: Sequence[RecordedRun], base: TrackerConfig, model: str) -> dict[str, Any]:
    """One model's figures: tuned on all runs, held-out RMS per run, the folds."""
    full = tune(runs, base, model)
    errors, folds = cross_fit(runs, base, model, folds=2 if len(runs) > 1 else 1)
    detected = [np.isfinite(r.measured[:, 0]) for r in runs]
    per_run = [rms(e) for e in errors]
    return {
        "q_name": MODELS[model].q_field, "r_name": "measurement_std_mm",
        "best_q": full.q, "best_r": full.r, "in_sample_rmse_mm": full.value,
        "optimum_inside_range": bool(full.inside and all(f["optimum_inside_range"] for f in folds)),
        "search_range_log10": {"q": list(full.bounds_log10[0]), "r": list(full.bounds_log10[1])},
        "range_widenings": full.widenings,
        "rmse_mm": pooled_rms(errors), "run_rmse_min_mm": min(per_run),
        "run_rmse_max_mm": max(per_run), "run_rmse_mm": per_run,
        "rmse_mm_detected": _masked_rms(errors, detected),
        "rmse_mm_undetected": _masked_rms(errors, [~m for m in detected]),
        "folds": folds, "held_out": len(folds) > 1, "_errors": errors,
    }  # fmt: skip


def _axis(run: RecordedRun) -> np.ndarray:
    start = run.truth[0] if run.start_mm is None else run.start_mm
    d = run.truth - start
    far = d[np.argmax(np.linalg.norm(d, axis=1))]
    n = np.linalg.norm(far)
    return far / n if n > 0 else np.array([1.0, 0.0])


def measurement_report(runs: Sequence[RecordedRun]) -> dict[str, Any]:
    """What the measurements add: misses, bias along and across the axis, lag, misalignment."""
    det = [np.isfinite(r.measured[:, 0]) for r in runs]
    along, across = [], []
    for r, m in zip(runs, det, strict=True):
        a = _axis(r)
        e = r.measured[m] - r.truth[m]
        along.append(e @ a)
        across.append(e @ np.array([-a[1], a[0]]))
    lag_rms = []
    for lag in range(MAX_LAG_FRAMES + 1):
        e = [np.linalg.norm(r.measured[lag:][m[lag:]] - r.truth[: len(r.truth) - lag][m[lag:]],
                            axis=1) for r, m in zip(runs, det, strict=True)]  # fmt: skip
        lag_rms.append(pooled_rms(e))
    mis = [r.misaligned for r in runs]
    raw_all = [raw_errors(r) for r in runs]
    half = np.concatenate([np.arange(r.frames) < r.frames // 2 for r in runs])
    missed = ~np.concatenate(det)
    return {
        "detected_fraction": float(np.mean(np.concatenate(det))),
        "undetected_fraction_insert": float(np.mean(missed[half])),
        "undetected_fraction_retract": float(np.mean(missed[~half])),
        "misaligned_fraction": float(np.mean(np.concatenate(mis))),
        "bias_along_axis_mm": float(np.mean(np.concatenate(along))),
        "bias_across_axis_mm": float(np.mean(np.concatenate(across))),
        "lag_frames": int(np.argmin(lag_rms)), "rmse_mm_by_lag": lag_rms,
        "rmse_mm_all_frames": pooled_rms(raw_all), "rmse_mm_detected": _masked_rms(raw_all, det),
        "rmse_mm_misaligned": _masked_rms(raw_all, mis),
        "rmse_mm_aligned": _masked_rms(raw_all, [~m for m in mis]),
    }  # fmt: skip


def measure(
    runs: Sequence[RecordedRun], sensing: str, noise: TipNoise, seed: int = 0
) -> list[RecordedRun]:
    """The runs with the measurement of ``sensing``: the noise model's (``oracle``, seeded:
    run ``k`` draws from ``SeedSequence(seed).spawn``'s k-th child) or the localizer's."""
    if sensing == "image":
        return list(runs)
    children = np.random.SeedSequence(seed).spawn(len(runs))
    return [with_measurements(r, noisy_measurements(r, noise, np.random.default_rng(c)))
            for r, c in zip(runs, children, strict=True)]  # fmt: skip


def _series(runs: Sequence[RecordedRun], errors: list[np.ndarray], n: int) -> list[dict]:
    """Fig. 4's runs: the best, the median and the worst held-out run (``n`` of them)."""
    order = np.argsort([rms(e) for e in errors])
    picks = sorted({int(order[i]) for i in np.linspace(0, len(order) - 1, n).round().astype(int)})
    return [{"label": f"run {i} (RMS {rms(errors[i]):.2f} mm)",
             "time_s": (np.arange(1, runs[i].frames + 1) * runs[i].dt_s).tolist(),
             "raw_error_mm": raw_errors(runs[i]).tolist(), "kalman_error_mm": errors[i].tolist(),
             "detected": np.isfinite(runs[i].measured[:, 0]).tolist(),
             "misaligned": runs[i].misaligned.tolist()} for i in picks]  # fmt: skip


def paper_study(
    runs: Sequence[RecordedRun],
    base: TrackerConfig,
    sensing: str = "oracle",
    noise: TipNoise | None = None,
    seed: int = 0,
    progress: bool = True,
) -> PaperStudy:
    """Tune, cross-fit and report the Kalman filter on the paper's protocol.

    Args:
        runs: Recorded paper runs (:func:`~needle_gym.paper.protocol.record_paper_runs`).
        base: The env's tracker config (gate, restart, initial velocity std are kept).
        sensing: ``oracle`` (truth through ``noise``) or ``image`` (the recorded localizer).
        noise: The tip measurement noise model for ``oracle`` (default :class:`TipNoise`).
        seed: Seed of the noise model.
        progress: Show a progress bar on stderr.

    Returns:
        The summary (the constant-velocity model's figures at the top level, every model under
        ``models``, the raw measurement's under ``raw_measurement_*`` and, with ``image``,
        ``raw_localizer_*``), the RMS surface and Fig. 4's series.
    """
    noise = noise or TipNoise()
    measured = measure(runs, sensing, noise, seed)
    names = ("constant_velocity",) + (("encoder_velocity",) if sensing == "image" else ())
    models = {m: model_report(measured, base, m)
              for m in with_progress(names, desc="tuning", disable=not progress)}
    cv = models["constant_velocity"]
    raw = measurement_report(measured)
    summary = _summary(measured, sensing, noise, seed, cv, raw, models)
    rms_surface = surface(objective(measured, base, "constant_velocity"),
                          (cv["best_q"], cv["best_r"]), 1.0, 15)  # fmt: skip
    return PaperStudy(summary, rms_surface, _series(measured, cv["_errors"], 3))


def _summary(
    runs: Sequence[RecordedRun], sensing: str, noise: TipNoise, seed: int,
    cv: dict[str, Any], raw: dict[str, Any], models: dict[str, dict[str, Any]],
) -> dict[str, Any]:  # fmt: skip
    keys = ("run_rmse_min_mm", "run_rmse_max_mm", "rmse_mm", "best_q", "best_r",
            "optimum_inside_range", "rmse_mm_detected", "rmse_mm_undetected", "q_name",
            "r_name", "in_sample_rmse_mm", "search_range_log10", "held_out")  # fmt: skip
    out: dict[str, Any] = {
        "protocol": "paper", "sensing": sensing,
        "noise_model": dataclasses.asdict(noise) | {"seed": seed} if sensing == "oracle" else None,
        "frames": int(sum(r.frames for r in runs)), "runs": len(runs),
        "frames_per_run": sorted({r.frames for r in runs}),
        "complete_runs": int(sum(r.success for r in runs)),
        **{k: cv[k] for k in keys},
        "paper_run_rmse_range_mm": list(PAPER_RMSE_RANGE_MM),
        "overlaps_paper_range": bool(cv["run_rmse_min_mm"] <= PAPER_RMSE_RANGE_MM[1]
                                     and cv["run_rmse_max_mm"] >= PAPER_RMSE_RANGE_MM[0]),
        "raw_measurement_rmse_mm_all_frames": raw["rmse_mm_all_frames"],
        "raw_measurement_rmse_mm_detected": raw["rmse_mm_detected"],
        "measurement": raw,
        "models": {m: {k: v for k, v in rep.items() if not k.startswith("_")}
                   for m, rep in models.items()},
    }  # fmt: skip
    if sensing == "image":
        out["raw_localizer_rmse_mm_all_frames"] = raw["rmse_mm_all_frames"]
        out["raw_localizer_rmse_mm_detected"] = raw["rmse_mm_detected"]
    return out


def paper_tracking_study(
    medium: str = "gelatin",
    runs: int = 50,
    seed: int = 0,
    sensing: str = "oracle",
    noise: TipNoise | None = None,
    progress: bool = True,
    localizer: str = "gabor",
    localizer_settings: dict[str, Any] | None = None,
) -> PaperStudy:
    """Record ``runs`` paper runs in ``medium`` (``localizer``: the image localizer's name) and
    run :func:`paper_study` on them.

    Raises:
        ValueError: If ``runs`` is less than 1 or ``sensing`` unknown.
    """
    if runs < 1:
        raise ValueError(f"runs must be at least 1, got {runs}")
    recorded = record_paper_runs(medium, runs, seed, sensing, progress, localizer,
                                 localizer_settings)  # fmt: skip
    study = paper_study(recorded, env_tracker_config(medium), sensing, noise, seed, progress)
    summary = {"medium": medium, **study.summary}
    if localizer != "gabor":  # the default's summary stays as it was
        summary["localizer"] = localizer
    if localizer_settings:
        summary["localizer_settings"] = dict(localizer_settings)
    if sensing == "image":
        summary["detection_by_visible_length"] = detection_by_visible_length(recorded)
    return dataclasses.replace(study, summary=summary)


def tuned_trackers(summary: dict[str, Any]) -> dict[str, dict[str, dict[str, Any]]]:
    """Each model's tuned Q and R as a config override, by model name."""
    return {m: {"tracker": {rep["q_name"]: rep["best_q"], "measurement_std_mm": rep["best_r"],
                            "robot_velocity_input": MODELS[m].velocity_input}}
            for m, rep in summary["models"].items()}  # fmt: skip
