"""Read and write body meshes (OBJ, PLY, STL, GLB) through trimesh, at a chosen resolution."""

from __future__ import annotations

import json
import logging
import struct
from pathlib import Path

import numpy as np
import trimesh

from .atomic import atomic_path
from .errors import BodyShapeError
from .resolution import RESOLUTIONS, at_resolution, fine_operator
from .template import load_template

log = logging.getLogger(__name__)

FORMATS = ("ply", "obj", "stl", "glb")

# trimesh's switch for per-vertex normals differs per exporter; STL stores
# only face normals, so it gets none.
_NORMALS_OPTION = {"ply": {"vertex_normal": True}, "obj": {"include_normals": True},
                   "glb": {"include_normals": True}, "stl": {}}


def mesh_format(path: str | Path, fmt: str | None = None) -> str:
    """The format of ``path`` from ``fmt`` or its suffix; raises if unsupported.

    A ``fmt`` that contradicts a mesh suffix is refused too: the file would
    not read back under its own name.
    """
    suffix = Path(path).suffix.lstrip(".").lower()
    f = (fmt or suffix).lower()
    if f not in FORMATS:
        raise BodyShapeError(
            f"{path}: unsupported mesh format {f!r}; use one of {', '.join(FORMATS)}")
    if fmt and suffix in FORMATS and suffix != f:
        raise BodyShapeError(f"{path}: the name says {suffix} but the format asked is {f}; "
                             "name the file for its format")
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
        if fmt == "glb":
            data = _glb_with_targets(data)
    except Exception as exc:  # trimesh raises assorted types
        raise BodyShapeError(f"{path}: cannot encode {fmt} ({exc})") from None
    # An OSError comes out of atomic_path as one OutputError line.
    with atomic_path(path) as tmp:
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode())
    return Path(path)


_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _glb_with_targets(data: bytes) -> bytes:
    """Give each bufferView of a GLB the ``target`` its accessors' use implies.

    trimesh leaves ``bufferView.target`` out; the Khronos validator then
    hints BUFFER_VIEW_TARGET_MISSING, and some loaders must guess whether a
    view holds vertex attributes (ARRAY_BUFFER) or indices
    (ELEMENT_ARRAY_BUFFER). Only the JSON chunk changes; the binary chunk
    is copied as it is.
    """
    magic, version, _ = struct.unpack_from("<4sII", data, 0)
    json_len, json_type = struct.unpack_from("<II", data, 12)
    if magic != b"glTF" or json_type != 0x4E4F534A:
        raise ValueError("not a GLB with a JSON chunk first")
    doc = json.loads(data[20:20 + json_len])
    rest = data[20 + json_len:]
    accessors = doc.get("accessors", [])
    views = doc.get("bufferViews", [])
    for mesh in doc.get("meshes", []):
        for prim in mesh.get("primitives", []):
            uses = [(a, _ARRAY_BUFFER) for a in prim.get("attributes", {}).values()]
            if "indices" in prim:
                uses.append((prim["indices"], _ELEMENT_ARRAY_BUFFER))
            for acc, target in uses:
                view = accessors[acc].get("bufferView")
                if view is not None:
                    views[view]["target"] = target
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)          # chunks are 4-byte aligned, padded with spaces
    total = 12 + 8 + len(text) + len(rest)
    return (struct.pack("<4sII", magic, version, total)
            + struct.pack("<II", len(text), json_type) + text + rest)


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh's vertices in file order and its triangles, as stored.

    An STL file stores no shared vertices: it comes back as triangle soup,
    three vertices per face. :func:`read_body` maps any mesh BodyShape
    writes back onto the template's vertices.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    """
    path = Path(path)
    if not path.exists():
        raise BodyShapeError(f"{path}: no such file")
    if path.is_dir():
        raise BodyShapeError(f"{path}: is a folder, not a mesh file")
    if not path.is_file():
        raise BodyShapeError(f"{path}: not a regular file (a device or a pipe?), not a mesh file")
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


def read_body(path: str | Path, template=None) -> np.ndarray:
    """Read a body in template topology, whatever format and resolution it was written in.

    Accepts every mesh :func:`write_mesh` makes: the template's own
    vertices (any format), its ``"fine"`` Loop subdivision (mapped back to
    the base vertices by least squares through the linear subdivision
    operator, exact to the file's rounding), and STL's triangle soup of
    either (each corner is a vertex of the template's, or the fine,
    triangles in their order).

    Parameters
    ----------
    path : path-like
    template : Template, optional
        The topology; the bundled template by default.

    Returns
    -------
    (V, 3) float64
        Base vertex positions, finite.

    Raises
    ------
    BodyShapeError
        Unreadable file, or a mesh that is none of the above.
    """
    template = template or load_template()
    v, f = read_mesh(path)
    V, F = template.n_vertices, len(template.faces)
    if len(v) == V:
        return template.check_body(v, str(path))
    if not np.isfinite(v).all():
        raise BodyShapeError(f"{path}: vertex coordinates contain NaN or infinity")
    op = fine_operator(template)
    if len(v) == 3 * len(f) and len(f) in (F, 4 * F):
        # Triangle soup (STL): corner k of face i is vertex faces[i, k].
        fine = len(f) == 4 * F
        welded = _weld(v, op.faces if fine else template.faces, op.n_fine if fine else V)
        if welded is not None:
            v = welded
            if not fine:
                return template.check_body(v, str(path))
    if len(v) == op.n_fine:
        base, residual = op.invert(v)
        # A fine mesh we wrote is reproduced to float32 rounding (< 1 um);
        # one edited at the fine level keeps only what the base can carry.
        scale = max(float(np.ptp(v, axis=0).max()), 1e-12)
        if residual > 1e-5 * scale:
            log.warning("%s: not an exact subdivision of a base body (up to %.3g off); "
                        "read as the nearest base body", path, residual)
        return template.check_body(base, str(path))
    raise BodyShapeError(
        f"{path} has {len(v)} vertices; bodies in template topology have {V} (base "
        f"resolution, or {3 * F} as STL triangles) or {op.n_fine} (fine, or "
        f"{12 * F} as STL triangles): a fitted scan or a body exported by BodyShape")


def _weld(soup: np.ndarray, faces: np.ndarray, n_vertices: int) -> np.ndarray | None:
    """Vertices of ``faces`` from triangle-soup corners, or None if they disagree.

    Parameters
    ----------
    soup : (3F, 3) float
        Corner ``3i + k`` is ``vertices[faces[i, k]]``.
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    (n_vertices, 3) float64 or None
        The mean of each vertex's copies; None if a vertex is unused or its
        copies differ (not a soup of these faces).
    """
    idx = faces.ravel()
    counts = np.bincount(idx, minlength=n_vertices)
    if (counts == 0).any():
        return None
    out = np.zeros((n_vertices, 3))
    np.add.at(out, idx, soup)
    out /= counts[:, None]
    # Every copy of a vertex is the same float32 number in a file we wrote.
    spread = float(np.abs(soup - out[idx]).max(initial=0.0))
    scale = max(float(np.ptp(soup, axis=0).max()), 1e-12)
    return out if spread <= 1e-6 * scale else None
