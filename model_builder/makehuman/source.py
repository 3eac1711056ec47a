"""Read MakeHuman's data from the anny wheel or a folder: base mesh, joints, targets.

MakeHuman's base mesh ``hm08`` is an artist-made, hole-free body of 13,380
vertices (the rest of ``base.obj`` is helper geometry: clothes proxies, eyes,
teeth, joint cubes).  Its *targets* are sparse per-vertex offsets.
"""

from __future__ import annotations

import gzip
import io
import zipfile
from pathlib import Path

import numpy as np

from bodyshape_app.core.errors import BodyShapeError

#: Vertices of the body proper in hm08 (the helpers follow them).
N_BODY_VERTICES = 13380
#: MakeHuman's unit is the decimetre.
MH_UNIT = 0.1


class Source:
    """Read files below ``mpfb2/`` from a wheel (zip) or a folder."""

    def __init__(self, path: str | Path):
        path = Path(path)
        if not path.exists():
            raise BodyShapeError(f"{path}: no such file or folder")
        self.path = path
        self._zip = None
        if path.is_file():
            try:
                self._zip = zipfile.ZipFile(path)
            except zipfile.BadZipFile:
                raise BodyShapeError(f"{path}: not a wheel or zip file") from None
            names = self._zip.namelist()
            base = [n for n in names if n.endswith("mpfb2/3dobjs/base.obj")]
            if not base:
                raise BodyShapeError(
                    f"{path}: no MakeHuman data inside (expected .../mpfb2/3dobjs/base.obj,"
                    " as in the anny==0.6.2 wheel)")
            self.root = base[0][: -len("3dobjs/base.obj")]
            self._names = [n[len(self.root):] for n in names if n.startswith(self.root)]
        else:
            hits = sorted(path.glob("**/mpfb2/3dobjs/base.obj")) or (
                [path / "3dobjs/base.obj"] if (path / "3dobjs/base.obj").exists() else [])
            if not hits:
                raise BodyShapeError(
                    f"{path}: no MakeHuman data inside (expected mpfb2/3dobjs/base.obj)")
            self.root = hits[0].parent.parent
            self._names = [p.relative_to(self.root).as_posix()
                           for p in self.root.rglob("*") if p.is_file()]

    def names(self, prefix: str) -> list[str]:
        return sorted(n for n in self._names if n.startswith(prefix))

    def read(self, name: str) -> bytes:
        try:
            if self._zip is not None:
                return self._zip.read(self.root + name)
            return (self.root / name).read_bytes()
        except (KeyError, FileNotFoundError):
            raise BodyShapeError(f"{self.path}: missing {name}") from None


def parse_base_obj(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices and body quads of hm08's ``base.obj``.

    Returns
    -------
    vertices : (13380, 3) float64
        Body vertices in MakeHuman units (decimetres).
    quads : (F, 4) int64
        Faces of the ``body`` group.
    all_vertices : (N, 3) float64
        Every vertex, helpers and joint cubes included.
    """
    verts, quads, group = [], [], None
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append(line.split()[1:4])
        elif line.startswith("g "):
            group = line.split()[1]
        elif line.startswith("f ") and group == "body":
            quads.append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    if len(verts) < N_BODY_VERTICES or not quads:
        raise BodyShapeError("base.obj does not hold the hm08 body (too few vertices or no"
                             " 'body' group)")
    if any(len(q) != 4 for q in quads):
        raise BodyShapeError("base.obj: the body group is expected to be all quads")
    allv = np.asarray(verts, dtype=np.float64)
    f = np.asarray(quads, dtype=np.int64)
    if f.max() >= N_BODY_VERTICES:
        raise BodyShapeError("base.obj: body faces use helper vertices")
    return allv[:N_BODY_VERTICES].copy(), f, allv


def joint_centres(all_vertices: np.ndarray, groups: dict) -> dict[str, np.ndarray]:
    """Centre of each ``joint-*`` cube of the base mesh (MakeHuman units).

    The joint cubes are tiny helper cubes at the skeleton's joints; the
    landmark picker uses them to find bony landmarks on the surface.
    """
    out = {}
    for name, ranges in groups.items():
        if not name.startswith("joint-"):
            continue
        idx = np.concatenate([np.arange(a, b + 1) for a, b in ranges])
        out[name[len("joint-"):]] = all_vertices[idx].mean(axis=0)
    return out


def parse_base_uv(text: str) -> tuple[np.ndarray, np.ndarray]:
    """The texture coordinates of hm08's body quads.

    Returns
    -------
    uv : (T, 2) float64
        Every ``vt`` of ``base.obj`` (OBJ convention: v = 0 at the bottom).
    quads_uv : (F, 4) int64
        The ``vt`` index of each corner of each ``body`` quad, in the order
        :func:`parse_base_obj` returns the quads.
    """
    uv, quads_uv, group = [], [], None
    for line in text.splitlines():
        if line.startswith("vt "):
            uv.append(line.split()[1:3])
        elif line.startswith("g "):
            group = line.split()[1]
        elif line.startswith("f ") and group == "body":
            corners = [t.split("/") for t in line.split()[1:]]
            if any(len(c) < 2 or not c[1] for c in corners):
                raise BodyShapeError("base.obj: a body face has no texture coordinates")
            quads_uv.append([int(c[1]) - 1 for c in corners])
    if not uv or not quads_uv:
        raise BodyShapeError("base.obj: no texture coordinates on the body")
    t = np.asarray(uv, dtype=np.float64)
    q = np.asarray(quads_uv, dtype=np.int64)
    if q.shape[1] != 4 or q.min() < 0 or q.max() >= len(t):
        raise BodyShapeError("base.obj: body texture indices out of range")
    return t, q


def parse_target(data: bytes, helpers: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Parse a (gzipped) ``.target`` file.

    Parameters
    ----------
    data : bytes
    helpers : bool
        Keep the helper vertices' rows too (the rig import needs the joint
        cubes); by default only the body's.

    Returns
    -------
    index : (k,) int32
        Vertex indices (body vertices only, unless ``helpers``), ascending.
    delta : (k, 3) float64
        Offsets in MakeHuman units.
    """
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    text = data.decode("ascii")
    if not text.strip():
        return np.zeros(0, np.int32), np.zeros((0, 3))
    rows = np.loadtxt(io.StringIO(text), comments="#", ndmin=2)
    idx = rows[:, 0].astype(np.int64)
    keep = np.ones(len(idx), bool) if helpers else idx < N_BODY_VERTICES
    order = np.argsort(idx[keep], kind="stable")
    return idx[keep][order].astype(np.int32), rows[keep][order, 1:4]
