"""Whether a posed body clears its own flesh: skin of one part buried inside another.

Posed by linear blend skinning, a heavy body's upper arms pass into its
flanks and its hands into its thighs (issue 24).  A vertex of one part is
*buried* when the point :data:`DEPTH` out from it along its own normal is
still inside the body: it lies at least that deep inside some other part.
Inside is the generalized winding number of the closed surface (the sum of
the solid angles its triangles subtend, over 4 pi), which stays right where
a skinned surface passes through itself and needs no ray library.
"""

from __future__ import annotations

import numpy as np

from ..mesh.geometry import vertex_normals

#: How deep (metres) a vertex must lie inside another part to count.
DEPTH = 0.005
#: Points per block of the winding-number sum (memory: block x triangles x 9 floats).
BLOCK = 48


def winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The generalized winding number of a closed triangle mesh at each point, (n,).

    About 1 inside (2 where two parts overlap), 0 outside, for an outward-wound
    surface (Van Oosterom and Strackee's solid angle of each triangle).

    Parameters
    ----------
    points : (n, 3) float
    vertices : (V, 3) float
    faces : (F, 3) int
    """
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]          # (F, 3, 3)
    out = np.empty(len(points))
    for s in range(0, len(points), BLOCK):
        p = np.asarray(points[s:s + BLOCK], np.float64)
        a, b, c = (tri[None, :, k, :] - p[:, None, :] for k in range(3))   # (n, F, 3)
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nfi,nfi->nf", a, b) * lc
               + np.einsum("nfi,nfi->nf", b, c) * la + np.einsum("nfi,nfi->nf", c, a) * lb)
        out[s:s + BLOCK] = 2.0 * np.arctan2(det, den).sum(axis=1) / (4.0 * np.pi)
    return out


def buried(vertices: np.ndarray, faces: np.ndarray, parts: dict[str, np.ndarray],
           depth: float = DEPTH) -> dict[str, int]:
    """How many vertices of each part lie more than ``depth`` inside the body.

    Parameters
    ----------
    vertices : (V, 3) float
        A posed body (closed, outward-wound).
    faces : (F, 3) int
    parts : dict of str to (V,) bool or (k,) int
        The vertices of each part (an arm, a thigh).
    depth : float
        Metres.

    Returns
    -------
    dict of str to int
    """
    v = np.asarray(vertices, np.float64)
    normals = vertex_normals(v, faces)
    out = {}
    for name, sel in parts.items():
        idx = np.flatnonzero(sel) if np.asarray(sel).dtype == bool else np.asarray(sel)
        probe = v[idx] + depth * normals[idx]
        out[name] = int((winding_numbers(probe, v, faces) > 0.5).sum())
    return out
