"""The paper's simulation protocol (section VI.B.1): recorded runs and the tip measurement model.

    runs = record_paper_runs("gelatin", runs=50, sensing="oracle")
    measured = noisy_measurements(runs[0], TipNoise(), np.random.default_rng(0))

A run is a PD-controlled insertion then a retraction *of equal duration*: :data:`PHASE_FRAMES`
(111) steps towards the target, then 111 steps back to the entry, dt = 50 ms, so 222 frames a
run and 11,100 over the paper's 50 runs. The study drives the phases itself, by the clock: the
env's ``insert_retract`` task turns back only after the tip has rested on the target for the
dwell and ends when the tip is back, so its phases (and runs) have lengths that vary with the
target depth. Here the task's own turn is switched off (a dwell longer than the run) and the PD
agent is told to retract (its ``retracting`` observation) at frame 111; the time limit ends the
run at frame 222. The PD reaches the target within about 60 frames and holds it, then returns
and rests at the entry, as the paper's equal-duration protocol implies.

The paper feeds its Kalman filter a *tip measurement noise model*. :class:`TipNoise` is ours:
the true tip plus isotropic Gaussian noise whose 2D RMS is the bench's measured tip error
(1.17 mm RMS, 1.22 ± 1.22 mm), and, in the frames the env marks as misaligned, either no
measurement (``drop``: the needle is not visible, as in the paper's Fig. 3), the point where the
shaft crosses the image plane (``jump``: section III's plane-crossing tip) or nothing special
(``none``). Every frame's image-localizer output is recorded too, for ``sensing="image"``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from needle_gym.envs.needle_insert import NeedleInsertEnv
from needle_gym.envs.observation import OBS_INDEX
from needle_gym.paper.tracking_grid import RecordedRun
from needle_gym.progress import with_progress
from needle_gym.registry import make_agent

PAPER_RUNS = 50
PHASE_FRAMES = 111  # 11,100 frames / 50 runs / 2 phases
PAPER_FRAMES_PER_RUN = 2 * PHASE_FRAMES
PAPER_DT_S = 0.05
PAPER_RMSE_RANGE_MM = (0.25, 0.84)  # the paper's min and max run RMS of the Kalman filter
BENCH_TIP_RMS_MM = 1.17  # the paper's bench: tip error RMS over 38 images
SENSING = ("oracle", "image")
MISALIGNMENT = ("drop", "jump", "none")
JUMP_FRACTION = (0.3, 0.9)  # where along the shaft a misaligned plane crosses it (from the entry)
# bands of visible shaft length for the detection report: a real scanner shows a needle a few
# millimetres into the tissue, so from 2 mm of shaft in the plane a localizer should find it
VISIBLE_BANDS_MM = (0.0, 2.0, 5.0, 10.0, 20.0, float("inf"))
SHORT_NEEDLE_MM = 2.0
FAR_OFF_MM = 2.0  # a detection this far from the true tip is counted apart: not this needle's tip


@dataclass(frozen=True)
class TipNoise:
    """The tip measurement noise model fed to the Kalman filter with ``sensing="oracle"``.

    Attributes:
        rms_mm: 2D RMS of the Gaussian tip error (per-axis std ``rms_mm / sqrt(2)``).
        misalignment: What a misaligned frame measures: ``drop`` (nothing), ``jump`` (the
            plane-crossing point on the shaft, drawn once per misalignment event) or ``none``.
    """

    rms_mm: float = BENCH_TIP_RMS_MM
    misalignment: str = "drop"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.rms_mm) and self.rms_mm >= 0):
            raise ValueError(f"rms_mm={self.rms_mm!r}: expected a number >= 0")
        if self.misalignment not in MISALIGNMENT:
            raise ValueError(
                f"misalignment={self.misalignment!r}: expected one of {', '.join(MISALIGNMENT)}"
            )


def paper_env(medium: str, sensing: str, localizer: str = "gabor",
              localizer_settings: dict[str, Any] | None = None) -> NeedleInsertEnv:  # fmt: skip
    """The env of one paper run: dt 50 ms, the task's own turn off, 222 frames then truncated;
    ``localizer`` names the image localizer (``sensing="image"``), ``localizer_settings``
    override its config section's values."""
    if sensing not in SENSING:
        raise ValueError(f"sensing={sensing!r}: expected one of {', '.join(SENSING)}")
    env = {
        "tip_sensing": sensing,
        "dwell_s": 60.0,  # longer than a run: the study, not the task, turns the needle back
        "time_limit_s": PAPER_FRAMES_PER_RUN * PAPER_DT_S,
    }
    return NeedleInsertEnv(task="insert_retract", medium=medium, env=env, dt_s=PAPER_DT_S,
                           localizer={"name": localizer, **(localizer_settings or {})})


def _log_frame(info: dict[str, Any], axis: np.ndarray, rows: dict[str, list]) -> None:
    loc = info["localizer"]
    rows["measured"].append(loc["tip_mm"] if loc["detected"] else np.full(2, np.nan))
    rows["truth"].append(info["true_tip_mm"])
    rows["misaligned"].append(info["misaligned"])
    rows["velocity_input"].append(info["speed_mm_s"] * axis)  # the encoder's tip velocity
    rows["visible_length_mm"].append(float(info["visible"]["length_mm"]))


def record_paper_run(medium: str, seed: int, sensing: str = "oracle", localizer: str = "gabor",
                     localizer_settings: dict[str, Any] | None = None) -> RecordedRun:
    """One paper run from ``reset(seed=seed)``: 111 PD frames in, 111 out (module docstring).

    The rows are the 222 frames after each step; ``start_mm`` is the reset's true tip (the
    entry point, where the robot starts the track); ``success``: the run went all 222 frames
    without a failure (force limit, overshoot, leaving the ROI).
    """
    env = paper_env(medium, sensing, localizer, localizer_settings)
    agent = make_agent("pd", env.base_config.env.control_mode)
    obs, info = env.reset(seed=seed)
    start = np.asarray(info["true_tip_mm"], dtype=float)
    angle = np.deg2rad(info["params"]["insertion_angle_deg"])
    axis = np.array([np.cos(angle), np.sin(angle)])
    rows: dict[str, list] = {"measured": [], "truth": [], "misaligned": [], "velocity_input": [],
                             "visible_length_mm": []}  # fmt: skip
    for k in range(PAPER_FRAMES_PER_RUN):
        seen = np.array(obs, dtype=np.float32)
        seen[OBS_INDEX["retracting"]] = float(k >= PHASE_FRAMES)  # equal durations
        obs, _, term, trunc, info = env.step(agent.predict(seen)[0])
        _log_frame(info, axis, rows)
        if term or trunc:
            break
    env.close()
    return RecordedRun(
        measured=np.array(rows["measured"], dtype=float),
        truth=np.array(rows["truth"], dtype=float),
        misaligned=np.array(rows["misaligned"], dtype=bool),
        velocity_input=np.array(rows["velocity_input"], dtype=float),
        success=info["failure"] is None and len(rows["truth"]) == PAPER_FRAMES_PER_RUN,
        dt_s=env.base_config.dt_s,
        start_mm=start,
        visible_length_mm=np.array(rows["visible_length_mm"], dtype=float),
    )


def record_paper_runs(
    medium: str, runs: int, seed: int = 0, sensing: str = "oracle", progress: bool = True,
    localizer: str = "gabor", localizer_settings: dict[str, Any] | None = None,
) -> list[RecordedRun]:
    """:func:`record_paper_run` for seeds ``seed`` .. ``seed + runs - 1``."""
    seeds = with_progress(range(runs), desc=f"paper runs ({sensing})", disable=not progress)
    return [record_paper_run(medium, seed + k, sensing, localizer, localizer_settings)
            for k in seeds]  # fmt: skip


def _events(flags: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in ``flags``."""
    edges = np.diff(np.concatenate([[0], flags.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def noisy_measurements(run: RecordedRun, noise: TipNoise, rng: np.random.Generator) -> np.ndarray:
    """The truth through ``noise``: (n, 2) measured tips in mm, NaN where nothing is measured."""
    std = noise.rms_mm / np.sqrt(2.0)
    measured = run.truth + rng.normal(0.0, std, run.truth.shape)
    if noise.misalignment == "none":
        return measured
    start = run.truth[0] if run.start_mm is None else run.start_mm
    for a, b in _events(run.misaligned):
        if noise.misalignment == "drop":
            measured[a:b] = np.nan
        else:  # the plane cuts the shaft between the entry and the tip
            u = rng.uniform(*JUMP_FRACTION)
            crossing = start + u * (run.truth[a:b] - start)
            measured[a:b] = crossing + rng.normal(0.0, std, crossing.shape)
    return measured


def with_measurements(run: RecordedRun, measured: np.ndarray) -> RecordedRun:
    """``run`` with its measurements replaced (e.g. by :func:`noisy_measurements`)."""
    if measured.shape != run.truth.shape:
        raise ValueError(f"measured has shape {measured.shape}, expected {run.truth.shape}")
    return dataclasses.replace(run, measured=np.asarray(measured, dtype=float))


def detection_by_visible_length(runs: list[RecordedRun],
                                bands: tuple[float, ...] = VISIBLE_BANDS_MM) -> dict[str, Any]:
    """How often the localizer found the needle, by the length of shaft the frame shows.

    Returns:
        ``bands``: per band ``[low, high)`` mm (high None: no bound), its frames, detections,
        rate, the detections' median tip error and how many lie more than :data:`FAR_OFF_MM`
        from the true tip (``off_by_2mm``), in the insertion and the retraction phase apart;
        ``at_least_2mm`` (:data:`SHORT_NEEDLE_MM`): the same over every frame showing that much
        shaft or more.

    Raises:
        ValueError: a run recorded without the visible length.
    """
    if any(r.visible_length_mm is None for r in runs):
        raise ValueError("detection_by_visible_length: runs recorded without visible_length_mm")
    length = np.concatenate([r.visible_length_mm for r in runs])
    found = np.concatenate([np.isfinite(r.measured[:, 0]) for r in runs])
    error = np.concatenate([np.hypot(*(r.measured - r.truth).T) for r in runs])
    back = np.concatenate([np.arange(r.frames) >= PHASE_FRAMES for r in runs])

    def rate(mask: np.ndarray) -> dict[str, Any]:
        n, hit = int(mask.sum()), mask & found
        # a detection's rate says nothing without where it lies: a chain of speckle near the
        # entry counts as found too
        return {"frames": n, "detected": int(hit.sum()),
                "detection_rate": float(found[mask].mean()) if n else None,
                "tip_error_median_mm": float(np.median(error[hit])) if hit.any() else None,
                f"off_by_{FAR_OFF_MM:g}mm": int((error[hit] > FAR_OFF_MM).sum())}  # fmt: skip

    rows = []
    for lo, hi in zip(bands[:-1], bands[1:], strict=True):
        band = (length >= lo) & (length < hi)
        rows.append({"band_mm": [lo, hi if np.isfinite(hi) else None], **rate(band),
                     "insertion": rate(band & ~back),
                     "retraction": rate(band & back)})  # fmt: skip
    return {"bands": rows, f"at_least_{SHORT_NEEDLE_MM:g}mm": rate(length >= SHORT_NEEDLE_MM)}
