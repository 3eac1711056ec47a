"""The template's texture layout (MakeHuman's UVs), at either resolution, and its seams split.

UV seams make a vertex carry several texture coordinates, one per side of
the seam: an OBJ says so per face corner (``f v/vt/vn``), while glTF needs
one vertex per (position, UV) pair. :func:`split_seams` makes those pairs,
the template's own vertices first and in order, so a reader that keeps the
first V vertices gets the body back.

At the fine resolution the UVs are subdivided linearly (each new corner at
its UV edge's midpoint, as OpenSubdiv's "linear face-varying" rule): the
texture then lies on the fine mesh as it lay on the base one, and seams
stay seams.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..core.assets_path import asset_path
from ..core.errors import BodyShapeError
from .subdivision import loop_subdivision
from .template import load_template, quads_to_triangles


@dataclass(frozen=True)
class UVLayout:
    """Texture coordinates on a mesh's triangles.

    Attributes
    ----------
    uv : (T, 2) float64
        OBJ convention: (u, v) with v = 0 at the bottom of the image.
    faces_uv : (F, 3) int64
        The ``uv`` index of each corner of each triangle, parallel to the
        mesh's faces.
    """

    uv: np.ndarray
    faces_uv: np.ndarray


@lru_cache(maxsize=1)
def load_uv_layout() -> UVLayout:
    """MakeHuman's UV layout on the template's triangles (``assets/rigs/uv.npz``)."""
    path = asset_path("rigs", "uv.npz")
    try:
        with np.load(path, allow_pickle=False) as z:
            uv = z["uv"].astype(np.float64)
            quads_uv = z["quads_uv"].astype(np.int64)
    except (OSError, KeyError, ValueError) as exc:
        raise BodyShapeError(f"{path}: cannot read the UV layout ({exc})") from None
    template = load_template()
    faces_uv = quads_to_triangles(quads_uv)
    if (faces_uv.shape != template.faces.shape or faces_uv.min() < 0
            or faces_uv.max() >= len(uv) or uv.ndim != 2 or uv.shape[1] != 2):
        raise BodyShapeError(f"{path}: not a UV layout of the template")
    return UVLayout(uv, faces_uv)


def subdivide_uv(layout: UVLayout) -> UVLayout:
    """The layout on the fine mesh (:func:`bodyshape_app.mesh.subdivision.loop_subdivision`'s faces).

    Fine face ``4f + k`` is split from face ``f`` exactly as the geometry's
    is, so its corners line up with the fine faces'.
    """
    n = len(layout.uv)
    _, fine = loop_subdivision(layout.faces_uv, n)
    f = layout.faces_uv
    uv = np.empty((int(fine.max()) + 1, 2))
    uv[:n] = layout.uv
    # Fine face 4f holds (corner 0, middle of 01, middle of 20); 4f+1 holds
    # (middle of 01, corner 1, middle of 12).
    for k, (a, b) in enumerate(((0, 1), (2, 0))):
        uv[fine[0::4, k + 1]] = (layout.uv[f[:, a]] + layout.uv[f[:, b]]) / 2
    uv[fine[1::4, 2]] = (layout.uv[f[:, 1]] + layout.uv[f[:, 2]]) / 2
    return UVLayout(uv, fine)


def uv_layout(resolution: str = "base") -> UVLayout:
    """The template's layout at ``"base"`` or ``"fine"`` resolution."""
    base = load_uv_layout()
    return base if resolution == "base" else _fine_layout()


@lru_cache(maxsize=1)
def _fine_layout() -> UVLayout:
    return subdivide_uv(load_uv_layout())


def split_seams(n_vertices: int, faces: np.ndarray,
                faces_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One vertex per distinct (vertex, uv) corner pair.

    Parameters
    ----------
    n_vertices : int
    faces, faces_uv : (F, 3) int
        Position and UV index of each corner.

    Returns
    -------
    vertex : (n,) int64
        The mesh vertex of each split vertex; ``vertex[:n_vertices]`` is
        ``arange(n_vertices)`` (every vertex must be used by a face).
    uv : (n,) int64
        Its UV index.
    faces : (F, 3) int64
        The faces over the split vertices.
    """
    f, t = np.asarray(faces, np.int64).ravel(), np.asarray(faces_uv, np.int64).ravel()
    # One integer per pair, ordered as (vertex, uv): a 1-D unique is ~20
    # times faster than np.unique(axis=0) on the rows.
    width = int(t.max()) + 1
    keys, inverse = np.unique(f * width + t, return_inverse=True)
    pairs = np.column_stack([keys // width, keys % width])
    inverse = inverse.ravel()
    # The first pair of each vertex keeps the vertex's own index; the rest
    # (the seams' other sides) follow, in (vertex, uv) order.
    first = np.ones(len(pairs), bool)
    first[1:] = pairs[1:, 0] != pairs[:-1, 0]
    if first.sum() != n_vertices or not np.array_equal(pairs[first, 0], np.arange(n_vertices)):
        raise BodyShapeError("every vertex must belong to a face to split UV seams")
    order = np.concatenate([np.flatnonzero(first), np.flatnonzero(~first)])
    rank = np.empty(len(pairs), np.int64)
    rank[order] = np.arange(len(pairs))
    return pairs[order, 0], pairs[order, 1], rank[inverse].reshape(-1, 3)

