"""Linear-elastic tissue: grid mesh of the rotated ROI, CST elements, implicit dynamics.

Units (consistent set, used everywhere inside): millimetres, newtons, seconds.

- Young's modulus ``E`` in kPa is ``E * 1e-3`` N/mm^2, so stiffness matrices are in N/mm.
- Masses are reported in kg (:attr:`Tissue.mass_kg`: ``density_kg_m3 * 1e-9`` kg/mm^3 times the
  element volume in mm^3). Since 1 N = 1 kg m/s^2 = 1e3 kg mm/s^2, a mass of 1 kg is
  1e-3 N s^2/mm; the equation of motion uses ``mass_kg * 1e-3`` so that ``M a`` (a in mm/s^2)
  is in newtons like ``K u`` and the applied forces (this is the classic mm-N-s-tonne system).
- Energies are reported in joules: ``K u . u`` in N mm times 1e-3; ``m v^2`` in kg mm^2/s^2
  times 1e-6.

Plane formulas (constant-strain triangles, Voigt strain ``[e_xx, e_yy, 2 e_xy]``):

- plane stress (a thin slab of ``thickness_mm``, ``s_zz = 0``):
  ``D = E / (1 - nu^2) * [[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]]``
- plane strain (a thick block, ``e_zz = 0``; ``thickness_mm`` is the slice depth that scales
  stiffness, mass and forces):
  ``D = E / ((1 + nu)(1 - 2 nu)) * [[1 - nu, nu, 0], [nu, 1 - nu, 0], [0, 0, (1 - 2 nu) / 2]]``

Element stiffness ``K_e = thickness * area * B^T D B``; lumped mass ``density * thickness * area
/ 3`` on each corner; Rayleigh damping ``C = alpha M + beta K``. The fixed nodes are eliminated:
only free degrees of freedom enter the solver, so fixed nodes stay exactly at zero.

Nodes are numbered ``k = i * nodes_across + j`` with ``i`` along the insertion axis (``s``, from
the entry surface ``s = 0``) and ``j`` across it (``t``, from ``-width / 2``); the triangles are
the union-jack pattern of :mod:`needle_gym.physics.mesh`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack
from scipy.sparse.linalg import splu

from needle_gym.config import (
    BOUNDARIES,
    PLANES,
    GeometryConfig,
    TissueConfig,
    TissueMotionConfig,
)
from needle_gym.geometry import RotatedRect, tissue_roi, vector_norm
from needle_gym.physics.mesh import (
    EMBED_PAD_MM,
    TOPOLOGY_CACHE_SIZE,
    EmbeddedPoints,
    GridMesh,
    as_points,
    entry_dofs,
    grid_mesh,
    grid_topology,
    local_coordinates,
)

__all__ = [
    "EMBED_PAD_MM",
    "EmbeddedPoints",
    "GeneralizedAlpha",
    "Tissue",
    "assemble_stiffness",
    "boundary_motion",
    "boundary_mask",
    "element_stiffness",
    "elasticity_matrix",
    "grid_mesh",
    "grid_stiffness",
    "lumped_mass_kg",
    "signed_areas_mm2",
]

KPA_TO_N_MM2 = 1e-3
KG_TO_N_S2_MM = 1e-3  # 1 kg = 1e-3 N s^2 / mm

# ----------------------------------------------------------------------------- mesh and matrices


def signed_areas_mm2(nodes_mm: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Signed triangle areas (positive when the corners turn from +x toward +y)."""
    p = nodes_mm[triangles]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def elasticity_matrix(youngs_n_mm2: float, nu: float, plane: str) -> np.ndarray:
    """The 3x3 constitutive matrix ``D`` (N/mm^2) of plane stress or plane strain."""
    if plane == "stress":
        c = youngs_n_mm2 / (1.0 - nu**2)
        return c * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, (1.0 - nu) / 2]])
    if plane == "strain":
        c = youngs_n_mm2 / ((1.0 + nu) * (1.0 - 2.0 * nu))
        return c * np.array(
            [[1.0 - nu, nu, 0.0], [nu, 1.0 - nu, 0.0], [0.0, 0.0, (1.0 - 2.0 * nu) / 2]]
        )
    raise ValueError(f"plane={plane!r}: expected one of {', '.join(PLANES)}")


def _b_matrices(nodes_mm: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strain-displacement matrices (m, 3, 6) and areas (m,) of CCW triangles."""
    p = nodes_mm[triangles]
    x, y = p[..., 0], p[..., 1]
    b = np.stack([y[:, 1] - y[:, 2], y[:, 2] - y[:, 0], y[:, 0] - y[:, 1]], axis=1)
    c = np.stack([x[:, 2] - x[:, 1], x[:, 0] - x[:, 2], x[:, 1] - x[:, 0]], axis=1)
    area = signed_areas_mm2(nodes_mm, triangles)
    bm = np.zeros((len(triangles), 3, 6))
    bm[:, 0, 0::2] = b
    bm[:, 1, 1::2] = c
    bm[:, 2, 0::2] = c
    bm[:, 2, 1::2] = b
    return bm / (2.0 * area[:, None, None]), area


def element_stiffness(
    nodes_mm: np.ndarray, triangles: np.ndarray, d_n_mm2: np.ndarray, thickness_mm: float
) -> np.ndarray:
    """CST element matrices ``thickness * area * B^T D B`` (m, 6, 6), N/mm, of CCW triangles."""
    bm, area = _b_matrices(nodes_mm, triangles)
    if np.any(area <= 0):
        raise ValueError("triangles must be counter-clockwise with positive area")
    return (thickness_mm * area)[:, None, None] * (bm.transpose(0, 2, 1) @ (d_n_mm2 @ bm))


def assemble_stiffness(
    nodes_mm: np.ndarray, triangles: np.ndarray, d_n_mm2: np.ndarray, thickness_mm: float
) -> sp.csr_matrix:
    """Global CST stiffness (2n x 2n, N/mm; dof ``2k`` is x of node k, ``2k + 1`` is y)."""
    ke = element_stiffness(nodes_mm, triangles, d_n_mm2, thickness_mm)
    rows, cols = entry_dofs(triangles)
    n = 2 * len(nodes_mm)
    k = sp.coo_matrix((ke.ravel(), (rows, cols)), shape=(n, n)).tocsr()
    k.sum_duplicates()
    return k


def grid_stiffness(
    mesh: GridMesh, nodes_mm: np.ndarray, d_n_mm2: np.ndarray, thickness_mm: float
) -> sp.csr_matrix:
    """:func:`assemble_stiffness` of a grid mesh with nodes ``nodes_mm`` (its rest positions).

    All cells of a grid are congruent, so its triangles are translates of four shapes (below
    and above the diagonal, for either diagonal): four element matrices, summed into the CSR
    structure of :class:`~needle_gym.physics.mesh.GridTopology` (which depends on the node counts
    only).
    """
    topo = mesh.topology
    ke = element_stiffness(nodes_mm, topo.triangles[topo.first], d_n_mm2, thickness_mm)
    data = np.bincount(topo.slot, weights=ke[topo.shape].ravel(), minlength=len(topo.indices))
    n = 2 * len(nodes_mm)
    return sp.csr_matrix((data, topo.indices, topo.indptr), shape=(n, n))


def lumped_mass_kg(
    nodes_mm: np.ndarray, triangles: np.ndarray, density_kg_m3: float, thickness_mm: float
) -> np.ndarray:
    """Row-sum lumped nodal masses (n,) in kg: a third of each triangle's mass per corner."""
    vol_mm3 = np.abs(signed_areas_mm2(nodes_mm, triangles)) * thickness_mm
    m = np.zeros(len(nodes_mm))
    np.add.at(m, triangles.ravel(), np.repeat(density_kg_m3 * 1e-9 * vol_mm3 / 3.0, 3))
    return m


def boundary_mask(nodes_along: int, nodes_across: int, boundary: str) -> np.ndarray:
    """Fixed nodes (n,) of a grid mesh: the far edge and/or the sides; never the entry edge."""
    i, j = np.divmod(np.arange(nodes_along * nodes_across), nodes_across)
    far = i == nodes_along - 1
    sides = (j == 0) | (j == nodes_across - 1)
    if boundary == "fixed_far_and_sides":
        return far | sides
    if boundary == "fixed_far":
        return far
    if boundary == "fixed_sides":
        return sides
    raise ValueError(f"boundary={boundary!r}: expected one of {', '.join(BOUNDARIES)}")


# ----------------------------------------------------------------------------- time integration


def boundary_motion(cfg: TissueMotionConfig, time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The supported boundary's displacement (2,) mm and velocity (2,) mm/s at ``time_s``.

    ``g(t) = A (sin^2(pi f t + phase) - sin^2(phase))`` (see :class:`TissueMotionConfig`).
    """
    amp = np.asarray(cfg.amplitude_mm, dtype=float)
    w, phase = math.pi * cfg.frequency_hz, math.radians(cfg.phase_deg)
    arg = w * time_s + phase
    shape = math.sin(arg) ** 2 - math.sin(phase) ** 2
    return amp * shape, amp * (w * math.sin(2.0 * arg))


class GeneralizedAlpha:
    """Generalized-alpha integrator (Chung and Hulbert 1993) of ``M a + C v + K u = f``.

    Why this scheme: at the paper's dt = 50 ms nearly every mode of the mesh has a period shorter
    than the step (the first mode of a 30 kPa block is ~40 Hz, the finest ones ~10 kHz), so an
    explicit scheme would need sub-steps of microseconds. Implicit Newmark schemes are
    unconditionally stable for linear systems and need one prefactorized solve per step:

    - Newmark average acceleration (``rho_inf = 1``) is second-order accurate and adds *no*
      numerical damping, so a measured decay is purely the Rayleigh damping; but its amplification
      tends to -1 for modes it cannot resolve, which then flip sign every step: the target and
      the speckle would jitter frame to frame.
    - backward Euler damps those modes, but it is first order and its numerical damping of a
      resolved mode (about ``omega dt / 2``) would swamp the Rayleigh damping ratio.
    - generalized-alpha with ``rho_inf < 1`` keeps second-order accuracy with a numerical damping
      ratio of order ``(omega dt)^3`` on resolved modes (negligible in the bar check, which
      resolves the period with 200 steps) while unresolved modes are scaled by at most
      ``rho_inf`` per step (``rho_inf = 0`` removes them at once). ``rho_inf = 1`` is exactly
      Newmark average acceleration.

    Applied forces are sampled at the step ends (``f_{n+1-alpha_f}`` interpolates the previous
    and the new load), so a constant load gives the exact static solution at steady state.

    Args:
        mass: (d,) lumped masses in N s^2/mm (kg * 1e-3), one per free dof.
        stiffness: (d, d) sparse stiffness in N/mm on the free dofs.
        alpha_per_s, beta_s: Rayleigh coefficients, ``C = alpha M + beta K``.
        dt_s: the time step.
        rho_inf: spectral radius at infinite ``omega dt``, in [0, 1].
    """

    def __init__(
        self,
        mass: np.ndarray,
        stiffness: sp.spmatrix,
        alpha_per_s: float,
        beta_s: float,
        dt_s: float,
        rho_inf: float,
    ) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s={dt_s!r}: expected a positive finite time step")
        if not 0.0 <= rho_inf <= 1.0:
            raise ValueError(f"rho_inf={rho_inf!r}: expected a value in [0, 1]")
        self.m = np.asarray(mass, dtype=float)
        self.k = sp.csr_matrix(stiffness)
        self.alpha, self.beta_r, self.dt = float(alpha_per_s), float(beta_s), float(dt_s)
        self.am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
        self.af = rho_inf / (rho_inf + 1.0)
        self.gamma = 0.5 - self.am + self.af
        self.beta = 0.25 * (1.0 - self.am + self.af) ** 2
        dt, af = self.dt, self.af
        cm = (1.0 - self.am) + (1.0 - af) * self.gamma * dt * self.alpha
        ck = (1.0 - af) * (self.gamma * dt * self.beta_r + self.beta * dt**2)
        self._coefficients = (cm, ck)  # the step's system: cm M + ck K
        self._lu = self._factor() if self.m.size else None
        self.reset()

    def _factor(self) -> BandedCholesky | object:
        """A factor of the step's system ``cm M + ck K`` (:func:`factor_spd`)."""
        cm, ck = self._coefficients
        return factor_spd(ck * self.k, cm * self.m)

    # SuperLU factors (the fallback of factor_spd) do not pickle: drop the factor and factorize
    # again on load (vector envs and env copies pickle the whole simulation).
    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_lu"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lu = self._factor() if self.m.size else None

    def reset(self) -> None:
        """Rest: zero displacement, velocity, acceleration and load."""
        d = self.m.size
        self.u, self.v, self.a, self.f = (np.zeros(d) for _ in range(4))

    def set_state(self, u: np.ndarray, v: np.ndarray, f: np.ndarray | None = None) -> None:
        """Start from ``u, v`` under load ``f`` with the consistent acceleration."""
        self.u, self.v = np.array(u, dtype=float), np.array(v, dtype=float)
        self.f = np.zeros_like(self.u) if f is None else np.array(f, dtype=float)
        self.a = (self.f - self.alpha * self.m * self.v - self.k @ (self.u + self.beta_r * self.v))
        self.a /= self.m

    def step(self, f_new: np.ndarray) -> None:
        """Advance one step to the new load ``f_new`` (d,) in N."""
        if self._lu is None:
            return
        dt, af, a = self.dt, self.af, self.a
        uh = self.u + dt * self.v + (dt * dt * (0.5 - self.beta)) * a
        vh = self.v + (dt * (1.0 - self.gamma)) * a
        ua = (1.0 - af) * uh + af * self.u
        va = (1.0 - af) * vh + af * self.v
        rhs = (1.0 - af) * f_new + af * self.f
        rhs -= self.m * (self.am * a + self.alpha * va)
        rhs -= self.k @ (ua + self.beta_r * va)
        a_new = self._lu.solve(rhs)
        self.u = uh + (self.beta * dt * dt) * a_new
        self.v = vh + (self.gamma * dt) * a_new
        self.a, self.f = a_new, np.array(f_new, dtype=float)


class BandedCholesky:
    """``A x = b`` for a symmetric positive definite banded ``A``, by LAPACK's banded Cholesky
    (``dpbtrf`` once, ``dpbtrs`` per solve). A grid mesh numbered row by row is banded (half
    bandwidth ~ 2 x nodes across): its solve and its factorization (every episode's tissue is
    new) cost less than SuperLU's on the step's system, for SuperLU's answer to rounding;
    tests/test_tissue.py::test_banded_cholesky_solves_the_step_system_as_superlu checks it.

    Args:
        band: ``A`` in LAPACK's upper band storage, ``band[u + i - j, j] = A[i, j]`` for
            ``i <= j`` (:func:`upper_band`).

    Raises:
        np.linalg.LinAlgError: ``A`` is not positive definite.
    """

    def __init__(self, band: np.ndarray) -> None:
        self.factor, info = lapack.dpbtrf(band, lower=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"banded Cholesky: not positive definite (info={info})")

    def solve(self, b: np.ndarray) -> np.ndarray:
        x, info = lapack.dpbtrs(self.factor, b, lower=0)
        if info != 0:  # only a wrong argument: the factor is good
            raise ValueError(f"dpbtrs: argument {-info} is invalid")
        return x


def upper_band(a: sp.spmatrix) -> np.ndarray | None:
    """The upper triangle of the sparse symmetric ``a`` in LAPACK's band storage, or None
    where the band is wide (a quarter of the order or more: the band would hold mostly zeros)."""
    coo = a.tocoo()
    coo.sum_duplicates()
    upper = coo.row <= coo.col
    rows, cols = coo.row[upper], coo.col[upper]
    half_band = int((cols - rows).max(initial=0))
    if half_band > a.shape[0] // 4:
        return None
    band = np.zeros((half_band + 1, a.shape[0]))
    band[half_band + rows - cols, cols] = coo.data[upper]
    return band


def factor_spd(a: sp.spmatrix, diagonal: np.ndarray | None = None) -> BandedCholesky | object:
    """A factor, with a ``solve(b)``, of the sparse symmetric system ``a + diag(diagonal)``:
    the banded Cholesky where the band is narrow and the system positive definite (a grid
    mesh; ``diagonal`` is added in the band, sparing each reset a sparse sum), else SuperLU."""
    band = upper_band(a)
    if band is not None:
        if diagonal is not None:
            band[-1] += diagonal  # the diagonal row: a_ii + d_i, the sparse sum's numbers
        try:
            return BandedCholesky(band)
        except np.linalg.LinAlgError:
            pass
    full = a if diagonal is None else sp.diags(diagonal) + a
    return splu(sp.csc_matrix(full))


@dataclass(frozen=True, eq=False)
class SupportSplit:
    """How the supports split a grid's stiffness (node counts and boundary decide it alone):
    where, in the data of the topology's CSR structure, the free-free block and the free rows'
    fixed columns are. ``K_free`` and ``K_fb E`` are then gathers of each episode's data instead
    of sparse fancy indexing at every reset: the same entries in the same order, so the same
    numbers (tests/test_tissue.py::test_the_support_split_gathers_the_sparse_slices_bit_for_bit
    checks it).

    Attributes:
        free, fixed_dofs: the free and the fixed dofs, ascending.
        ff_entries, ff_indices, ff_indptr: the free-free block as CSR (its data the entries
            ``ff_entries`` of the full matrix's, in its order).
        fb_entries, fb_targets: the entries of free rows in fixed columns, and where each adds
            in ``K_fb E`` (free row x translation component, flattened).
    """

    free: np.ndarray
    fixed_dofs: np.ndarray
    ff_entries: np.ndarray
    ff_indices: np.ndarray
    ff_indptr: np.ndarray
    fb_entries: np.ndarray
    fb_targets: np.ndarray


@functools.lru_cache(maxsize=TOPOLOGY_CACHE_SIZE)
def support_split(nodes_along: int, nodes_across: int, boundary: str) -> SupportSplit:
    """The :class:`SupportSplit` of these node counts and boundary, built once and kept."""
    topo = grid_topology(nodes_along, nodes_across)
    fixed = np.repeat(boundary_mask(nodes_along, nodes_across, boundary), 2)
    free, fixed_dofs = np.flatnonzero(~fixed), np.flatnonzero(fixed)
    position = np.full(fixed.size, -1)
    position[free] = np.arange(free.size)
    rows = np.repeat(np.arange(fixed.size), np.diff(topo.indptr))
    cols = np.asarray(topo.indices)
    in_free_row = ~fixed[rows]
    ff = np.flatnonzero(in_free_row & ~fixed[cols])
    fb = np.flatnonzero(in_free_row & fixed[cols])
    ff_indptr = np.searchsorted(position[rows[ff]], np.arange(free.size + 1)).astype(np.int32)
    arrays = (free, fixed_dofs, ff, position[cols[ff]].astype(np.int32), ff_indptr, fb,
              2 * position[rows[fb]] + cols[fb] % 2)  # fmt: skip
    for a in arrays:
        a.flags.writeable = False
    return SupportSplit(*arrays)


# ----------------------------------------------------------------------------- the tissue


class Tissue:
    """The deformable tissue block in the rotated tissue ROI (free entry surface at ``s = 0``).

    Args:
        cfg: material, mesh and boundary condition.
        geom: insertion geometry; the ROI is :func:`needle_gym.geometry.tissue_roi`.
        dt_s: the step advanced by :meth:`step`.

    Attributes:
        roi, nodes_rest_mm (n, 2), nodes_local_mm (n, 2: s, t; read-only), triangles (m, 3,
        CCW; read-only, shared by meshes of the same node counts), fixed (n,) bool,
        mass_kg (n,), stiffness (2n x 2n CSR, N/mm), target_points (the embedded
        ``geom.target_mm``), time_s, is_fluid; ``u_mm`` (n, 2) and ``v_mm_s``
        (n, 2) are read-only views of the state (change it with :meth:`set_state`).
    """

    def __init__(self, cfg: TissueConfig, geom: GeometryConfig, dt_s: float) -> None:
        if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s={dt_s!r}: expected a positive finite time step")
        self.cfg, self.geom, self.dt_s = cfg, geom, float(dt_s)
        self.roi: RotatedRect = tissue_roi(geom)
        self._mesh = GridMesh.build(
            self.roi.length_mm, self.roi.width_mm, cfg.nodes_along, cfg.nodes_across
        )
        self.nodes_local_mm = self._mesh.local_mm
        self.nodes_rest_mm = self.roi.to_image(self.nodes_local_mm)
        # CCW in (s, t), and to_image is a rotation: CCW in the image too
        self.triangles = tri = self._mesh.triangles
        self.fixed = boundary_mask(cfg.nodes_along, cfg.nodes_across, cfg.boundary)
        self.is_fluid = cfg.material == "fluid"
        self.n_nodes = len(self.nodes_rest_mm)
        d = elasticity_matrix(cfg.youngs_modulus_kpa * KPA_TO_N_MM2, cfg.poisson_ratio, cfg.plane)
        self.stiffness = grid_stiffness(self._mesh, self.nodes_rest_mm, d, cfg.thickness_mm)
        self.mass_kg = lumped_mass_kg(self.nodes_rest_mm, tri, cfg.density_kg_m3, cfg.thickness_mm)
        split = support_split(cfg.nodes_along, cfg.nodes_across, cfg.boundary)
        self._free, self._fixed_dofs = split.free, split.fixed_dofs
        data = self.stiffness.data  # on the topology's structure (grid_stiffness)
        nf = split.free.size
        self._k_free = sp.csr_matrix((data[split.ff_entries], split.ff_indices, split.ff_indptr),
                                     shape=(nf, nf))  # fmt: skip
        # a rigid translation g of the supports loads the free dofs with -K_fb g (and the
        # Rayleigh part -beta K_fb g'; the lumped mass couples nothing): K_fb E, E = the
        # (fixed dofs x 2) map of g to every supported node, summed row by row
        self._k_fb_translation = np.bincount(split.fb_targets, weights=data[split.fb_entries],
                                             minlength=2 * nf).reshape(nf, 2)  # fmt: skip
        self._static_lu = None
        self._int: GeneralizedAlpha | None = None
        if not self.is_fluid:  # water: nothing deforms, nothing to factorize
            self._int = GeneralizedAlpha(
                np.repeat(self.mass_kg, 2)[self._free] * KG_TO_N_S2_MM,
                self._k_free,
                cfg.rayleigh_alpha_per_s,
                cfg.rayleigh_beta_s,
                self.dt_s,
                cfg.integrator_rho_inf,
            )
        self._u = np.zeros(2 * self.n_nodes)
        self._v = np.zeros(2 * self.n_nodes)
        self._target_u: np.ndarray | None = None  # see _target_displacement
        self._make_views()
        self.boundary_mm = np.zeros(2)  # where the supports are (see step)
        self.time_s = 0.0
        self.target_points = self.embed(np.asarray(geom.target_mm, dtype=float))
        w = self.target_points.W  # its row's (node, weight) terms, in the stored order
        lo, hi = w.indptr[0], w.indptr[1]
        self._target_terms = list(zip(w.indices[lo:hi].tolist(), w.data[lo:hi].tolist(),
                                      strict=True))  # fmt: skip

    def _make_views(self) -> None:
        self._u_view, self._v_view = self._u.reshape(-1, 2), self._v.reshape(-1, 2)
        self._u_view.flags.writeable = False  # views of the state: change it with set_state
        self._v_view.flags.writeable = False

    # Pickling copies arrays, which would cut the views loose from the state: rebuild them.
    def __getstate__(self) -> dict:
        skip = {"_u_view", "_v_view", "_static_lu"}
        return {k: v for k, v in self.__dict__.items() if k not in skip}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._static_lu = None
        self._make_views()

    # -- state

    def reset(self) -> None:
        """Back to rest at time 0."""
        self._target_u = None
        self._u[:] = 0.0
        self._v[:] = 0.0
        self.boundary_mm = np.zeros(2)
        self.time_s = 0.0
        if self._int is not None:
            self._int.reset()

    def _check_field(self, values: np.ndarray, name: str) -> np.ndarray:
        f = np.asarray(values, dtype=float)
        if f.shape != (self.n_nodes, 2):
            raise ValueError(f"{name}: expected shape ({self.n_nodes}, 2), got {np.shape(values)}")
        if not np.isfinite(f).all():
            raise ValueError(f"{name}: contains NaN or infinite values")
        return f

    def set_state(self, u_mm: np.ndarray, v_mm_s: np.ndarray | None = None) -> None:
        """Impose nodal displacement and velocity (zero on fixed nodes), e.g. a free vibration.

        Raises:
            ValueError: wrong shape, non-finite values, or motion of a fixed node.
        """
        u = self._check_field(u_mm, "u_mm")
        v = np.zeros_like(u) if v_mm_s is None else self._check_field(v_mm_s, "v_mm_s")
        if np.any(u[self.fixed]) or np.any(v[self.fixed]):
            raise ValueError("set_state: fixed nodes must have zero displacement and velocity")
        self._target_u = None
        if self.is_fluid:
            return
        self._int.set_state(u.reshape(-1)[self._free], v.reshape(-1)[self._free])
        self._u[:], self._v[:] = u.reshape(-1), v.reshape(-1)

    def step(
        self,
        nodal_forces_n: np.ndarray | None = None,
        boundary_mm: np.ndarray | None = None,
        boundary_velocity_mm_s: np.ndarray | None = None,
    ) -> None:
        """Advance ``dt_s`` under nodal forces (n, 2) in N (None: no load).

        Args:
            nodal_forces_n: forces on the nodes; those on fixed nodes go into the supports.
            boundary_mm: where the supports are at the end of the step: a rigid translation
                (2,) of every fixed node (None: at rest). The free nodes follow through the
                elastic dynamics; a fluid (nothing deforms) moves with it as a whole.
            boundary_velocity_mm_s: the supports' velocity (2,) then (for Rayleigh damping).

        Raises:
            ValueError: a wrong shape or NaN.
        """
        f = None if nodal_forces_n is None else self._check_field(nodal_forces_n, "nodal_forces_n")
        self._target_u = None
        moving = boundary_mm is not None
        was_moved = bool(self.boundary_mm.any())
        g, g_dot = self._supports(boundary_mm, boundary_velocity_mm_s)
        self.time_s += self.dt_s
        self.boundary_mm = g
        if self._int is None:  # a fluid: carried along as a whole, nothing deforms
            if moving or was_moved:  # else it was and stays at rest: exactly zero already
                self._u[:] = np.tile(g, self.n_nodes)
                self._v[:] = np.tile(g_dot, self.n_nodes)
            return
        f_free = np.zeros(self._free.size) if f is None else f.reshape(-1)[self._free]
        if moving:
            f_free = f_free - self._k_fb_translation @ (g + self.cfg.rayleigh_beta_s * g_dot)
        self._int.step(f_free)
        self._u[self._free] = self._int.u
        self._v[self._free] = self._int.v
        if moving or was_moved:  # supports at rest stay at exactly zero: nothing to write
            self._u[self._fixed_dofs] = np.tile(g, self._fixed_dofs.size // 2)
            self._v[self._fixed_dofs] = np.tile(g_dot, self._fixed_dofs.size // 2)

    @staticmethod
    def _supports(
        boundary_mm: np.ndarray | None, boundary_velocity_mm_s: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The supports' displacement and velocity (2,) each; zeros when they are at rest."""
        if boundary_mm is None:
            return np.zeros(2), np.zeros(2)
        g = np.asarray(boundary_mm, dtype=float)
        g_dot = (np.zeros(2) if boundary_velocity_mm_s is None
                 else np.asarray(boundary_velocity_mm_s, dtype=float))  # fmt: skip
        if g.shape != (2,) or g_dot.shape != (2,) or not np.isfinite([*g, *g_dot]).all():
            raise ValueError("boundary_mm and boundary_velocity_mm_s: expected finite (2,) values")
        return g, g_dot

    def solve_static(self, nodal_forces_n: np.ndarray) -> np.ndarray:
        """The static displacement (n, 2) mm under nodal forces (n, 2) N; the state is unchanged."""
        f = self._check_field(nodal_forces_n, "nodal_forces_n")
        u = np.zeros(2 * self.n_nodes)
        if not self.is_fluid:
            if self._static_lu is None:
                self._static_lu = splu(sp.csc_matrix(self._k_free))
            u[self._free] = self._static_lu.solve(f.reshape(-1)[self._free])
        return u.reshape(-1, 2)

    # -- embedded points and loads

    def embed(self, points_mm: np.ndarray) -> EmbeddedPoints:
        """Embed (k, 2) image-mm points (or one (2,) point) in their rest triangles.

        Points are located in the rest configuration (small-displacement theory). A point outside
        the mesh gets ``inside = False`` and an empty row: it never moves.
        """
        p = as_points(points_mm, "points_mm")
        rows, bary, cols = self._embed_rows(p)
        inside = np.zeros(len(p), bool)
        inside[rows] = True
        indptr = np.zeros(len(p) + 1, np.intp)
        indptr[rows + 1] = 3
        np.cumsum(indptr, out=indptr)
        w = sp.csr_matrix((bary.ravel(), cols.ravel(), indptr), shape=(len(p), self.n_nodes))
        return EmbeddedPoints(p, inside, w)

    def embed_inside(self, points_mm: np.ndarray) -> tuple[np.ndarray, EmbeddedPoints]:
        """Embed only the points inside the mesh: cheap for many points mostly outside.

        Returns:
            ``(inside, embedded)``: the (k,) mask of :meth:`embed` and the embedding of
            ``points_mm[inside]``, whose ``W`` holds exactly the inside rows of ``embed``'s.
        """
        p = as_points(points_mm, "points_mm")
        rows, bary, cols = self._embed_rows(p)
        inside = np.zeros(len(p), bool)
        inside[rows] = True
        indptr = np.arange(0, 3 * len(rows) + 1, 3, dtype=np.intp)
        w = sp.csr_matrix((bary.ravel(), cols.ravel(), indptr), shape=(len(rows), self.n_nodes))
        return inside, EmbeddedPoints(p[rows], np.ones(len(rows), bool), w)

    def _embed_rows(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The inside points' indices (ascending), barycentric weights (m, 3) and nodes (m, 3)."""
        s, t = local_coordinates(self.roi, p)
        rows, triangle, bary = self._mesh.locate(s, t)
        return rows, bary, self.triangles[triangle]

    def nodal_forces_from_points(
        self, points_mm: np.ndarray | EmbeddedPoints, forces_n: np.ndarray
    ) -> np.ndarray:
        """Consistent nodal loads ``W^T f`` (n, 2) of point forces (k, 2) N at points (k, 2) mm.

        The total force of the inside points is conserved; outside points contribute nothing.
        ``points_mm`` may be an :class:`EmbeddedPoints` to skip the point location.
        """
        emb = points_mm if isinstance(points_mm, EmbeddedPoints) else self.embed(points_mm)
        f = as_points(forces_n, "forces_n")
        if f.shape != emb.rest_mm.shape:
            raise ValueError(f"forces_n: expected shape {emb.rest_mm.shape}, got {f.shape}")
        return np.asarray(emb.W_T @ f)

    # -- outputs

    @property
    def u_mm(self) -> np.ndarray:
        """(n, 2) nodal displacements, mm (a read-only view of the state)."""
        return self._u_view

    @property
    def v_mm_s(self) -> np.ndarray:
        """(n, 2) nodal velocities, mm/s (a read-only view of the state)."""
        return self._v_view

    @property
    def node_positions_mm(self) -> np.ndarray:
        """(n, 2) current node positions, image mm."""
        return self.nodes_rest_mm + self.u_mm

    @property
    def strain_energy_j(self) -> float:
        """``0.5 u^T K u`` in joules (N mm * 1e-3)."""
        return 0.5e-3 * float(self._u @ (self.stiffness @ self._u))

    @property
    def kinetic_energy_j(self) -> float:
        """``0.5 v^T M v`` in joules (kg mm^2/s^2 * 1e-6)."""
        return 0.5e-6 * float(np.repeat(self.mass_kg, 2) @ self._v**2)

    @property
    def elastic_forces_n(self) -> np.ndarray:
        """(n, 2) elastic restoring force ``-K u`` on the nodes (support reactions included), N."""
        return -(self.stiffness @ self._u).reshape(-1, 2)

    @property
    def damping_forces_n(self) -> np.ndarray:
        """(n, 2) Rayleigh damping force ``-C v`` on the nodes, N."""
        c = self.cfg
        m = np.repeat(self.mass_kg, 2) * KG_TO_N_S2_MM
        cv = c.rayleigh_alpha_per_s * m * self._v + c.rayleigh_beta_s * (self.stiffness @ self._v)
        return -cv.reshape(-1, 2) if not self.is_fluid else np.zeros((self.n_nodes, 2))

    @property
    def target_mm(self) -> np.ndarray:
        """(2,) the embedded target (``geom.target_mm`` at rest) now; outside the mesh it stays."""
        return self.target_points.rest_mm[0] + self._target_displacement()

    @property
    def target_shift_mm(self) -> float:
        """Distance the target has moved from rest, mm."""
        return vector_norm(self._target_displacement())

    def _target_displacement(self) -> np.ndarray:
        """(2,) the displacement at the target, ``W @ u``: once per state (an env step reads
        the target and its shift). On floats, the sparse product's sums in its order (the
        same numbers, without its per-call cost)."""
        if self._target_u is None:
            u, x, y = self._u, 0.0, 0.0
            for node, weight in self._target_terms:
                x += weight * u[2 * node]
                y += weight * u[2 * node + 1]
            self._target_u = np.array([x, y])
        return self._target_u
