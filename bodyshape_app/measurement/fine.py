"""Measurements of the fine (Loop-subdivided) mesh, as functions of the base vertices.

Loop subdivision approximates: it moves every base vertex towards its
neighbours, so the fine surface lies inside the base one (a 175.0 cm, 80.0
kg base body is 174.88 cm and 79.37 kg once subdivided). What a user is
given at fine resolution is the fine mesh, so that is what is measured:
:class:`FineMeasurer` takes base vertices (the solver's unknowns), measures
their subdivision with the same definitions (the landmarks are base
vertices, which keep their indices in the fine mesh) and carries the
Jacobian back through the subdivision (``J_base = J_fine S``). The exact
solver given this measurer meets the requests on the fine surface.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .measurer import Measurer, default_measurer
from ..mesh.subdivision import fine_operator
from ..mesh.template import Template, load_template


class FineMeasurer:
    """Measure the fine mesh of base bodies of one topology.

    Parameters
    ----------
    base : Measurer, optional
        The base topology's measurer (its template and landmarks); the
        bundled one by default.

    Attributes
    ----------
    names : tuple of str
        The measurements it takes (those of the base measurer).
    fine : Measurer
        The measurer of the fine topology itself (fine vertices in).
    """

    def __init__(self, base: Measurer | None = None):
        base = base or default_measurer()
        self.base = base
        self.operator = fine_operator(base.template)
        bundled = load_template()
        # The sections' regions are picked on the topology's reference shape
        # (measure._reference_shape): for the bundled topology, its own rest
        # shape, here subdivided.
        rest = bundled.vertices if base.template.faces.shape == bundled.faces.shape and \
            np.array_equal(base.template.faces, bundled.faces) else base.template.vertices
        template = Template(self.operator.apply(rest), np.asarray(self.operator.faces),
                            dict(base.lm))
        self.fine = Measurer(template)
        # The regions some sections look at, as the base draws them: a fine
        # vertex is in a region if it is a base vertex in it, or sits on an
        # edge of two (its row of S gives 3/8 + 3/8 to the edge's ends, 1/8
        # each to the two opposite vertices). Picked anew on the fine shape,
        # the neck's border moved and its base girth read 44 mm more.
        n = self.operator.n_base
        odd = self.operator.matrix[n:]
        self.fine.set_regions({
            r: np.concatenate([m, np.asarray(odd @ m.astype(np.float64)) > 0.75 - 1e-9])
            for r, m in base.vertex_regions.items()})
        self.names = tuple(n for n in base.names if n in self.fine.names)
        self.template = base.template

    def __call__(self, vertices: np.ndarray, names=None) -> dict[str, float]:
        """Measurements of the subdivision of base ``vertices``: name -> value (m, kg)."""
        names = self.names if names is None else tuple(names)
        values, _ = self.evaluate(vertices, jacobian=False, names=names)
        return dict(zip(names, values.tolist()))

    def evaluate(self, vertices: np.ndarray, jacobian: bool = True, names=None
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """Measurements of the fine mesh and their Jacobian with respect to the base.

        Parameters
        ----------
        vertices : (V, 3) float
            Base vertices.
        jacobian : bool
        names : sequence of str, optional

        Returns
        -------
        values : (M,) float64
        jac : (M, V, 3) float64 or None
            d value / d base vertex coordinates.
        """
        names = self.names if names is None else tuple(names)
        fine = self.operator.apply(vertices)
        values, jac = self.fine.evaluate(fine, jacobian=jacobian, names=names)
        if not jacobian:
            return values, None
        m, nf, _ = jac.shape
        # (M, Vf, 3) -> (Vf, 3M): one sparse product for every measurement.
        stacked = jac.transpose(1, 0, 2).reshape(nf, 3 * m)
        base = np.asarray(self.operator.matrix.T @ stacked)            # (V, 3M)
        return values, np.ascontiguousarray(
            base.reshape(-1, m, 3).transpose(1, 0, 2))


@lru_cache(maxsize=4)
def _cached(base: Measurer) -> FineMeasurer:
    return FineMeasurer(base)


def fine_measurer(base: Measurer | None = None) -> FineMeasurer:
    """The (cached) :class:`FineMeasurer` of ``base`` (the bundled measurer by default)."""
    return _cached(base or default_measurer())
