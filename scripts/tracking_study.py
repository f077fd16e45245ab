#!/usr/bin/env python
"""The paper's tracking simulation: tune the Kalman Q and R on simulated PD insertions.

    python scripts/tracking_study.py [--runs 50] [--medium gelatin] [--json]

As in section VI.B.1: a PD-controlled insertion then a retraction of equal duration
(``task="insert_retract"``), dt = 50 ms, repeated ``--runs`` times with misalignments and tissue
deformation. Every frame's localizer measurement and true tip are recorded once; the Kalman
tracker is then replayed offline over a grid of process noise (white-noise acceleration std,
Q) and measurement noise (std, R), and each setting's RMS error against the true tip is reported.
The replay is open loop: the controller saw the tracker of the default config while the runs were
recorded. Writes ``runs/<timestamp>/``: tracking_grid.png (RMS over the grid), tracker_tuned.yaml
(the best Q and R) and study.json. With ``--json`` the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

import matplotlib
import numpy as np
import yaml
from tqdm import tqdm

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from agents.pd import PDAgent  # noqa: E402
from needle_gym.config import MEDIA, TrackerConfig  # noqa: E402
from needle_gym.envs.needle_insert import NeedleInsertEnv  # noqa: E402
from needle_gym.io import atomic_savefig, atomic_write, format_table, json_line, new_run_dir  # noqa: E402
from needle_gym.localization.tracking import KalmanTracker  # noqa: E402

ACCEL_GRID = (1.0, 3.0, 10.0, 30.0, 100.0)
STD_GRID = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)


def record_run(medium: str, seed: int) -> dict[str, np.ndarray]:
    """One PD insert-retract episode: per frame, the measured tip (NaN if not detected), the
    true tip and the misalignment flag."""
    env = NeedleInsertEnv(task="insert_retract", medium=medium)
    agent = PDAgent.from_config("velocity")
    obs, info = env.reset(seed=seed)
    measured, truth, misaligned, inputs = [], [], [], []
    axis = np.array([np.cos(np.deg2rad(info["params"]["insertion_angle_deg"])),
                     np.sin(np.deg2rad(info["params"]["insertion_angle_deg"]))])  # fmt: skip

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
    return {
        "measured": np.array(measured, dtype=float),
        "truth": np.array(truth, dtype=float),
        "misaligned": np.array(misaligned, dtype=bool),
        "velocity_input": np.array(inputs, dtype=float),
        "success": bool(info["is_success"]),
        "dt_s": env.base_config.dt_s,
    }


def replay(run: dict[str, np.ndarray], cfg: TrackerConfig) -> np.ndarray:
    """Per-frame Kalman error (mm) of one recorded run under a tracker config.

    With ``cfg.robot_velocity_input`` the encoder's velocity is the known input, as in the env;
    without it, the paper's constant-velocity model.
    """
    tracker = KalmanTracker(cfg, run["dt_s"])
    tracker.reset(initial_mm=run["truth"][0])  # the robot knows its entry point
    errors = np.empty(len(run["truth"]))
    rows = zip(run["measured"], run["truth"], run["velocity_input"], strict=True)
    for k, (z, true, u) in enumerate(rows):
        u = u if cfg.robot_velocity_input else None
        est = tracker.step(None if np.isnan(z[0]) else z, velocity_input_mm_s=u)
        errors[k] = np.linalg.norm(np.asarray(est.position_mm) - true)
    return errors


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def study(runs: list[dict], base: TrackerConfig) -> dict[str, Any]:
    grid = np.full((len(ACCEL_GRID), len(STD_GRID)), np.nan)
    per_run: dict[tuple[int, int], list[float]] = {}
    cells = [(i, j) for i in range(len(ACCEL_GRID)) for j in range(len(STD_GRID))]
    for i, j in tqdm(cells, desc="Q/R grid", file=sys.stderr):
        cfg = dataclasses.replace(  # the paper's model: constant velocity, tuned Q and R
            base,
            process_accel_mm_s2=ACCEL_GRID[i],
            measurement_std_mm=STD_GRID[j],
            robot_velocity_input=False,
        )
        errs = [replay(r, cfg) for r in runs]
        grid[i, j] = rms(np.concatenate(errs))
        per_run[(i, j)] = [rms(e) for e in errs]
    bi, bj = np.unravel_index(np.nanargmin(grid), grid.shape)
    best_runs = per_run[(bi, bj)]
    raw = np.concatenate(
        [np.linalg.norm(r["measured"] - r["truth"], axis=1) for r in runs]
    )
    return {
        "frames": int(sum(len(r["truth"]) for r in runs)),
        "runs": len(runs),
        "success_rate": float(np.mean([r["success"] for r in runs])),
        "best_process_accel_mm_s2": ACCEL_GRID[bi],
        "best_measurement_std_mm": STD_GRID[bj],
        "best_rmse_mm": float(grid[bi, bj]),
        "best_run_rmse_min_mm": float(min(best_runs)),
        "best_run_rmse_max_mm": float(max(best_runs)),
        "env_tracker_rmse_mm": rms(np.concatenate([replay(r, base) for r in runs])),
        "env_tracker_uses_robot_velocity": bool(base.robot_velocity_input),
        "raw_localizer_rmse_mm": rms(raw[np.isfinite(raw)]),
        "detected_fraction": float(np.mean(np.isfinite(raw))),
        "grid_rmse_mm": grid.tolist(),
        "grid_accel_mm_s2": list(ACCEL_GRID),
        "grid_std_mm": list(STD_GRID),
    }


def plot_grid(result: dict[str, Any], path) -> None:
    grid = np.array(result["grid_rmse_mm"])
    fig, ax = plt.subplots(figsize=(7, 5))
    im = ax.imshow(grid, cmap="viridis_r", origin="lower")
    ax.set_xticks(range(len(STD_GRID)), [f"{v:g}" for v in STD_GRID])
    ax.set_yticks(range(len(ACCEL_GRID)), [f"{v:g}" for v in ACCEL_GRID])
    ax.set_xlabel("measurement noise std, R (mm)")
    ax.set_ylabel("process noise: acceleration std, Q (mm/s²)")
    for (i, j), v in np.ndenumerate(grid):
        ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w", fontsize=8)
    fig.colorbar(im, label="Kalman RMS error (mm)")
    ax.set_title(f"Kalman RMS over {result['runs']} runs, {result['frames']} frames")
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--medium", choices=MEDIA, default="gelatin")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be at least 1")
    base = NeedleInsertEnv(medium=args.medium).base_config.tracker
    runs = [
        record_run(args.medium, args.seed + k)
        for k in tqdm(range(args.runs), desc="runs", file=sys.stderr)
    ]
    result = {"medium": args.medium, **study(runs, base)}
    out = new_run_dir(args.out)
    plot_grid(result, out / "tracking_grid.png")
    tuned = {"tracker": {"process_accel_mm_s2": result["best_process_accel_mm_s2"],
                         "measurement_std_mm": result["best_measurement_std_mm"]}}  # fmt: skip
    atomic_write(out / "tracker_tuned.yaml", yaml.safe_dump(tuned))
    atomic_write(out / "study.json", json.dumps(result, indent=1))
    rows = [(k, result[k]) for k in result if not k.startswith("grid")]
    print(format_table(("figure", "value"), rows))
    print("paper: Kalman RMS between 0.25 and 0.84 mm over 50 runs, 11,100 frames")
    print(f"wrote {out}/ (tracking_grid.png, tracker_tuned.yaml, study.json)")
    if args.json:
        print(json_line({**result, "run_dir": str(out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
