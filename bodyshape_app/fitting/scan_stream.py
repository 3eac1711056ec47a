"""Read a scan too large to load whole (binary PLY or STL, OBJ) in bounded memory, subsampled.

A body scanner's full-resolution file can be hundreds of megabytes; a fit
needs at most :data:`POINT_BUDGET` points.  These readers check the
header's declared counts against the file's size (a header cannot make
them allocate more than the file holds), then read the records in fixed
chunks and keep every k-th, so their memory is the budget's plus one
chunk's, whatever the file's size.
"""

from __future__ import annotations

import array
import io
import math

import numpy as np

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.core.readers import MiB, short_repr

#: Most points a fit reads from one scan; beyond, every k-th is kept.
POINT_BUDGET = 2_000_000
#: Bytes read at a time.
CHUNK = 4 * MiB
#: A PLY header is a few hundred bytes; a long comment block, a few kB.
_PLY_HEADER_LIMIT = 64 << 10
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
              "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
              "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _strided(fh: io.BufferedReader, dtype: np.dtype, count: int, step: int) -> np.ndarray:
    """Every ``step``-th of ``count`` records of ``dtype`` from ``fh``'s position.

    Returns
    -------
    (ceil(count / step),) structured array of ``dtype``
    """
    per = max(step, (CHUNK // dtype.itemsize) // step * step)   # a multiple of step
    kept = []
    for start in range(0, count, per):
        n = min(per, count - start)
        data = fh.read(n * dtype.itemsize)
        if len(data) != n * dtype.itemsize:
            raise BodyShapeError(f"{getattr(fh, 'name', 'scan')}: the scan ends early "
                                 "(truncated)")
        kept.append(np.frombuffer(data, dtype)[::step].copy())
    return np.concatenate(kept) if kept else np.empty(0, dtype)


def _notes(count: int, step: int, what: str) -> list:
    if step == 1:
        return []
    return [f"the scan's {count:,} {what} were subsampled, one in {step} kept "
            f"({math.ceil(count / step):,}; a fit reads at most {POINT_BUDGET:,} points)"]


def binary_ply(fh: io.BufferedReader, path, size: int):
    """The points (and ``nx ny nz`` normals) of a binary PLY, subsampled to the budget.

    Only the vertex element is read (it must come first, all scalar
    properties): faces are not needed for points, and their variable-length
    lists could not be skipped without parsing them.

    Returns
    -------
    points : (N, 3) float64
    normals : (N, 3) float64 or None
    notes : list of str
    None
        When the file is no binary PLY of that layout (the caller refuses it).
    """
    head = fh.read(_PLY_HEADER_LIMIT)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return None
    body = head.index(b"\n", end) + 1
    lines = [ln.split() for ln in head[:end].decode("ascii", "replace").splitlines()]
    fmt = next((ln[1] for ln in lines if ln[:1] == ["format"] and len(ln) > 1), "")
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    elements = [i for i, ln in enumerate(lines) if ln[:1] == ["element"]]
    if order is None or not elements or lines[elements[0]][1:2] != ["vertex"]:
        return None
    try:
        count = int(lines[elements[0]][2])
    except (IndexError, ValueError):
        raise BodyShapeError(f"{path}: the PLY header's vertex count is not a number") from None
    stop = elements[1] if len(elements) > 1 else len(lines)
    fields = []
    for ln in lines[elements[0] + 1:stop]:
        if ln[:1] != ["property"]:
            continue
        if len(ln) != 3 or ln[1] not in _PLY_TYPES:
            return None              # a list property in the vertex element
        fields.append((ln[2], order + _PLY_TYPES[ln[1]]))
    try:
        dtype = np.dtype(fields)
    except (TypeError, ValueError):
        raise BodyShapeError(f"{path}: the PLY header's vertex properties "
                             f"{short_repr([f[0] for f in fields])} are not distinct") from None
    if not {"x", "y", "z"} <= set(dtype.names or ()):
        raise BodyShapeError(f"{path}: the PLY's vertices have no x, y, z")
    if count < 0 or body + count * dtype.itemsize > size:
        raise BodyShapeError(f"{path}: the PLY header declares {count:,} vertices of "
                             f"{dtype.itemsize} bytes; the file holds at most "
                             f"{max(size - body, 0) // dtype.itemsize:,}")
    fh.seek(body)
    step = max(1, math.ceil(count / POINT_BUDGET))
    rows = _strided(fh, dtype, count, step)
    pts = np.stack([rows["x"], rows["y"], rows["z"]], axis=1).astype(np.float64)
    normals = None
    if {"nx", "ny", "nz"} <= set(dtype.names):
        normals = np.stack([rows["nx"], rows["ny"], rows["nz"]], axis=1).astype(np.float64)
    return pts, normals, _notes(count, step, "vertices")


def binary_stl(fh: io.BufferedReader, path, size: int):
    """Corner points and face normals of a binary STL's triangles, subsampled to the budget.

    Returns
    -------
    points : (N, 3) float64
        Three corners of every kept triangle.
    normals : (N, 3) float64
        Each corner's triangle's unit normal (from its corners: STL's own
        are often zero).
    notes : list of str
    None
        When the size is not a binary STL's ``84 + 50 n`` bytes.
    """
    head = fh.read(84)
    if len(head) < 84:
        return None
    count = int(np.frombuffer(head, "<u4", 1, 80)[0])
    if 84 + 50 * count != size:
        return None
    dtype = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    step = max(1, math.ceil(3 * count / POINT_BUDGET))
    tri = _strided(fh, dtype, count, step)["v"].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    keep = length[:, 0] > 0         # a degenerate triangle has no normal to give
    n = n[keep] / length[keep]
    notes = _notes(count, step, "triangles")
    if not keep.all():
        notes.append(f"{int((~keep).sum())} degenerate scan triangles were dropped")
    return tri[keep].reshape(-1, 3), np.repeat(n, 3, axis=0), notes


def _obj_chunks(fh: io.BufferedReader):
    """The lines of an OBJ file, a list per chunk of about :data:`CHUNK` bytes."""
    rest = b""
    while True:
        data = fh.read(CHUNK)
        if not data:
            if rest:
                yield [rest]
            return
        data = rest + data
        cut = data.rfind(b"\n") + 1
        if cut == 0 and len(data) > 16 * CHUNK:
            raise BodyShapeError(f"{getattr(fh, 'name', 'scan')}: a line of the OBJ runs "
                                 f"over {16 * CHUNK // MiB} MiB; not a scan")
        rest = data[cut:]
        yield data[:cut].split(b"\n")


def text_obj(fh: io.BufferedReader, path, size: int):
    """The ``v`` points of an OBJ, subsampled to the budget, in two passes.

    The first pass counts the vertices (the step), the second keeps every
    k-th; faces and ``vn`` normals are not read (points suffice for a fit).

    Returns
    -------
    points : (N, 3) float64
    normals : None
    notes : list of str
    """
    start = fh.tell()
    count = sum(sum(1 for ln in lines if ln.startswith(b"v ") or ln.startswith(b"v\t"))
                for lines in _obj_chunks(fh))
    step = max(1, math.ceil(count / POINT_BUDGET))
    fh.seek(start)
    kept, i = array.array("d"), 0       # 24 bytes a point, not a list's 160
    for lines in _obj_chunks(fh):
        v = [ln for ln in lines if ln.startswith(b"v ") or ln.startswith(b"v\t")]
        for ln in v[(-i) % step::step]:
            xyz = ln.split()[1:4]
            try:
                kept.extend([float(x) for x in xyz])
            except ValueError:
                raise BodyShapeError(f"{path}: not a readable OBJ vertex line "
                                     f"{short_repr(ln.decode('utf-8', 'replace'))}") from None
            if len(xyz) != 3:
                raise BodyShapeError(f"{path}: an OBJ vertex line with {len(xyz)} "
                                     "coordinates")
        i += len(v)
    return (np.frombuffer(kept, np.float64).reshape(-1, 3).copy(), None,
            _notes(count, step, "vertices"))
