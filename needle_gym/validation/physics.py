"""Analytic checks of the tissue FEM; each builds its own small problem and returns plain floats.

Used by ``tests/test_tissue.py`` and ``needle-gym validate-physics`` (the limits are
:data:`needle_gym.validation.coupled.LIMITS`). Axis-aligned problems (block, bar) use a
geometry with insertion angle 0, so the ROI's ``s`` is image ``x`` and ``t`` is image ``y``.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from needle_gym.config import GeometryConfig, TissueConfig
from needle_gym.geometry import tissue_roi
from needle_gym.physics.tissue import (
    KPA_TO_N_MM2,
    Tissue,
    assemble_stiffness,
    elasticity_matrix,
    grid_mesh,
)

BAR_DT_STEPS_PER_PERIOD = 200
BAR_PERIODS = 10


def axis_aligned_geometry(length_mm: float, width_mm: float) -> GeometryConfig:
    """A geometry whose tissue ROI is ``[0, length] x [-width/2, width/2]`` in image mm."""
    return dataclasses.replace(
        GeometryConfig(),
        insertion_angle_deg=0.0,
        entry_mm=(0.0, 0.0),
        target_mm=(length_mm, 0.0),
        roi_margin_mm=0.0,
        needle_roi_width_mm=width_mm / 2.0,
    )


def _grid(geom: GeometryConfig, nodes_along: int, nodes_across: int):
    """Image-mm nodes, CCW triangles and local (s, t) of a grid mesh of the tissue ROI."""
    roi = tissue_roi(geom)
    local, tri = grid_mesh(roi.length_mm, roi.width_mm, nodes_along, nodes_across)
    nodes = roi.to_image(local)
    t = tri.triangles.astype(np.int64)
    p = nodes[t]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    flip = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    t[flip] = t[flip][:, [0, 2, 1]]
    return nodes, t, local


def _solve_constrained(k: sp.csr_matrix, f: np.ndarray, fixed_dofs: np.ndarray, u_fixed):
    """Static solve with prescribed dofs: ``K_ff u_f = f_f - K_fc u_c``."""
    n = k.shape[0]
    u = np.zeros(n)
    u[fixed_dofs] = u_fixed
    free = np.setdiff1d(np.arange(n), fixed_dofs)
    rhs = f[free] - k[free][:, fixed_dofs] @ u[fixed_dofs]
    u[free] = spsolve(sp.csc_matrix(k[free][:, free]), rhs)
    return u


def patch_test_max_err_mm() -> float:
    """Max nodal error of a linear field imposed on the boundary of the default rotated mesh.

    CST elements represent linear fields exactly, so the interior must reproduce it to round-off
    (both plane formulations, nu = 0.45, the default 11x24 mesh of the 30 deg ROI).
    """
    geom = GeometryConfig()
    na, nc = 11, 24
    nodes, tri, _ = _grid(geom, na, nc)
    i, j = np.divmod(np.arange(len(nodes)), nc)
    boundary = (i == 0) | (i == na - 1) | (j == 0) | (j == nc - 1)
    bnodes = np.flatnonzero(boundary)
    bdofs = np.sort(np.concatenate([2 * bnodes, 2 * bnodes + 1]))
    grad = np.array([[0.012, -0.004], [0.007, 0.009]])
    exact = (np.array([0.3, -0.2]) + nodes @ grad.T).reshape(-1)
    err = 0.0
    for plane in ("stress", "strain"):
        d = elasticity_matrix(30.0 * KPA_TO_N_MM2, 0.45, plane)
        k = assemble_stiffness(nodes, tri, d, 10.0)
        u = _solve_constrained(k, np.zeros(k.shape[0]), bdofs, exact[bdofs])
        err = max(err, float(np.abs(u - exact).max()))
    return err


def uniaxial_rel_errs(
    youngs_kpa: float = 30.0, nu: float = 0.45, traction_n_mm2: float = 1e-3
) -> tuple[float, float]:
    """A 20x10 mm block on rollers (x = 0: u_x = 0; y = -5: u_y = 0) pulled at x = 20.

    Plane stress: ``delta = F L / (E A)``, lateral strain ``-nu`` times axial. Plane strain:
    ``delta = F L (1 - nu^2) / (E A)``, lateral strain ``-nu / (1 - nu)`` times axial. The traction
    becomes consistent nodal loads (half a segment's force on each of its end nodes).

    Returns:
        (max relative elongation error, max relative lateral-strain error) over both planes.
    """
    length, width, thick, na, nc = 20.0, 10.0, 10.0, 9, 7
    geom = axis_aligned_geometry(length, width)
    nodes, tri, local = _grid(geom, na, nc)
    i, j = np.divmod(np.arange(len(nodes)), nc)
    far = np.flatnonzero(i == na - 1)
    seg = width / (nc - 1)
    f = np.zeros(2 * len(nodes))
    share = np.where((j[far] == 0) | (j[far] == nc - 1), 0.5, 1.0)
    f[2 * far] = traction_n_mm2 * thick * seg * share
    fixed = np.sort(np.concatenate([2 * np.flatnonzero(i == 0), 2 * np.flatnonzero(j == 0) + 1]))
    force, area, e = traction_n_mm2 * width * thick, width * thick, youngs_kpa * KPA_TO_N_MM2
    err_axial = err_lateral = 0.0
    for plane in ("stress", "strain"):
        k = assemble_stiffness(nodes, tri, elasticity_matrix(e, nu, plane), thick)
        u = _solve_constrained(k, f, fixed, 0.0).reshape(-1, 2)
        delta = force * length / (e * area) * (1.0 if plane == "stress" else 1.0 - nu**2)
        ratio = nu if plane == "stress" else nu / (1.0 - nu)
        err_axial = max(err_axial, float(np.abs(u[far, 0] - delta).max() / delta))
        top = np.flatnonzero(j == nc - 1)
        lateral = (u[top, 1] - u[j == 0, 1]) / width
        expected = -ratio * delta / length
        err_lateral = max(err_lateral, float(np.abs(lateral - expected).max() / abs(expected)))
    return err_axial, err_lateral


def _peaks(t_s: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of the local maxima of a sampled signal (parabolic refinement)."""
    k = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:])) + 1
    y0, y1, y2 = x[k - 1], x[k], x[k + 1]
    den = y0 - 2 * y1 + y2
    off = np.where(den != 0, 0.5 * (y0 - y2) / np.where(den != 0, den, 1.0), 0.0)
    return t_s[k] + off * (t_s[1] - t_s[0]), y1 - 0.25 * (y0 - y2) * off


def bar_mode_checks(
    length_mm: float = 100.0,
    youngs_kpa: float = 30.0,
    density_kg_m3: float = 1050.0,
    alpha_per_s: float = 4.0,
    beta_s: float = 6e-4,
    rho_inf: float | None = None,
) -> tuple[float, float, float]:
    """First axial mode of a fixed-free bar from a free vibration run (no eigen-solve).

    The bar is an 81x3-node strip (100 x 5 mm, nu = 0, plane stress: the 2D mesh then carries
    exactly the 1D axial field) fixed at its far end ("fixed_far") and released from the first
    mode shape ``u = cos(pi s / 2L)``. The step is a 200th of the analytic period (about 0.37 ms
    with the defaults) for 10 periods. The free-end trace's peaks give the damped period and,
    from the log decrement, ``zeta omega``; these give the undamped frequency and ``zeta``,
    compared with ``f = sqrt(E / rho) / (4 L)`` and ``zeta = alpha / (2 w) + beta w / 2``.
    The integrator is the tissue's own (``rho_inf`` from TissueConfig unless given).

    Returns:
        (frequency relative error, damping ratio relative error, dt_s used).
    """
    e, rho = youngs_kpa * KPA_TO_N_MM2, density_kg_m3 * 1e-12  # N/mm^2, N s^2/mm^4
    f_exact = math.sqrt(e / rho) / (4.0 * length_mm)
    w = 2.0 * math.pi * f_exact
    zeta_exact = alpha_per_s / (2.0 * w) + beta_s * w / 2.0
    dt = 1.0 / (f_exact * BAR_DT_STEPS_PER_PERIOD)
    base = TissueConfig()
    cfg = dataclasses.replace(
        base,
        youngs_modulus_kpa=youngs_kpa,
        poisson_ratio=0.0,
        density_kg_m3=density_kg_m3,
        rayleigh_alpha_per_s=alpha_per_s,
        rayleigh_beta_s=beta_s,
        nodes_along=81,
        nodes_across=3,
        plane="stress",
        boundary="fixed_far",
        integrator_rho_inf=base.integrator_rho_inf if rho_inf is None else rho_inf,
    )
    tissue = Tissue(cfg, axis_aligned_geometry(length_mm, 5.0), dt)
    u0 = np.zeros((tissue.n_nodes, 2))
    u0[:, 0] = 0.1 * np.cos(math.pi * tissue.nodes_local_mm[:, 0] / (2.0 * length_mm))
    u0[tissue.fixed] = 0.0
    tissue.set_state(u0)
    free_end = tissue.nodes_local_mm[:, 0] == 0.0
    n_steps = BAR_DT_STEPS_PER_PERIOD * BAR_PERIODS
    trace = np.empty(n_steps + 1)
    trace[0] = tissue.u_mm[free_end, 0].mean()
    for k in range(n_steps):
        tissue.step()
        trace[k + 1] = tissue.u_mm[free_end, 0].mean()
    tp, yp = _peaks(np.arange(n_steps + 1) * dt, trace)
    tp, yp = np.r_[0.0, tp], np.r_[trace[0], yp]  # the release is the first maximum
    wd = 2.0 * math.pi / float(np.mean(np.diff(tp)))
    zw = -float(np.polyfit(tp, np.log(yp), 1)[0])
    w_meas = math.sqrt(wd**2 + zw**2)
    freq_err = abs(w_meas / (2.0 * math.pi) - f_exact) / f_exact
    return freq_err, abs(zw / w_meas - zeta_exact) / zeta_exact, dt


def tissue_stability(
    steps: int = 10000,
    moduli_kpa: tuple[float, ...] = (1.0, 10.0, 100.0, 500.0),
    poisson_ratios: tuple[float, ...] = (0.0, 0.25, 0.49),
    dt_s: float = 0.05,
    force_std_n: float = 0.01,
    energy_factor: float = 10.0,
    rng: np.random.Generator | None = None,
) -> bool:
    """Random nodal forces at ``dt_s`` on the default mesh for every (modulus, nu) pair.

    Stable means: no NaN or infinity, and the strain energy never exceeds ``energy_factor`` times
    the largest static strain energy of 20 draws of the same random loads (a quasi-static run
    stays near 1; an instability grows without bound).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    geom = GeometryConfig()
    for e in moduli_kpa:
        for nu in poisson_ratios:
            cfg = dataclasses.replace(TissueConfig(), youngs_modulus_kpa=e, poisson_ratio=nu)
            tissue = Tissue(cfg, geom, dt_s)
            shape = (tissue.n_nodes, 2)
            ref = 0.0
            for _ in range(20):
                u = tissue.solve_static(rng.normal(0.0, force_std_n, shape)).reshape(-1)
                ref = max(ref, 0.5e-3 * float(u @ (tissue.stiffness @ u)))
            worst = 0.0
            for _ in range(steps):
                tissue.step(rng.normal(0.0, force_std_n, shape))
                worst = max(worst, tissue.strain_energy_j)
            if not (np.all(np.isfinite(tissue.u_mm)) and np.all(np.isfinite(tissue.v_mm_s))):
                return False
            if not (math.isfinite(worst) and worst <= energy_factor * ref):
                return False
    return True


def needle_like_load(tissue: Tissue, total_force_n: float = 1.0, fraction: float = 0.8):
    """Nodal loads of a force spread evenly along the insertion axis, entry to ``fraction``
    of the target's depth, pointing along the insertion direction."""
    geom = tissue.geom
    entry = np.asarray(geom.entry_mm, dtype=float)
    depth = float((np.asarray(geom.target_mm) - entry) @ tissue.roi.direction)
    s = (np.arange(200) + 0.5) / 200 * fraction * depth
    points = entry + s[:, None] * tissue.roi.direction
    forces = np.tile(tissue.roi.direction * total_force_n / len(s), (len(s), 1))
    return tissue.nodal_forces_from_points(points, forces)


def target_static_shift(nodes_along: int, nodes_across: int) -> np.ndarray:
    """(2,) static displacement of the target under :func:`needle_like_load` (default tissue)."""
    cfg = dataclasses.replace(TissueConfig(), nodes_along=nodes_along, nodes_across=nodes_across)
    tissue = Tissue(cfg, GeometryConfig(), 0.05)
    u = tissue.solve_static(needle_like_load(tissue))
    return tissue.target_points.displacements(u)[0]


def mesh_convergence_ratio() -> float:
    """|d(22x48) - d(11x24)| / |d(11x24) - d(7x7)| of the target's static displacement."""
    d1, d2, d3 = (target_static_shift(a, c) for a, c in ((7, 7), (11, 24), (22, 48)))
    return float(np.linalg.norm(d3 - d2) / np.linalg.norm(d2 - d1))


def step_ms(
    nodes_along: int, nodes_across: int, n: int = 200, rng: np.random.Generator | None = None
) -> float:
    """Median wall time (ms) of one :meth:`Tissue.step` at dt = 50 ms with random loads.

    SuperLU and SciPy's sparse products run on one thread; call it in a process started with
    ``OMP_NUM_THREADS=1`` to keep NumPy's BLAS on one thread too.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    cfg = dataclasses.replace(TissueConfig(), nodes_along=nodes_along, nodes_across=nodes_across)
    tissue = Tissue(cfg, GeometryConfig(), 0.05)
    loads = rng.normal(0.0, 0.01, (8, tissue.n_nodes, 2))
    for k in range(5):
        tissue.step(loads[k % 8])
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        tissue.step(loads[k % 8])
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e3)
