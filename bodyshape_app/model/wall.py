"""The plausibility wall: how far from a reference body a result may lie.

Three limits, all in standard-deviation units of the PCA weights ``z``
measured from a *reference* (the population's average, or the individual
being edited): the population's 99.9 % ellipsoid (chi-square radius), no
component past :data:`COMPONENT_LIMIT`, and no measured attribute, as the
inverse regression predicts it from the shape, past :data:`ATTRIBUTE_LIMIT`
of the people's standard deviations.  The wall is widened to include the
origin of an edit, so a body already outside it can still be edited.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .typicality import chi2_radius

WALL_QUANTILE = 0.999
# ... and no single component beyond this many standard deviations: the
# chi-square ball alone would allow 8 SD along one axis (a 2.3 m man).
COMPONENT_LIMIT = 4.0
# ... and no measured attribute, as the shape predicts it, beyond this many
# of the people's standard deviations from the reference's: with many
# measurements in the model, weight is spread over many components, and
# the ball and the box alone admitted a 250 kg man.
ATTRIBUTE_LIMIT = 4.0


@lru_cache(maxsize=8)
def wall_radius(n_components: int) -> float:
    """Mahalanobis radius of the population's 99.9 % ellipsoid (chi-square)."""
    return chi2_radius(WALL_QUANTILE, n_components)


def attribute_slab(model, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wall's slabs: (P (p, k), L (p,)) with ``|P (z - reference)| <= L``.

    ``P`` is each measured attribute's change, in the people's standard
    deviations, per standard deviation of each component; ``L`` is
    :data:`ATTRIBUTE_LIMIT`, widened to include the origin (``origin`` is
    its offset from the reference, in standard deviations).
    """
    idx = [i for i, a in enumerate(model.attributes) if a.measured]
    if not idx:
        return np.zeros((0, model.n_components)), np.zeros(0)
    sd = np.maximum(np.std(model.train_attributes[:, idx], axis=0), 1e-12)
    P = model.attribute_slopes[idx] / sd[:, None]
    return P, np.maximum(ATTRIBUTE_LIMIT, np.abs(P @ origin))


@dataclass(frozen=True)
class Wall:
    """The wall about ``centre`` (``z`` of the reference), widened to include an origin.

    Attributes
    ----------
    centre : (k,) float64
    radius : float
        Of the ball, in standard deviations.
    limit : (k,) float64
        Per component.
    slab : tuple of (p, k) and (p,) float64
        :func:`attribute_slab`.
    """

    centre: np.ndarray
    radius: float
    limit: np.ndarray
    slab: tuple[np.ndarray, np.ndarray]

    @classmethod
    def around(cls, model, origin: np.ndarray, centre: np.ndarray) -> "Wall":
        """The model's wall about ``centre``, widened to include ``origin`` (both ``z``)."""
        radius = max(wall_radius(model.n_components), float(np.linalg.norm(origin - centre)))
        limit = np.maximum(COMPONENT_LIMIT, np.abs(origin - centre))
        return cls(centre, radius, limit, attribute_slab(model, origin - centre))

    def beyond(self, z: np.ndarray) -> float:
        """How far ``z`` lies beyond the wall (<= 0 inside), in shares of its size."""
        d = z - self.centre
        P, L = self.slab
        return max(np.linalg.norm(d) / self.radius, float(np.max(np.abs(d) / self.limit)),
                   float(np.max(np.abs(P @ d) / L, initial=0.0))) - 1.0
