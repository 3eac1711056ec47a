"""Read and write body meshes (OBJ, PLY, STL, GLB) at a chosen resolution, rig and pose."""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..core.atomic import atomic_path
from ..core.errors import BodyShapeError, printable
from .export import glb_of, obj_text, prepare
from ..core.readers import MiB, out_of_memory, read_bytes_capped, short_repr
from ..mesh.subdivision import RESOLUTIONS, at_resolution, fine_operator
from ..rig.rest_pose import SEGMENT_WORDS, fit_pose
from ..mesh.template import load_template

log = logging.getLogger(__name__)

FORMATS = ("ply", "obj", "stl", "glb")

# trimesh writes PLY and STL (OBJ and GLB are ours, with UVs and skins); STL
# stores only face normals, so it gets none.
_NORMALS_OPTION = {"ply": {"vertex_normal": True}, "stl": {}}


class NotInTemplateTopology(BodyShapeError):
    """A readable mesh or point cloud that is no body in template topology (a raw
    scan, say): what the window fits before it can open it as an individual."""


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
               resolution: str = "base", rig: str | None = None, pose=None) -> Path:
    """Write a triangle mesh atomically (an existing file survives a failure).

    OBJ, PLY and GLB files carry unit vertex normals so that viewers shade
    the body smoothly. A body in the template's topology also carries
    MakeHuman's UV layout in OBJ (``vt``, ``f v/vt/vn``; the ``v`` lines stay
    the template's vertices in order) and GLB (seams split, the template's
    vertices first); a GLB with ``rig`` carries that skeleton and its skin
    (4 influences), bound to the rest pose and shown in ``pose``.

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
        4F faces; see :mod:`bodyshape_app.mesh.subdivision`), with subdivided UVs
        and skin weights.
    rig : str, optional
        ``default``, ``game_engine``, ``mixamo`` or ``cmu_mb``: a GLB gets the
        skeleton (other formats get only the pose it makes); None or
        ``"none"``: no skeleton.
    pose : str or Pose, optional
        ``a-pose`` (the rest pose, default), ``t-pose``, ``seated`` or a pose
        file (:mod:`bodyshape_app.rig.poses`); other formats than GLB store the
        posed positions.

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
        prepared = prepare(v, f, resolution, rig, pose)
        if prepared.uv is None:
            v, f = at_resolution(v, f, resolution)
            prepared.rest = prepared.vertices = v
            prepared.faces = f
    except BodyShapeError as exc:
        raise BodyShapeError(f"{path}: {exc}") from None
    try:
        if fmt == "glb":
            data = glb_of(prepared, dtype)
        elif fmt == "obj":
            data = obj_text(prepared, dtype)
        else:
            mesh = trimesh.Trimesh(np.asarray(prepared.vertices, dtype=dtype), prepared.faces,
                                   process=False, validate=False)
            data = mesh.export(file_type=fmt, **_NORMALS_OPTION[fmt])
    except Exception as exc:  # trimesh raises assorted types
        raise BodyShapeError(f"{path}: cannot encode {fmt} ({exc})") from None
    # An OSError comes out of atomic_path as one OutputError line.
    with atomic_path(path) as tmp:
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode())
    return Path(path)


#: Largest body mesh read (bytes).  The largest file BodyShape writes is a
#: fine OBJ, 11 MB (fine PLY 2.7 MB, STL 5.4 MB, rigged GLB 4.2 MB); another
#: tool's ASCII STL of a fine body is 32 MB.  A file far beyond is no body
#: in template topology, and trimesh takes ~11 bytes per byte of OBJ text.
MESH_LIMIT = 64 * MiB


class NoSideFiles(trimesh.resolvers.Resolver):
    """A trimesh resolver that reads no file beside the mesh.

    trimesh's own opens whatever an OBJ's ``mtllib`` or a GLB buffer's
    ``uri`` names (a FIFO there blocks forever, a link reads anywhere);
    a body needs neither materials nor outside buffers.  The OBJ reader
    drops materials it cannot get; a GLB that needs an outside buffer is
    refused, naming it.
    """

    def __init__(self, path: Path):
        self.path = path

    def get(self, key):
        raise BodyShapeError(f"{self.path}: refers to the side file "
                             f"{printable(short_repr(str(key)))}; BodyShape reads "
                             "self-contained meshes only (a GLB with its buffers inside)")

    def write(self, name, data):
        raise BodyShapeError(f"{self.path}: mesh reading writes no files")

    def namespaced(self, namespace):
        return self

    def keys(self):
        return []


def read_mesh(path: str | Path, limit: int = MESH_LIMIT,
              what: str = "mesh file") -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh's vertices in file order and its triangles, as stored.

    An STL file stores no shared vertices: it comes back as triangle soup,
    three vertices per face. :func:`read_body` maps any mesh BodyShape
    writes back onto the template's vertices.  Only the file itself is
    read (no material or buffer file beside it, see :class:`NoSideFiles`).

    Parameters
    ----------
    path : path-like
    limit : int
        Largest file accepted, in bytes (:data:`MESH_LIMIT`).
    what : str
        What the file is, for the messages.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Raises
    ------
    BodyShapeError
        Missing, a folder, device or pipe, over ``limit``, not a mesh, or
        needing a side file; or out of memory reading it.
    """
    path = Path(path)
    data = read_bytes_capped(path, limit, what)
    fmt = mesh_format(path)
    try:
        # process=False keeps vertex order: the topology is what matters;
        # an OBJ's texture coordinates must not split its vertices either.
        extra = {"maintain_order": True, "skip_materials": True} if fmt == "obj" else {}
        loaded = trimesh.load(io.BytesIO(data), file_type=fmt, process=False, force="mesh",
                              resolver=NoSideFiles(path), **extra)
        v = np.asarray(loaded.vertices, dtype=np.float64)
        f = np.asarray(loaded.faces, dtype=np.int64)
    except BodyShapeError:
        raise
    except MemoryError:
        raise out_of_memory(path, what, len(data)) from None
    except Exception as exc:
        raise BodyShapeError(f"{path}: not a readable {fmt} mesh "
                             f"({short_repr(str(exc), 120)})") from None
    if v.size == 0:
        # force="mesh" keeps only triangles: a point cloud comes back empty.
        raise NotInTemplateTopology(f"{path}: no triangle mesh in the file (empty, or a point "
                                    "cloud)")
    return v, f


@dataclass(frozen=True)
class BodyFile:
    """A body read from a mesh file (:func:`read_body_file`).

    Attributes
    ----------
    vertices : (V, 3) float64
        Base vertex positions (a fine file's solved back through the subdivision).
    resolution : {"base", "fine"}
        The file's own resolution: what it shows, and so what is measured.
    """

    vertices: np.ndarray
    resolution: str


def read_body(path: str | Path, template=None) -> np.ndarray:
    """The base vertices (V, 3) of the body in ``path`` (:func:`read_body_file`)."""
    return read_body_file(path, template).vertices


def _check_rest_pose(v: np.ndarray, template, path) -> None:
    """Refuse a posed body: every measurement and edit is defined on the rest pose."""
    bundled = load_template()
    if template.n_vertices != bundled.n_vertices:
        return                      # another topology: no rig to fit a pose with
    fit = fit_pose(v, bundled.vertices)
    if fit.posed:
        segment, angle = fit.worst
        raise BodyShapeError(
            f"{path} is posed (its {SEGMENT_WORDS.get(segment, segment)} is turned "
            f"{angle:.0f} degrees from the rest pose); BodyShape measures and edits bodies "
            "standing in the rest pose (A-pose): use the rest-pose export (a GLB keeps it "
            "under any pose, or write it with --pose a-pose)")


def read_body_file(path: str | Path, template=None) -> BodyFile:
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
    BodyFile
        Base vertex positions, finite, and the file's resolution.

    Raises
    ------
    BodyShapeError
        Unreadable file, a mesh that is none of the above, or a posed body
        (:func:`bodyshape_app.rig.rest_pose.fit_pose`: a seated or T-posed OBJ,
        PLY or STL stores the posed positions).
    """
    template = template or load_template()
    v, f = read_mesh(path)
    V, F = template.n_vertices, len(template.faces)
    if not np.isfinite(v).all():
        raise BodyShapeError(f"{path}: vertex coordinates contain NaN or infinity")
    op = fine_operator(template)
    if len(v) > V and len(f) in (F, 4 * F):
        # A GLB's UV seams: copies of the template's vertices after them.
        v, f = _drop_seam_copies(v, f, template.faces if len(f) == F else op.faces)
    if len(v) == 3 * len(f) and len(f) in (F, 4 * F) and len(v) not in (V, op.n_fine):
        # Triangle soup (STL): corner k of face i is vertex faces[i, k].
        fine = len(f) == 4 * F
        welded = _weld(v, op.faces if fine else template.faces, op.n_fine if fine else V)
        if welded is None:
            raise BodyShapeError(
                f"{path}: its {len(f)} triangles ({len(v)} vertices, three a triangle as "
                f"STL stores them) are as many as a {'fine ' if fine else ''}body's, but "
                "their corners are not the template's vertices in its order")
        v, f = welded, (op.faces if fine else template.faces)
    if len(v) == V:
        v = _in_template_order(v, f, template.faces, path)
        v = template.check_body(v, str(path))
        _check_rest_pose(v, template, path)
        return BodyFile(v, "base")
    if len(v) == op.n_fine:
        v = _in_template_order(v, f, op.faces, path)
        base, residual = op.invert(v)
        # A fine mesh we wrote is reproduced to float32 rounding (< 1 um);
        # one edited at the fine level keeps only what the base can carry.
        scale = max(float(np.ptp(v, axis=0).max()), 1e-12)
        if residual > 1e-5 * scale:
            log.warning("%s: not an exact subdivision of a base body (up to %.3g off); "
                        "read as the nearest base body", path, residual)
        base = template.check_body(base, str(path))
        _check_rest_pose(base, template, path)
        return BodyFile(base, "fine")
    if _is_stl(path):
        raise NotInTemplateTopology(
            f"{path} has {len(f)} triangles; bodies in template topology have {F} (base "
            f"resolution, {V} vertices) or {4 * F} (fine, {op.n_fine} vertices): a fitted "
            "scan or a body exported by BodyShape")
    raise NotInTemplateTopology(
        f"{path} has {len(v)} vertices; bodies in template topology have {V} (base "
        f"resolution) or {op.n_fine} (fine), or as STL {F} or {4 * F} triangles: a fitted "
        "scan or a body exported by BodyShape")


def _is_stl(path: str | Path) -> bool:
    """Whether ``path`` names an STL file (triangles, no shared vertices)."""
    return Path(path).suffix.lower() == ".stl"


def _in_template_order(v: np.ndarray, f: np.ndarray, faces: np.ndarray,
                       path) -> np.ndarray:
    """The vertices ``v`` of a mesh with triangles ``f``, in the order of ``faces``.

    A mesh with the template's vertex count is a body only if its triangles
    are the template's: as they are, or under a renumbering of the vertices
    (another tool's export, faces in the template's order), which is undone.

    Parameters
    ----------
    v : (n, 3) float
    f : (F', 3) int
    faces : (F, 3) int
        The topology expected, on ``n`` vertices.

    Raises
    ------
    BodyShapeError
        Other triangles (or none): a mesh that only has as many vertices as a body.
    """
    n = len(v)
    if f.shape == faces.shape and np.array_equal(f, faces):
        return v
    if f.shape == faces.shape and f.min(initial=0) >= 0 and f.max(initial=0) < n:
        # File vertex f[i, k] is template vertex faces[i, k], if that is one map.
        to_template = np.full(n, -1, np.int64)
        to_template[f.ravel()] = faces.ravel()
        if (to_template[f] == faces).all() and np.array_equal(
                np.sort(to_template), np.arange(n)):
            out = np.empty_like(v)
            out[to_template] = v
            return out
    raise NotInTemplateTopology(
        f"{path}: has a body's {n} vertices but not its triangles ({len(f)} triangles, "
        f"{len(faces)} expected, not the template's even renumbered): not a body in "
        "template topology")


def _drop_seam_copies(v: np.ndarray, f: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The first vertices of a mesh whose later ones are exact copies of them (UV seams).

    Kept only if the faces, with each copy mapped back to its original, are
    ``faces``; otherwise ``v`` and ``f`` are returned as they are (and
    refused later).

    Returns
    -------
    v : (n', 3) float
    f : (F, 3) int
        ``faces`` when the copies were dropped.

    Parameters
    ----------
    v : (n, 3) float
        ``n > len(faces' vertices)``.
    f : (F, 3) int
    faces : (F, 3) int
        The topology expected (template or fine).
    """
    n = int(faces.max()) + 1
    if len(v) <= n or f.min(initial=0) < 0 or f.max(initial=0) >= len(v):
        return v, f
    _, first, inverse = np.unique(v, axis=0, return_index=True, return_inverse=True)
    original = first[inverse.ravel()]          # the first vertex at each position
    if original.max() >= n or not np.array_equal(original[:n], np.arange(n)):
        return v, f
    if not np.array_equal(original[f], faces):
        return v, f
    return v[:n], faces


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
