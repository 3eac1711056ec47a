"""The model's linear statistics as pure functions: M = W A+, its inverse, Gaussian conditionals.

The paper's regression maps attributes ``a = [x_1 ... x_q 1]`` to shape
weights ``w = M a`` with ``M = W A+`` over the training bodies; it can be
taken on any subset of the attributes.  The trend of the measurements nobody
asked for is taken in measurement space instead (:func:`conditional_map`,
:func:`trend_weights`): they take their conditional expectation given the
requested ones, and the body is the full regression's for the whole vector,
asked through a calibration (:func:`calibration_step`) that makes the
synthesized body measure what it was asked for.  The rest are the small pieces of
statistics the model, the explorer and the population statistics share: the
conditional of a multivariate normal, a least-squares line, Mahalanobis
distances and the chi-square share of the population nearer the mean.

:class:`~bodyshape_app.model.ShapeModel` is a thin class over these (it
caches what they return); nothing here knows about model files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
# chdtr(k, x) is scipy.stats.chi2.cdf(x, df=k), bit for bit, without
# importing all of scipy.stats (over a second at start-up).
from scipy.special import chdtr

#: Smallest column scale when standardising attributes: a constant column
#: (sex in a one-sex subset) must not divide by zero.
_MIN_SCALE = 1e-12


def regression_matrix(weights: np.ndarray, attributes: np.ndarray) -> np.ndarray:
    """The paper's ``M = W A+``: shape weights as a linear function of attributes.

    Parameters
    ----------
    weights : (n, k) float
        The training bodies' PCA weights W.
    attributes : (n, q) float
        Their values of the ``q`` attributes regressed on (``q`` may be 0:
        then ``M`` is the mean weight vector).

    Returns
    -------
    (k, q + 1) float64
        ``M`` with ``w = M @ [x_1 ... x_q 1]``: the least-squares solution,
        computed on standardised columns so that it is well conditioned
        whatever the units (kilograms next to metres).
    """
    W = np.asarray(weights, np.float64)
    X = np.asarray(attributes, np.float64)
    A = np.column_stack([X, np.ones(len(W))])
    scale = np.ones(A.shape[1])
    if X.shape[1]:
        scale[:-1] = np.maximum(X.std(axis=0), _MIN_SCALE)
    coef, *_ = np.linalg.lstsq(A / scale, W, rcond=None)
    return (coef / scale[:, None]).T


def inverse_regression(weights: np.ndarray, attributes: np.ndarray) -> np.ndarray:
    """The inverse regression ``A ~ W``: attributes as a linear function of the shape.

    Parameters
    ----------
    weights : (n, k) float
    attributes : (n, p) float

    Returns
    -------
    (k + 1, p) float64
        ``C`` with predicted attributes ``[w_1 ... w_k 1] @ C`` (see
        :func:`predict_attributes`).
    """
    W = np.asarray(weights, np.float64)
    Wa = np.column_stack([W, np.ones(len(W))])
    coef, *_ = np.linalg.lstsq(Wa, np.asarray(attributes, np.float64), rcond=None)
    return coef


def predict_attributes(coef: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Attributes (p,) of the body of weights (k,) under :func:`inverse_regression`'s ``coef``."""
    return np.append(np.asarray(weights, float), 1.0) @ coef


def conditional_map(mean: np.ndarray, cov: np.ndarray, given) -> np.ndarray:
    """The linear conditional expectation of every attribute given some, as a matrix.

    Parameters
    ----------
    mean : (p,) float
    cov : (p, p) float
        The attributes' mean and covariance (the training people's).
    given : sequence of int
        The q given attributes' indices, in the order their values come.

    Returns
    -------
    (p, q + 1) float64
        ``T`` with ``E[a | a_given = x] = T @ [x_1 ... x_q 1]`` (the
        Gaussian conditional, i.e. the least-squares regression of each
        attribute on the given ones over the training people); the given
        rows reproduce their values exactly.
    """
    mu = np.asarray(mean, np.float64)
    cov = np.asarray(cov, np.float64)
    b = np.asarray(list(given), dtype=int)
    T = np.zeros((len(mu), len(b) + 1))
    T[:, -1] = mu
    if len(b) == 0:
        return T
    s_bb, s_pb = cov[np.ix_(b, b)], cov[:, b]
    try:
        gain = np.linalg.solve(s_bb, s_pb.T).T
    except np.linalg.LinAlgError:  # a singular given block: least squares
        gain = s_pb @ np.linalg.pinv(s_bb)
    gain[b] = np.eye(len(b))
    T[:, :-1] = gain
    T[:, -1] = mu - gain @ mu[b]
    return T


#: The attribute a calibration also varies with: a combined model's sex (its
#: two groups' shortfalls differ in how they grow, not only in level).
CALIBRATION_BY = "sex"


def calibration_rows(names) -> int:
    """Rows of the calibration of a model with these attributes (p + 2, doubled with sex)."""
    return (len(names) + 2) * (2 if CALIBRATION_BY in names else 1)


@dataclass(frozen=True)
class CalibrationBasis:
    """What a calibration is a linear function of (see :meth:`features`).

    Attributes
    ----------
    mean : (p,) float
    precision : (p, p) float
        :func:`attribute_moments` of the training people.
    by : int or None
        Index of :data:`CALIBRATION_BY` among the attributes, if there.
    """

    mean: np.ndarray
    precision: np.ndarray
    by: int | None = None

    @classmethod
    def of(cls, attributes: np.ndarray, names) -> "CalibrationBasis":
        """The basis of a model's training attributes (n, p) named ``names``."""
        mean, precision = attribute_moments(attributes)
        names = list(names)
        return cls(mean, precision, names.index(CALIBRATION_BY) if CALIBRATION_BY in names
                   else None)

    def features(self, attributes: np.ndarray) -> np.ndarray:
        """``[a 1 d^2]`` of attribute vectors (p,) or (n, p), times ``[1 a_by]``.

        ``d^2 = (a - mean)' precision (a - mean)`` is the squared Mahalanobis
        distance from the training mean: the shortfall of the regression's
        body is, to first order, an even function of how far from the
        average the vector lies (it is largest at the average, an average
        of shapes), so its leading curved term is quadratic.

        Returns
        -------
        (..., rows) float64
            :func:`calibration_rows` columns.
        """
        A = np.asarray(attributes, np.float64)
        d = A - self.mean
        d2 = np.einsum("...i,ij,...j->...", d, self.precision, d)
        F = np.concatenate([A, np.ones(A.shape[:-1] + (1,)), d2[..., None]], axis=-1)
        if self.by is None:
            return F
        return np.concatenate([F, F * A[..., self.by:self.by + 1]], axis=-1)

    def identity(self) -> np.ndarray:
        """The calibration (rows, p) that asks the regression for what is wanted."""
        p = len(self.mean)
        C = np.zeros(((p + 2) * (1 if self.by is None else 2), p))
        C[:p] = np.eye(p)
        return C


def trend_weights(full: np.ndarray, calibration: np.ndarray, conditional: np.ndarray,
                  values: np.ndarray, basis: CalibrationBasis) -> np.ndarray:
    """Weights of the body that measures the given values and the others' trend.

    The given values ``x`` (q,) stand for the whole attribute vector
    ``a = T [x 1]`` (their conditional expectation); the calibration turns
    it into what to ask the full regression for, ``u = features(a) C``
    (:meth:`CalibrationBasis.features`), so that the body measures ``a``
    rather than the smaller girths of an average of shapes; the body is
    ``w = M [u 1]``.

    Parameters
    ----------
    full : (k, p + 1) float
        :func:`regression_matrix` on every attribute.
    calibration : (rows, p) float
        ``C`` (:meth:`CalibrationBasis.identity` when there is none).
    conditional : (p, q + 1) float
        :func:`conditional_map` of the given attributes.
    values : (q,) float
        ``x``.
    basis : CalibrationBasis

    Returns
    -------
    (k,) float64
        With the identity calibration, the regression on the given
        attributes alone (the paper's Fig. 3a) up to rounding: the full
        regression at the conditional mean is the regression on the given ones.
    """
    a = np.asarray(conditional, np.float64) @ np.append(np.asarray(values, np.float64), 1.0)
    u = basis.features(a) @ np.asarray(calibration, np.float64)
    return np.asarray(full, np.float64) @ np.append(u, 1.0)


def calibration_step(attributes: np.ndarray, measured: np.ndarray, calibration: np.ndarray,
                     basis: CalibrationBasis) -> np.ndarray:
    """One fixed-point step of the calibration: ask for more where the body fell short.

    Parameters
    ----------
    attributes : (n, p) float
        The attribute vectors ``a_i`` the bodies were made for.
    measured : (n, p) float
        What the bodies made for them under ``calibration`` measure; NaN
        where nothing is measured (demographic columns, a body that could
        not be measured): those columns keep their calibration, those rows
        are left out.
    calibration : (rows, p) float
        ``C``, with ``u = features(a) C`` asked of the full regression.
    basis : CalibrationBasis

    Returns
    -------
    (rows, p) float64
        ``C + R`` where ``R`` is the least-squares fit of the shortfall
        ``a_i - measured_i`` on ``features(a_i)``: the step of a fixed-point
        iteration that converges because a unit asked for moves the
        regression's body by about a unit.
    """
    A = np.asarray(attributes, np.float64)
    m = np.asarray(measured, np.float64)
    C = np.array(calibration, np.float64)
    cols = np.flatnonzero(np.isfinite(m).any(axis=0))
    rows = np.isfinite(m[:, cols]).all(axis=1) if len(cols) else np.zeros(len(A), bool)
    if not len(cols) or not rows.any():
        return C
    F = basis.features(A[rows])
    # Standardised columns, as in regression_matrix (kilograms beside metres);
    # a constant column (the intercept, sex times it in a one-sex subset)
    # keeps its scale.
    sd = F.std(axis=0)
    scale = np.where(sd > _MIN_SCALE, sd, 1.0)
    R, *_ = np.linalg.lstsq(F / scale, A[rows][:, cols] - m[rows][:, cols], rcond=None)
    C[:, cols] += R / scale[:, None]
    return C


def gaussian_conditional(mean: np.ndarray, cov: np.ndarray, given: dict[int, float]
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The normal distribution N(mean, cov) conditioned on some coordinates.

    Parameters
    ----------
    mean : (p,) float
    cov : (p, p) float
    given : dict of int to float
        Index -> known value.

    Returns
    -------
    mean : (p,) float64
        ``mu_a + S_ab S_bb^-1 (x_b - mu_b)`` for the free coordinates ``a``;
        the given ones hold their values.
    cov : (p, p) float64
        ``S_aa - S_ab S_bb^-1 S_ba``, zero in the given rows and columns.
    """
    mu = np.asarray(mean, np.float64)
    cov = np.asarray(cov, np.float64)
    p = len(mu)
    b = np.array(sorted(given), dtype=int)
    if len(b) == 0:
        return mu.copy(), cov.copy()
    a = np.array([i for i in range(p) if i not in given], dtype=int)
    xb = np.array([given[i] for i in b], dtype=np.float64)
    s_bb, s_ab = cov[np.ix_(b, b)], cov[np.ix_(a, b)]
    try:
        gain = np.linalg.solve(s_bb, s_ab.T).T
    except np.linalg.LinAlgError:  # a singular given block: least squares
        gain = s_ab @ np.linalg.pinv(s_bb)
    out_mean = np.empty(p)
    out_mean[b] = xb
    out_mean[a] = mu[a] + gain @ (xb - mu[b])
    out_cov = np.zeros((p, p))
    cond = cov[np.ix_(a, a)] - gain @ s_ab.T
    out_cov[np.ix_(a, a)] = 0.5 * (cond + cond.T)
    return out_mean, out_cov


@dataclass(frozen=True)
class Fit:
    """A least-squares line ``y = slope * x + intercept``, its R^2 and its number of points."""

    slope: float
    intercept: float
    r2: float
    n: int = 0

    def __call__(self, x):
        return self.slope * np.asarray(x) + self.intercept


def line_fit(x: np.ndarray, y: np.ndarray) -> Fit:
    """Least-squares line through the points (x, y), with its R^2.

    Parameters
    ----------
    x, y : (n,) float

    Returns
    -------
    Fit
        ``r2`` is ``1 - SS_res / SS_tot``; it is NaN when ``y`` is constant
        (``SS_tot = 0``): there is no variance to explain, so the share
        explained is undefined, however exact the (flat) line is.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    ss_res = float(resid @ resid)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
    return Fit(float(slope), float(intercept), r2, int(len(x)))


def mahalanobis(weights: np.ndarray, stdev: np.ndarray) -> float:
    """Distance of weights (k,) from the mean of independent components of stdev (k,), in sds."""
    return float(np.sqrt(np.sum((np.asarray(weights) / stdev) ** 2)))


def chi2_share(d2: float, df: int) -> float:
    """Share (0-1) of a ``df``-dimensional standard normal nearer the mean than squared distance ``d2``."""
    return float(chdtr(df, d2))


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
