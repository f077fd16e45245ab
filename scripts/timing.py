"""Reproduce Table I and the bin-packing speed-up (paper section V) on this machine.

For the faithful and the fast localizer: time each of the twelve steps over N frames, pack them
into K bins (exact DP), then measure the wall time per frame sequentially and through every
executor (the paper's bin-packed threads, a stage pipeline of threads, and whole frames on
worker processes), interleaving the runs so that load from other processes hits them alike; the
fastest is each mode's ``executor``. OpenCV runs single-threaded throughout
(cv2.setNumThreads(1), also in the worker processes): the speed-up measured is the executors'.

    python scripts/timing.py --frames 112 --bins 4 --json
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from needle_gym.config import load_config
from needle_gym.io import atomic_write, format_table, json_line
from needle_gym.pipeline.executors import (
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

# Table I of the paper: (mean ms, std ms, bin), and the per-frame figures of section VI-A4.
PAPER_STEPS = [(2.51, 0.41, 1), (0.92, 0.18, 1), (7.43, 1.22, 1), (0.42, 0.09, 1),
               (1.98, 0.39, 2), (0.10, 0.02, 2), (3.99, 0.55, 2), (0.31, 0.05, 3),
               (7.25, 1.13, 3), (0.31, 0.06, 3), (1.70, 0.21, 4), (3.31, 0.34, 4)]
PACED_FRACTION = 0.5  # the live source of the latency run, as a fraction of the measured rate
WHY_NOTE = (
    "why: threads overlap only while a step runs outside the GIL. OpenCV releases it inside its "
    "filters (the faithful steps are mostly large Gabor/median filters), so the paper's threads "
    "suffice there; the fast steps are many small NumPy calls on downscaled images that hold the "
    "GIL, so only worker processes (one interpreter and GIL each) run its frames side by side.")
PAPER_SEQUENTIAL_MS, PAPER_BINPACKED_MS, PAPER_REDUCTION_PCT = (35.01, 3.04), (13.28, 3.30), 56.0


def synthetic_frames(n: int, rng: np.random.Generator, cfg: Any) -> list[np.ndarray]:
    """Speckle-like frames with a bright needle advancing along the insertion axis."""
    g = cfg.geometry
    h, w, px = g.image_height_px, g.image_width_px, g.pixel_mm
    d = np.array([math.cos(math.radians(g.insertion_angle_deg)),
                  math.sin(math.radians(g.insertion_angle_deg))])
    entry = np.asarray(g.entry_mm) / px
    frames = []
    for i in range(n):
        speckle = rng.rayleigh(40.0, (h, w)).astype(np.float32)
        img = cv2.GaussianBlur(speckle, (0, 0), 1.2)
        tip = entry + d * (10.0 + 15.0 * i / max(n - 1, 1)) / px
        cv2.line(img, tuple(int(v) for v in entry), tuple(int(v) for v in tip), 220.0, 3)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return frames


def rendered_frames(n: int, rng: np.random.Generator, cfg: Any) -> list[np.ndarray] | None:
    """B-mode frames of an insertion from the project's renderer, or None if unavailable."""
    try:
        from needle_gym.geometry import ShaftGeometry
        from needle_gym.imaging.renderer import UltrasoundRenderer

        renderer = UltrasoundRenderer(cfg, rng)
        if not hasattr(renderer, "render"):
            return None
    except ImportError:
        return None
    g = cfg.geometry
    d = np.array([math.cos(math.radians(g.insertion_angle_deg)),
                  math.sin(math.radians(g.insertion_angle_deg)), 0.0])
    base = np.array([*g.entry_mm, 0.0])
    frames = []
    for i in tqdm(range(n), desc="render", leave=False, file=sys.stderr):
        shaft = ShaftGeometry(base, base + d * (10.0 + 15.0 * i / max(n - 1, 1)),
                              cfg.needle.diameter_mm)
        out = renderer.render(shaft=shaft)
        frame = out[0] if isinstance(out, tuple) else out
        frames.append(np.asarray(frame))
    return frames


def _ms_stats(values: list[float]) -> tuple[float, float]:
    return float(np.mean(values)), float(np.std(values))


def measure_mode(mode: str, frames: list[np.ndarray], bins_k: int, repeats: int,
                 cfg: Any) -> dict[str, Any]:
    """Table I, sequential and both executors for one localizer mode."""
    from needle_gym.localization.localizer import Localizer

    loc = Localizer(cfg.localizer, pixel_mm=cfg.geometry.pixel_mm,
                    reference_angle_deg=cfg.geometry.insertion_angle_deg, mode=mode)
    timings = time_steps(loc, frames, n_warmup=2)
    bins = pack_bins([t.mean_ms for t in timings], bins_k)
    reference = [loc.localize(f) for f in frames]
    seq_ms, frame_ms, runs = [], [], {k: [] for k in EXECUTORS}
    identical = True
    for _ in tqdm(range(repeats), desc=mode, leave=False, file=sys.stderr):
        t0 = time.perf_counter()
        steps = loc.steps()
        for f in frames:
            t1 = time.perf_counter()
            state = loc.start(f)
            for _, fn in steps:
                fn(state)
            loc.finish(state)
            frame_ms.append((time.perf_counter() - t1) * 1e3)
        seq_ms.append((time.perf_counter() - t0) * 1e3 / len(frames))
        for kind in EXECUTORS:
            tp = measure_throughput(make_executor(loc, bins, kind=kind, cv2_threads=1), frames)
            runs[kind].append(tp)
            identical &= all(results_equal(a, b, ignore=("step_ms",))
                             for a, b in zip(tp.results, reference, strict=True))
    seq = statistics.median(seq_ms)
    per_kind = {k: statistics.median(t.ms_per_frame for t in v) for k, v in runs.items()}
    best = min(per_kind, key=per_kind.get)
    best_run = min(runs[best], key=lambda t: abs(t.ms_per_frame - per_kind[best]))
    bp = per_kind[best]
    # Latency as a live source sees it: frames arriving at half the measured rate (headroom
    # for the other load on this machine), real-time mode. A saturated batch would only
    # measure the queue that max_in_flight allows.
    with make_executor(loc, bins, kind=best, drop_stale=True, cv2_threads=1) as ex:
        paced = replay(ex, frames, fps=PACED_FRACTION * 1e3 / bp)
        paced_dropped = ex.n_dropped
    identical &= all(results_equal(o.result, reference[o.index], ignore=("step_ms",))
                     for o in paced)
    paced_ms = [o.latency_s * 1e3 for o in paced]
    names = [t.name for t in timings]
    workers_n = os.cpu_count() or 1
    return {
        "steps": [{"name": t.name, "mean_ms": t.mean_ms, "std_ms": t.std_ms, "bin": b + 1}
                  for t, b in zip(timings, bin_of_step(bins), strict=True)],
        "sequential_ms_per_frame": seq,
        "binpacked_ms_per_frame": bp,
        "reduction_pct": 100.0 * (seq - bp) / seq,
        "binpacked_fps": 1e3 / bp,
        "latency_ms": float(np.mean(paced_ms)),
        "executor": best,
        "threads": workers_n if best == "processes" else len(bins),
        "_extra": {"per_kind_ms": per_kind, "frame_ms": _ms_stats(frame_ms),
                   "interval_std_ms": best_run.interval_std_ms, "identical": identical,
                   "batch_latency_ms": best_run.latency_mean_ms,
                   "paced_fps": PACED_FRACTION * 1e3 / bp,
                   "paced_dropped": paced_dropped, "paced_latency_ms": _ms_stats(paced_ms),
                   "bin_ms": bin_times([t.mean_ms for t in timings], bins), "names": names,
                   "detected_n": sum(r.detected for r in reference)},
    }


def print_mode(mode: str, res: dict[str, Any]) -> None:
    ex = res["_extra"]
    rows = []
    for i, s in enumerate(res["steps"]):
        pm, ps, pb = PAPER_STEPS[i] if i < len(PAPER_STEPS) else (math.nan, math.nan, "")
        rows.append([s["name"], f"{s['mean_ms']:.3f}", f"{s['std_ms']:.3f}", f"P{s['bin']}",
                     f"{pm:.2f} +/- {ps:.2f}", f"P{pb}"])
    total = sum(s["mean_ms"] for s in res["steps"])
    rows.append(["overall (sum)", f"{total:.3f}", "", "", "35.01 +/- 3.04", ""])
    print(f"\nTable I, {mode} localizer ({ex['detected_n']} frames detected)")
    print(format_table(["step", "mean ms", "std ms", "bin", "paper ms", "paper bin"], rows))
    print("bin totals (ms): " + ", ".join(f"P{i + 1} {t:.3f}" for i, t in enumerate(ex["bin_ms"])))
    fm, fs = ex["frame_ms"]
    rows = [["sequential", f"{res['sequential_ms_per_frame']:.3f}", f"{fm:.2f} +/- {fs:.2f}",
             "", f"{PAPER_SEQUENTIAL_MS[0]} +/- {PAPER_SEQUENTIAL_MS[1]}"]]
    for kind, ms in ex["per_kind_ms"].items():
        mark = " (default)" if kind == res["executor"] else ""
        red = 100.0 * (res["sequential_ms_per_frame"] - ms) / res["sequential_ms_per_frame"]
        rows.append([f"{kind}{mark}", f"{ms:.3f}", f"{1e3 / ms:.0f} fps", f"{red:.1f}%",
                     f"{PAPER_BINPACKED_MS[0]} +/- {PAPER_BINPACKED_MS[1]} ({PAPER_REDUCTION_PCT}%)"
                     if kind == "binpacked" else ""])
    print(format_table(["run", "ms/frame", "per frame / rate", "reduction", "paper"], rows))
    lm, ls = ex["paced_latency_ms"]
    print(f"{res['executor']}, {res['threads']} threads: latency arrival->result {lm:.2f} +/- "
          f"{ls:.2f} ms with a live source at {ex['paced_fps']:.0f} fps ({ex['paced_dropped']} "
          f"dropped), {ex['batch_latency_ms']:.1f} ms in the saturated batch; "
          f"interval between results +/- {ex['interval_std_ms']:.2f} ms")
    print(f"pipelined results identical to sequential: {ex['identical']}")
    print(WHY_NOTE)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=112, help="frames timed (the paper: 112)")
    ap.add_argument("--bins", type=int, default=4, help="bins K (the paper: 4)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repeats (median kept)")
    ap.add_argument("--modes", nargs="+", default=["faithful", "fast"],
                    choices=["faithful", "fast"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--synthetic", action="store_true", help="skip the B-mode renderer")
    ap.add_argument("--out", type=Path, help="also write the JSON object to this file")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.bins < 1 or args.repeats < 1:
        ap.error("--frames, --bins and --repeats must be >= 1")
    cv2.setNumThreads(1)
    cfg = load_config()
    rng = np.random.default_rng(args.seed)
    frames = None if args.synthetic else rendered_frames(args.frames, rng, cfg)
    source = "rendered B-mode" if frames is not None else "synthetic"
    frames = frames if frames is not None else synthetic_frames(args.frames, rng, cfg)
    print(f"{len(frames)} {source} frames {frames[0].shape}, {args.bins} bins, "
          f"{args.repeats} repeats, cv2 threads {cv2.getNumThreads()}")
    results = {m: measure_mode(m, frames, args.bins, args.repeats, cfg) for m in args.modes}
    for mode, res in results.items():
        print_mode(mode, res)
    identical = all(r["_extra"]["identical"] for r in results.values())
    out = {m: {k: v for k, v in r.items() if k != "_extra"} for m, r in results.items()}
    out["identical_outputs"] = identical
    line = json_line(out)
    if args.out:
        atomic_write(args.out, line + "\n")
    if args.json:
        print(line)
    return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
