"""Scan files: read a scan, and read and write its markers CSV and PLY point cloud.

The one home of the two input formats a fit reads: the scan (a PLY/OBJ/STL
point cloud or range mesh, any units) and its landmark markers (a CSV
``name,x,y,z`` in the scan's frame and units).  The scanner simulation
writes both through here.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from bodyshape_app.core.atomic import atomic_path
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.mesh.geometry import unique_edges, vertex_normals
from bodyshape_app.io.meshes import NoSideFiles
from bodyshape_app.core.readers import (MiB, open_regular, out_of_memory, parse_number,
                                   read_csv_rows, short_repr)
from bodyshape_app.fitting import scan_stream
from bodyshape_app.fitting.caesar_lnd import read_lnd

#: Fewer points than this cannot be a whole-body scan.
MIN_POINTS = 1000
#: A marker file lists ~74 landmarks; a megabyte is thousands of them.
MARKER_FILE_LIMIT = 1 * MiB
#: Largest scan file read whole (trimesh takes up to ~11 bytes per byte of
#: OBJ text); a 1M-point binary mesh is ~30 MB.
SCAN_IN_MEMORY = 128 * MiB
#: Largest scan file at all (binary PLY or STL, or OBJ, beyond SCAN_IN_MEMORY,
#: read in chunks: its size costs time, not memory).
SCAN_LIMIT = 64 << 30


@dataclass
class Scan:
    """Scan points (any units, any frame) with normals where the file had them.

    Attributes
    ----------
    points : (N, 3) float64
    normals : (N, 3) float64 or None
        Unit normals; None when the file has neither faces nor normals.
    notes : list of str
        Automatic handling applied on reading (for the report).
    """

    points: np.ndarray
    normals: np.ndarray | None
    notes: list = field(default_factory=list)


def as_scan_points(points: np.ndarray, what: str = "the scan") -> np.ndarray:
    """Return ``points`` as (N, 3) float64, or raise if too few for a whole body."""
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < MIN_POINTS:
        raise BodyShapeError(f"{what} has {len(pts)} points; a whole-body scan needs at least "
                             f"{MIN_POINTS}")
    return pts


def read_scan(path: str | Path) -> Scan:
    """Read a scan: a PLY/OBJ/STL point cloud or triangle mesh.

    A mesh's triangles give area-weighted vertex normals; nothing else of its
    connectivity is used, so a non-manifold or multi-piece range mesh is
    accepted (stated in ``notes``).  A PLY point cloud's ``nx ny nz`` are
    used when present.  Only the file itself is read (no material file beside
    it).  A file over :data:`SCAN_IN_MEMORY` is read in bounded memory if it
    is a binary PLY or STL, or an OBJ (its points only;
    :mod:`~bodyshape_app.fitting.scan_stream`), and
    any scan over :data:`~bodyshape_app.fitting.scan_stream.POINT_BUDGET`
    points is subsampled to it (stated in ``notes``).

    Raises
    ------
    BodyShapeError
        Missing, a folder, device or pipe, over :data:`SCAN_LIMIT`, a large
        text scan, unreadable, or too few points.
    """
    path = Path(path)
    with open_regular(path, SCAN_LIMIT, "scan file") as fh:
        size = os.fstat(fh.fileno()).st_size
        fmt = path.suffix.lstrip(".").lower()
        try:
            if size <= SCAN_IN_MEMORY:
                pts, normals, notes = _load_whole(path, fh, fmt, size)
            else:
                got = {"ply": scan_stream.binary_ply, "stl": scan_stream.binary_stl,
                       "obj": scan_stream.text_obj}.get(fmt, lambda *a: None)(fh, path, size)
                if got is None:
                    raise BodyShapeError(
                        f"{path}: the scan is {size / MiB:.0f} MiB; scans over "
                        f"{SCAN_IN_MEMORY // MiB} MiB are read only as binary PLY or STL, "
                        "or OBJ (subsampled to a point budget): convert it to one of those")
                pts, normals, notes = got
        except MemoryError:
            raise out_of_memory(path, "scan", size) from None
        except OSError as exc:
            raise BodyShapeError(f"{path}: cannot read the scan ({exc.strerror or exc})") from None
    if len(pts) == 0:
        raise BodyShapeError(f"{path}: the scan has no points")
    if not np.isfinite(pts).all():
        bad = ~np.isfinite(pts).all(axis=1)
        notes.append(f"{int(bad.sum())} scan points with NaN/inf coordinates were dropped")
        pts = pts[~bad]
        normals = None if normals is None else normals[~bad]
    if len(pts) > scan_stream.POINT_BUDGET:
        step = math.ceil(len(pts) / scan_stream.POINT_BUDGET)
        notes.append(f"the scan's {len(pts):,} points were subsampled, one in {step} kept")
        pts = pts[::step]
        normals = None if normals is None else normals[::step]
    if len(pts) < MIN_POINTS:
        raise BodyShapeError(f"{path}: the scan has {len(pts)} points; a whole-body scan "
                             f"needs at least {MIN_POINTS}")
    return Scan(pts, normals, notes)


def _load_whole(path: Path, fh, fmt: str, size: int):
    """Points, normals (or None) and notes of a scan read whole through trimesh."""
    data = fh.read(size + 1)
    if len(data) > size:
        raise BodyShapeError(f"{path}: the scan grew while it was read")
    try:
        extra = {"skip_materials": True} if fmt == "obj" else {}
        loaded = trimesh.load(io.BytesIO(data), file_type=fmt, process=False,
                              resolver=NoSideFiles(path), **extra)
    except (BodyShapeError, MemoryError):
        raise
    except Exception as exc:
        raise BodyShapeError(f"{path}: not a readable scan ({short_repr(str(exc), 120)})") from None
    del data
    if isinstance(loaded, trimesh.Scene):
        geoms = list(loaded.geometry.values())
        if not geoms:
            raise BodyShapeError(f"{path}: the scan is empty")
        loaded = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
    pts = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    notes: list[str] = []
    normals = None
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))))
    if len(pts) == 0:
        raise BodyShapeError(f"{path}: the scan has no points")
    if len(faces):
        normals = vertex_normals(pts, faces)
        used = np.linalg.norm(normals, axis=1) > 0
        if (~used).any():
            notes.append(f"{int((~used).sum())} scan vertices in no triangle were dropped")
            pts, normals = pts[used], normals[used]
        face_edges = unique_edges(faces)[1]
        nonmanifold = int((np.bincount(face_edges.ravel()) > 2).sum())
        if nonmanifold:
            notes.append(f"the scan mesh has {nonmanifold} non-manifold edges: it is used as "
                         "points with normals, its connectivity ignored")
    else:
        raw = getattr(loaded, "metadata", {}).get("_ply_raw", {}).get("vertex", {}).get("data")
        if raw is not None and raw.dtype.names and {"nx", "ny", "nz"} <= set(raw.dtype.names):
            normals = np.stack([raw["nx"], raw["ny"], raw["nz"]], axis=1).astype(np.float64)
            ln = np.linalg.norm(normals, axis=1, keepdims=True)
            normals = normals / np.where(ln > 0, ln, 1)
    return pts, normals, notes


def write_point_cloud(path: str | Path, points: np.ndarray, normals: np.ndarray | None = None
                      ) -> Path:
    """Write a binary PLY point cloud (float32 ``x y z`` and, if given, ``nx ny nz``).

    Parameters
    ----------
    path : str or Path
    points : (N, 3) float
    normals : (N, 3) float, optional
    """
    p = np.asarray(points, np.float32)
    cols = ["x", "y", "z"]
    data = p
    if normals is not None:
        cols += ["nx", "ny", "nz"]
        data = np.hstack([p, np.asarray(normals, np.float32)])
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(p)}\n"
              + "".join(f"property float {c}\n" for c in cols) + "end_header\n")
    buf = io.BytesIO()
    buf.write(header.encode("ascii"))
    buf.write(np.ascontiguousarray(data, dtype="<f4").tobytes())
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())
    return Path(path)


def write_markers(path: str | Path, markers: dict) -> Path:
    """Write markers as CSV ``name,x,y,z`` (a dict of name to (3,) float)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["name", "x", "y", "z"])
    for name, p in markers.items():
        w.writerow([name, *(f"{float(c):.6g}" for c in p)])
    with atomic_path(path) as tmp:
        tmp.write_text(out.getvalue(), encoding="utf-8")
    return Path(path)


def read_markers(path: str | Path, notes: list | None = None) -> dict[str, np.ndarray]:
    """Read a marker CSV (``name,x,y,z``, header optional) or a CAESAR-style ``.lnd`` file.

    A ``.lnd`` file's landmarks are renamed to the template's where they
    are the same point (:mod:`bodyshape_app.fitting.caesar_lnd`); what it
    leaves out goes into ``notes``.

    Parameters
    ----------
    path : path-like
    notes : list of str, optional
        Appended with what was left out (a ``.lnd`` file's).

    Returns
    -------
    dict of str to (3,) float64

    Raises
    ------
    BodyShapeError
        Missing file, a malformed row, a repeated name or a non-finite value.
    """
    path = Path(path)
    if path.suffix.lower() == ".lnd":
        markers, left_out = read_lnd(path)
        if notes is not None:
            notes.extend(left_out)
        return markers
    table = read_csv_rows(path, "marker file", limit=MARKER_FILE_LIMIT, header=False,
                          comments=True)
    out: dict[str, np.ndarray] = {}
    for k, (line, row) in enumerate(table.rows):
        if k == 0 and row[0].lower() == "name":
            continue
        if len(row) != 4:
            raise BodyShapeError(f"{path}, line {line}: expected name,x,y,z, got {len(row)} fields")
        name = row[0]
        if not name:
            raise BodyShapeError(f"{path}, line {line}: the marker has no name")
        p = np.array([parse_number(c, f"{path}, line {line}") for c in row[1:]])
        if name in out:
            raise BodyShapeError(f"{path}: marker {name!r} is listed twice")
        out[name] = p
    return out
