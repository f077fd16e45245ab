"""Tissue FEM: analytic checks, embedded points, loads, boundary conditions, bad input."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
import scipy.sparse as sp

from needle_gym.config import GeometryConfig, TissueConfig, config_dir, read_yaml, to_dict
from needle_gym.geometry import tissue_roi
from needle_gym.physics import mesh
from needle_gym.physics.tissue import (
    Tissue,
    assemble_stiffness,
    elasticity_matrix,
    grid_stiffness,
    signed_areas_mm2,
)
from needle_gym.validation import physics as pc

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


@pytest.mark.slow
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


def brute_force_weights(m: mesh.GridMesh, local: np.ndarray) -> np.ndarray:
    """(k, triangles, 3) barycentric coordinates of every point in every triangle (2x2 solves,
    independent of the grid lookup)."""
    p = m.local_mm[m.triangles]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    d = local[:, None, :] - p[None, :, 0]
    l1 = (d[..., 0] * e2[:, 1] - d[..., 1] * e2[:, 0]) / det
    l2 = (e1[:, 0] * d[..., 1] - e1[:, 1] * d[..., 0]) / det
    return np.stack([1.0 - l1 - l2, l1, l2], axis=-1)


def dense_rows(m: mesh.GridMesh, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The located points' (k,) inside mask and (k, n) interpolation rows, in local coords."""
    rows, tri, w = m.locate(local[:, 0], local[:, 1])
    dense = np.zeros((len(local), len(m.local_mm)))
    np.add.at(dense, (rows[:, None], m.triangles[tri]), w)
    inside = np.zeros(len(local), bool)
    inside[rows] = True
    return inside, dense


def cell_points(m: mesh.GridMesh, fractions: np.ndarray) -> np.ndarray:
    """Local points at the given fractions of every cell, both ways (nodes, edges, diagonals)."""
    ds = m.length_mm / (m.nodes_along - 1)
    dt = m.width_mm / (m.nodes_across - 1)
    s = (np.arange(m.nodes_along - 1)[:, None] + fractions).ravel() * ds
    t = (np.arange(m.nodes_across - 1)[:, None] + fractions).ravel() * dt - m.width_mm / 2
    ss, tt = np.meshgrid(s, t, indexing="ij")
    return np.column_stack([ss.ravel(), tt.ravel()])


MESHES = [(30.0, 12.0, 2, 2), (30.0, 12.0, 7, 5), (31.7, 12.0, 11, 24)]


@pytest.mark.parametrize("args", MESHES)
def test_location_is_the_brute_force_triangle(args):
    # generic points: the one triangle that contains them, with the same weights
    m = mesh.GridMesh.build(*args)
    rng = np.random.default_rng(11)
    local = np.column_stack(
        [rng.uniform(-2.0, m.length_mm + 2.0, 3000), rng.uniform(-8.0, 8.0, 3000)]
    )
    lam = brute_force_weights(m, local)
    containing = lam.min(axis=-1) >= -1e-12
    rows, tri, w = m.locate(local[:, 0], local[:, 1])
    np.testing.assert_array_equal(rows, np.flatnonzero(containing.any(axis=1)))
    assert 0 < len(rows) < len(local)
    assert np.all(containing.sum(axis=1)[rows] == 1)  # no overlaps: exactly one triangle
    np.testing.assert_array_equal(tri, np.argmax(containing[rows], axis=1))
    np.testing.assert_allclose(w, lam[rows, tri], atol=1e-12)


@pytest.mark.parametrize("args", MESHES)
def test_points_on_nodes_edges_and_diagonals_get_the_weights_of_every_triangle_there(args):
    # on a shared edge two triangles (at a node up to eight) contain the point: whichever is
    # picked, the interpolation row is the one of each of them
    m = mesh.GridMesh.build(*args)
    local = cell_points(m, np.array([0.0, 0.25, 0.5, 0.75, 1.0]))
    inside, dense = dense_rows(m, local)
    assert inside.all()
    lam = brute_force_weights(m, local)
    containing = lam.min(axis=-1) >= -1e-12
    # union jack: an interior node with i + j even is a corner of 8 triangles (4 cells x 2)
    interior = m.nodes_along > 2 and m.nodes_across > 2
    assert containing.sum(axis=1).max() == (8 if interior else 2)
    for k, tris in zip(*np.nonzero(containing), strict=True):
        ref = np.zeros(len(m.local_mm))
        ref[m.triangles[tris]] = lam[k, tris]
        np.testing.assert_allclose(dense[k], ref, atol=1e-12)
    assert np.all(dense >= 0.0) and np.all(dense <= 1.0)


def test_weights_at_nodes_and_cell_centres():
    m = mesh.GridMesh.build(31.7, 12.0, 11, 24)
    inside, dense = dense_rows(m, m.local_mm)
    assert inside.all()
    np.testing.assert_allclose(dense, np.eye(len(m.local_mm)), atol=1e-14)
    # a cell centre: half on each end of the cell's diagonal, which alternates (union jack)
    inside, dense = dense_rows(m, cell_points(m, np.array([0.5])))
    assert inside.all()
    nc = m.nodes_across
    i, j = np.divmod(np.arange(len(dense)), nc - 1)
    k00 = i * nc + j
    even = (i + j) % 2 == 0
    ends = np.where(even[:, None], np.column_stack([k00, k00 + nc + 1]),
                    np.column_stack([k00 + nc, k00 + 1]))  # fmt: skip
    expected = np.zeros_like(dense)
    np.put_along_axis(expected, ends, 0.5, axis=1)
    np.testing.assert_allclose(dense, expected, atol=1e-14)


def test_border_points_are_inside_and_beyond_the_rounding_pad_outside():
    m = mesh.GridMesh.build(31.7, 12.0, 11, 24)
    length, half, tiny = m.length_mm, m.width_mm / 2, mesh.EMBED_PAD_MM / 10
    border = np.array([[0.0, 0.3], [length, -2.1], [7.3, half], [7.3, -half], [length, half]])
    outward = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0]])
    on, on_rows = dense_rows(m, border)
    near, near_rows = dense_rows(m, border + tiny * outward)
    far, _ = dense_rows(m, border + 10 * mesh.EMBED_PAD_MM * outward)
    assert on.all() and near.all() and not far.any()
    np.testing.assert_allclose(near_rows, on_rows, atol=1e-12)  # projected on the border
    np.testing.assert_allclose(on_rows @ m.local_mm, border, atol=1e-12)


def test_embedded_points_reproduce_their_position_with_weights_summing_to_one():
    t = make(youngs_modulus_kpa=10.0)  # the 30 deg ROI: points located through the rotation
    pts = points_in_roi(t, np.random.default_rng(12), 20_000, margin=2.0)
    emb = t.embed(pts)
    assert 0 < emb.inside.sum() < len(pts)
    w = emb.W[emb.inside]
    assert np.all(np.diff(w.indptr) == 3)
    assert np.all(w.data >= 0.0) and np.all(w.data <= 1.0)
    np.testing.assert_allclose(np.asarray(w.sum(axis=1)).ravel(), 1.0, atol=1e-14)
    np.testing.assert_allclose(w @ t.nodes_rest_mm, pts[emb.inside], atol=1e-12)


@pytest.mark.parametrize(("na", "nc"), [(2, 2), (2, 5), (7, 7), (11, 24)])
def test_triangulation_tiles_the_rectangle(na, nc):
    m = mesh.GridMesh.build(25.0, 9.0, na, nc)
    assert m.triangles.shape == (2 * (na - 1) * (nc - 1), 3)
    areas = signed_areas_mm2(m.local_mm, m.triangles)
    assert np.all(areas > 0)
    assert areas.sum() == pytest.approx(25.0 * 9.0, rel=1e-12)
    # every edge is shared by two triangles, except those on the border, which cover it once
    edges = np.sort(m.triangles[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    assert set(count) <= {1, 2}
    i, j = np.divmod(uniq[count == 1], nc)
    on_border = ((i == 0) | (i == na - 1)).all(axis=1) | ((j == 0) | (j == nc - 1)).all(axis=1)
    assert on_border.all() and len(i) == 2 * (na - 1) + 2 * (nc - 1)


def test_mesh_depends_only_on_sizes_and_counts():
    args = (31.7, 12.0, 11, 24)
    a, b = mesh.GridMesh.build(*args), mesh.GridMesh.build(*args)
    for x, y in [(a.local_mm, b.local_mm), (a.triangles, b.triangles)]:
        np.testing.assert_array_equal(x, y)
    other = mesh.GridMesh.build(27.3, 8.0, 11, 24)  # another size: the same triangles
    np.testing.assert_array_equal(other.triangles, a.triangles)
    mesh.clear_mesh_cache()
    np.testing.assert_array_equal(mesh.GridMesh.build(*args).triangles, a.triangles)
    # the tissue's mesh: not the material, the boundary, or where the ROI lies in the image
    base = make()
    moved = dataclasses.replace(
        GEOM,
        entry_mm=tuple(np.add(GEOM.entry_mm, (3.0, -1.5))),
        target_mm=tuple(np.add(GEOM.target_mm, (3.0, -1.5))),
    )
    cfg = dataclasses.replace(TissueConfig(), youngs_modulus_kpa=80.0, boundary="fixed_far")
    other = Tissue(cfg, moved, 0.05)
    assert other.roi.length_mm == base.roi.length_mm
    np.testing.assert_array_equal(other.nodes_local_mm, base.nodes_local_mm)
    np.testing.assert_array_equal(other.triangles, base.triangles)


def test_topology_is_cached_by_node_counts_and_read_only():
    mesh.clear_mesh_cache()
    base = make()
    deeper = Tissue(TissueConfig(), dataclasses.replace(GEOM, target_mm=(25.65, 16.6)), 0.05)
    assert deeper.roi.length_mm != base.roi.length_mm
    assert deeper.triangles is base.triangles  # a new length only rescales the nodes
    np.testing.assert_array_equal(deeper.nodes_local_mm[-1], [deeper.roi.length_mm, 6.0])
    finer = make(nodes_along=12)
    assert finer.triangles is not base.triangles and finer.n_nodes == 12 * 24
    assert not base.triangles.flags.writeable and not base.nodes_local_mm.flags.writeable


@pytest.mark.parametrize(("na", "nc"), [(2, 2), (3, 5), (11, 24)])
def test_grid_stiffness_is_the_assembled_stiffness(na, nc):
    t = make(nodes_along=na, nodes_across=nc, poisson_ratio=0.3)
    d = elasticity_matrix(30.0 * pc.KPA_TO_N_MM2, 0.3, "strain")
    fast = grid_stiffness(t._mesh, t.nodes_rest_mm, d, 7.0).toarray()
    ref = assemble_stiffness(t.nodes_rest_mm, t.triangles, d, 7.0).toarray()
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.count_nonzero(ref) > 0


def test_axial_load_on_a_symmetric_mesh_gives_a_mirror_symmetric_displacement():
    # with an odd number of nodes across, the union-jack mesh is its own mirror image in the
    # insertion axis: a load along the axis deforms the tissue symmetrically (one uniform diagonal
    # would lean every element the same way and push it sideways)
    na, nc = 9, 7
    t = make(nodes_along=na, nodes_across=nc)
    u = t.solve_static(pc.needle_like_load(t))
    u_local = (u @ np.column_stack([t.roi.direction, t.roi.normal])).reshape(na, nc, 2)
    mirror = u_local[:, ::-1] * [1.0, -1.0]
    scale = np.abs(u_local).max()
    assert scale > 0.01
    np.testing.assert_allclose(u_local, mirror, rtol=0, atol=1e-9 * scale)
    assert np.abs(u_local[:, nc // 2, 1]).max() < 1e-9 * scale  # the axis stays on the axis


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


def test_target_displacement_is_the_embedding_s_product_bit_for_bit():
    t = make()
    for _ in range(5):
        t.step(pc.needle_like_load(t))
        expected = t.target_points.rest_mm[0] + t.target_points.displacements(t.u_mm)[0]
        assert np.array_equal(t.target_mm, expected)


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


def test_banded_cholesky_solves_the_step_system_as_superlu():
    from scipy.sparse.linalg import splu

    from needle_gym.physics.tissue import BandedCholesky, factor_spd

    rng = np.random.default_rng(0)
    n, half_band = 120, 9
    a = sp.diags([rng.uniform(-0.3, 0.3, n - k) for k in range(1, half_band + 1)],
                 list(range(1, half_band + 1)), shape=(n, n))  # fmt: skip
    a = a + a.T + sp.identity(n) * 8.0  # diagonally dominant: positive definite
    b = rng.normal(size=n)
    solver = factor_spd(a.tocsc())
    assert isinstance(solver, BandedCholesky)
    x = solver.solve(b)
    np.testing.assert_allclose(a @ x, b, atol=1e-12)
    np.testing.assert_allclose(x, splu(a.tocsc()).solve(b), rtol=1e-12, atol=1e-14)


def test_factor_spd_falls_back_to_superlu_off_the_band_or_not_definite():
    from needle_gym.physics.tissue import BandedCholesky, factor_spd

    indefinite = sp.diags(np.array([1.0, -2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])).tocsc()
    wide = (sp.identity(8) * 4.0 + sp.csr_matrix(([1.0, 1.0], ([0, 7], [7, 0])), shape=(8, 8)))
    b = np.arange(1.0, 9.0)
    for a in (indefinite, wide.tocsc()):
        solver = factor_spd(a)
        assert not isinstance(solver, BandedCholesky)
        np.testing.assert_allclose(a @ solver.solve(b), b, atol=1e-12)


@pytest.mark.parametrize("boundary", ["fixed_far_and_sides", "fixed_far", "fixed_sides"])
def test_the_support_split_gathers_the_sparse_slices_bit_for_bit(boundary):
    """K_free and K_fb E gathered through the cached split are the fancy-indexed slices."""
    t = make(boundary=boundary)
    free_rows = t.stiffness[t._free]
    k_free = free_rows[:, t._free].tocsr()
    fixed_dofs = np.flatnonzero(np.repeat(t.fixed, 2))
    translation = np.tile(np.eye(2), (int(t.fixed.sum()), 1))
    assert np.array_equal(t._fixed_dofs, fixed_dofs)
    assert np.array_equal(t._k_free.indptr, k_free.indptr)
    assert np.array_equal(t._k_free.indices, k_free.indices)
    assert np.array_equal(t._k_free.data, k_free.data)
    assert np.array_equal(t._k_fb_translation, free_rows[:, fixed_dofs] @ translation)
