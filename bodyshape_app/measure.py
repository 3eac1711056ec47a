"""Anthropometric measurements of a body in template topology, with Jacobians.

Every measurement is a function of the vertex coordinates alone, so it is
the same on the corpus, on a synthesized body and on a fitted scan:

- heights from the floor (the lowest vertex) to a landmark;
- breadths and lengths as straight distances between landmarks;
- girths as a tape would take them: the perimeter of the convex hull of the
  body's cross-section by a plane through a landmark (the hull bridges the
  hollows a tape does not follow, e.g. between the breasts);
- weight as the closed surface's volume times :data:`~bodyshape_app.vocabulary.BODY_DENSITY`.

Each comes with its exact gradient with respect to the vertices (the cross
section's edges held; the plane moves with its landmark), for the corpus
generator and the exact-measurement solver.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from .errors import BodyShapeError
from .template import Template, load_template
from .vocabulary import BODY_DENSITY, MEASUREMENT_NAMES

# The neck girth plane is perpendicular to the neck, which leans forward:
# its normal is +Y tilted this far towards +Z.
NECK_TILT_DEG = 20.0
# The thigh girth is taken this far below the crotch: at the gluteal furrow,
# where ANSUR II takes it, just below the buttocks.
THIGH_BELOW_CROTCH = 0.01


@dataclass(frozen=True)
class Girth:
    """A tape girth: a plane through landmarks and which section loop to take.

    Attributes
    ----------
    landmarks : tuple of str
        The plane passes through the mean of these landmarks (plus ``offset``).
    normal : (3,) float
        Unit normal of the plane (fixed in the body's frame).
    offset : float
        Shift of the plane along ``normal`` from the landmarks' mean, metres.
    loop : str
        ``"midline"``: the largest loop that crosses x = 0 (the torso, the
        neck); ``"left_leg"``: the largest loop of the left leg's surface
        (template vertices left of the midline and below the hips), so a
        heavy body's touching thighs still give one thigh.
    """

    landmarks: tuple[str, ...]
    normal: tuple[float, float, float]
    offset: float
    loop: str


_UP = (0.0, 1.0, 0.0)
_t = np.radians(NECK_TILT_DEG)
GIRTHS: dict[str, Girth] = {
    "chest_circumference": Girth(("bust_point_left", "bust_point_right"), _UP, 0.0, "midline"),
    "waist_circumference": Girth(("omphalion",), _UP, 0.0, "midline"),
    "hip_circumference": Girth(("buttock_point_left", "buttock_point_right"), _UP, 0.0, "midline"),
    "neck_circumference": Girth(("neck_front",), (0.0, float(np.cos(_t)), float(np.sin(_t))),
                                0.0, "midline"),
    "thigh_circumference": Girth(("crotch",), _UP, -THIGH_BELOW_CROTCH, "left_leg"),
}

# Point-to-point measurements: sums of distances between landmark pairs,
# averaged over the listed alternatives (left and right arm).
DISTANCES: dict[str, tuple[tuple[tuple[str, str], ...], ...]] = {
    "head_breadth": ((("euryon_left", "euryon_right"),),),
    "shoulder_breadth": ((("acromion_left", "acromion_right"),),),
    "hip_breadth": ((("iliocristale_left", "iliocristale_right"),),),
    "arm_length": (
        (("acromion_left", "radiale_left"), ("radiale_left", "stylion_left")),
        (("acromion_right", "radiale_right"), ("radiale_right", "stylion_right")),
    ),
}

# Heights above the floor (the lowest vertex).
HEIGHTS: dict[str, str] = {"stature": "top_of_head", "leg_length": "crotch"}

REQUIRED_LANDMARKS = sorted(
    {lm for g in GIRTHS.values() for lm in g.landmarks}
    | {a for alts in DISTANCES.values() for pairs in alts for pr in pairs for a in pr}
    | set(HEIGHTS.values()))


class Measurer:
    """Measure bodies in one template topology.

    Parameters
    ----------
    template : Template, optional
        The bundled template by default.
    """

    def __init__(self, template: Template | None = None):
        self.template = template or load_template()
        missing = [n for n in REQUIRED_LANDMARKS if n not in self.template.landmarks]
        if missing:
            raise BodyShapeError(f"landmark set lacks {', '.join(missing)}")
        faces = self.template.faces
        self.faces = faces
        # Unique edges and, per face, the indices of its three edges: a
        # plane section is then a set of crossed edges linked by faces.
        self.edges = self.template.edges
        self.face_edges = self.template.face_edges
        self.lm = self.template.landmarks
        self.names = MEASUREMENT_NAMES
        # The left leg's surface: the thigh girth only looks at edges of
        # this region.  The region is a set of vertices of the topology,
        # picked on its reference shape (see _reference_shape), so that every
        # Measurer of one topology has the same definition whatever its
        # template's rest shape (a model's template rests on its mean body).
        tv = _reference_shape(self.template)
        crotch_y = tv[self.lm["crotch"], 1]
        left_leg = (tv[:, 0] > 0.01) & (tv[:, 1] < crotch_y + 0.05)
        self.edge_regions = {"left_leg": left_leg[self.edges].all(axis=1)}

    # ------------------------------------------------------------------
    def __call__(self, vertices: np.ndarray) -> dict[str, float]:
        """All measurements of a body: name -> value (m, kg)."""
        values, _ = self.evaluate(vertices, jacobian=False)
        return dict(zip(self.names, values.tolist()))

    def evaluate(self, vertices: np.ndarray, jacobian: bool = True,
                 names: list[str] | tuple[str, ...] | None = None
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """Measurements and their Jacobian.

        Parameters
        ----------
        vertices : (V, 3) float
        jacobian : bool
            Whether to compute the gradient.
        names : sequence of str, optional
            Only these measurements, in this order (default: all, in the
            order of :data:`~bodyshape_app.vocabulary.MEASUREMENT_NAMES`).

        Returns
        -------
        values : (M,) float64
        jac : (M, V, 3) float64 or None
            d value / d vertex coordinates.
        """
        v = self.template.check_vertices(vertices)
        names = self.names if names is None else tuple(names)
        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise BodyShapeError(f"unknown measurement(s): {', '.join(unknown)}")
        n = len(names)
        values = np.zeros(n)
        jac = np.zeros((n, len(v), 3)) if jacobian else None
        for i, name in enumerate(names):
            g = jac[i] if jacobian else None
            if name in HEIGHTS:
                values[i] = self._height(v, HEIGHTS[name], g)
            elif name in DISTANCES:
                values[i] = self._distance(v, DISTANCES[name], g)
            elif name in GIRTHS:
                values[i] = self._girth(v, GIRTHS[name], g, name)
            elif name == "weight":
                values[i] = self._weight(v, g)
            else:  # pragma: no cover - vocabulary and code out of step
                raise AssertionError(name)
        return values, jac

    def landmark_positions(self, vertices: np.ndarray) -> dict[str, np.ndarray]:
        """Landmark name -> (3,) position on the given body."""
        v = self.template.check_vertices(vertices)
        return {k: v[i].copy() for k, i in self.lm.items()}

    # ------------------------------------------------------------------
    def _height(self, v, landmark, g):
        top = self.lm[landmark]
        low = int(np.argmin(v[:, 1]))
        if g is not None:
            g[top, 1] += 1.0
            g[low, 1] -= 1.0
        return float(v[top, 1] - v[low, 1])

    def _distance(self, v, alternatives, g):
        total = 0.0
        w = 1.0 / len(alternatives)
        for pairs in alternatives:
            for a, b in pairs:
                ia, ib = self.lm[a], self.lm[b]
                d = v[ia] - v[ib]
                L = float(np.linalg.norm(d))
                total += w * L
                if g is not None and L > 0:
                    u = d / L
                    g[ia] += w * u
                    g[ib] -= w * u
        return total

    def _weight(self, v, g):
        f = self.faces
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cross_bc = np.cross(b, c)
        vol = float(np.einsum("ij,ij->", a, cross_bc)) / 6.0
        if g is not None:
            k = BODY_DENSITY / 6.0
            _scatter_add(g, f[:, 0], k * cross_bc)
            _scatter_add(g, f[:, 1], k * np.cross(c, a))
            _scatter_add(g, f[:, 2], k * np.cross(a, b))
        return BODY_DENSITY * vol

    def section(self, v: np.ndarray, girth: Girth, name: str = "girth"):
        """The cross-section loop a girth measures.

        Returns
        -------
        points : (k, 3) float64
            Loop points (one per crossed edge), in no particular order.
        edge_ids : (k,) int
            The crossed edges.
        t : (k,) float
            Position of each point along its edge.
        s : (V,) float
            Signed distances of the vertices to the plane.
        centre : (3,) float
            The plane's anchor point.
        """
        n = np.asarray(girth.normal, float)
        ids = [self.lm[k] for k in girth.landmarks]
        centre = v[ids].mean(axis=0) + girth.offset * n
        s = (v - centre) @ n
        # A vertex exactly on the plane counts as above it, so every crossed
        # edge has endpoints strictly on both sides.
        s = np.where(s == 0.0, 1e-12, s)
        sa, sb = s[self.edges[:, 0]], s[self.edges[:, 1]]
        crossing = (sa > 0) != (sb > 0)
        if girth.loop in self.edge_regions:
            crossing &= self.edge_regions[girth.loop]
        crossed = np.where(crossing)[0]
        if len(crossed) < 3:
            raise BodyShapeError(f"{name}: the measuring plane misses the body")
        local = -np.ones(len(self.edges), dtype=np.int64)
        local[crossed] = np.arange(len(crossed))
        fe = local[self.face_edges]
        hit = fe[(fe >= 0).sum(axis=1) == 2]
        pairs = np.sort(hit, axis=1)[:, 1:]  # the two crossed edges (the -1 sorts first)
        adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                         shape=(len(crossed), len(crossed)))
        ncomp, label = connected_components(adj, directed=False)
        t = sa[crossed] / (sa[crossed] - sb[crossed])
        ea, eb = self.edges[crossed, 0], self.edges[crossed, 1]
        pts = v[ea] + t[:, None] * (v[eb] - v[ea])
        best, best_area = None, -1.0
        for c in range(ncomp):
            m = label == c
            if m.sum() < 3:
                continue
            # Every anchor lies on the midline: its x is the body's midline.
            xs = pts[m, 0] - centre[0]
            if girth.loop == "midline":
                ok = xs.min() < 0.0 < xs.max()
            else:
                ok = xs.mean() > 0.0
            if not ok:
                continue
            q = self._plane_coords(pts[m], n)
            try:
                area = ConvexHull(q).volume
            except QhullError:
                continue
            if area > best_area:
                best, best_area = m, area
        if best is None:
            raise BodyShapeError(f"{name}: no cross-section loop of the expected kind")
        return pts[best], crossed[best], t[best], s, centre

    @staticmethod
    def _plane_basis(n):
        e1 = np.array([1.0, 0.0, 0.0])
        e1 -= n * (e1 @ n)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        return e1, e2

    def _plane_coords(self, p, n):
        e1, e2 = self._plane_basis(n)
        return np.stack([p @ e1, p @ e2], axis=1)

    def _girth(self, v, girth: Girth, g, name):
        n = np.asarray(girth.normal, float)
        pts, eids, t, s, _ = self.section(v, girth, name)
        e1, e2 = self._plane_basis(n)
        q = np.stack([pts @ e1, pts @ e2], axis=1)
        hull = ConvexHull(q).vertices  # counter-clockwise order
        h = q[hull]
        d = np.roll(h, -1, axis=0) - h
        seg = np.linalg.norm(d, axis=1)
        perimeter = float(seg.sum())
        if g is None:
            return perimeter
        u = d / np.maximum(seg, 1e-15)[:, None]
        # d perimeter / d hull point (2D), lifted to 3D in the plane.
        g2 = np.roll(u, 1, axis=0) - u
        G = g2[:, :1] * e1 + g2[:, 1:] * e2  # (h, 3)
        ia, ib = self.edges[eids[hull], 0], self.edges[eids[hull], 1]
        th = t[hull]
        sa, sb = s[ia], s[ib]
        dv = v[ib] - v[ia]
        # P = va + t (vb - va),  t = sa / (sa - sb),  s = n . (v - centre)
        dt_dsa = -sb / (sa - sb) ** 2
        dt_dsb = sa / (sa - sb) ** 2
        Gd = np.einsum("ij,ij->i", G, dv)  # G . (vb - va)
        _scatter_add(g, ia, (1 - th)[:, None] * G + (Gd * dt_dsa)[:, None] * n)
        _scatter_add(g, ib, th[:, None] * G + (Gd * dt_dsb)[:, None] * n)
        # The anchor moves with its landmarks: ds/dcentre = -n for both ends.
        dc = -(Gd * (dt_dsa + dt_dsb)).sum() * n
        for k in girth.landmarks:
            g[self.lm[k]] += dc / len(girth.landmarks)
        return perimeter


def _reference_shape(template: Template) -> np.ndarray:
    """The shape a topology's regions are picked on, (V, 3) float64.

    The bundled template's own rest shape for the bundled topology (the
    one the corpus was measured with), whichever body a template of that
    topology rests on; a template of another topology uses its rest shape.
    The regions' borders run close to the inner thighs, so picking them on
    another body (a model's mean) would move a few edges in or out and the
    thigh girth by millimetres.
    """
    bundled = load_template()
    if (template is bundled or (template.faces.shape == bundled.faces.shape
                                and np.array_equal(template.faces, bundled.faces)
                                and template.landmarks == bundled.landmarks)):
        return bundled.vertices
    return template.vertices


def _scatter_add(g: np.ndarray, index: np.ndarray, values: np.ndarray) -> None:
    """``g[index] += values`` with repeated indices summed (faster than np.add.at)."""
    for c in range(3):
        g[:, c] += np.bincount(index, weights=values[:, c], minlength=len(g))


@lru_cache(maxsize=1)
def default_measurer() -> Measurer:
    """A :class:`Measurer` on the bundled template (cached)."""
    return Measurer()


def measure(vertices: np.ndarray, measurer: Measurer | None = None) -> dict[str, float]:
    """Every measurement of a body in template topology, name -> value (SI units)."""
    return (measurer or default_measurer())(vertices)
