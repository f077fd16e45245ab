"""The tissue's structured grid mesh and its analytic point location (used by :mod:`tissue`).

The mesh of a rectangle of ``length x width`` mm in local ``(s, t)`` coordinates (``s`` along the
insertion axis from the entry surface, ``t`` across it from ``-width / 2``) is its equally spaced
nodes, node ``k = i * nodes_across + j``, and an explicit triangulation of the grid: each cell
``(i, j)`` (corners ``(i, j)``, ``(i + 1, j)``, ``(i, j + 1)``, ``(i + 1, j + 1)``) is cut along
one diagonal into two triangles, numbered ``2 c`` and ``2 c + 1`` for cell ``c = i * (nodes_across
- 1) + j``, counter-clockwise in ``(s, t)`` (and so in the image, which :class:`RotatedRect` maps
by a rotation).

Diagonal pattern: "union jack". The diagonal alternates like a checkerboard: cells with ``i + j``
even are cut from ``(i, j)`` to ``(i + 1, j + 1)``, the others from ``(i + 1, j)`` to
``(i, j + 1)``, so every 2x2 block of cells around a node with ``i + j`` odd forms a union jack
(nodes with ``i + j`` even have 8 neighbours, the others 4). Why: with one uniform diagonal every
element leans the same way, so the discrete stiffness is not mirror-symmetric and the mesh
responds differently to a load and to its mirror image: a needle load along the axis of a 9x7
mesh moves mirror-image nodes differently by 4 % of the largest displacement (and the axis
sideways by 1 %), a mesh artefact. The alternating pattern has no preferred diagonal: its mirror
image in any grid line is the same pattern (shifted by one cell at most; exactly itself about the
ROI's centre line when ``nodes_across`` is odd, where that test gives 1e-15). The 4-triangle
criss-cross with a node at each cell centre would be fully symmetric but adds nodes; this keeps
the grid's nodes and two triangles per cell. Not scipy's Delaunay triangulation: its choice of
diagonal in these degenerate (co-circular) cells is an arbitrary tie-break that changes with the
ROI's length and can change with the qhull version or the CPU.

What depends only on the node counts (the triangle table, the triangles' congruence classes and
the sparse structure of the stiffness) is built once per ``(nodes_along, nodes_across)`` by
:func:`grid_topology` and shared, read-only; a mesh of a new size (every episode draws a new
target depth) only scales node coordinates. Point location and barycentric coordinates follow
from the cell index in closed form (no search): a point's cell is ``floor(s / ds), floor((t +
width / 2) / dt)``, its triangle the side of the cell's diagonal it lies on, and its weights
linear in its position in the cell.
Points on a shared edge belong to either neighbour with the same weights (the weight of the node
off the edge is 0); the cell is the ``floor`` above (the last one on the far borders), and a point
on a diagonal goes to triangle ``2 c``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from needle_gym.geometry import RotatedRect

EMBED_PAD_MM = 1e-9  # points this close outside the ROI (rounding) are inside, on its border
TOPOLOGY_CACHE_SIZE = 8  # node counts whose topology grid_topology keeps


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
        self._w_t: sp.csr_matrix | None = None

    @property
    def W_T(self) -> sp.csr_matrix:
        """``W`` transposed (CSR): lumping loads to nodes every step, transposed once, on first
        use (most embeddings only interpolate, and their resets then skip the transpose)."""
        if self._w_t is None:
            self._w_t = self.W.T.tocsr()
        return self._w_t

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
    if not np.isfinite(p).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    return p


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


def _check_counts(nodes_along: int, nodes_across: int) -> None:
    if nodes_along < 2 or nodes_across < 2:
        raise ValueError(f"mesh needs at least 2x2 nodes, got {nodes_along}x{nodes_across}")


def entry_dofs(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global (row, col) dofs (m * 36,) of the entries of (m, 6, 6) element matrices, row-major.

    Element dofs are ``x, y`` of each corner in the triangle's order; global dof ``2 k`` is x of
    node ``k``, ``2 k + 1`` its y.
    """
    dofs = np.empty((len(triangles), 6), dtype=np.int64)
    dofs[:, 0::2] = 2 * triangles
    dofs[:, 1::2] = 2 * triangles + 1
    return np.repeat(dofs, 6, axis=1).ravel(), np.tile(dofs, (1, 6)).ravel()


@dataclass(frozen=True, eq=False)
class GridTopology:
    """What the node counts of a grid mesh decide alone (read-only, shared through the cache).

    Attributes:
        nodes_along, nodes_across: the counts.
        triangles: (m, 3) the union-jack triangles (see the module docstring): row ``2 c`` of cell
            ``c`` is the one below its diagonal (at the cell's ``(i, j) -> (i + 1, j)`` edge),
            ``2 c + 1`` the one above; corners counter-clockwise in ``(s, t)``.
        shape: (m,) the congruence class of each triangle: in any mesh of these counts, the
            triangles of one class are translates of each other (all cells are congruent).
        first: (classes,) one triangle of each class (at most four).
        slot: (m * 36,) where each entry of the element matrices (see :func:`entry_dofs`) goes
            in the data of the global CSR matrix (two dofs per node) with this structure:
        indices, indptr: the CSR column indices and row pointers of that matrix.
    """

    nodes_along: int
    nodes_across: int
    triangles: np.ndarray
    shape: np.ndarray
    first: np.ndarray
    slot: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray


def _union_jack(nodes_along: int, nodes_across: int) -> np.ndarray:
    nc = nodes_across
    i, j = np.divmod(np.arange((nodes_along - 1) * (nc - 1)), nc - 1)
    n00 = i * nc + j
    n10, n01, n11 = n00 + nc, n00 + 1, n00 + nc + 1
    main = (i + j) % 2 == 0  # diagonal (i, j) -> (i + 1, j + 1)
    tri = np.empty((len(n00), 2, 3), np.intp)
    tri[:, 0] = np.where(main[:, None], np.column_stack([n00, n10, n11]),
                         np.column_stack([n00, n10, n01]))  # fmt: skip
    tri[:, 1] = np.where(main[:, None], np.column_stack([n00, n11, n01]),
                         np.column_stack([n10, n11, n01]))  # fmt: skip
    return tri.reshape(-1, 3)


@functools.lru_cache(maxsize=TOPOLOGY_CACHE_SIZE)
def grid_topology(nodes_along: int, nodes_across: int) -> GridTopology:
    """The :class:`GridTopology` of these node counts, built once and kept."""
    _check_counts(nodes_along, nodes_across)
    tri = _union_jack(nodes_along, nodes_across)
    # on a grid, triangles whose corners have the same node-index offsets are translates
    _, first, shape = np.unique(tri - tri[:, :1], axis=0, return_index=True, return_inverse=True)
    rows, cols = entry_dofs(tri)
    n = 2 * nodes_along * nodes_across
    entry, slot = np.unique(rows * n + cols, return_inverse=True)
    indptr = np.searchsorted(entry // n, np.arange(n + 1)).astype(np.int32)
    arrays = (tri, shape.ravel(), first, slot.ravel(), (entry % n).astype(np.int32), indptr)
    for a in arrays:
        a.flags.writeable = False
    return GridTopology(nodes_along, nodes_across, *arrays)


def clear_mesh_cache() -> None:
    """Forget the topologies kept by :func:`grid_topology`."""
    grid_topology.cache_clear()


@dataclass(frozen=True, eq=False)
class GridMesh:
    """A union-jack triangulated grid of a ``length x width`` rectangle in local coordinates.

    Attributes:
        length_mm, width_mm, nodes_along, nodes_across: what it was built from.
        local_mm: (n, 2) node coordinates ``(s, t)``, node ``k = i * nodes_across + j``
            (read-only; ``s`` is exactly 0 on the entry edge).
        topology: the :func:`grid_topology` of the node counts (read-only, shared).
    """

    length_mm: float
    width_mm: float
    nodes_along: int
    nodes_across: int
    local_mm: np.ndarray
    topology: GridTopology

    @classmethod
    def build(
        cls, length_mm: float, width_mm: float, nodes_along: int, nodes_across: int
    ) -> GridMesh:
        """Equally spaced nodes on the rectangle and the cached topology of their counts."""
        _check_counts(nodes_along, nodes_across)
        if not (np.isfinite(length_mm) and np.isfinite(width_mm)) or min(length_mm, width_mm) <= 0:
            raise ValueError(f"mesh needs a positive size, got {length_mm!r} x {width_mm!r} mm")
        s = np.linspace(0.0, length_mm, nodes_along)
        t = np.linspace(-width_mm / 2, width_mm / 2, nodes_across)
        local = np.empty((nodes_along, nodes_across, 2))
        local[..., 0], local[..., 1] = s[:, None], t[None, :]
        local = local.reshape(-1, 2)
        local.flags.writeable = False
        topo = grid_topology(nodes_along, nodes_across)
        return cls(float(length_mm), float(width_mm), nodes_along, nodes_across, local, topo)

    @property
    def triangles(self) -> np.ndarray:
        """(m, 3) CCW triangles (:attr:`GridTopology.triangles`)."""
        return self.topology.triangles

    def locate(self, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The triangles and barycentric coordinates of local points, in closed form.

        A point within :data:`EMBED_PAD_MM` outside the rectangle is inside, projected on its
        border; its weights are those of that border point.

        Args:
            s, t: (k,) local coordinates.

        Returns:
            ``(rows, triangle, weights)``: the ascending indices of the points in the mesh, their
            triangle (index into :attr:`triangles`) and their (m, 3) weights, in ``[0, 1]``, for
            the triangle's corners in the order of :attr:`triangles`. Every other point is outside.
        """
        pad, half = EMBED_PAD_MM, self.width_mm / 2
        rows = np.flatnonzero((s >= -pad) & (s <= self.length_mm + pad))
        rows = rows[np.abs(t[rows]) <= half + pad]
        na, nc = self.nodes_along, self.nodes_across
        u = s[rows] * ((na - 1) / self.length_mm)  # position in cells
        v = (t[rows] + half) * ((nc - 1) / self.width_mm)
        i = np.clip(np.floor(u), 0, na - 2).astype(np.intp)
        j = np.clip(np.floor(v), 0, nc - 2).astype(np.intp)
        a = np.clip(u - i, 0.0, 1.0)  # position in the cell, [0, 1] each way
        b = np.clip(v - j, 0.0, 1.0)
        main = ((i + j) & 1) == 0
        # the side of the cell's diagonal, from the very numbers that become weights (so they
        # are never negative): main a - b >= 0 and anti 1 - a - b >= 0 are below (triangle 2 c)
        side = np.where(main, a - b, 1.0 - a - b)
        upper = side < 0.0
        triangle = 2 * (i * (nc - 1) + j) + upper
        # the weights of the corners in grid_topology's order (n_ab: node (i + a, j + b)):
        #   main, below: n00 n10 n11 <- 1-a, a-b, b      main, above: n00 n11 n01 <- 1-b, a, b-a
        #   anti, below: n00 n10 n01 <- 1-a-b, a, b      anti, above: n10 n11 n01 <- 1-b, a+b-1, 1-a
        w = np.empty((len(rows), 3))
        w[:, 0] = np.where(upper, 1.0 - b, np.where(main, 1.0 - a, side))
        w[:, 1] = np.where(upper, np.where(main, a, -side), np.where(main, side, a))
        w[:, 2] = np.where(upper, np.where(main, -side, 1.0 - a), b)
        return rows, triangle, w


def grid_mesh(
    length_mm: float, width_mm: float, nodes_along: int, nodes_across: int
) -> tuple[np.ndarray, GridMesh]:
    """Equally spaced nodes ``(s, t)`` (n, 2) and their mesh (its ``triangles``, CCW)."""
    m = GridMesh.build(length_mm, width_mm, nodes_along, nodes_across)
    return m.local_mm, m
