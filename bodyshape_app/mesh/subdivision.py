"""Mesh resolutions: the template's own ("base") and one Loop subdivision finer ("fine").

Every body shares the template topology, so one step of Loop subdivision is a
fixed sparse linear map ``S`` from base to fine vertex positions. Building it
once per topology makes a fine body cost one sparse product (or, for a PCA
basis mapped through ``S`` ahead of time, one dense matvec) at slider speed.

Fine vertex order
-----------------
Fine vertex ``i < V`` is base vertex ``i`` (moved by the even rule); fine
vertex ``V + j`` sits on base edge ``edges[j]``, where ``edges`` is
``trimesh.Trimesh(vertices, faces, process=False).edges_unique``: each
undirected edge once as ``(a, b)`` with ``a < b``, sorted by ``(b, a)``
lexicographically (that is trimesh's order: it sorts rows by a key that
packs ``b`` in the high bits). We sort explicitly as well, so exported fine
meshes keep the same vertex order even if trimesh's internal order changes.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.linalg import splu

from ..core.errors import BodyShapeError
from .template import load_template

RESOLUTIONS = ("base", "fine")

BETAS = ("loop", "warren")


def loop_beta(valence: np.ndarray, kind: str = "loop") -> np.ndarray:
    """The weight of each neighbour in Loop's even-vertex rule.

    Parameters
    ----------
    valence : (n,) int
        Number of neighbours of each vertex (> 0).
    kind : {"loop", "warren"}
        ``"loop"``: Loop's (1987) β = (5/8 - (3/8 + cos(2π/n)/4)²) / n, the
        one ``trimesh.remesh.subdivide_loop`` uses; ``"warren"``: Warren's
        simplification, β = 3/16 for n = 3 and 3/(8n) otherwise.

    Returns
    -------
    (n,) float64
    """
    n = np.asarray(valence, dtype=np.float64)
    if kind == "loop":
        return (5.0 / 8.0 - (3.0 / 8.0 + 0.25 * np.cos(2.0 * np.pi / n)) ** 2) / n
    if kind == "warren":
        return np.where(n == 3, 3.0 / 16.0, 3.0 / (8.0 * n))
    raise ValueError(f"unknown Loop weights {kind!r}; use one of {', '.join(BETAS)}")


def loop_subdivision(faces: np.ndarray, n_vertices: int,
                     beta: str = "loop") -> tuple[sp.csr_matrix, np.ndarray]:
    """One step of Loop subdivision as a sparse operator.

    Interior rules: an even (original) vertex with n neighbours moves to
    ``(1 - n β) v + β Σ neighbours`` (β from :func:`loop_beta`, Loop's by
    default); an odd (edge) vertex on edge ``ab`` with opposite vertices ``c``
    and ``d`` goes to ``3/8 (a + b) + 1/8 (c + d)``. Boundary rules (for open
    meshes; the template is closed): a boundary edge's vertex is its midpoint,
    a boundary vertex goes to ``3/4 v + 1/8 (b0 + b1)`` over its two boundary
    neighbours, and a vertex with more than two boundary edges (a
    non-manifold pinch) stays where it is.

    Parameters
    ----------
    faces : (F, 3) int
        Triangles; an edge may be shared by at most two of them.
    n_vertices : int
        V, the number of vertices the faces index (unreferenced ones are kept
        as they are).
    beta : {"loop", "warren"}
        Which even-vertex weights.

    Returns
    -------
    S : (V + E, V) scipy.sparse.csr_matrix, float64
        ``S @ vertices`` gives the fine vertices: rows ``0..V-1`` are the
        original vertices, row ``V + j`` the vertex on unique edge ``j`` (the
        order in this module's docstring). Every row sums to 1.
    fine_faces : (4F, 3) int64
        Face ``f`` becomes faces ``4f .. 4f+3``: its three corners, then the
        middle triangle, wound like ``f`` (so orientation is kept).

    Raises
    ------
    ValueError
        If faces index outside ``range(n_vertices)`` or an edge has more than
        two faces.
    """
    f = np.asarray(faces, dtype=np.int64)
    V = int(n_vertices)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3), got shape {f.shape}")
    if len(f) and (f.min() < 0 or f.max() >= V):
        raise ValueError(f"faces index vertices outside range({V})")

    # Only the topology matters; the coordinates are placeholders.
    mesh = trimesh.Trimesh(np.zeros((V, 3)), f, process=False, validate=False)
    edges = np.asarray(mesh.edges_unique, dtype=np.int64)        # (E, 2), a < b
    face_edges = np.asarray(mesh.faces_unique_edges, dtype=np.int64)  # (F, 3): 01, 12, 20
    # Pin the documented (b, a) order ourselves: fine vertex numbering is part
    # of every exported fine mesh, so it must not follow trimesh internals.
    order = np.lexsort((edges[:, 0], edges[:, 1]))
    if not np.array_equal(order, np.arange(len(edges))):
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        edges, face_edges = edges[order], rank[face_edges]
    E = len(edges)

    # Faces per edge: 2 inside, 1 on a boundary.
    n_faces = np.bincount(face_edges.ravel(), minlength=E)
    if (n_faces > 2).any():
        raise ValueError(
            f"{int((n_faces > 2).sum())} edges are shared by more than two faces; "
            "Loop subdivision needs a manifold mesh")
    boundary_edge = n_faces == 1

    rows, cols, vals = [], [], []

    # Odd vertices. Endpoints: 3/8 each inside, 1/2 on a boundary.
    w_end = np.where(boundary_edge, 0.5, 0.375)
    odd_rows = V + np.arange(E)
    rows += [odd_rows, odd_rows]
    cols += [edges[:, 0], edges[:, 1]]
    vals += [w_end, w_end]
    # Opposite vertices: local edge k of a face runs k -> k+1, so the corner
    # opposite it is k+2. Each interior edge collects 1/8 from both faces;
    # a boundary edge has no opposite weight.
    opp_edge = face_edges.ravel()
    opp_vert = f[:, [2, 0, 1]].ravel()
    inner = ~boundary_edge[opp_edge]
    rows.append(V + opp_edge[inner])
    cols.append(opp_vert[inner])
    vals.append(np.full(int(inner.sum()), 0.125))

    # Even vertices. Valence counts unique edges, i.e. distinct neighbours.
    valence = np.bincount(edges.ravel(), minlength=V)
    n_bnd = np.bincount(edges[boundary_edge].ravel(), minlength=V)
    interior = (valence > 0) & (n_bnd == 0)
    on_boundary = n_bnd == 2
    beta_v = np.zeros(V)
    beta_v[interior] = loop_beta(valence[interior], beta)
    centre = np.ones(V)             # isolated and pinched vertices stay put
    centre[interior] = 1.0 - valence[interior] * beta_v[interior]
    centre[on_boundary] = 0.75
    rows.append(np.arange(V))
    cols.append(np.arange(V))
    vals.append(centre)
    # Each edge gives each endpoint the other as a neighbour: β inside;
    # a boundary vertex takes 1/8 from its two boundary edges only.
    both = np.concatenate([edges, edges[:, ::-1]])         # (2E, 2): (vertex, neighbour)
    on_bnd_edge = np.concatenate([boundary_edge, boundary_edge])
    v_of, nb = both[:, 0], both[:, 1]
    w_nb = np.where(interior[v_of], beta_v[v_of],
                    np.where(on_boundary[v_of] & on_bnd_edge, 0.125, 0.0))
    keep = w_nb != 0
    rows.append(v_of[keep])
    cols.append(nb[keep])
    vals.append(w_nb[keep])

    S = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(V + E, V)).tocsr()   # tocsr sums duplicates (c == d in degenerate pairs)
    S.sort_indices()

    odd = V + face_edges                                   # (F, 3): on 01, 12, 20
    fine_faces = np.column_stack([
        f[:, 0], odd[:, 0], odd[:, 2],
        odd[:, 0], f[:, 1], odd[:, 1],
        odd[:, 2], odd[:, 1], f[:, 2],
        odd[:, 0], odd[:, 1], odd[:, 2],
    ]).reshape(-1, 3)
    return S, fine_faces


@dataclass(frozen=True)
class FineOperator:
    """Base-to-fine map for one topology.

    Attributes
    ----------
    matrix : (V + E, V) scipy.sparse.csr_matrix
        Loop subdivision, :func:`loop_subdivision`'s ``S``.
    faces : (4F, 3) int64
        The fine triangles (read-only).
    """

    matrix: sp.csr_matrix
    faces: np.ndarray

    @property
    def n_base(self) -> int:
        return int(self.matrix.shape[1])

    @property
    def n_fine(self) -> int:
        return int(self.matrix.shape[0])

    def apply(self, vertices: np.ndarray) -> np.ndarray:
        """Fine vertex positions.

        Parameters
        ----------
        vertices : (V, 3) float

        Returns
        -------
        (V + E, 3) float64
        """
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != (self.n_base, 3):
            raise BodyShapeError(
                f"expected ({self.n_base}, 3) vertices for this topology, got {v.shape}")
        return self.matrix @ v

    @cached_property
    def _normal_solver(self):
        # S is (V + E, V) with full column rank (its even rows alone are a
        # diagonally dominant V x V block), so SᵀS is sparse, symmetric
        # positive definite and banded like the 2-ring; one LU per topology
        # (~0.1 s) makes every later fine -> base a pair of triangular solves.
        S = self.matrix
        return splu((S.T @ S).tocsc())

    def invert(self, fine_vertices: np.ndarray) -> tuple[np.ndarray, float]:
        """The base vertices whose subdivision is ``fine_vertices``.

        Least squares over all fine vertices (``SᵀS x = Sᵀ f``): exact (to
        rounding) for a mesh this operator made, and the closest base body
        for a fine mesh edited or rounded on the way (float32 files).

        Parameters
        ----------
        fine_vertices : (V + E, 3) float

        Returns
        -------
        vertices : (V, 3) float64
        residual : float
            Largest distance between ``fine_vertices`` and the subdivision
            of the result (metres for a body): ~0 for our own exports.
        """
        f = np.asarray(fine_vertices, dtype=np.float64)
        if f.shape != (self.n_fine, 3):
            raise BodyShapeError(
                f"expected ({self.n_fine}, 3) fine vertices for this topology, got {f.shape}")
        S = self.matrix
        x = self._normal_solver.solve(np.asarray(S.T @ f))
        residual = float(np.abs(S @ x - f).max(initial=0.0))
        return x, residual

    def apply_to_basis(self, basis: np.ndarray) -> np.ndarray:
        """Map a stack of per-vertex fields (a PCA mean or basis) to the fine mesh.

        Subdivision is linear, so subdividing each component once lets a fine
        body be synthesized as one dense product, ``w @ fine_basis``.

        Parameters
        ----------
        basis : (k, 3V) float
            Rows are flattened (V, 3) fields (x, y, z per vertex).

        Returns
        -------
        (k, 3(V + E)) float64
            Rows are flattened (V + E, 3) fields.
        """
        b = np.asarray(basis, dtype=np.float64)
        V = self.n_base
        if b.ndim != 2 or b.shape[1] != 3 * V:
            raise BodyShapeError(f"expected a (k, {3 * V}) basis, got shape {b.shape}")
        k = b.shape[0]
        # (k, V, 3) -> (V, 3k): one sparse-dense product for all k fields and
        # all three coordinates instead of k * 3 sparse matvecs.
        stacked = b.reshape(k, V, 3).transpose(1, 0, 2).reshape(V, 3 * k)
        fine = self.matrix @ stacked                          # (V + E, 3k)
        return np.ascontiguousarray(
            fine.reshape(self.n_fine, k, 3).transpose(1, 0, 2)).reshape(k, 3 * self.n_fine)


_CACHE: OrderedDict[tuple, FineOperator] = OrderedDict()
_CACHE_SIZE = 4
_LOCK = threading.Lock()


def _operator(faces: np.ndarray, n_vertices: int) -> FineOperator:
    f = np.ascontiguousarray(faces, dtype=np.int64)
    # Key on content, not identity: callers pass fresh copies of the same faces.
    key = (int(n_vertices), f.shape, hashlib.blake2b(f.tobytes(), digest_size=16).digest())
    with _LOCK:
        op = _CACHE.get(key)
        if op is not None:
            _CACHE.move_to_end(key)
            return op
    # Build outside the lock (~0.1 s); a concurrent duplicate build is harmless.
    S, fine_faces = loop_subdivision(f, n_vertices)
    fine_faces.setflags(write=False)
    op = FineOperator(S, fine_faces)
    with _LOCK:
        _CACHE[key] = op
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return op


def fine_operator(template=None) -> FineOperator:
    """The cached base-to-fine operator of a topology.

    Parameters
    ----------
    template : Template, optional
        Anything with ``vertices`` (V, 3) and ``faces`` (F, 3); the bundled
        template by default. Operators are cached per faces content and V.

    Returns
    -------
    FineOperator
    """
    if template is None:
        template = load_template()
    return _operator(template.faces, len(template.vertices))


def at_resolution(vertices: np.ndarray, faces: np.ndarray,
                  resolution: str = "base") -> tuple[np.ndarray, np.ndarray]:
    """A mesh at one of :data:`RESOLUTIONS`.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    resolution : {"base", "fine"}
        ``"base"`` returns the mesh as given; ``"fine"`` one Loop subdivision.

    Returns
    -------
    vertices : (V, 3) or (V + E, 3) float
    faces : (F, 3) or (4F, 3) int
    """
    if resolution not in RESOLUTIONS:
        raise BodyShapeError(
            f"unknown resolution {resolution!r}; use one of {', '.join(RESOLUTIONS)}")
    if resolution == "base":
        return np.asarray(vertices), np.asarray(faces)
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise BodyShapeError(f"expected (V, 3) vertices, got shape {v.shape}")
    try:
        op = _operator(faces, len(v))
    except ValueError as exc:
        raise BodyShapeError(f"cannot subdivide this mesh: {exc}") from None
    return op.apply(v), op.faces
