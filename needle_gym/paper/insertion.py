"""One constant-velocity insertion to the target and back, without the image loop.

    run = simulate(load_config(medium="agar"), speed_mm_s=5.0, seed=0)
    trajectory_summary(run.rows)["peak_force_n"]

``run.rows`` holds one plain row per step (time, phase, depth, tip, force components, target
shift, strain energy); ``run.snapshots`` the deformed mesh at :data:`N_SNAPSHOTS` times of the
insertion, as in the paper's Fig. 5.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from needle_gym.config import SimConfig
from needle_gym.physics.needle import InsertionSim
from needle_gym.progress import with_progress

N_SNAPSHOTS = 6


@dataclass(frozen=True)
class InsertionRun:
    """What :func:`simulate` returns.

    Attributes:
        rows: One dict of plain values per step (the trajectory CSV's rows).
        snapshots: Mesh snapshots during the insertion: ``time_s``, ``nodes`` (node positions,
            mm), ``u`` (displacement magnitude per node, mm), ``tip`` and ``target`` (mm).
        triangles: The mesh's triangles (node indices), for plotting the snapshots.
    """

    rows: list[dict[str, Any]]
    snapshots: list[dict[str, Any]]
    triangles: np.ndarray


def target_depth_mm(cfg: SimConfig) -> float:
    """Distance from the entry to the target along the insertion axis."""
    geom = cfg.geometry
    return float(np.linalg.norm(np.subtract(geom.target_mm, geom.entry_mm)))


def simulate(
    cfg: SimConfig, speed_mm_s: float, seed: int = 0, progress: bool = True
) -> InsertionRun:
    """Insert at constant speed to the target depth, then retract to the entry.

    Args:
        cfg: The simulation config.
        speed_mm_s: Insertion speed, in (0, ``cfg.needle.max_speed_mm_s``].
        seed: Seed of the simulation's generator.
        progress: Show a progress bar on stderr.

    Returns:
        The trajectory rows, mesh snapshots and the mesh's triangles.

    Raises:
        ValueError: If the speed is out of range.
    """
    if not 0 < speed_mm_s <= cfg.needle.max_speed_mm_s:
        raise ValueError(
            f"speed_mm_s={speed_mm_s} must be in (0, {cfg.needle.max_speed_mm_s}] mm/s"
        )
    sim = InsertionSim(cfg, np.random.default_rng(seed))
    n_steps = int(np.ceil(target_depth_mm(cfg) / (speed_mm_s * cfg.dt_s)))
    commands = [speed_mm_s] * n_steps + [-speed_mm_s] * n_steps
    snap_at = set(np.linspace(0, n_steps, N_SNAPSHOTS).astype(int).tolist())
    rows, snaps = [], []
    steps = with_progress(commands, desc="insertion", disable=not progress)
    for i, command in enumerate(steps):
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
    return InsertionRun(rows, snaps, np.array(sim.tissue.triangles))


def trajectory_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Steps, deepest point, peak applied force and largest target shift of a trajectory."""
    return {
        "steps": len(rows),
        "max_depth_mm": max(r["depth_mm"] for r in rows),
        "peak_force_n": max(r["f_applied_n"] for r in rows),
        "max_target_shift_mm": max(r["target_shift_mm"] for r in rows),
    }
