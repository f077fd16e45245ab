#!/usr/bin/env python
"""Constant-velocity insertion to the target and back, in one medium: plots and a CSV.

    python scripts/simulate_insertion.py [--medium gelatin] [--speed 5] [--out runs] [--json]

Writes to ``runs/<timestamp>/``: ``mesh_snapshots.png`` (deformed mesh during the insertion, as
in the paper's Fig. 5), ``forces.png`` (force components against depth) and ``trajectory.csv``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from needle_gym.config import MEDIA, SimConfig, load_config  # noqa: E402
from needle_gym.io import atomic_savefig, json_line, new_run_dir, write_csv  # noqa: E402
from needle_gym.physics.needle import InsertionSim  # noqa: E402

N_SNAPSHOTS = 6


def target_depth_mm(cfg: SimConfig) -> float:
    """Distance from the entry to the target along the insertion axis."""
    geom = cfg.geometry
    return float(np.linalg.norm(np.subtract(geom.target_mm, geom.entry_mm)))


def simulate(cfg: SimConfig, speed_mm_s: float, seed: int) -> tuple[list[dict], list[dict]]:
    """Insert at constant speed to the target depth, then retract to the entry.

    Returns the trajectory rows and mesh snapshots (node positions, tip, time).
    """
    sim = InsertionSim(cfg, np.random.default_rng(seed))
    depth_goal = target_depth_mm(cfg)
    n_steps = int(np.ceil(depth_goal / (speed_mm_s * cfg.dt_s)))
    commands = [speed_mm_s] * n_steps + [-speed_mm_s] * n_steps
    snap_at = set(np.linspace(0, n_steps, N_SNAPSHOTS).astype(int).tolist())
    rows, snaps = [], []
    for i, command in enumerate(tqdm(commands, desc="insertion", file=sys.stderr)):
        s = sim.step(command, "velocity")
        rows.append(
            {
                "time_s": round(s.time_s, 6),
                "phase": "insert" if command > 0 else "retract",
                "depth_mm": s.depth_mm,
                "speed_mm_s": s.speed_mm_s,
                "tip_x_mm": s.tip_mm[0],
                "tip_y_mm": s.tip_mm[1],
                "punctured": int(s.punctured),
                "f_applied_n": s.forces.applied_n,
                "f_stiffness_n": s.forces.stiffness_n,
                "f_friction_n": s.forces.friction_n,
                "f_cutting_n": s.forces.cutting_n,
                "f_damping_n": s.forces.damping_n,
                "target_x_mm": s.target_mm[0],
                "target_y_mm": s.target_mm[1],
                "target_shift_mm": s.target_shift_mm,
                "strain_energy_j": sim.tissue.strain_energy_j,
            }
        )
        if i in snap_at:
            snaps.append(
                {
                    "time_s": s.time_s,
                    "nodes": sim.tissue.node_positions_mm.copy(),
                    "u": np.linalg.norm(sim.tissue.u_mm, axis=1),
                    "tip": np.array(s.tip_mm),
                    "target": np.array(s.target_mm),
                }
            )
    return rows, snaps


def plot_mesh_snapshots(cfg: SimConfig, snaps: list[dict], triangles: np.ndarray, path: Path):
    entry = np.asarray(cfg.geometry.entry_mm)
    fig, axes = plt.subplots(2, (len(snaps) + 1) // 2, figsize=(13, 7), sharex=True, sharey=True)
    umax = max(float(s["u"].max()) for s in snaps) or 1.0
    for ax, snap in zip(axes.ravel(), snaps, strict=False):
        x, y = snap["nodes"][:, 0], snap["nodes"][:, 1]
        tc = ax.tripcolor(x, y, triangles, snap["u"], shading="gouraud", vmin=0, vmax=umax)
        ax.triplot(x, y, triangles, color="k", lw=0.3)
        ax.plot(x, y, "o", ms=2, mfc="none", mec="k", mew=0.4)
        ax.plot([entry[0], snap["tip"][0]], [entry[1], snap["tip"][1]], "r-", lw=1.5)
        ax.plot(*snap["tip"], "r+", ms=10, mew=2)
        ax.plot(*snap["target"], "bx", ms=8)
        ax.set_title(f"t = {snap['time_s']:.2f} s")
        ax.set_aspect("equal")
    axes.ravel()[0].invert_yaxis()  # image convention: depth grows downward
    fig.colorbar(tc, ax=axes, label="|displacement| (mm)", shrink=0.8)
    fig.suptitle(
        f"{cfg.medium}: E = {cfg.tissue.youngs_modulus_kpa:g} kPa, nu = "
        f"{cfg.tissue.poisson_ratio:g}, {cfg.tissue.nodes_along}x{cfg.tissue.nodes_across} nodes "
        "(red: needle, +: tip, x: target)"
    )
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def plot_forces(rows: list[dict], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 5))
    for phase, style in (("insert", "-"), ("retract", "--")):
        part = [r for r in rows if r["phase"] == phase]
        depth = [r["depth_mm"] for r in part]
        for key, color in (
            ("f_applied_n", "k"),
            ("f_stiffness_n", "tab:blue"),
            ("f_friction_n", "tab:orange"),
            ("f_cutting_n", "tab:green"),
        ):
            label = f"{key[2:-2]} ({phase})"
            ax.plot(depth, [r[key] for r in part], style, color=color, label=label)
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_xlabel("insertion depth (mm)")
    ax.set_ylabel("force along the axis (N)")
    ax.legend(ncol=2, fontsize=8)
    ax.set_title("Needle forces against depth (insertion solid, retraction dashed)")
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--medium", choices=MEDIA, default=None, help="default: the config's")
    parser.add_argument("--speed", type=float, default=5.0, help="insertion speed, mm/s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs", help="parent folder of the run folder")
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    args = parser.parse_args(argv)
    cfg = load_config(medium=args.medium)
    if not 0 < args.speed <= cfg.needle.max_speed_mm_s:
        parser.error(f"--speed must be in (0, {cfg.needle.max_speed_mm_s}] mm/s")
    rows, snaps = simulate(cfg, args.speed, args.seed)
    out = new_run_dir(args.out)
    triangles = InsertionSim(cfg, np.random.default_rng(args.seed)).tissue.triangles
    plot_mesh_snapshots(cfg, snaps, triangles, out / "mesh_snapshots.png")
    plot_forces(rows, out / "forces.png")
    write_csv(out / "trajectory.csv", rows)
    summary = {
        "run_dir": str(out),
        "medium": cfg.medium,
        "steps": len(rows),
        "max_depth_mm": max(r["depth_mm"] for r in rows),
        "peak_force_n": max(r["f_applied_n"] for r in rows),
        "max_target_shift_mm": max(r["target_shift_mm"] for r in rows),
    }
    print(f"Simulated {len(rows)} steps of {cfg.dt_s * 1e3:g} ms in {cfg.medium}.")
    print(f"Peak force {summary['peak_force_n']:.3f} N, target moved up to "
          f"{summary['max_target_shift_mm']:.3f} mm.")
    for name in ("mesh_snapshots.png", "forces.png", "trajectory.csv"):
        print(f"wrote {out / name}")
    if args.json:
        print(json_line(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
