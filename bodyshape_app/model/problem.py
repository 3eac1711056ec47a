"""One exact solve, frozen: what is asked, how it is measured, the wall around it.

:func:`bodyshape_app.model.solver.solve_exact` builds a :class:`Problem`
once, and its steps (:func:`~bodyshape_app.model.solver.meet`, the path's
stop, :func:`~bodyshape_app.model.closest.refine`) are functions of it and
of the body they start from.  Bodies are PCA weights in standard-deviation
units, ``z = w / stdev``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .wall import Wall


class Trial(NamedTuple):
    """A body and what it measures.

    Attributes
    ----------
    vertices : (V, 3) float64
    values : (m,) float64
        The problem's measurements, in :attr:`Problem.names` order.
    jacobian : (m, k) float64 or None
        d values / d z, when asked for.
    """

    vertices: np.ndarray
    values: np.ndarray
    jacobian: np.ndarray | None


@dataclass(frozen=True, eq=False)
class Problem:
    """What one solve asks (read-only once made).

    Attributes
    ----------
    model : ShapeModel
    measurer : Measurer or FineMeasurer
        Measures the mesh the user is given.
    names : tuple of str
        The measurements asked for, in the model's order.
    targets : (m,) float64
    held : (m,) bool
        Hard constraints among them.
    tol : (m,) float64
        Residual scales (the vocabulary's exact tolerances).
    met : (m,) float64
        What counts as met (1 mm, 0.1 kg).
    start, origin : (k,) float64
        ``z`` of the linear answer and of the body the change starts from.
    offset : (V, 3) float64 or None
        An individual's detail outside the model, added before measuring.
    r_inv : (k, k) float64
        Inverse of the follow factor: the metric in which steps are shortest.
    comps : (3V, k) float64
        d vertices / d z.
    wall : Wall
    max_iterations : int
        Gauss-Newton iterations per point of the path.
    """

    model: object
    measurer: object
    names: tuple
    targets: np.ndarray
    held: np.ndarray
    tol: np.ndarray
    met: np.ndarray
    start: np.ndarray
    origin: np.ndarray
    offset: np.ndarray | None
    r_inv: np.ndarray
    comps: np.ndarray
    wall: Wall
    max_iterations: int

    @property
    def sigma(self) -> np.ndarray:
        """(k,) the components' standard deviations."""
        return self.model.stdev

    def evaluate(self, z: np.ndarray, jacobian: bool) -> Trial:
        """The body at ``z``: its vertices, measured values and (optionally) Jacobian."""
        v = self.model.vertices(z * self.sigma)
        if self.offset is not None:
            v = v + self.offset
        vals, jac = self.measurer.evaluate(v, jacobian=jacobian, names=list(self.names))
        J = jac.reshape(len(self.names), -1) @ self.comps if jacobian else None
        return Trial(v, vals, J)

    def beyond(self, z: np.ndarray) -> float:
        """How far ``z`` lies beyond the wall (<= 0 inside)."""
        return self.wall.beyond(z)
