"""Read and write body meshes (OBJ, PLY, STL, GLB) through trimesh, at a chosen resolution."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .errors import BodyShapeError
from .resolution import RESOLUTIONS, at_resolution

FORMATS = ("ply", "obj", "stl", "glb")

# trimesh's switch for per-vertex normals differs per exporter; STL stores
# only face normals, so it gets none.
_NORMALS_OPTION = {"ply": {"vertex_normal": True}, "obj": {"include_normals": True},
                   "glb": {"include_normals": True}, "stl": {}}


def mesh_format(path: str | Path, fmt: str | None = None) -> str:
    """The format of ``path`` from ``fmt`` or its suffix; raises if unsupported."""
    f = (fmt or Path(path).suffix.lstrip(".")).lower()
    if f not in FORMATS:
        raise BodyShapeError(
            f"{path}: unsupported mesh format {f!r}; use one of {', '.join(FORMATS)}")
    return f


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
               fmt: str | None = None, dtype=np.float32,
               resolution: str = "base") -> Path:
    """Write a triangle mesh atomically (an existing file survives a failure).

    OBJ, PLY and GLB files carry unit vertex normals (trimesh's corner-angle
    weighted mean of face normals) so that viewers shade the body smoothly.

    Parameters
    ----------
    path : path-like
    vertices : (V, 3) float
    faces : (F, 3) int
    fmt : str, optional
        ``ply``, ``obj``, ``stl`` or ``glb``; from the suffix by default.
    dtype : numpy dtype
        Coordinate precision written (float32: 0.1 um at body scale).
    resolution : {"base", "fine"}
        ``"fine"`` writes one Loop subdivision of the mesh (V + E vertices,
        4F faces; see :mod:`bodyshape_app.resolution`).

    Returns
    -------
    Path
    """
    import trimesh

    fmt = mesh_format(path, fmt)
    if resolution not in RESOLUTIONS:
        raise BodyShapeError(
            f"{path}: unknown resolution {resolution!r}; use one of {', '.join(RESOLUTIONS)}")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or not np.isfinite(v).all():
        raise BodyShapeError(f"{path}: refusing to write vertices that are not finite (V, 3)")
    if f.ndim != 2 or f.shape[1] != 3 or f.min(initial=0) < 0 or f.max(initial=0) >= len(v):
        raise BodyShapeError(f"{path}: faces must be (F, 3) indices into the vertices")
    try:
        # Subdivide in float64, then round once to the written precision.
        v, f = at_resolution(v, f, resolution)
    except BodyShapeError as exc:
        raise BodyShapeError(f"{path}: {exc}") from None
    v = np.asarray(v, dtype=dtype)
    mesh = trimesh.Trimesh(v, f, process=False, validate=False)
    try:
        data = mesh.export(file_type=fmt, **_NORMALS_OPTION[fmt])
    except Exception as exc:  # trimesh raises assorted types
        raise BodyShapeError(f"{path}: cannot encode {fmt} ({exc})") from None
    try:
        with atomic_path(path) as tmp:
            tmp.write_bytes(data if isinstance(data, bytes) else data.encode())
    except OSError as exc:
        raise BodyShapeError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return Path(path)


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh's vertices in file order and its triangles.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise BodyShapeError(f"{path}: no such file")
    fmt = mesh_format(path)
    try:
        # process=False keeps vertex order: the topology is what matters.
        loaded = trimesh.load(str(path), file_type=fmt, process=False, force="mesh")
    except Exception as exc:
        raise BodyShapeError(f"{path}: not a readable {fmt} mesh ({exc})") from None
    v = np.asarray(loaded.vertices, dtype=np.float64)
    f = np.asarray(loaded.faces, dtype=np.int64)
    if v.size == 0:
        raise BodyShapeError(f"{path}: the mesh has no vertices")
    return v, f
