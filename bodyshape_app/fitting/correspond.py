"""Correspondence between a body and the scan: nearest points, rejected matches, distances.

The scan's search structure (a :class:`scipy.spatial.cKDTree`), its normals
and the border of its holes are built once (:class:`ScanTarget`); each
iteration of the fit then matches the body's vertices to it
(:func:`match_scan`).  Distances from points to a mesh use
``trimesh.triangles.closest_point`` on candidate triangles near each point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree
from trimesh.triangles import closest_point

#: Matched normals must agree to within 60 degrees (cosine 0.5).
NORMAL_AGREEMENT = 0.5
#: A match is rejected when another vertex is nearer its scan point by more
#: than this (metres): that point belongs to the other vertex.
OCCLUDED_TOL = 0.002
#: Scan points within this of the nearest (metres) are on the same sheet and
#: averaged into the target, to average the range noise.
SHEET_TOL = 0.004
#: Nearest scan points considered per vertex for that average.
NEIGHBOURS = 5
#: Tangential offset (metres) of a match accepted at least: over a hole the
#: nearest point is on its edge, off to the side of the vertex.
TANGENT_TOL = 0.006


def estimate_normals(points: np.ndarray, tree: cKDTree, k: int = 12) -> np.ndarray:
    """Unoriented unit normals by PCA of the k nearest points.

    Parameters
    ----------
    points : (N, 3) float
    tree : cKDTree of ``points``

    Returns
    -------
    (N, 3) float
    """
    _, idx = tree.query(points, k=k, workers=-1)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


def border_points(points: np.ndarray, normals: np.ndarray, tree: cKDTree,
                  k: int = 32, ratio: float = 0.45) -> np.ndarray:
    """Scan points on the border of a hole.

    A point inside the surface has neighbours all around it; on a border
    they lie to one side, and their centroid, in the tangent plane, is far
    from the point compared with their spread.

    Parameters
    ----------
    points, normals : (N, 3) float
    tree : cKDTree of ``points``

    Returns
    -------
    (N,) bool
    """
    dist, idx = tree.query(points, k=k, workers=-1)
    off = points[idx[:, 1:]].mean(axis=1) - points
    off -= np.einsum("ni,ni->n", off, normals)[:, None] * normals
    return np.linalg.norm(off, axis=1) > ratio * dist[:, 1:].mean(axis=1)


def normals_agree(dot: np.ndarray, oriented: bool) -> np.ndarray:
    """(n,) bool: normals with these dot products agree (either sign if unoriented)."""
    return (dot > NORMAL_AGREEMENT) if oriented else (np.abs(dot) > NORMAL_AGREEMENT)


@dataclass(frozen=True)
class ScanTarget:
    """The scan in the work frame with what matching needs, built once per fit.

    Attributes
    ----------
    points : (N, 3) float
        Metres, the template's axes.
    normals : (N, 3) float
        Unit normals (estimated, unoriented, when the scan had none).
    oriented : bool
        Whether ``normals`` point outwards (they came with the scan).
    tree : cKDTree of ``points``
    border : (N,) bool
        Points on the border of a hole.
    """

    points: np.ndarray
    normals: np.ndarray
    oriented: bool
    tree: cKDTree
    border: np.ndarray

    @classmethod
    def build(cls, points: np.ndarray, normals: np.ndarray | None = None) -> ScanTarget:
        """Index ``points`` (N, 3); ``normals`` (N, 3) are estimated when None."""
        tree = cKDTree(points)
        oriented = normals is not None
        if not oriented:
            normals = estimate_normals(points, tree)
        return cls(points, normals, oriented, tree, border_points(points, normals, tree))


class Matches(NamedTuple):
    """One iteration's data matches of the body's V vertices.

    Attributes
    ----------
    accepted : (V,) bool
    targets : (V, 3) float
        The point-to-plane target of each vertex (meaningful where accepted).
    distance : (V,) float
        Signed distance from the vertex to the scan along the scan's normal.
    """

    accepted: np.ndarray
    targets: np.ndarray
    distance: np.ndarray


def match_scan(x: np.ndarray, x_normals: np.ndarray, scan: ScanTarget, max_dist: float,
               tangent_tol: float = TANGENT_TOL) -> Matches:
    """Match body vertices to the scan: point-to-plane targets and which to trust.

    The target is the projection of ``x`` onto the tangent plane of the scan
    at its nearest point, offset to the mean of the few nearest points on the
    same sheet.  A match is rejected when the nearest scan point is farther
    than ``max_dist``, on a hole's border, off to the side (over a hole the
    nearest point is on its edge), with a disagreeing normal, or much nearer
    another vertex (a vertex hidden behind the body, as in the eye sockets).

    Parameters
    ----------
    x, x_normals : (V, 3) float
        The body's vertices and unit normals, work frame.
    scan : ScanTarget
    max_dist : float
        Rejection distance, metres.
    tangent_tol : float
        Tangential offset accepted at least (metres); a quarter of
        ``max_dist`` when larger.
    """
    P, N = scan.points, scan.normals
    dist, nn = scan.tree.query(x, k=NEIGHBOURS, workers=-1)
    q = P[nn[:, 0]]
    qn = N[nn[:, 0]]
    dot = np.einsum("ij,ij->i", x_normals, qn)
    ok = (dist[:, 0] < max_dist) & ~scan.border[nn[:, 0]]
    off = x - q
    tang = off - np.einsum("ij,ij->i", off, qn)[:, None] * qn
    ok &= np.linalg.norm(tang, axis=1) < max(tangent_tol, 0.25 * max_dist)
    ok &= normals_agree(dot, scan.oriented)
    dq, _ = cKDTree(x).query(q, k=1, workers=-1)
    ok &= dist[:, 0] < dq + OCCLUDED_TOL
    near = dist <= dist[:, :1] + SHEET_TOL
    qbar = (P[nn] * near[..., None]).sum(1) / near.sum(1, keepdims=True)
    d = np.einsum("ij,ij->i", qbar - x, qn)
    return Matches(ok, x + d[:, None] * qn, d)


def vertex_faces(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """The faces around each vertex, padded with -1.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    (V, w) int64
        ``w`` is the largest vertex valence.
    """
    fv = np.asarray(faces).ravel()
    order = np.argsort(fv, kind="stable")
    counts = np.bincount(fv, minlength=n_vertices)
    start = np.r_[0, np.cumsum(counts)[:-1]]
    vf = -np.ones((n_vertices, int(counts.max())), np.int64)
    col = np.arange(len(fv)) - np.repeat(start, counts)
    vf[fv[order], col] = order // 3
    return vf


def point_to_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                           k: int = 6) -> np.ndarray:
    """Distance from each point to a triangle mesh.

    The candidates are the triangles around the k nearest vertices: exact
    for a mesh of fairly even triangles (the template), without the R-tree
    ``trimesh.proximity`` needs.

    Parameters
    ----------
    points : (n, 3) float
    vertices : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    (n,) float
    """
    pts = np.asarray(points, float)
    vertices = np.asarray(vertices, float)
    vf = vertex_faces(faces, len(vertices))
    _, nn = cKDTree(vertices).query(pts, k=k, workers=-1)
    best = np.full(len(pts), np.inf)
    for j in range(k):
        cand = vf[nn[:, j]]
        for w in range(vf.shape[1]):
            f = cand[:, w]
            ok = f >= 0
            if not ok.any():
                continue
            q = closest_point(vertices[faces[f[ok]]], pts[ok])
            best[ok] = np.minimum(best[ok], np.linalg.norm(pts[ok] - q, axis=1))
    return best
