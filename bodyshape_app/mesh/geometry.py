"""Mesh topology and normals as pure array functions (edges, incidence, vertex normals).

One copy of each, used by the measurements, the renderer and the fitter;
:class:`bodyshape_app.mesh.template.Template` caches them for the shared topology.
The tests check them against trimesh's own.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh's edges, each once, and every face's three edges.

    Parameters
    ----------
    faces : (F, 3) int

    Returns
    -------
    edges : (E, 2) int64
        ``a < b``, sorted by ``(a, b)``.
    face_edges : (F, 3) int64
        Index into ``edges`` of each face's edges 0-1, 1-2 and 2-0.
    """
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    n = int(f.max(initial=-1)) + 1
    # One integer key per edge: np.unique on it is several times faster than
    # np.unique(axis=0) on the pairs.
    uniq, inv = np.unique(e[:, 0] * n + e[:, 1], return_inverse=True)
    edges = np.stack([uniq // n, uniq % n], axis=1) if n else np.zeros((0, 2), np.int64)
    return edges, inv.reshape(3, -1).T


def vertex_face_incidence(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, F) sparse incidence: ``incidence @ per_face`` sums a face value onto its corners.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int
    """
    f = np.asarray(faces, dtype=np.int64)
    rows = f.ravel()
    cols = np.repeat(np.arange(len(f)), 3)
    return sp.csr_matrix((np.ones(len(rows), np.float32), (rows, cols)),
                         shape=(n_vertices, len(f)))


def face_cross_products(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) ``(b - a) x (c - a)`` per face: the normal scaled by twice the area."""
    v = np.asarray(vertices)
    a = v[faces[:, 0]]
    return np.cross(v[faces[:, 1]] - a, v[faces[:, 2]] - a)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray,
                   incidence: sp.csr_matrix | None = None,
                   dtype=np.float64) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    incidence : (V, F) sparse, optional
        :func:`vertex_face_incidence` of ``faces``, precomputed for speed
        (a couple of milliseconds on 53k vertices with it).
    dtype : numpy dtype
        Precision of the computation and the result (the renderer uses float32).

    Returns
    -------
    (V, 3) ``dtype``
        Unit length; a vertex on no face (or on degenerate ones only) gets 0.
    """
    v = np.asarray(vertices, dtype=dtype)
    if incidence is None:
        incidence = vertex_face_incidence(faces, len(v))
    n = np.asarray(incidence @ face_cross_products(v, faces), dtype=dtype)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1)


def winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalized winding number of each point: 1 inside a closed mesh, 0 outside.

    It stays right where a surface passes through itself: 2 where two parts
    of an outward-wound surface overlap (a skinned limb inside the trunk).

    Parameters
    ----------
    points : (P, 3) float
    vertices : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    (P,) float64
        The solid angle the surface subtends at each point over 4 pi
        (van Oosterom and Strackee's triangle formula), 48 points at a time
        (memory: 48 x F x 9 floats).
    """
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]          # (F, 3, 3)
    out = np.empty(len(points))
    for s in range(0, len(points), 48):
        p = np.asarray(points[s:s + 48], np.float64)
        a, b, c = (tri[None, :, k, :] - p[:, None, :] for k in range(3))   # (n, F, 3)
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nfi,nfi->nf", a, b) * lc
               + np.einsum("nfi,nfi->nf", b, c) * la + np.einsum("nfi,nfi->nf", c, a) * lb)
        out[s:s + 48] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out
