"""Checks of the tissue and the needle together, and the whole list of physics checks.

:func:`run_checks` runs the FEM's analytic checks (:mod:`needle_gym.validation.physics`) and the
coupled ones here: random velocity and force commands across moduli and Poisson ratios
(:func:`coupled_stability`), the puncture force and the target's shift of an insertion in gelatin
(:func:`insertion_figures`), and the wall time of one coupled step (:func:`insertion_step_ms`).
:data:`LIMITS` holds each key's limit and :func:`verdict` judges a value against it.

    from needle_gym.validation.coupled import run_checks, verdict
    results = run_checks(stability_steps=2000)
    failed = [k for k, v in results.items() if verdict(k, v) == "FAIL"]
"""

from __future__ import annotations

import time

import numpy as np

from needle_gym.config import load_config
from needle_gym.physics import InsertionSim, constant_velocity_insertion
from needle_gym.progress import with_progress
from needle_gym.validation import physics as fem

# key -> (comparison, limit); "info" keys are reported, not judged
LIMITS: dict[str, tuple[str, float | bool | None]] = {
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
STABILITY_MODE_STEPS = 200  # the command switches between velocity and force this often
STABILITY_OVERDRIVE = 1.2  # commands up to this multiple of the actuator's limits
INSERTION_SPEED_MM_S = 5.0


def coupled_stability(steps: int, seed: int = 0) -> bool:
    """Random velocity and force commands at dt = 50 ms across moduli and Poisson ratios.

    For every pair of :data:`STABILITY_MODULI_KPA` and :data:`STABILITY_POISSON`, ``steps``
    steps of uniform random commands up to :data:`STABILITY_OVERDRIVE` times the limits,
    alternating velocity and force every :data:`STABILITY_MODE_STEPS` steps; then the tissue
    alone under random nodal forces (:func:`needle_gym.validation.physics.tissue_stability`).

    Args:
        steps: steps per (modulus, Poisson ratio) case.
        seed: root seed of the commands and the simulations.

    Returns:
        True when no state ever holds a NaN and the tissue's strain energy stays bounded (below
        the work the largest allowed force could do over the whole ROI, a generous physical cap).
    """
    rng = np.random.default_rng(seed)
    cases = [(e, nu) for e in STABILITY_MODULI_KPA for nu in STABILITY_POISSON]
    for e_kpa, nu in with_progress(cases, desc="stability"):
        cfg = load_config(tissue={"youngs_modulus_kpa": e_kpa, "poisson_ratio": nu})
        sim = InsertionSim(cfg, np.random.default_rng(rng.integers(2**32)))
        energy_cap_j = cfg.needle.max_force_n * sim.tissue.roi.length_mm * 1e-3 * 10
        for i in range(steps):
            mode = "velocity" if (i // STABILITY_MODE_STEPS) % 2 == 0 else "force"
            limit = cfg.needle.max_speed_mm_s if mode == "velocity" else cfg.needle.max_force_n
            command = rng.uniform(-STABILITY_OVERDRIVE, STABILITY_OVERDRIVE) * limit
            state = sim.step(float(command), mode)
            energy = sim.tissue.strain_energy_j
            values = np.concatenate([np.ravel(sim.tissue.u_mm), [state.depth_mm, energy]])
            if not np.all(np.isfinite(values)) or energy > energy_cap_j:
                return False
    return fem.tissue_stability(steps=steps)


def insertion_figures(seed: int = 0) -> tuple[float, float]:
    """Force peak at puncture and the target's shift before the tip reaches it (gelatin).

    Args:
        seed: seed of the insertion.

    Returns:
        ``(puncture_peak_n, target_shift_mm)`` of a constant-velocity insertion at
        :data:`INSERTION_SPEED_MM_S` to the target's depth: the largest within-step applied
        force (the step mean would smear the puncture drop over 50 ms) and the largest shift of
        the target.
    """
    cfg = load_config(medium="gelatin")
    target_depth = float(
        np.linalg.norm(np.subtract(cfg.geometry.target_mm, cfg.geometry.entry_mm))
    )
    states = constant_velocity_insertion(cfg, INSERTION_SPEED_MM_S, target_depth,
                                         np.random.default_rng(seed))
    peak = max(s.forces.peak_applied_n for s in states if s.depth_mm <= target_depth)
    shift = max(s.target_shift_mm for s in states if s.depth_mm <= target_depth)
    return float(peak), float(shift)


def insertion_step_ms(nodes_along: int, nodes_across: int, steps: int = 200) -> float:
    """Median wall time (ms) of one coupled 50 ms step (tissue and needle) while inserting.

    Args:
        nodes_along: mesh nodes along the insertion axis.
        nodes_across: mesh nodes across it.
        steps: steps timed.
    """
    cfg = load_config(tissue={"nodes_along": nodes_along, "nodes_across": nodes_across})
    sim = InsertionSim(cfg, np.random.default_rng(0))
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.step(INSERTION_SPEED_MM_S, "velocity")
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def run_checks(stability_steps: int) -> dict[str, float | bool]:
    """Run every physics check.

    Args:
        stability_steps: steps per case of :func:`coupled_stability`.

    Returns:
        The keys of :data:`LIMITS`, in that order, with plain floats and a bool.
    """
    out: dict[str, float | bool] = {}
    out["patch_test_max_err_mm"] = float(fem.patch_test_max_err_mm())
    uni, poisson = fem.uniaxial_rel_errs()
    out["uniaxial_rel_err"], out["poisson_rel_err"] = float(uni), float(poisson)
    freq_err, zeta_err, _dt = fem.bar_mode_checks()
    out["bar_mode_freq_rel_err"], out["damping_ratio_rel_err"] = float(freq_err), float(zeta_err)
    out["stable"] = bool(coupled_stability(stability_steps))
    out["mesh_convergence_ratio"] = float(fem.mesh_convergence_ratio())
    out["puncture_peak_n"], out["target_shift_mm"] = insertion_figures()
    out["step_ms_11x24"] = insertion_step_ms(11, 24)
    out["step_ms_44x96"] = insertion_step_ms(44, 96, steps=50)
    return out


def verdict(key: str, value: float | bool) -> str:
    """``"pass"`` or ``"FAIL"`` of ``value`` against the limit of ``key``, ``"-"`` for info keys.

    Raises:
        KeyError: ``key`` is not in :data:`LIMITS`.
    """
    op, limit = LIMITS[key]
    if op == "info":
        return "-"
    ok = {"<": lambda: value < limit, "<=": lambda: value <= limit, "==": lambda: value == limit}
    return "pass" if ok[op]() else "FAIL"
