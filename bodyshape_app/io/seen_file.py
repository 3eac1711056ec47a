"""What a fitted individual's scan saw: a small file beside the fitted mesh.

``bodyshape-build fit SCAN -o me.ply`` writes ``me.ply.seen.json`` with
it: which of the template's vertices the fit matched to scan points (the
rest, under the arms, the crown, the soles, came from the shape model).
``bodyshape measure me.ply`` and the window read it back to flag the
measurements that rest on unseen surface
(:mod:`bodyshape_app.measurement.unseen`).

The file names the SHA-256 of the mesh file it was written with: a mesh
changed since (edited, overwritten by another body) no longer matches, and
its stale file is ignored with a note, never applied to the wrong body.  A
damaged or planted file is one line of note too; nothing reads it as more
than a bit mask of the stated length.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
from pathlib import Path

import numpy as np

from ..core.errors import BodyShapeError
from ..core.readers import KiB, load_json, read_bytes_capped
from ..measurement.unseen import unseen_measurements
from .meshes import MESH_LIMIT, BodyFile

FORMAT = "bodyshape seen vertices"
VERSION = 1
SUFFIX = ".seen.json"
#: The file is a few kilobytes (a bit per vertex, base64); far more is not one.
SEEN_LIMIT = 256 * KiB


def seen_path(mesh: str | Path) -> Path:
    """The file beside ``mesh`` that says what its scan saw (``me.ply.seen.json``)."""
    mesh = Path(mesh)
    return mesh.with_name(mesh.name + SUFFIX)


def _digest(mesh_file: str | Path) -> str:
    return hashlib.sha256(read_bytes_capped(mesh_file, MESH_LIMIT, "mesh")).hexdigest()


def seen_document(seen: np.ndarray, mesh_file: str | Path, scan: str | None = None) -> dict:
    """The file's content for a mask and the mesh file (already written) it belongs to.

    Parameters
    ----------
    seen : (V,) bool
        The template's vertices the fit matched to scan points.
    mesh_file : path
        The fitted mesh as written (its bytes are hashed; it may be a staged
        temporary file of the mesh's).
    scan : str, optional
        The scan fitted, for the reader.
    """
    seen = np.asarray(seen, bool).ravel()
    return {"format": FORMAT, "version": VERSION, "scan": scan,
            "mesh_sha256": _digest(mesh_file), "n_vertices": int(seen.size),
            "n_seen": int(seen.sum()),
            "seen": base64.b64encode(np.packbits(seen).tobytes()).decode("ascii")}


def read_seen(mesh: str | Path, n_vertices: int) -> tuple[np.ndarray | None, str | None]:
    """The seen mask beside a mesh file, if there is one that belongs to it.

    Parameters
    ----------
    mesh : path
        The individual's mesh file.
    n_vertices : int
        The template's vertex count (the base mesh's: a fit is written at
        the base resolution).

    Returns
    -------
    seen : (n_vertices,) bool or None
        None: no seen file, or one that is not of this mesh or not readable.
    note : str or None
        Why a seen file beside the mesh was not used (one line), else None.
    """
    path = seen_path(mesh)
    if not path.exists() and not path.is_symlink():
        return None, None
    try:
        doc = load_json(path, SEEN_LIMIT, "seen file")
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise BodyShapeError(f"{path}: not a seen file (no \"format\": \"{FORMAT}\")")
        if doc.get("version") != VERSION:
            raise BodyShapeError(f"{path}: seen file version {doc.get('version')!r}, "
                                 f"this BodyShape reads {VERSION}")
        n = doc.get("n_vertices")
        if type(n) is not int or n != n_vertices:
            raise BodyShapeError(f"{path}: is for a mesh of {n!r} vertices, not the "
                                 f"template's {n_vertices}")
        bits = doc.get("seen")
        if not isinstance(bits, str):
            raise BodyShapeError(f"{path}: \"seen\" is not a base64 text")
        try:
            raw = base64.b64decode(bits, validate=True)
        except (binascii.Error, ValueError):
            raise BodyShapeError(f"{path}: \"seen\" is not valid base64") from None
        if len(raw) != (n_vertices + 7) // 8:
            raise BodyShapeError(f"{path}: \"seen\" holds {len(raw) * 8} bits, not "
                                 f"{n_vertices}")
        if doc.get("mesh_sha256") != _digest(mesh):
            raise BodyShapeError(f"{path}: is not of {Path(mesh).name} as it is now (the mesh "
                                 "changed since the fit)")
    except BodyShapeError as exc:
        return None, f"{exc}; no unseen measurements flagged"
    seen = np.unpackbits(np.frombuffer(raw, np.uint8), count=n_vertices).astype(bool)
    return seen, None


def unseen_of_file(mesh: str | Path, found: BodyFile, measurer) -> tuple[dict, str | None]:
    """The measurements of a fitted individual's file its scan did not see.

    Parameters
    ----------
    mesh : path
        The file ``found`` was read from.
    found : BodyFile
        Its body (:func:`~bodyshape_app.io.meshes.read_body_file`); a fine
        file has no flags (a fit is written at the base resolution).
    measurer : Measurer
        Its template's (:func:`~bodyshape_app.measurement.unseen.unseen_measurements`).

    Returns
    -------
    unseen : dict of str to float
        Name -> unseen share; empty without a seen file that belongs to it.
    note : str or None
        As :func:`read_seen`.
    """
    seen, note = read_seen(mesh, measurer.template.n_vertices)
    if seen is None or found.resolution != "base":
        return {}, note
    return unseen_measurements(found.vertices, seen, measurer=measurer), note
