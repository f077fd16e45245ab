"""Constant-velocity insertion to the target and back, in one medium: plots and a CSV.

    needle-gym simulate [--medium gelatin] [--speed 5] [--out runs] [--json]

Writes to ``runs/<timestamp>/``: ``mesh_snapshots.png`` (deformed mesh during the insertion, as
in the paper's Fig. 5), ``forces.png`` (force components against depth) and ``trajectory.csv``.
"""

from __future__ import annotations

import argparse

from needle_gym.commands.options import add_output_options, new_parser
from needle_gym.config import MEDIA, load_config
from needle_gym.io import json_line, new_run_dir, write_csv
from needle_gym.paper.figures import plot_insertion_forces, plot_mesh_snapshots
from needle_gym.paper.insertion import simulate, trajectory_summary


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym simulate``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--medium", choices=MEDIA, default=None,
                   help="the medium preset (none: the config's own)")  # fmt: skip
    p.add_argument("--speed", type=float, default=5.0, help="insertion speed, mm/s")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation")
    add_output_options(p)
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym simulate`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)

    cfg = load_config(medium=args.medium)
    try:
        run = simulate(cfg, args.speed, args.seed)
    except ValueError:
        p.error(f"--speed must be in (0, {cfg.needle.max_speed_mm_s}] mm/s")
    out = new_run_dir(args.out)
    plot_mesh_snapshots(cfg, run.snapshots, run.triangles, out / "mesh_snapshots.png")
    plot_insertion_forces(run.rows, out / "forces.png")
    write_csv(out / "trajectory.csv", run.rows)
    summary = {"run_dir": str(out), "medium": cfg.medium, **trajectory_summary(run.rows)}
    print(f"Simulated {len(run.rows)} steps of {cfg.dt_s * 1e3:g} ms in {cfg.medium}.")
    print(f"Peak force {summary['peak_force_n']:.3f} N, target moved up to "
          f"{summary['max_target_shift_mm']:.3f} mm.")  # fmt: skip
    for name in ("mesh_snapshots.png", "forces.png", "trajectory.csv"):
        print(f"wrote {out / name}")
    if args.json:
        print(json_line(summary))
    return 0
