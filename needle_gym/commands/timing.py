"""Table I and the bin-packing speed-up (paper section V) on this machine: `needle-gym timing`.

For the faithful and the fast localizer: each step's time over N frames, the packing into K bins,
and the wall time per frame sequentially and through every executor
(:mod:`needle_gym.paper.table1`). With ``--json`` the last stdout line is one JSON object:
per mode ``steps``, ``sequential_ms_per_frame``, ``best_executor_ms_per_frame``,
``reduction_pct``, ``best_executor_fps``, ``latency_ms``, ``executor``, ``threads`` (and the
deprecated aliases ``binpacked_ms_per_frame``, ``binpacked_fps``), then ``identical_outputs``
and ``deprecated_keys``. The exit code is 1 when an executor's results differ from the
sequential ones.

    needle-gym timing --frames 112 --bins 4 --json
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from needle_gym.commands.options import add_markdown_option, new_parser
from needle_gym.config import LOCALIZER_MODES, load_config
from needle_gym.io import atomic_write, format_table, json_line
from needle_gym.pages import publish
from needle_gym.paper.table1 import (
    PAPER_BINPACKED_MS,
    PAPER_REDUCTION_PCT,
    PAPER_SEQUENTIAL_MS,
    PAPER_STEPS,
    measure_mode,
    rendered_frames,
    synthetic_frames,
    timing_report,
)

WHY_NOTE = (
    "why: threads overlap only while a step runs outside the GIL. OpenCV releases it inside its "
    "filters (the faithful steps are mostly large Gabor/median filters), so the paper's threads "
    "suffice there; the fast steps are many small NumPy calls on downscaled images that hold the "
    "GIL, so only worker processes (one interpreter and GIL each) run its frames side by side.")

DESCRIPTION = "Table I and the bin-packing speed-up (paper section V) on this machine."


def print_mode(mode: str, res: dict[str, Any]) -> None:
    """Table I of one mode against the paper's, then the executors' rates and latency."""
    ex = res["_extra"]
    rows = []
    for i, s in enumerate(res["steps"]):
        pm, ps, pb = PAPER_STEPS[i] if i < len(PAPER_STEPS) else (math.nan, math.nan, "")
        rows.append([s["name"], f"{s['mean_ms']:.3f}", f"{s['std_ms']:.3f}", f"P{s['bin']}",
                     f"{pm:.2f} +/- {ps:.2f}", f"P{pb}"])
    total = sum(s["mean_ms"] for s in res["steps"])
    rows.append(["overall (sum)", f"{total:.3f}", "", "",
                 f"{PAPER_SEQUENTIAL_MS[0]} +/- {PAPER_SEQUENTIAL_MS[1]}", ""])
    print(f"\nTable I, {mode} localizer ({ex['n_detected']} frames detected)")
    print(format_table(["step", "mean ms", "std ms", "bin", "paper ms", "paper bin"], rows))
    print("bin totals (ms): " + ", ".join(f"P{i + 1} {t:.3f}" for i, t in enumerate(ex["bin_ms"])))
    fm, fs = ex["frame_ms"]
    seq = res["sequential_ms_per_frame"]
    rows = [["sequential", f"{seq:.3f}", f"{fm:.2f} +/- {fs:.2f}",
             "", f"{PAPER_SEQUENTIAL_MS[0]} +/- {PAPER_SEQUENTIAL_MS[1]}"]]
    for kind, ms in ex["per_kind_ms"].items():
        mark = " (best)" if kind == res["executor"] else ""
        paper = (f"{PAPER_BINPACKED_MS[0]} +/- {PAPER_BINPACKED_MS[1]} ({PAPER_REDUCTION_PCT}%)"
                 if kind == "binpacked" else "")
        rows.append([f"{kind}{mark}", f"{ms:.3f}", f"{1e3 / ms:.0f} fps",
                     f"{100.0 * (seq - ms) / seq:.1f}%", paper])
    print(format_table(["run", "ms/frame", "per frame / rate", "reduction", "paper"], rows))
    lm, ls = ex["paced_latency_ms"]
    print(f"{res['executor']}, {res['threads']} threads: latency arrival->result {lm:.2f} +/- "
          f"{ls:.2f} ms with a live source at {ex['paced_fps']:.0f} fps ({ex['paced_dropped']} "
          f"dropped), {ex['batch_latency_ms']:.1f} ms in the saturated batch; "
          f"interval between results +/- {ex['interval_std_ms']:.2f} ms")
    print(f"pipelined results identical to sequential: {ex['identical']}")
    print(WHY_NOTE)


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's options."""
    ap = new_parser(prog, DESCRIPTION)
    ap.add_argument("--frames", type=int, default=112, help="frames timed (the paper: 112)")
    ap.add_argument("--bins", type=int, default=4, help="bins K (the paper: 4)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repeats (median kept)")
    ap.add_argument("--modes", nargs="+", default=list(LOCALIZER_MODES), choices=LOCALIZER_MODES,
                    help="localizer modes timed")
    ap.add_argument("--seed", type=int, default=0, help="seed of the frames")
    ap.add_argument("--synthetic", action="store_true",
                    help="synthetic speckle frames instead of the B-mode renderer's")
    ap.add_argument("--out", type=Path, help="also write the JSON object to this file")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    add_markdown_option(ap, "docs/reproduction.md")
    return ap


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Measure and print; returns 0, or 1 when pipelined results differ from sequential."""
    ap = build_parser(prog)
    args = ap.parse_args(argv)
    if args.frames < 1 or args.bins < 1 or args.repeats < 1:
        ap.error("--frames, --bins and --repeats must be >= 1")
    cv2.setNumThreads(1)
    cfg = load_config()
    rng = np.random.default_rng(args.seed)
    make = synthetic_frames if args.synthetic else rendered_frames
    frames = make(args.frames, rng, cfg)
    source = "synthetic" if args.synthetic else "rendered B-mode"
    print(f"{len(frames)} {source} frames {frames[0].shape}, {args.bins} bins, "
          f"{args.repeats} repeats, cv2 threads {cv2.getNumThreads()}")
    results = {m: measure_mode(m, frames, args.bins, args.repeats, cfg) for m in args.modes}
    for mode, res in results.items():
        print_mode(mode, res)
    report = timing_report(results)
    line = json_line(report)
    if args.out:
        atomic_write(args.out, line + "\n")
    if args.markdown is not None:
        print(f"wrote {publish(args.markdown, 'table1', report)}")
    if args.json:
        print(line)
    return 0 if report["identical_outputs"] else 1
