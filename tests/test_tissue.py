"""Tissue FEM: analytic checks, embedded points, loads, boundary conditions, bad input."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from needle_gym import mesh
from needle_gym import physics_checks as pc
from needle_gym.config import GeometryConfig, TissueConfig, config_dir, read_yaml, to_dict
from needle_gym.geometry import tissue_roi
from needle_gym.tissue import Tissue, signed_areas_mm2

GEOM = GeometryConfig()


def make(dt_s: float = 0.05, **tissue) -> Tissue:
    return Tissue(dataclasses.replace(TissueConfig(), **tissue), GEOM, dt_s)


def points_in_roi(t: Tissue, rng: np.random.Generator, k: int, margin: float = 0.0) -> np.ndarray:
    """Random points in the ROI (margin > 0 puts some of them outside)."""
    s = rng.uniform(-margin, t.roi.length_mm + margin, k)
    w = t.roi.width_mm / 2 + margin
    return t.roi.to_image(np.column_stack([s, rng.uniform(-w, w, k)]))


# ----------------------------------------------------------------------------- analytic checks


def test_patch_test_reproduces_linear_field():
    assert pc.patch_test_max_err_mm() < 1e-9


def test_uniaxial_block_matches_elongation_and_poisson():
    axial, lateral = pc.uniaxial_rel_errs()
    assert axial < 1e-6
    assert lateral < 1e-6


def test_bar_free_vibration_frequency_and_damping():
    freq_err, zeta_err, dt = pc.bar_mode_checks()
    period_s = 4 * 100.0 / math.sqrt(30e-3 / 1050e-12)
    assert dt <= period_s / 100
    assert freq_err < 0.05
    assert zeta_err < 0.10


def test_bar_damping_check_detects_wrong_damping():
    # an undamped bar must not pass as one with the Rayleigh damping it was not given
    _, zeta_err, _ = pc.bar_mode_checks(alpha_per_s=1e-6, beta_s=0.0)
    assert zeta_err > 0.10


def test_stable_at_50ms_over_moduli_and_poisson():
    assert pc.tissue_stability(steps=2000, rng=np.random.default_rng(3))


def test_stability_criterion_is_not_vacuous():
    assert not pc.tissue_stability(
        steps=5, moduli_kpa=(30.0,), poisson_ratios=(0.3,), energy_factor=1e-3
    )


def test_mesh_convergence():
    assert pc.mesh_convergence_ratio() < 1.0


def test_dynamic_run_settles_on_static_solution():
    t = make()
    f = pc.needle_like_load(t)
    for _ in range(60):
        t.step(f)
    np.testing.assert_allclose(t.u_mm, t.solve_static(f), atol=1e-9)
    assert t.target_shift_mm > 0.01
    assert np.abs(t.v_mm_s).max() < 1e-6


# ----------------------------------------------------------------------------- units


def test_mass_and_energies_in_si():
    t = make()
    volume_m3 = t.roi.length_mm * t.roi.width_mm * 10.0 * 1e-9
    assert t.mass_kg.sum() == pytest.approx(1050.0 * volume_m3, rel=1e-12)
    f = pc.needle_like_load(t)
    u = t.solve_static(f)
    t.set_state(u)
    # Clapeyron: strain energy = half the work of the load, N mm -> J
    assert t.strain_energy_j == pytest.approx(0.5e-3 * float(np.sum(f * u)), rel=1e-9)
    np.testing.assert_allclose(t.elastic_forces_n[~t.fixed], -f[~t.fixed], atol=1e-12)
    v = np.zeros_like(u)
    v[~t.fixed] = [3.0, -4.0]  # 5 mm/s
    t.set_state(u, v)
    expected = 0.5 * t.mass_kg[~t.fixed].sum() * (5e-3) ** 2
    assert t.kinetic_energy_j == pytest.approx(expected, rel=1e-12)


# ----------------------------------------------------------------------------- embedded points


def test_embedded_points_follow_rigid_translation_exactly():
    t = make()
    rng = np.random.default_rng(0)
    pts = points_in_roi(t, rng, 5000, margin=3.0)
    emb = t.embed(pts)
    assert 0 < emb.inside.sum() < len(pts)
    assert emb.inside[t.roi.contains(pts, tol_mm=-1e-9)].all()
    assert t.roi.contains(pts[emb.inside], tol_mm=1e-9).all()
    shift = np.array([0.37, -1.25])
    moved = emb.positions(np.tile(shift, (t.n_nodes, 1)))
    np.testing.assert_allclose(moved[emb.inside], pts[emb.inside] + shift, atol=1e-12)
    np.testing.assert_array_equal(moved[~emb.inside], pts[~emb.inside])


def test_embedded_points_reproduce_linear_field():
    t = make(nodes_along=7, nodes_across=7)
    pts = points_in_roi(t, np.random.default_rng(1), 1000)
    emb = t.embed(pts)
    assert emb.inside.all()
    grad = np.array([[0.02, -0.01], [0.005, 0.03]])
    moved = emb.positions(t.nodes_rest_mm @ grad.T)
    np.testing.assert_allclose(moved, pts + pts @ grad.T, atol=1e-12)


@pytest.mark.parametrize("nodes", [(11, 24), (7, 5)])
def test_embed_grid_lookup_matches_scipy_point_location(nodes):
    # embed finds the triangle from the grid cell; scipy's find_simplex is the reference,
    # on random points and on points exactly at, just inside and just outside nodes and edges
    t = make(nodes_along=nodes[0], nodes_across=nodes[1])
    rng = np.random.default_rng(7)
    s = np.linspace(0.0, t.roi.length_mm, 4 * nodes[0])
    w = np.linspace(-t.roi.width_mm / 2, t.roi.width_mm / 2, 3 * nodes[1])
    grid = np.stack(np.meshgrid(s, w), axis=-1).reshape(-1, 2)
    local = np.vstack([grid, grid * (1 + 1e-9), grid * (1 - 1e-9), t.nodes_local_mm])
    pts = np.vstack([points_in_roi(t, rng, 4000, margin=2.0), t.roi.to_image(local)])
    emb = t.embed(pts)
    simplex = t._delaunay.find_simplex(t.roi.to_local(pts))
    np.testing.assert_array_equal(emb.inside, simplex >= 0)
    tr = t._delaunay.transform[simplex[emb.inside]]
    b12 = np.einsum("kij,kj->ki", tr[:, :2], t.roi.to_local(pts[emb.inside]) - tr[:, 2])
    ref = np.zeros((len(pts), t.n_nodes))
    rows = np.flatnonzero(emb.inside)[:, None]
    np.add.at(
        ref,
        (rows, t._delaunay.simplices[simplex[emb.inside]]),
        np.column_stack([b12, 1.0 - b12.sum(axis=1)]),
    )
    np.testing.assert_allclose(emb.W.toarray(), ref, atol=1e-12)


def reference_embedding(t: Tissue, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The straightforward embedding: ``roi.to_local``, scipy's ``find_simplex`` on every point
    and its barycentric transform, as (k,) simplices and (k, 3) weights (0 outside)."""
    local = t.roi.to_local(pts)
    simplex = t._delaunay.find_simplex(local)
    tr = t._delaunay.transform[np.maximum(simplex, 0)]
    ds, dt = local[:, 0] - tr[:, 2, 0], local[:, 1] - tr[:, 2, 1]
    b0, b1 = tr[:, 0, 0] * ds + tr[:, 0, 1] * dt, tr[:, 1, 0] * ds + tr[:, 1, 1] * dt
    weights = np.column_stack([b0, b1, 1.0 - b0 - b1])
    weights[simplex < 0] = 0.0
    return simplex, weights


@pytest.mark.parametrize("k", [1, 2, 3, 5, 7, 8, 9, 17, 1000, 102_145])
def test_local_coordinates_are_to_local_bit_for_bit(k):
    # the fast path feeds the same BLAS products as RotatedRect.to_local: no last-bit change,
    # for every array length (BLAS kernels treat the tail of an array differently)
    roi = tissue_roi(dataclasses.replace(GEOM, insertion_angle_deg=37.3))
    pts = np.random.default_rng(k).uniform(-5.0, 60.0, (k, 2))
    s, t = mesh.local_coordinates(roi, pts)
    local = roi.to_local(pts)
    np.testing.assert_array_equal(s, local[:, 0])
    np.testing.assert_array_equal(t, local[:, 1])


@pytest.mark.parametrize("nodes", [(11, 24), (7, 5)])
def test_embed_is_the_straightforward_embedding_bit_for_bit(nodes):
    # generic points (none on an edge, where two triangles are equally right): the grid lookup
    # picks scipy's simplex and the weights are the same floating-point numbers
    t = make(nodes_along=nodes[0], nodes_across=nodes[1])
    pts = points_in_roi(t, np.random.default_rng(3), 20_000, margin=2.0)
    simplex, weights = reference_embedding(t, pts)
    emb = t.embed(pts)
    np.testing.assert_array_equal(emb.inside, simplex >= 0)
    assert 0 < emb.inside.sum() < len(pts)
    rows = emb.W[emb.inside]
    np.testing.assert_array_equal(
        rows.indices.reshape(-1, 3), t._delaunay.simplices[simplex[emb.inside]]
    )
    np.testing.assert_array_equal(rows.data.reshape(-1, 3), weights[emb.inside])
    assert emb.W[~emb.inside].nnz == 0


def test_embed_inside_is_embed_without_the_outside_rows():
    t = make()
    rng = np.random.default_rng(5)
    pts = np.vstack([points_in_roi(t, rng, 30_000, margin=15.0), t.nodes_rest_mm])
    full = t.embed(pts)
    inside, emb = t.embed_inside(pts)
    np.testing.assert_array_equal(inside, full.inside)
    np.testing.assert_array_equal(emb.rest_mm, pts[inside])
    assert emb.inside.all() and len(emb) == inside.sum()
    rows = full.W[full.inside]
    for a in ("data", "indices", "indptr"):
        np.testing.assert_array_equal(getattr(emb.W, a), getattr(rows, a))
    u = rng.normal(0.0, 0.3, (t.n_nodes, 2))
    np.testing.assert_array_equal(emb.positions(u), full.positions(u)[inside])


def test_cached_mesh_is_the_mesh_built_afresh():
    roi = tissue_roi(GEOM)
    args = (roi.length_mm, roi.width_mm, 11, 24)
    mesh.clear_mesh_cache()
    cached = mesh.cached_grid_mesh(*args)
    assert mesh.cached_grid_mesh(*args) is cached  # the same geometry shares it
    fresh = mesh.GridMesh.build(*args)
    local, tri = mesh.grid_mesh(*args)
    for a, b in [
        (cached.local_mm, local),
        (cached.delaunay.simplices, tri.simplices),
        (cached.delaunay.transform, tri.transform),
        (cached.cells, fresh.cells),
    ]:
        np.testing.assert_array_equal(a, b)
    assert not cached.local_mm.flags.writeable and not cached.delaunay.transform.flags.writeable


def test_mesh_cache_follows_the_geometry_and_the_node_counts():
    mesh.clear_mesh_cache()
    base = make()
    assert make()._mesh is base._mesh
    deeper = Tissue(TissueConfig(), dataclasses.replace(GEOM, target_mm=(25.65, 16.6)), 0.05)
    assert deeper._mesh is not base._mesh
    assert deeper.roi.length_mm != base.roi.length_mm
    np.testing.assert_array_equal(deeper.nodes_local_mm[-1], [deeper.roi.length_mm, 6.0])
    finer = make(nodes_along=12)
    assert finer._mesh is not base._mesh and finer.n_nodes == 12 * 24
    big = mesh.cached_grid_mesh(30.0, 12.0, 70, 70)  # above MESH_CACHE_MAX_NODES: not kept
    assert mesh.cached_grid_mesh(30.0, 12.0, 70, 70) is not big


@pytest.mark.parametrize("material", ["elastic", "fluid"])
def test_tissue_on_a_cached_mesh_is_the_tissue_built_afresh(material):
    rng = np.random.default_rng(9)
    pts = None
    runs = []
    for warm in (False, True):
        if not warm:
            mesh.clear_mesh_cache()
        t = make(material=material, youngs_modulus_kpa=42.0, poisson_ratio=0.47)
        pts = points_in_roi(t, rng, 5000, margin=1.0) if pts is None else pts
        emb = t.embed(pts)
        forces = t.nodal_forces_from_points(emb, np.tile([0.02, 0.01], (len(pts), 1)))
        for _ in range(5):
            t.step(forces)
        runs.append(
            (
                t.triangles,
                t.stiffness.data,
                t.stiffness.indices,
                t.mass_kg,
                emb.W.data,
                emb.W.indices,
                t.u_mm.copy(),
                t.target_mm,
            )
        )
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_target_moves_with_tissue():
    t = make()
    np.testing.assert_allclose(t.target_mm, GEOM.target_mm)
    assert t.target_shift_mm == 0.0
    t.step(pc.needle_like_load(t))
    assert t.target_shift_mm > 0
    assert np.linalg.norm(t.target_mm - np.asarray(GEOM.target_mm)) == pytest.approx(
        t.target_shift_mm
    )


def test_nodal_forces_conserve_force_and_moment():
    t = make()
    rng = np.random.default_rng(2)
    pts = points_in_roi(t, rng, 300, margin=2.0)
    forces = rng.normal(0.0, 1.0, pts.shape)
    emb = t.embed(pts)
    nodal = t.nodal_forces_from_points(pts, forces)
    inside = emb.inside
    np.testing.assert_allclose(nodal.sum(axis=0), forces[inside].sum(axis=0), atol=1e-10)

    def moment(x, f):
        return float(np.sum(x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0]))

    assert moment(t.nodes_rest_mm, nodal) == pytest.approx(
        moment(pts[inside], forces[inside]), abs=1e-8
    )
    np.testing.assert_allclose(t.nodal_forces_from_points(emb, forces), nodal)
    far = t.roi.to_image(np.array([[-5.0, 0.0]]))
    assert not np.any(t.nodal_forces_from_points(far, np.array([[1.0, 1.0]])))


# ----------------------------------------------------------------------------- mesh and boundary


@pytest.mark.parametrize(("na", "nc"), [(7, 7), (11, 24)])
def test_meshes_are_valid(na, nc):
    t = make(nodes_along=na, nodes_across=nc)
    assert t.nodes_rest_mm.shape == (na * nc, 2)
    assert t.triangles.shape == (2 * (na - 1) * (nc - 1), 3)
    areas = signed_areas_mm2(t.nodes_rest_mm, t.triangles)
    assert np.all(areas > 0)
    assert areas.sum() == pytest.approx(t.roi.length_mm * t.roi.width_mm, rel=1e-12)
    assert np.all(t.roi.contains(t.nodes_rest_mm))
    t.step(pc.needle_like_load(t))
    assert t.target_shift_mm > 0
    assert np.all(np.isfinite(t.node_positions_mm))


@pytest.mark.parametrize("boundary", ["fixed_far_and_sides", "fixed_far", "fixed_sides"])
def test_fixed_nodes_stay_at_zero(boundary):
    t = make(boundary=boundary)
    s, w = t.nodes_local_mm[:, 0], t.roi.width_mm / 2
    far = np.isclose(s, t.roi.length_mm)
    sides = np.isclose(np.abs(t.nodes_local_mm[:, 1]), w)
    expected = {"fixed_far_and_sides": far | sides, "fixed_far": far, "fixed_sides": sides}
    np.testing.assert_array_equal(t.fixed, expected[boundary])
    rng = np.random.default_rng(4)
    for _ in range(20):
        t.step(rng.normal(0.0, 0.05, (t.n_nodes, 2)))
    assert not np.any(t.u_mm[t.fixed])
    assert not np.any(t.v_mm_s[t.fixed])
    entry_free = np.isclose(s, 0.0) & ~t.fixed
    assert entry_free.any()
    assert np.all(np.linalg.norm(t.u_mm[entry_free], axis=1) > 0)


def test_fluid_nothing_deforms():
    t = make(material="fluid")
    assert t.is_fluid
    for _ in range(10):
        t.step(np.full((t.n_nodes, 2), 5.0))
    assert not np.any(t.u_mm)
    assert t.strain_energy_j == 0.0
    assert t.target_shift_mm == 0.0
    assert t.time_s == pytest.approx(0.5)
    assert not np.any(t.solve_static(pc.needle_like_load(t)))


def test_reset_returns_to_rest():
    t = make()
    for _ in range(3):
        t.step(pc.needle_like_load(t))
    t.reset()
    assert t.time_s == 0.0
    assert not np.any(t.u_mm)
    t.step()
    assert not np.any(t.u_mm)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "forces",
    [
        np.zeros((5, 2)),
        np.zeros((264, 3)),
        np.zeros(528),
        np.full((264, 2), np.nan),
        np.full((264, 2), np.inf),
    ],
)
def test_bad_forces_raise(forces):
    t = make()
    with pytest.raises(ValueError, match="nodal_forces_n"):
        t.step(forces)


def test_bad_points_and_state_raise():
    t = make()
    with pytest.raises(ValueError, match="points_mm"):
        t.embed(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="forces_n"):
        t.nodal_forces_from_points(np.zeros((3, 2)), np.zeros((2, 2)))
    u = np.zeros((t.n_nodes, 2))
    u[t.fixed] = 1.0
    with pytest.raises(ValueError, match="fixed nodes"):
        t.set_state(u)
    with pytest.raises(ValueError, match="dt_s"):
        make(dt_s=0.0)


def test_default_yaml_tissue_section_mirrors_dataclass():
    assert read_yaml(config_dir() / "default.yaml")["tissue"] == to_dict(TissueConfig())


def test_pickled_tissue_continues_identically():
    tissue = Tissue(TissueConfig(), GeometryConfig(), 0.05)
    rng = np.random.default_rng(0)
    tissue.step(rng.normal(0, 0.1, (tissue.n_nodes, 2)))
    clone = pickle.loads(pickle.dumps(tissue))
    forces = rng.normal(0, 0.1, (tissue.n_nodes, 2))
    for _ in range(3):
        tissue.step(forces)
        clone.step(forces)
    np.testing.assert_array_equal(clone.u_mm, tissue.u_mm)
    assert not clone.u_mm.flags.writeable  # the state view is rebuilt, not a loose copy
