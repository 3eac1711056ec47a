"""Plane sections of a body and the tape measures on them, with exact gradients.

A :class:`~bodyshape_app.measurement.table.Plane` is fixed to landmarks; its
section of the mesh is one point per crossed edge,
``P = va + t (vb - va)`` with ``t = sa / (sa - sb)`` and ``s = n . (v - c)``.
Every measure here (a hull's perimeter, a section's extent, a tape path)
is a function of such points, and its gradient flows back through them to
the edges' vertices, the plane's anchor ``c`` and its normal ``n``, and from
those to the landmarks that place the plane (the section's combinatorics —
which edges are crossed, which points are on the hull — held).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from ..core.errors import BodyShapeError
from .table import Girth, Plane, Point, SurfacePath


@dataclass
class Frame:
    """A plane placed on one body: anchor ``c`` and unit normal ``n``, and
    what its gradient needs (the normal's construction)."""

    c: np.ndarray
    n: np.ndarray
    m: np.ndarray | None = None     # (3,) the line's vector (axis, through); a x b (span)
    u: np.ndarray | None = None     # (3,) its unit direction (through); a (span)
    k: np.ndarray | None = None     # (3,) the unnormalised normal (through); b (span)


@dataclass
class Cut:
    """The crossed edges of one plane section (possibly several loops)."""

    frame: Frame
    pts: np.ndarray      # (k, 3) section points
    eids: np.ndarray     # (k,) crossed edges
    t: np.ndarray        # (k,) position along each edge
    s: np.ndarray        # (V,) signed distances of the vertices
    label: np.ndarray    # (k,) connected component of each point
    ncomp: int


def point_position(v: np.ndarray, lm: dict, point: Point) -> np.ndarray:
    """A weighted mean of landmarks on body ``v``, (3,) (a weight may be per axis)."""
    if len(point) == 1 and np.ndim(point[0][1]) == 0:
        return v[lm[point[0][0]]] * point[0][1]
    return sum(np.asarray(w) * v[lm[n]] for n, w in point)


def add_point_grad(g: np.ndarray, lm: dict, point: Point, grad: np.ndarray) -> None:
    """Scatter d value / d point onto the point's landmarks (in place)."""
    for n, w in point:
        g[lm[n]] += np.asarray(w) * grad


def place(v: np.ndarray, lm: dict, plane: Plane) -> Frame:
    """The plane on body ``v``."""
    d = np.asarray(plane.normal, float)
    m = u = k = None
    if plane.span is not None:
        p0, p1, p2 = (point_position(v, lm, p) for p in plane.span)
        m = np.cross(p1 - p0, p2 - p0)
        n = m / np.linalg.norm(m)
        u, k = p1 - p0, p2 - p0
    elif plane.axis is not None:
        m = point_position(v, lm, plane.axis[1]) - point_position(v, lm, plane.axis[0])
        n = m / np.linalg.norm(m)
    elif plane.through is not None:
        m = point_position(v, lm, plane.through[1]) - point_position(v, lm, plane.through[0])
        u = m / np.linalg.norm(m)
        k = d - (d @ u) * u
        n = k / np.linalg.norm(k)
    else:
        n = d
    c = point_position(v, lm, plane.anchor)
    if plane.offset:
        c = c + plane.offset * n
    return Frame(c, n, m, u, k)


def plane_backprop(g: np.ndarray, lm: dict, plane: Plane, f: Frame,
                   gc: np.ndarray, gn: np.ndarray) -> None:
    """Push d value / d anchor and d value / d normal onto the landmarks."""
    add_point_grad(g, lm, plane.anchor, gc)
    gn = gn + plane.offset * gc
    n = f.n
    if plane.span is not None:
        gm = (gn - n * (n @ gn)) / np.linalg.norm(f.m)
        ga, gb = np.cross(f.k, gm), np.cross(gm, f.u)     # m = a x b
        p0, p1, p2 = plane.span
        add_point_grad(g, lm, p1, ga)
        add_point_grad(g, lm, p2, gb)
        add_point_grad(g, lm, p0, -(ga + gb))
        return
    if plane.axis is not None:
        gm = (gn - n * (n @ gn)) / np.linalg.norm(f.m)
        ends = plane.axis
    elif plane.through is not None:
        d, u = np.asarray(plane.normal, float), f.u
        gk = (gn - n * (n @ gn)) / np.linalg.norm(f.k)
        gu = -(d @ u) * gk - d * (u @ gk)        # (dk/du)^T gk, k = d - (d.u) u
        gm = (gu - u * (u @ gu)) / np.linalg.norm(f.m)
        ends = plane.through
    else:
        return
    add_point_grad(g, lm, ends[1], gm)
    add_point_grad(g, lm, ends[0], -gm)


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal in-plane axes for normal ``n`` (the first from +X)."""
    e1 = np.array([1.0, 0.0, 0.0])
    if abs(n[0]) > 0.9:     # a sagittal plane: start from +Z instead
        e1 = np.array([0.0, 0.0, 1.0])
    e1 = e1 - n * (e1 @ n)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def cut(v: np.ndarray, edges: np.ndarray, face_edges: np.ndarray, frame: Frame,
        edge_mask: np.ndarray | None, name: str) -> Cut:
    """Section of the mesh by ``frame``'s plane (edges of ``edge_mask`` only)."""
    s = (v - frame.c) @ frame.n
    # A vertex exactly on the plane counts as above it, so every crossed
    # edge has endpoints strictly on both sides.
    s = np.where(s == 0.0, 1e-12, s)
    sa, sb = s[edges[:, 0]], s[edges[:, 1]]
    crossing = (sa > 0) != (sb > 0)
    if edge_mask is not None:
        crossing &= edge_mask
    crossed = np.where(crossing)[0]
    if len(crossed) < 3:
        raise BodyShapeError(f"{name}: the measuring plane misses the body")
    local = -np.ones(len(edges), dtype=np.int64)
    local[crossed] = np.arange(len(crossed))
    fe = local[face_edges]
    hit = fe[(fe >= 0).sum(axis=1) == 2]
    pairs = np.sort(hit, axis=1)[:, 1:]  # the two crossed edges (the -1 sorts first)
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                     shape=(len(crossed), len(crossed)))
    ncomp, label = connected_components(adj, directed=False)
    t = sa[crossed] / (sa[crossed] - sb[crossed])
    ea, eb = edges[crossed, 0], edges[crossed, 1]
    pts = v[ea] + t[:, None] * (v[eb] - v[ea])
    return Cut(frame, pts, crossed, t, s, label, ncomp)


def choose_loop(c: Cut, loop: str, name: str) -> np.ndarray:
    """Mask of the section points of the girth's loop: the largest (by hull
    area) loop crossing the anchor's x (``"midline"``), else the largest of
    the region's (which lies on one side of the body)."""
    e1, e2 = plane_basis(c.frame.n)
    best, best_area = None, -1.0
    for k in range(c.ncomp):
        m = c.label == k
        if m.sum() < 3:
            continue
        xs = c.pts[m, 0] - c.frame.c[0]
        if loop == "midline" and not xs.min() < 0.0 < xs.max():
            continue
        try:
            area = ConvexHull(np.stack([c.pts[m] @ e1, c.pts[m] @ e2], axis=1)).volume
        except QhullError:
            continue
        if area > best_area:
            best, best_area = m, area
    if best is None:
        raise BodyShapeError(f"{name}: no cross-section loop of the expected kind")
    return best


def point_backprop(g: np.ndarray, v: np.ndarray, edges: np.ndarray, c: Cut,
                   idx: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scatter d value / d section point (``G`` (h, 3) for points ``idx``)
    onto the edges' vertices; returns (d value / d anchor, d value / d normal)."""
    n, centre = c.frame.n, c.frame.c
    eids = c.eids[idx]
    ia, ib = edges[eids, 0], edges[eids, 1]
    th = c.t[idx]
    sa, sb = c.s[ia], c.s[ib]
    dv = v[ib] - v[ia]
    # P = va + t (vb - va),  t = sa / (sa - sb),  s = n . (v - c)
    Gd = np.einsum("ij,ij->i", G, dv)
    ga = Gd * (-sb / (sa - sb) ** 2)     # d value / d sa
    gb = Gd * (sa / (sa - sb) ** 2)      # d value / d sb
    scatter_add(g, ia, (1 - th)[:, None] * G + ga[:, None] * n)
    scatter_add(g, ib, th[:, None] * G + gb[:, None] * n)
    gc = -(ga.sum() + gb.sum()) * n
    gn = ga @ (v[ia] - centre) + gb @ (v[ib] - centre)
    return gc, gn


def hull_perimeter(q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Perimeter of the convex hull of 2-D points ``q`` (k, 2).

    Returns the perimeter, the hull's point indices (counter-clockwise) and
    d perimeter / d hull point (h, 2).
    """
    hull = ConvexHull(q).vertices
    h = q[hull]
    d = np.roll(h, -1, axis=0) - h
    seg = np.linalg.norm(d, axis=1)
    u = d / np.maximum(seg, 1e-15)[:, None]
    return float(seg.sum()), hull, np.roll(u, 1, axis=0) - u


class SectionMeasures:
    """Girths, extents and paths on one topology (its edges and regions)."""

    def __init__(self, edges: np.ndarray, face_edges: np.ndarray, lm: dict,
                 edge_regions: dict):
        self.edges, self.face_edges, self.lm = edges, face_edges, lm
        self.edge_regions = edge_regions

    def section(self, v: np.ndarray, girth: Girth, name: str = "girth") -> tuple[Cut, np.ndarray]:
        """The girth's cut and the mask of its loop's points."""
        frame = place(v, self.lm, girth.plane)
        c = cut(v, self.edges, self.face_edges, frame, self.edge_regions.get(girth.loop), name)
        if girth.whole:
            return c, np.ones(len(c.pts), dtype=bool)
        return c, choose_loop(c, girth.loop, name)

    def girth(self, v, girth: Girth, g, name) -> float:
        c, m = self.section(v, girth, name)
        idx = np.where(m)[0]
        e1, e2 = plane_basis(c.frame.n)
        q = np.stack([c.pts[idx] @ e1, c.pts[idx] @ e2], axis=1)
        perimeter, hull, g2 = hull_perimeter(q)
        if g is not None:
            G = g2[:, :1] * e1 + g2[:, 1:] * e2   # lifted to 3-D in the plane
            gc, gn = point_backprop(g, v, self.edges, c, idx[hull], G)
            plane_backprop(g, self.lm, girth.plane, c.frame, gc, gn)
        return perimeter

    def extent(self, v, girth: Girth, axis, g, name) -> float:
        c, m = self.section(v, girth, name)
        idx = np.where(m)[0]
        a = np.asarray(axis, float)
        x = c.pts[idx] @ a
        # The extremes softened over points within EXTENT_SOFTNESS of them: a
        # symmetric body's front and back have tied points left and right of
        # the midline, where a hard maximum has no gradient.
        wh, hi = _softmax(x)
        wl, lo = _softmax(-x)
        if g is not None:
            G = (wh - wl)[:, None] * a
            gc, gn = point_backprop(g, v, self.edges, c, idx, G)
            plane_backprop(g, self.lm, girth.plane, c.frame, gc, gn)
        return float(hi + lo)

    def path(self, v, path: SurfacePath, g, name) -> float:
        lm = self.lm
        frame = place(v, lm, path.plane)
        n, c0 = frame.n, frame.c
        ends = [point_position(v, lm, p) for p in path.ends]
        # The ends projected onto the plane.
        A, B = (p - ((p - c0) @ n) * n for p in ends)
        ab = B - A
        L = float(np.linalg.norm(ab))
        c = cut(v, self.edges, self.face_edges, frame, self.edge_regions.get(path.region), name)
        rel = c.pts - A
        side = np.asarray(path.side, float)
        w = side - n * (side @ n)
        w = w - ab * (w @ ab) / L ** 2
        ok = rel @ w > 0
        if path.clip == "segment":
            along = rel @ ab / L ** 2
            ok &= (along > 0) & (along < 1)
        elif path.clip == "height":
            y = c.pts[:, 1]
            ok &= (y > min(A[1], B[1])) & (y < max(A[1], B[1]))
        keep = np.where(ok)[0]
        e1, e2 = plane_basis(n)
        P = np.vstack([A, B, c.pts[keep]])
        q = np.stack([P @ e1, P @ e2], axis=1)
        try:
            perimeter, hull, g2 = hull_perimeter(q) if len(keep) else (2 * L, None, None)
        except QhullError:      # degenerate (all on the line): the straight line
            perimeter, hull = 2 * L, None
        if g is not None:
            gA, gB = ab / L, -ab / L        # less the straight line
            gc, gn = np.zeros(3), np.zeros(3)
            if hull is None:
                gA, gB = -gA, -gB
            else:
                G = g2[:, :1] * e1 + g2[:, 1:] * e2
                gA = gA + G[hull == 0].sum(axis=0)
                gB = gB + G[hull == 1].sum(axis=0)
                sec = hull >= 2
                gc, gn = point_backprop(g, v, self.edges, c, keep[hull[sec] - 2], G[sec])
            for p, end, ge in zip(path.ends, ends, (gA, gB)):
                # X' = X - ((X - c) . n) n
                r = end - c0
                add_point_grad(g, lm, p, ge - n * (n @ ge))
                gc = gc + n * (n @ ge)
                gn = gn - (r * (n @ ge) + (r @ n) * ge)
            plane_backprop(g, lm, path.plane, frame, gc, gn)
        return perimeter - L


#: Softness of a section's extremes (metres): within 0.1 mm of the hard maximum.
EXTENT_SOFTNESS = 1e-4


def _softmax(x: np.ndarray) -> tuple[np.ndarray, float]:
    """Weights and value of ``tau log sum exp(x / tau)`` (tau = EXTENT_SOFTNESS)."""
    top = x.max()
    e = np.exp((x - top) / EXTENT_SOFTNESS)
    total = e.sum()
    return e / total, float(top + EXTENT_SOFTNESS * np.log(total))


def scatter_add(g: np.ndarray, index: np.ndarray, values: np.ndarray) -> None:
    """``g[index] += values`` with repeated indices summed (faster than np.add.at)."""
    for k in range(3):
        g[:, k] += np.bincount(index, weights=values[:, k], minlength=len(g))
