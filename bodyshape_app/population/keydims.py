"""Key dimensions of a population: their normal statistics, coverage ellipsoids and the points on them.

The families of boundary manikins (:mod:`bodyshape_app.population.family`) and the
accommodation figures (:mod:`bodyshape_app.population.accommodation`) both work on a few
*key dimensions* (stature and weight, say) of one sex of the shipped
population statistics (:class:`bodyshape_app.population.statistics.Population`),
modelled as the multivariate normal of their mean and covariance.

The coverage region of share ``c`` is the ellipsoid
``(x - mu)^T S^-1 (x - mu) <= r^2`` with ``r^2`` the chi-square quantile of
``c`` for ``d`` dimensions; under the normal it holds exactly the share
``c`` of the population.  Its *principal axes* are taken on standardised
dimensions (the eigenvectors of the correlation matrix, as in Bertilsson et
al.'s boundary manikins), so that they do not depend on the units: a
principal component of metres and kilograms would otherwise be mostly
kilograms.  Every function is pure and Qt-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
# ndtr is the normal CDF without importing all of scipy.stats (over a second
# at start-up).
from scipy.special import ndtr

from ..core.errors import BodyShapeError
from ..model.typicality import chi2_radius, distance
from .statistics import Population

#: The two ways of placing a family on the ellipsoid (see :func:`family_points`).
METHODS = ("axes", "ellipse")
#: Points around a two-dimensional ellipse (``--points``): three make a
#: triangle, beyond a dozen neighbours differ by less than the survey can tell.
MIN_POINTS, MAX_POINTS = 3, 12


@dataclass(frozen=True)
class KeyPoint:
    """Where one manikin stands in the key dimensions.

    Attributes
    ----------
    id : str
        A safe file name, unique in its family (``female_pc1_plus``).
    sex : str
        Whose statistics the point is taken in (``"male"``, ``"female"``).
    role : str
        What the point is, for people (``"centre"``, ``"pc1+"``, ``"45 deg"``,
        ``"stature <= 1.9"``).
    values : dict of str to float
        Key dimension -> value (SI units).
    """

    id: str
    sex: str
    role: str
    values: dict


def check_names(population: Population, names: Sequence[str]) -> tuple[str, ...]:
    """The key dimensions, checked: known to ``population``, each once, at least one.

    Raises
    ------
    BodyShapeError
        For an empty list, a repeated name or one the population lacks.
    """
    names = tuple(str(n).strip() for n in names)
    if not names or not all(names):
        raise BodyShapeError("give the key dimensions, e.g. --dims stature,weight")
    for n in names:
        population.index(n)  # a clear error naming the known variables
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise BodyShapeError(f"key dimension {repeated[0]} is given twice")
    return names


def moments(population: Population, sex: str, names: Sequence[str]
            ) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(d,)`` and covariance ``(d, d)`` of the dimensions ``names`` of ``sex``."""
    idx = [population.index(n) for n in names]
    return population.mean(sex)[idx], population.cov(sex)[np.ix_(idx, idx)]


def mahalanobis(population: Population, sex: str, values: Mapping[str, float]) -> float:
    """Mahalanobis distance of ``values`` (name -> SI value) from the mean of ``sex``.

    Taken in the dimensions named in ``values`` alone (the key dimensions):
    1 is one standard deviation along any direction of their ellipsoid.
    """
    names = list(values)
    mu, cov = moments(population, sex, names)
    return distance(np.array([values[n] for n in names], float) - mu, cov)


def percentile(population: Population, sex: str, name: str, value: float) -> float:
    """Percentile (0-100) of ``value`` for dimension ``name`` of ``sex``, under its normal."""
    i = population.index(name)
    sd = float(population.std(sex)[i])
    if not sd > 0:
        return float("nan")
    return 100.0 * float(ndtr((value - population.mean(sex)[i]) / sd))


def coverage_radius(coverage: float, n_dims: int) -> float:
    """Mahalanobis radius of the ellipsoid holding the share ``coverage`` of a normal.

    ``sqrt`` of the chi-square quantile of ``coverage`` for ``n_dims``
    degrees of freedom (1.645 for 90 % in one dimension, 2.146 in two).

    Raises
    ------
    BodyShapeError
        If ``coverage`` is not strictly between 0 and 1.
    """
    try:
        c = float(coverage)
    except (TypeError, ValueError):
        raise BodyShapeError(f"coverage {coverage!r} is not a number") from None
    if not 0.0 < c < 1.0:
        raise BodyShapeError(f"coverage must lie strictly between 0 and 1 (0.90 for 90 %), "
                             f"got {coverage!r}")
    return chi2_radius(c, n_dims)


@dataclass(frozen=True)
class Ellipsoid:
    """The coverage ellipsoid of some key dimensions for one sex.

    Attributes
    ----------
    sex : str
    names : tuple of str
        The ``d`` key dimensions.
    mean : (d,) float
    cov : (d, d) float
    coverage : float
        Share of the population inside (0-1).
    radius : float
        Its Mahalanobis radius (:func:`coverage_radius`).
    variances : (d,) float
        Eigenvalues of the correlation matrix, largest first.
    directions : (d, d) float
        Their unit eigenvectors as columns, in standardised units, each
        signed so that its first clearly non-zero entry is positive
        (``pc1+`` of stature and weight is the tall, heavy end).
    """

    sex: str
    names: tuple
    mean: np.ndarray
    cov: np.ndarray
    coverage: float
    radius: float
    variances: np.ndarray
    directions: np.ndarray

    @property
    def std(self) -> np.ndarray:
        """Standard deviations ``(d,)`` of the key dimensions."""
        return np.sqrt(np.diag(self.cov))

    @property
    def semi_axes(self) -> np.ndarray:
        """The semi-axes in SI units ``(d, d)``: column ``j`` runs from the centre to ``pc{j+1}+``."""
        return (self.std[:, None] * self.directions) * (self.radius * np.sqrt(self.variances))

    def at(self, u: np.ndarray) -> np.ndarray:
        """The point ``(d,)`` at principal coordinates ``u`` ``(d,)`` (1: on the surface)."""
        return self.mean + self.semi_axes @ np.asarray(u, float)

    def mahalanobis(self, x: np.ndarray) -> float:
        """Mahalanobis distance of ``x`` ``(d,)`` from the centre (``radius``: on the surface)."""
        d = np.asarray(x, float) - self.mean
        return float(np.sqrt(max(d @ np.linalg.solve(self.cov, d), 0.0)))


def coverage_ellipsoid(population: Population, sex: str, names: Sequence[str],
                       coverage: float) -> Ellipsoid:
    """The ellipsoid of ``names`` holding the share ``coverage`` of ``sex`` (see the module)."""
    names = check_names(population, names)
    radius = coverage_radius(coverage, len(names))
    mu, cov = moments(population, sex, names)
    sd = np.sqrt(np.diag(cov))
    lam, vec = np.linalg.eigh(cov / np.outer(sd, sd))
    order = np.argsort(lam)[::-1]
    lam, vec = np.clip(lam[order], 0.0, None), vec[:, order]
    for j in range(vec.shape[1]):
        first = np.flatnonzero(np.abs(vec[:, j]) > 1e-6)[0]
        vec[:, j] *= np.sign(vec[first, j])
    return Ellipsoid(sex, names, mu, cov, float(coverage), radius, lam, vec)


def axes_points(ell: Ellipsoid) -> list[KeyPoint]:
    """The centre and both ends of each principal axis: ``2 d + 1`` points."""
    d = len(ell.names)
    out = [KeyPoint(f"{ell.sex}_centre", ell.sex, "centre", dict(zip(ell.names, ell.mean.tolist())))]
    for j in range(d):
        for sign, word in ((1.0, "plus"), (-1.0, "minus")):
            u = np.zeros(d)
            u[j] = sign
            out.append(KeyPoint(f"{ell.sex}_pc{j + 1}_{word}", ell.sex,
                                f"pc{j + 1}{'+' if sign > 0 else '-'}",
                                dict(zip(ell.names, ell.at(u).tolist()))))
    return out


def check_ellipse(n_dims: int, n: int) -> None:
    """Refuse an ellipse family of other than two key dimensions or a bad point count.

    Raises
    ------
    BodyShapeError
        Unless ``n_dims`` is 2 and ``n`` a whole number from
        :data:`MIN_POINTS` to :data:`MAX_POINTS`.
    """
    if n_dims != 2:
        raise BodyShapeError(f"--method ellipse places points around a two-dimensional "
                             f"ellipse; {n_dims} key dimensions were given "
                             "(use --method axes)")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) \
            or not MIN_POINTS <= n <= MAX_POINTS:
        raise BodyShapeError(f"--points must be a whole number from {MIN_POINTS} to "
                             f"{MAX_POINTS}, got {n!r}")


def ellipse_points(ell: Ellipsoid, n: int) -> list[KeyPoint]:
    """``n`` points evenly spaced around a two-dimensional coverage ellipse.

    Even in angle in principal coordinates, where the ellipse is a circle
    (so each sector between neighbours holds an equal share of the
    population), starting at ``pc1+`` and turning towards ``pc2+``.

    Raises
    ------
    BodyShapeError
        See :func:`check_ellipse`.
    """
    check_ellipse(len(ell.names), n)
    out = []
    for k in range(int(n)):
        theta = 2.0 * np.pi * k / n
        x = ell.at([np.cos(theta), np.sin(theta)])
        out.append(KeyPoint(f"{ell.sex}_e{k + 1:02d}", ell.sex,
                            f"{np.degrees(theta):.0f} deg", dict(zip(ell.names, x.tolist()))))
    return out


def family_points(population: Population, sexes: Sequence[str], names: Sequence[str],
                  coverage: float, method: str = "axes", n_points: int = 8
                  ) -> tuple[list[Ellipsoid], list[KeyPoint]]:
    """The coverage ellipsoid of each sex and the family's points on it.

    Parameters
    ----------
    population : Population
    sexes : sequence of str
        Each sex gets its own ellipsoid and points (``("female", "male")``
        for a mixed family: each sex covered at ``coverage``, so any mixture
        of them at least as well).
    names : sequence of str
        The key dimensions.
    coverage : float
        Share of each sex inside its ellipsoid, strictly between 0 and 1.
    method : {"axes", "ellipse"}
        :func:`axes_points` or :func:`ellipse_points`.
    n_points : int
        Points per ellipse for ``"ellipse"``.

    Returns
    -------
    ellipsoids : list of Ellipsoid
        One per sex.
    points : list of KeyPoint
        Sex by sex.
    """
    if method not in METHODS:
        raise BodyShapeError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    names = check_names(population, names)
    coverage_radius(coverage, len(names))  # refused before any sex is looked at
    if method == "ellipse":
        check_ellipse(len(names), n_points)
    ellipsoids, points = [], []
    for sex in sexes:
        ell = coverage_ellipsoid(population, sex, names, coverage)
        ellipsoids.append(ell)
        points += axes_points(ell) if method == "axes" else ellipse_points(ell, n_points)
    return ellipsoids, points
