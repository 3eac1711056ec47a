"""Anthropometric measurements of a body in template topology, with Jacobians.

Every measurement is a function of the vertex coordinates alone, so it is
the same on the corpus, on a synthesized body and on a fitted scan:

- heights from the floor (the lowest vertex) to a landmark;
- breadths and lengths as straight distances between landmarks;
- girths as a tape would take them: the perimeter of the convex hull of the
  body's cross-section by a plane through landmarks (the hull bridges the
  hollows a tape does not follow, e.g. between the breasts);
- breadths and depths of a cross-section (its extent along x or z);
- surface lengths as a tape laid in a plane from one landmark to another
  (sleeve outseam, waist back length, crotch lengths);
- weight as the closed surface's volume times :data:`~bodyshape_app.core.vocabulary.BODY_DENSITY`.

Each comes with its exact gradient with respect to the vertices (the cross
section's edges held; the plane moves with its landmarks), for the corpus
generator and the exact-measurement solver.  What each measurement is made
of is the table :mod:`bodyshape_app.measurement.table`; the plane sections are
:mod:`bodyshape_app.measurement.sections`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..core.errors import BodyShapeError
from .table import (DISTANCE_AXES, DISTANCES, EXTENTS, GIRTHS, HEIGHTS, PATHS,
                            REGION_RULES, THIGH_BELOW_CROTCH, NECK_TILT_DEG, Girth, as_point,
                            landmarks_needed, path_pieces)
from .sections import SectionMeasures, add_point_grad, point_position, scatter_add
from ..mesh.template import Template, load_template
from ..core.vocabulary import BODY_DENSITY, ESSENTIAL_NAMES, MEASUREMENT_NAMES

__all__ = ["Measurer", "measure", "default_measurer", "GIRTHS", "HEIGHTS", "DISTANCES",
           "EXTENTS", "PATHS", "REQUIRED_LANDMARKS", "Girth", "NECK_TILT_DEG",
           "THIGH_BELOW_CROTCH"]

#: Landmark -> the measurements that need it.
_NEEDS = {name: landmarks_needed(name) for name in MEASUREMENT_NAMES}

#: The landmarks every measurement together needs.
REQUIRED_LANDMARKS = sorted(set().union(*_NEEDS.values()))


class Measurer:
    """Measure bodies in one template topology.

    Parameters
    ----------
    template : Template, optional
        The bundled template by default.  A template of the bundled topology
        whose landmark set is older (a model file written before the
        standing set) borrows the missing landmarks from the bundled one; a
        template of another topology measures what its landmarks allow (the
        twelve essentials at least).

    Attributes
    ----------
    names : tuple of str
        The measurements this measurer can take, in vocabulary order.
    """

    def __init__(self, template: Template | None = None):
        self.template = template or load_template()
        lm = dict(self.template.landmarks)
        bundled = load_template()
        if _same_topology(self.template, bundled):
            lm = {**bundled.landmarks, **lm}
        missing = sorted({n for e in ESSENTIAL_NAMES for n in _NEEDS[e]} - set(lm))
        if missing:
            raise BodyShapeError(f"landmark set lacks {', '.join(missing)}")
        self.lm = lm
        self.names = tuple(n for n in MEASUREMENT_NAMES if _NEEDS[n] <= set(lm))
        self.faces = self.template.faces
        # Unique edges and, per face, the indices of its three edges: a
        # plane section is then a set of crossed edges linked by faces.
        self.edges = self.template.edges
        self.face_edges = self.template.face_edges
        # The regions some sections look at (one leg, one arm, the trunk):
        # sets of vertices of the topology, picked on its reference shape
        # (see _reference_shape), so that every Measurer of one topology has
        # the same definition whatever its template's rest shape (a model's
        # template rests on its mean body).
        tv = _reference_shape(self.template)
        pos = {k: tv[i] for k, i in lm.items()}
        masks = {}
        for region, rule in REGION_RULES.items():
            try:
                masks[region] = rule(tv, pos)
            except KeyError:     # a landmark this topology lacks
                continue
        self.set_regions(masks)

    def set_regions(self, masks: dict[str, np.ndarray]) -> None:
        """Use these regions: name -> (V,) bool vertex mask (a finer topology's,
        lifted from its base's, keeps the base's borders)."""
        self.vertex_regions = dict(masks)
        self.edge_regions = {r: m[self.edges].all(axis=1) for r, m in masks.items()}
        self._sections = SectionMeasures(self.edges, self.face_edges, self.lm, self.edge_regions)

    # ------------------------------------------------------------------
    def __call__(self, vertices: np.ndarray, names=None) -> dict[str, float]:
        """Measurements of a body: name -> value (m, kg); all of them by default."""
        names = self.names if names is None else tuple(names)
        values, _ = self.evaluate(vertices, jacobian=False, names=names)
        return dict(zip(names, values.tolist()))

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
            Only these measurements, in this order (default: all of
            :attr:`names`, in the order of
            :data:`~bodyshape_app.core.vocabulary.MEASUREMENT_NAMES`).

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
        sec = self._sections
        for i, name in enumerate(names):
            g = jac[i] if jacobian else None
            if name in HEIGHTS:
                values[i] = self._height(v, HEIGHTS[name], g)
            elif name in DISTANCES:
                values[i] = self._distance(v, DISTANCES[name], DISTANCE_AXES.get(name), g)
            elif name in GIRTHS:
                values[i] = sec.girth(v, GIRTHS[name], g, name)
            elif name in EXTENTS:
                values[i] = sec.extent(v, EXTENTS[name].girth, EXTENTS[name].axis, g, name)
            elif name in PATHS:
                values[i] = sum(sec.path(v, p, g, name) for p in path_pieces(name))
            elif name == "weight":
                values[i] = self._weight(v, g)
            else:  # pragma: no cover - vocabulary and code out of step
                raise AssertionError(name)
        return values, jac

    def landmark_positions(self, vertices: np.ndarray) -> dict[str, np.ndarray]:
        """Landmark name -> (3,) position on the given body."""
        v = self.template.check_vertices(vertices)
        return {k: v[i].copy() for k, i in self.lm.items()}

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
        c, m = self._sections.section(np.asarray(v, float), girth, name)
        return c.pts[m], c.eids[m], c.t[m], c.s, c.frame.c

    # ------------------------------------------------------------------
    def _height(self, v, spec, g):
        point = as_point(spec)
        low = int(np.argmin(v[:, 1]))
        if g is not None:
            add_point_grad(g, self.lm, point, np.array([0.0, 1.0, 0.0]))
            g[low, 1] -= 1.0
        return float(point_position(v, self.lm, point)[1] - v[low, 1])

    def _distance(self, v, alternatives, axes, g):
        total = 0.0
        w = 1.0 / len(alternatives)
        mask = np.zeros(3)
        mask[list(axes or (0, 1, 2))] = 1.0
        for pairs in alternatives:
            for a, b in pairs:
                pa, pb = as_point(a), as_point(b)
                d = (point_position(v, self.lm, pa) - point_position(v, self.lm, pb))
                if axes is not None:
                    d = d * mask
                L = float(np.linalg.norm(d))
                total += w * L
                if g is not None and L > 0:
                    u = d / L
                    add_point_grad(g, self.lm, pa, w * u)
                    add_point_grad(g, self.lm, pb, -w * u)
        return total

    def _weight(self, v, g):
        f = self.faces
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cross_bc = np.cross(b, c)
        vol = float(np.einsum("ij,ij->", a, cross_bc)) / 6.0
        if g is not None:
            k = BODY_DENSITY / 6.0
            scatter_add(g, f[:, 0], k * cross_bc)
            scatter_add(g, f[:, 1], k * np.cross(c, a))
            scatter_add(g, f[:, 2], k * np.cross(a, b))
        return BODY_DENSITY * vol


def _same_topology(a: Template, b: Template) -> bool:
    return a is b or (a.faces.shape == b.faces.shape and np.array_equal(a.faces, b.faces))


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
    if _same_topology(template, bundled):
        return bundled.vertices
    return template.vertices


@lru_cache(maxsize=1)
def default_measurer() -> Measurer:
    """A :class:`Measurer` on the bundled template (cached)."""
    return Measurer()


def measure(vertices: np.ndarray, measurer: Measurer | None = None,
            names=None) -> dict[str, float]:
    """Measurements of a body in template topology, name -> value (SI units);
    every one the measurer can take by default."""
    return (measurer or default_measurer())(vertices, names)
