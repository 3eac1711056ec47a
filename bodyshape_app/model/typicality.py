"""How far from the average, and how many people are nearer: Mahalanobis distances and chi-square shares.

The one place they are computed: the shape model's typicality (PCA weights,
independent components), the attributes' (their covariance), the
plausibility wall's radius, and the key dimensions' coverage ellipsoids.
Under a Gaussian, the squared Mahalanobis distance is chi-square with as
many degrees of freedom as dimensions.  ``scipy.special``'s ``chdtr`` and
``chdtri`` (cheap to import, unlike ``scipy.stats``).
"""

from __future__ import annotations

import numpy as np
# chdtr(k, x) is scipy.stats.chi2.cdf(x, df=k), bit for bit, and chdtri its
# inverse, without importing all of scipy.stats (over a second at start-up).
from scipy.special import chdtr, chdtri


def mahalanobis(weights: np.ndarray, stdev: np.ndarray) -> float:
    """Distance of weights (k,) from the mean of independent components of stdev (k,), in sds."""
    return float(np.sqrt(np.sum((np.asarray(weights) / stdev) ** 2)))


def chi2_share(d2: float, df: int) -> float:
    """Share (0-1) of a ``df``-dimensional standard normal nearer the mean than squared distance ``d2``."""
    return float(chdtr(df, d2))


def chi2_radius(share: float, df: int) -> float:
    """Mahalanobis radius of the ellipsoid holding ``share`` (0-1) of a ``df``-dimensional
    normal: the square root of the chi-square quantile (the inverse of :func:`chi2_share`)."""
    return float(np.sqrt(chdtri(df, 1.0 - share)))


def distance(d: np.ndarray, cov: np.ndarray) -> float:
    """Mahalanobis length of the offset ``d`` (d,) from a mean, under covariance ``cov`` (d, d)."""
    d = np.asarray(d, float)
    return float(np.sqrt(max(d @ np.linalg.solve(cov, d), 0.0)))


def typicality(weights: np.ndarray, stdev: np.ndarray) -> float:
    """Share (0-1) of the population nearer the mean than weights (k,) of component sds stdev (k,).

    Under the Gaussian shape model the squared Mahalanobis distance is
    chi-square with k degrees of freedom.
    """
    return chi2_share(mahalanobis(weights, stdev) ** 2, len(stdev))


def attribute_moments(attributes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (q,) and precision (q, q) (pseudo-inverse covariance) of attributes (n, q)."""
    A = np.asarray(attributes, np.float64)
    cov = np.atleast_2d(np.cov(A, rowvar=False))
    return A.mean(axis=0), np.linalg.pinv(cov)


def attribute_typicality(values: np.ndarray, mean: np.ndarray, precision: np.ndarray) -> float:
    """Share (0-1) of the population whose attributes (q,) are nearer the mean than ``values``.

    ``mean`` and ``precision`` are :func:`attribute_moments`'; the squared
    Mahalanobis distance is taken as chi-square with q degrees of freedom.
    """
    d = np.asarray(values, np.float64) - mean
    return chi2_share(float(d @ precision @ d), len(d))
