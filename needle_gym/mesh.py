"""The tissue's grid mesh and its point location (used by :mod:`needle_gym.tissue`).

The mesh of a rectangle of ``length x width`` mm in local ``(s, t)`` coordinates (``s`` along the
insertion axis from the entry surface, ``t`` across it from ``-width / 2``) is its equally spaced
nodes and their Delaunay triangulation. It depends only on the rectangle's size and the node
counts, never on the material or where the rectangle lies in the image, so
:func:`cached_grid_mesh` keeps the last few (an episode that repeats its geometry, e.g. with the
same seed or with fixed reset options, then skips the triangulation and its barycentric
transforms). The key is the exact sizes, so a cached mesh is always the very one :func:`grid_mesh`
would build; an episode that draws a new target depth has a new length and builds its own (the
triangulation of a grid is degenerate, and qhull breaks its ties differently for every length).

Point location is vectorized: a point well inside the rectangle lies in one of the two triangles
of its grid cell; points within :data:`EMBED_PAD_MM` of the border go to scipy's point location,
which settles the boundary exactly; points farther out are outside.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay

from needle_gym.geometry import RotatedRect

EMBED_PAD_MM = 1e-6  # points farther than this outside the ROI rectangle are outside the mesh
MESH_CACHE_SIZE = 8  # meshes kept by cached_grid_mesh
MESH_CACHE_MAX_NODES = 4096  # larger meshes are not kept (about 1 MB each at this size)


class EmbeddedPoints:
    """Points carried by the tissue through the barycentric coordinates of their rest triangle.

    Attributes:
        rest_mm: (k, 2) rest positions, image mm.
        inside: (k,) True where the point lies in the mesh; the others never move.
        W: (k, n) sparse CSR interpolation matrix; each inside row sums to 1, outside rows are 0.
    """

    def __init__(self, rest_mm: np.ndarray, inside: np.ndarray, w: sp.csr_matrix) -> None:
        self.rest_mm = rest_mm
        self.inside = inside
        self.W = w

    def __len__(self) -> int:
        return len(self.rest_mm)

    def displacements(self, u_mm: np.ndarray) -> np.ndarray:
        """(k, 2) interpolated nodal field (displacement, or velocity) at the points."""
        return np.asarray(self.W @ u_mm)

    def positions(self, u_mm: np.ndarray) -> np.ndarray:
        """(k, 2) current positions ``rest + W @ u`` for nodal displacements ``u_mm`` (n, 2)."""
        return self.rest_mm + self.W @ u_mm


def as_points(points_mm: np.ndarray, name: str) -> np.ndarray:
    """(k, 2) finite float points from (k, 2) or one (2,); a clear ValueError otherwise."""
    p = np.asarray(points_mm, dtype=float)
    if p.ndim == 1 and p.shape == (2,):
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (k, 2), got {np.shape(points_mm)}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return p


def grid_mesh(
    length_mm: float, width_mm: float, nodes_along: int, nodes_across: int
) -> tuple[np.ndarray, Delaunay]:
    """Equally spaced nodes in local ``(s, t)`` coordinates and their Delaunay triangulation."""
    if nodes_along < 2 or nodes_across < 2:
        raise ValueError(f"mesh needs at least 2x2 nodes, got {nodes_along}x{nodes_across}")
    s = np.linspace(0.0, length_mm, nodes_along)
    t = np.linspace(-width_mm / 2, width_mm / 2, nodes_across)
    ss, tt = np.meshgrid(s, t, indexing="ij")
    local = np.column_stack([ss.ravel(), tt.ravel()])
    return local, Delaunay(local)


def barycentric(tr: np.ndarray, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first two barycentric coordinates of points (s, t) from Delaunay transforms (k, 3, 2)."""
    ds, dt = s - tr[:, 2, 0], t - tr[:, 2, 1]
    return tr[:, 0, 0] * ds + tr[:, 0, 1] * dt, tr[:, 1, 0] * ds + tr[:, 1, 1] * dt


def local_coordinates(roi: RotatedRect, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(s, t)`` of (k, 2) float points, bit for bit the columns of ``roi.to_local(points_mm)``.

    The same two matrix-vector products on the whole array: BLAS rounds a row differently
    depending on its place in the array, so they cannot be narrowed to a subset first. Only the
    subtraction is done column by column (exact either way; a (k, 2) broadcast is slow).
    """
    d = np.empty(points_mm.shape)
    np.subtract(points_mm[:, 0], roi.origin_mm[0], out=d[:, 0])
    np.subtract(points_mm[:, 1], roi.origin_mm[1], out=d[:, 1])
    return d @ roi.direction, d @ roi.normal


def cell_triangles(
    local: np.ndarray,
    simplices: np.ndarray,
    length_mm: float,
    width_mm: float,
    nodes_along: int,
    nodes_across: int,
) -> np.ndarray | None:
    """(cells, 2) the Delaunay triangles of each grid cell, or None if they do not tile them."""
    ds = length_mm / (nodes_along - 1)
    dt = width_mm / (nodes_across - 1)
    corners = local[simplices]
    centre = corners.mean(axis=1)
    i = np.floor(centre[:, 0] / ds).astype(np.intp)
    j = np.floor((centre[:, 1] + width_mm / 2) / dt).astype(np.intp)
    n_cells = (nodes_along - 1) * (nodes_across - 1)
    cell = i * (nodes_across - 1) + j
    span = corners.max(axis=1) - corners.min(axis=1)
    if len(simplices) != 2 * n_cells or np.any(span > np.array([ds, dt]) * (1 + 1e-9)):
        return None
    order = np.argsort(cell, kind="stable")
    if not np.array_equal(cell[order], np.repeat(np.arange(n_cells), 2)):
        return None
    return order.reshape(n_cells, 2)


@dataclass(frozen=True, eq=False)
class GridMesh:
    """A triangulated grid of a ``length x width`` rectangle in local coordinates (read-only).

    Attributes:
        length_mm, width_mm, nodes_along, nodes_across: what it was built from.
        local_mm: (n, 2) node coordinates ``(s, t)``, node ``k = i * nodes_across + j``.
        delaunay: the triangulation (its barycentric ``transform`` already computed).
        cells: (cells, 2) the two triangles of each grid cell, or None if they do not tile them.
    """

    length_mm: float
    width_mm: float
    nodes_along: int
    nodes_across: int
    local_mm: np.ndarray
    delaunay: Delaunay
    cells: np.ndarray | None

    @classmethod
    def build(
        cls, length_mm: float, width_mm: float, nodes_along: int, nodes_across: int
    ) -> GridMesh:
        """Triangulate the grid (see :func:`grid_mesh`)."""
        local, tri = grid_mesh(length_mm, width_mm, nodes_along, nodes_across)
        _ = tri.transform  # computed once here, shared by every tissue of this mesh
        cells = cell_triangles(local, tri.simplices, length_mm, width_mm, nodes_along, nodes_across)
        for a in (local, tri.simplices, tri.transform, cells):
            if a is not None:
                a.flags.writeable = False  # shared through the cache
        return cls(length_mm, width_mm, nodes_along, nodes_across, local, tri, cells)

    def locate(self, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The triangles of local points: ``delaunay.find_simplex``, vectorized on the grid.

        Points well inside go to one of the two triangles of their grid cell; those near the
        border to ``find_simplex`` (in their original order, so its walk is the same).

        Args:
            s, t: (k,) local coordinates.

        Returns:
            ``(rows, simplex)``: the ascending indices of the points in the mesh and their
            Delaunay simplex; every other point is outside.
        """
        if self.cells is None:
            simplex = self.delaunay.find_simplex(np.column_stack([s, t]))
            rows = np.flatnonzero(simplex >= 0)
            return rows, simplex[rows].astype(np.intp)
        pad, length, half = EMBED_PAD_MM, self.length_mm, self.width_mm / 2
        rows = np.flatnonzero((s >= -pad) & (s <= length + pad))
        rows = rows[np.abs(t[rows]) <= half + pad]
        s, t = s[rows], t[rows]
        well = (s > pad) & (s < length - pad) & (np.abs(t) < half - pad)
        simplex = np.full(len(rows), -1, np.intp)
        edge = np.flatnonzero(~well)
        if len(edge):  # near the border: scipy settles it
            simplex[edge] = self.delaunay.find_simplex(np.column_stack([s[edge], t[edge]]))
        k = np.flatnonzero(well)
        sk, tk = s[k], t[k]
        na, nc = self.nodes_along, self.nodes_across
        i = np.minimum((sk * ((na - 1) / length)).astype(np.intp), na - 2)
        j = np.minimum(((tk + half) * ((nc - 1) / (2 * half))).astype(np.intp), nc - 2)
        cand = self.cells[i * (nc - 1) + j]  # (k, 2)
        b0, b1 = barycentric(self.delaunay.transform[cand[:, 0]], sk, tk)
        lo = np.minimum(np.minimum(b0, b1), 1.0 - b0 - b1)
        simplex[k] = np.where(lo >= -1e-12, cand[:, 0], cand[:, 1])
        inside = np.flatnonzero(simplex >= 0)
        return rows[inside], simplex[inside]


def cached_grid_mesh(
    length_mm: float, width_mm: float, nodes_along: int, nodes_across: int
) -> GridMesh:
    """:meth:`GridMesh.build`, remembered for the last :data:`MESH_CACHE_SIZE` exact sizes.

    Meshes of more than :data:`MESH_CACHE_MAX_NODES` nodes are built afresh (memory).
    """
    if nodes_along * nodes_across > MESH_CACHE_MAX_NODES:
        return GridMesh.build(length_mm, width_mm, nodes_along, nodes_across)
    return _cached_build(length_mm, width_mm, nodes_along, nodes_across)


@functools.lru_cache(maxsize=MESH_CACHE_SIZE)
def _cached_build(
    length_mm: float, width_mm: float, nodes_along: int, nodes_across: int
) -> GridMesh:
    return GridMesh.build(length_mm, width_mm, nodes_along, nodes_across)


def clear_mesh_cache() -> None:
    """Forget the meshes kept by :func:`cached_grid_mesh`."""
    _cached_build.cache_clear()
