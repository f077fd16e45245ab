#!/usr/bin/env python
"""Validate the tissue FEM and the needle model against analytic solutions, and time a step.

    python scripts/validate_physics.py [--json] [--quick]

Prints a table of each check against its limit; with ``--json`` the last stdout line is one JSON
object with exactly the keys of issue 2 (plain floats and a bool).
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np
from tqdm import tqdm

from needle_gym.config import load_config
from needle_gym.io import format_table, json_line
from needle_gym.physics.needle import InsertionSim, constant_velocity_insertion
from needle_gym.validation import physics as pc

# (key, limit, how it is judged) — the limits of issue 2
LIMITS = {
    "patch_test_max_err_mm": ("<", 1e-9),
    "uniaxial_rel_err": ("<", 1e-6),
    "poisson_rel_err": ("<", 1e-6),
    "bar_mode_freq_rel_err": ("<", 0.05),
    "damping_ratio_rel_err": ("<", 0.10),
    "stable": ("==", True),
    "mesh_convergence_ratio": ("<", 1.0),
    "puncture_peak_n": ("info", None),
    "target_shift_mm": ("info", None),
    "step_ms_11x24": ("<=", 0.5),
    "step_ms_44x96": ("<=", 50.0),
}

STABILITY_MODULI_KPA = (1.0, 10.0, 100.0, 500.0)
STABILITY_POISSON = (0.0, 0.25, 0.49)


def coupled_stability(steps: int, seed: int = 0) -> bool:
    """Random velocity and force commands at dt = 50 ms across moduli and Poisson ratios.

    True when no state ever holds a NaN and the tissue's strain energy stays bounded (below the
    work the largest allowed force could do over the whole ROI, a generous physical cap).
    """
    rng = np.random.default_rng(seed)
    cases = [(e, nu) for e in STABILITY_MODULI_KPA for nu in STABILITY_POISSON]
    for e_kpa, nu in tqdm(cases, desc="stability", leave=False, file=sys.stderr):
        cfg = load_config(tissue={"youngs_modulus_kpa": e_kpa, "poisson_ratio": nu})
        sim = InsertionSim(cfg, np.random.default_rng(rng.integers(2**32)))
        energy_cap_j = cfg.needle.max_force_n * sim.tissue.roi.length_mm * 1e-3 * 10
        for i in range(steps):
            mode = "velocity" if (i // 200) % 2 == 0 else "force"
            limit = cfg.needle.max_speed_mm_s if mode == "velocity" else cfg.needle.max_force_n
            state = sim.step(float(rng.uniform(-1.2, 1.2) * limit), mode)
            energy = sim.tissue.strain_energy_j
            values = np.concatenate([np.ravel(sim.tissue.u_mm), [state.depth_mm, energy]])
            if not np.all(np.isfinite(values)) or energy > energy_cap_j:
                return False
    return pc.tissue_stability(steps=steps)


def insertion_figures(seed: int = 0) -> tuple[float, float]:
    """Force peak at puncture and the target's shift before the tip reaches it (gelatin)."""
    cfg = load_config(medium="gelatin")
    target_depth = float(
        np.linalg.norm(np.subtract(cfg.geometry.target_mm, cfg.geometry.entry_mm))
    )
    states = constant_velocity_insertion(cfg, 5.0, target_depth, np.random.default_rng(seed))
    # the within-step peak: the step mean would smear the puncture drop over 50 ms
    peak = max(s.forces.peak_applied_n for s in states if s.depth_mm <= target_depth)
    shift = max(s.target_shift_mm for s in states if s.depth_mm <= target_depth)
    return float(peak), float(shift)


def step_ms(nodes_along: int, nodes_across: int, steps: int = 200) -> float:
    """Median wall time of one 50 ms step (tissue + needle) while inserting, in ms."""
    cfg = load_config(tissue={"nodes_along": nodes_along, "nodes_across": nodes_across})
    sim = InsertionSim(cfg, np.random.default_rng(0))
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.step(5.0, "velocity")
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def run_checks(stability_steps: int) -> dict[str, float | bool]:
    """Run every check; returns the issue's keys and values."""
    out: dict[str, float | bool] = {}
    out["patch_test_max_err_mm"] = float(pc.patch_test_max_err_mm())
    uni, poisson = pc.uniaxial_rel_errs()
    out["uniaxial_rel_err"], out["poisson_rel_err"] = float(uni), float(poisson)
    freq_err, zeta_err, _dt = pc.bar_mode_checks()
    out["bar_mode_freq_rel_err"], out["damping_ratio_rel_err"] = float(freq_err), float(zeta_err)
    out["stable"] = bool(coupled_stability(stability_steps))
    out["mesh_convergence_ratio"] = float(pc.mesh_convergence_ratio())
    out["puncture_peak_n"], out["target_shift_mm"] = insertion_figures()
    out["step_ms_11x24"] = step_ms(11, 24)
    out["step_ms_44x96"] = step_ms(44, 96, steps=50)
    return out


def passed(key: str, value: float | bool) -> str:
    op, limit = LIMITS[key]
    if op == "info":
        return "-"
    ok = {"<": lambda: value < limit, "<=": lambda: value <= limit, "==": lambda: value == limit}
    return "pass" if ok[op]() else "FAIL"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument(
        "--stability-steps", type=int, default=10_000, help="steps per stability case"
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)  # the step timings are single-thread figures
    results = run_checks(args.stability_steps)
    rows = [
        (k, v, "" if LIMITS[k][1] is None else f"{LIMITS[k][0]} {LIMITS[k][1]}", passed(k, v))
        for k, v in results.items()
    ]
    print(format_table(("check", "value", "limit", "result"), rows))
    if args.json:
        print(json_line(results))
    return 0 if all(r[3] != "FAIL" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
