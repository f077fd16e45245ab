"""Table I and the bin-packing speed-up (paper section V), measured on this machine.

For a localizer mode: time each of the twelve steps over N frames, pack them into K bins (exact
DP), then measure the wall time per frame sequentially and through every executor of
:mod:`needle_gym.pipeline` (the paper's bin-packed threads, a stage pipeline of threads, whole
frames on worker processes), interleaving the runs so that load from other processes hits them
alike; the fastest is the mode's best executor. OpenCV runs single-threaded throughout
(``cv2.setNumThreads(1)``, also in the worker processes): the speed-up measured is the
executors'.

    from needle_gym.config import load_config
    from needle_gym.paper.table1 import measure_mode, rendered_frames
    cfg = load_config()
    frames = rendered_frames(112, np.random.default_rng(0), cfg)
    table = measure_mode("faithful", frames, n_bins=4, repeats=3, cfg=cfg)

Deprecated keys: ``binpacked_ms_per_frame`` and ``binpacked_fps`` are aliases of
``best_executor_ms_per_frame`` and ``best_executor_fps`` (they always held the best executor's
figures, whichever it is, not the bin-packed executor's), kept for one release.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from needle_gym.config import SimConfig
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.localization import Localizer
from needle_gym.pipeline import (
    EXECUTORS,
    bin_of_step,
    bin_times,
    make_executor,
    measure_throughput,
    pack_bins,
    replay,
    results_equal,
    time_steps,
)
from needle_gym.progress import with_progress

# Table I of the paper: (mean ms, std ms, bin) of each step, and the per-frame figures of
# section VI-A4.
PAPER_STEPS = ((2.51, 0.41, 1), (0.92, 0.18, 1), (7.43, 1.22, 1), (0.42, 0.09, 1),
               (1.98, 0.39, 2), (0.10, 0.02, 2), (3.99, 0.55, 2), (0.31, 0.05, 3),
               (7.25, 1.13, 3), (0.31, 0.06, 3), (1.70, 0.21, 4), (3.31, 0.34, 4))
PAPER_SEQUENTIAL_MS = (35.01, 3.04)
PAPER_BINPACKED_MS = (13.28, 3.30)
PAPER_REDUCTION_PCT = 56.0
PACED_FRACTION = 0.5  # the live source of the latency run, as a fraction of the measured rate
# Insertion depths (mm along the axis) of the first and the last frame.
FIRST_DEPTH_MM, DEPTH_SPAN_MM = 10.0, 15.0
# Old key -> new key of measure_mode's result (the old keys are kept for one release).
DEPRECATED_ALIASES = {"binpacked_ms_per_frame": "best_executor_ms_per_frame",
                      "binpacked_fps": "best_executor_fps"}


def _depth_mm(i: int, n: int) -> float:
    return FIRST_DEPTH_MM + DEPTH_SPAN_MM * i / max(n - 1, 1)


def synthetic_frames(n: int, rng: np.random.Generator, cfg: SimConfig) -> list[np.ndarray]:
    """Speckle-like frames with a bright needle advancing along the insertion axis.

    Args:
        n: number of frames.
        rng: the speckle's generator.
        cfg: the simulation config (image size, pixel spacing, entry and insertion angle).
    """
    g = cfg.geometry
    h, w, px = g.image_height_px, g.image_width_px, g.pixel_mm
    d = axis_direction(g.insertion_angle_deg)
    entry = np.asarray(g.entry_mm) / px
    frames = []
    for i in range(n):
        speckle = rng.rayleigh(40.0, (h, w)).astype(np.float32)
        img = cv2.GaussianBlur(speckle, (0, 0), 1.2)
        tip = entry + d * _depth_mm(i, n) / px
        cv2.line(img, tuple(int(v) for v in entry), tuple(int(v) for v in tip), 220.0, 3)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return frames


def rendered_frames(n: int, rng: np.random.Generator, cfg: SimConfig,
                    progress: bool = True) -> list[np.ndarray]:
    """B-mode frames of an insertion (the needle advancing along the axis) from the renderer.

    Args:
        n: number of frames.
        rng: the renderer's generator.
        cfg: the simulation config.
        progress: show a progress bar on stderr.
    """
    g = cfg.geometry
    d = np.r_[axis_direction(g.insertion_angle_deg), 0.0]
    base = np.array([*g.entry_mm, 0.0])
    renderer = UltrasoundRenderer(cfg, rng)
    frames = []
    for i in with_progress(range(n), desc="render", disable=not progress):
        shaft = ShaftGeometry(base, base + d * _depth_mm(i, n), cfg.needle.diameter_mm)
        frame, _ = renderer.render(shaft=shaft)
        frames.append(np.asarray(frame))
    return frames


def mean_std(values: Iterable[float]) -> tuple[float, float]:
    """(mean, standard deviation) of ``values`` as plain floats."""
    arr = np.asarray(list(values), dtype=float)
    return float(arr.mean()), float(arr.std())


def sequential_run(loc: Localizer, frames: Sequence[np.ndarray]) -> tuple[float, list[float]]:
    """One sequential pass through ``frames``: ms per frame overall, and each frame's ms."""
    frame_ms = []
    t0 = time.perf_counter()
    steps = loc.steps()
    for f in frames:
        t1 = time.perf_counter()
        state = loc.start(f)
        for _, fn in steps:
            fn(state)
        loc.finish(state)
        frame_ms.append((time.perf_counter() - t1) * 1e3)
    return (time.perf_counter() - t0) * 1e3 / len(frames), frame_ms


def measure_mode(mode: str, frames: Sequence[np.ndarray], n_bins: int, repeats: int,
                 cfg: SimConfig, progress: bool = True) -> dict[str, Any]:
    """Table I, the sequential run and every executor for one localizer mode.

    Args:
        mode: the localizer mode, ``"faithful"`` or ``"fast"``.
        frames: the frames timed (at least one).
        n_bins: bins K of the packing.
        repeats: interleaved repeats of the sequential and executor runs (medians are kept).
        cfg: the simulation config (localizer, pixel spacing, reference angle).
        progress: show a progress bar on stderr.

    Returns:
        ``steps`` (name, mean_ms, std_ms, bin of each step), ``sequential_ms_per_frame``,
        ``best_executor_ms_per_frame``, ``reduction_pct``, ``best_executor_fps``,
        ``latency_ms`` (with a live source at :data:`PACED_FRACTION` of the best rate),
        ``executor`` (the best one's name), ``threads`` (its threads or worker processes), the
        deprecated aliases of :data:`DEPRECATED_ALIASES`, and ``_extra``: figures for the table
        (not for JSON) with ``identical`` (every executor's results equal the sequential ones).
    """
    if len(frames) == 0 or n_bins < 1 or repeats < 1:
        raise ValueError("measure_mode needs frames, n_bins >= 1 and repeats >= 1")
    cv2.setNumThreads(1)
    loc = Localizer(cfg.localizer, pixel_mm=cfg.geometry.pixel_mm,
                    reference_angle_deg=cfg.geometry.insertion_angle_deg, mode=mode)
    timings = time_steps(loc, frames, n_warmup=2)
    bins = pack_bins([t.mean_ms for t in timings], n_bins)
    reference = [loc.localize(f) for f in frames]
    seq_ms, frame_ms, runs = [], [], {k: [] for k in EXECUTORS}
    identical = True
    for _ in with_progress(range(repeats), desc=mode, disable=not progress):
        ms, per_frame = sequential_run(loc, frames)
        seq_ms.append(ms)
        frame_ms += per_frame
        for kind in EXECUTORS:
            tp = measure_throughput(make_executor(loc, bins, kind=kind, cv2_threads=1), frames)
            runs[kind].append(tp)
            identical &= all(results_equal(a, b, ignore=("step_ms",))
                             for a, b in zip(tp.results, reference, strict=True))
    seq = statistics.median(seq_ms)
    per_kind = {k: statistics.median(t.ms_per_frame for t in v) for k, v in runs.items()}
    best = min(per_kind, key=per_kind.get)
    best_run = min(runs[best], key=lambda t: abs(t.ms_per_frame - per_kind[best]))
    best_ms = per_kind[best]
    # Latency as a live source sees it: frames arriving at half the measured rate (headroom
    # for the other load on this machine), real-time mode. A saturated batch would only
    # measure the queue that max_in_flight allows.
    paced_fps = PACED_FRACTION * 1e3 / best_ms
    with make_executor(loc, bins, kind=best, drop_stale=True, cv2_threads=1) as ex:
        paced = replay(ex, frames, fps=paced_fps)
        paced_dropped = ex.n_dropped
    identical &= all(results_equal(o.result, reference[o.index], ignore=("step_ms",))
                     for o in paced)
    paced_ms = [o.latency_s * 1e3 for o in paced]
    n_workers = os.cpu_count() or 1
    out: dict[str, Any] = {
        "steps": [{"name": t.name, "mean_ms": t.mean_ms, "std_ms": t.std_ms, "bin": b + 1}
                  for t, b in zip(timings, bin_of_step(bins), strict=True)],
        "sequential_ms_per_frame": seq,
        "best_executor_ms_per_frame": best_ms,
        "reduction_pct": 100.0 * (seq - best_ms) / seq,
        "best_executor_fps": 1e3 / best_ms,
        "latency_ms": float(np.mean(paced_ms)),
        "executor": best,
        "threads": n_workers if best == "processes" else len(bins),
    }
    out.update({old: out[new] for old, new in DEPRECATED_ALIASES.items()})
    out["_extra"] = {
        "per_kind_ms": per_kind, "frame_ms": mean_std(frame_ms),
        "interval_std_ms": best_run.interval_std_ms, "identical": identical,
        "batch_latency_ms": best_run.latency_mean_ms, "paced_fps": paced_fps,
        "paced_dropped": paced_dropped, "paced_latency_ms": mean_std(paced_ms),
        "bin_ms": bin_times([t.mean_ms for t in timings], bins),
        "names": [t.name for t in timings], "n_detected": sum(r.detected for r in reference),
    }
    return out


def timing_report(results: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The JSON-ready report of :func:`measure_mode` results by mode.

    Returns:
        One entry per mode (without ``_extra``), ``identical_outputs`` (every executor gave the
        sequential results in every mode) and ``deprecated_keys`` (old key -> new key).
    """
    out: dict[str, Any] = {m: {k: v for k, v in r.items() if k != "_extra"}
                           for m, r in results.items()}
    out["identical_outputs"] = all(r["_extra"]["identical"] for r in results.values())
    out["deprecated_keys"] = dict(DEPRECATED_ALIASES)
    return out
