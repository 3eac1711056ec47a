"""Whether a posed body clears its own flesh: skin of one part buried inside another.

Posed by linear blend skinning, a heavy body's upper arms pass into its
flanks and its hands into its thighs (issue 24).  A vertex of one part is
*buried* when it lies more than :data:`DEPTH` inside another part: the
point that far *in* from it, along its own normal, is inside its own part
and inside another one too.  Inside is the generalized winding number of the
closed surface (:func:`bodyshape_app.mesh.geometry.winding_number`), about
1 within one part and 2 where two parts overlap, which stays right where a
skinned surface passes through itself and needs no ray library.  Skin that
only touches another part (a thigh flattened against its neighbour) is not
buried.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..mesh.geometry import vertex_normals, winding_number

#: How deep (metres) a vertex must lie inside another part to count.
DEPTH = 0.005
#: Only a vertex this near (metres) some vertex of another part is probed:
#: one farther from all of them would lie deeper inside it than a limb is thick.
REACH = 0.06


def buried_vertices(vertices: np.ndarray, faces: np.ndarray, sel: np.ndarray,
                    depth: float = DEPTH, normals: np.ndarray | None = None) -> np.ndarray:
    """The vertices among ``sel`` that lie more than ``depth`` inside another part.

    Parameters
    ----------
    vertices : (V, 3) float
        A posed body (closed, outward-wound).
    faces : (F, 3) int
    sel : (V,) bool or (k,) int
        The vertices of one part (an arm, a thigh), or any of them.
    depth : float
        Metres.
    normals : (V, 3) float, optional
        The body's vertex normals, if already at hand.

    Returns
    -------
    (m,) int64
        Their indices.
    """
    v = np.asarray(vertices, np.float64)
    if normals is None:
        normals = vertex_normals(v, faces)
    idx = np.flatnonzero(sel) if np.asarray(sel).dtype == bool else np.asarray(sel, np.int64)
    rest = np.ones(len(v), bool)
    rest[idx] = False
    near = cKDTree(v[rest]).query(v[idx], distance_upper_bound=REACH)[0] < REACH
    idx = idx[near]
    probe = v[idx] - depth * normals[idx]
    # Within its own part (1) and another (1 more): a limb part thinner
    # than twice the depth (a finger) is not probed past its far side.
    return idx[winding_number(probe, v, faces) > 1.5]


def buried(vertices: np.ndarray, faces: np.ndarray, parts: dict[str, np.ndarray],
           depth: float = DEPTH) -> dict[str, int]:
    """How many vertices of each part lie more than ``depth`` inside another part.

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
    normals = vertex_normals(np.asarray(vertices, np.float64), faces)
    return {name: len(buried_vertices(vertices, faces, sel, depth, normals))
            for name, sel in parts.items()}
