"""The model's linear statistics as pure functions: M = W A+, its inverse, Gaussian conditionals, line fits.

The paper's regression maps attributes ``a = [x_1 ... x_q 1]`` to shape
weights ``w = M a`` with ``M = W A+`` over the training bodies; it can be
taken on any subset of the attributes.  Its body is the average shape of
the people with the requested values, whose girths are smaller than theirs
on average; :func:`average_gap` and :func:`gap_step` give the shift that
makes the body measure what those people measure (the trend of the
measurements nobody asked for, in measurement space).  The rest are the small pieces of
statistics the model, the explorer and the population statistics share: the
conditional of a multivariate normal, a least-squares line, Mahalanobis
distances and the chi-square share of the population nearer the mean.

:class:`~bodyshape_app.model.shape_model.ShapeModel` is a thin class over these (it
caches what they return); nothing here knows about model files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Smallest column scale when standardising attributes: a constant column
#: (sex in a one-sex subset) must not divide by zero.
_MIN_SCALE = 1e-12
#: Shape directions that move the measurements less than this share of the
#: strongest are left out of :func:`gap_step`: the least-squares compromise
#: must not push far along directions nothing measures, where the average
#: body's Jacobian no longer holds.
GAP_RCOND = 1e-3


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


def residual_cov(weights: np.ndarray, attributes: np.ndarray, given) -> np.ndarray:
    """Covariance of the shapes of people who share the ``given`` attributes.

    Parameters
    ----------
    weights : (n, k) float
        The training bodies' weights (in standard deviations, ``w / stdev``).
    attributes : (n, p) float
    given : sequence of int
        The given attributes' columns.

    Returns
    -------
    (k, k) float64
        ``S_zz - S_zg S_gg^+ S_gz``: what the linear regression on the given
        attributes leaves of the shapes' covariance.
    """
    Z = np.asarray(weights, np.float64)
    Z = Z - Z.mean(axis=0)
    s_zz = Z.T @ Z / max(len(Z) - 1, 1)
    g = list(given)
    if not g:
        return s_zz
    G = np.asarray(attributes, np.float64)[:, g]
    G = G - G.mean(axis=0)
    s_zg, s_gg = Z.T @ G / max(len(Z) - 1, 1), G.T @ G / max(len(Z) - 1, 1)
    return s_zz - s_zg @ np.linalg.pinv(s_gg) @ s_zg.T


def average_gap(gap_at_mean: np.ndarray, cond_cov: np.ndarray, full_cov: np.ndarray,
                curvature: np.ndarray | None = None) -> np.ndarray:
    """How much less the regression's body measures than the people it stands for.

    The regression's body is the average shape of the people who share the
    given values, and a girth of an average of shapes is smaller than the
    average of their girths (the waist also moves with the navel): by
    ``1/2 tr(H S)`` to second order, ``H`` a measurement's curvature in the
    shape and ``S`` the people's remaining shape covariance.  The gap of the
    average body (nothing given) is known exactly from the training people;
    it shrinks as the given values pin the shape, by the share
    ``tr(H S_given) / tr(H S_all)`` (the share of shape variance left,
    ``tr(S_given) / tr(S_all)``, where there is no curvature or the share is
    not between 0 and 1).

    Parameters
    ----------
    gap_at_mean : (m,) float
        The training people's mean measurements minus the average body's.
    cond_cov, full_cov : (k, k) float
        :func:`residual_cov` given the attributes and given none.
    curvature : (m, k, k) float, optional
        Each measurement's Hessian in the shape weights (standard deviations).

    Returns
    -------
    (m,) float64
    """
    iso = float(np.trace(cond_cov) / np.trace(full_cov)) if np.trace(full_cov) > 0 else 0.0
    share = np.full(len(gap_at_mean), iso)
    if curvature is not None:
        left = np.einsum("jab,ab->j", curvature, cond_cov)
        whole = np.einsum("jab,ab->j", curvature, full_cov)
        ok = np.abs(whole) > 1e-12
        rho = np.where(ok, left / np.where(ok, whole, 1.0), iso)
        share = np.where((rho >= 0.0) & (rho <= 1.0), rho, iso)
    return np.asarray(gap_at_mean, np.float64) * share


def gap_step(jacobian: np.ndarray, gap: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The smallest change of shape (k,), in standard deviations, that adds ``gap`` (m,).

    ``jacobian`` (m, k) is the measurements' derivative in the weights
    (standard deviations) and ``scale`` (m,) their spreads over the people
    (so a kilogram counts beside a millimetre as the population varies in
    each); with more measurements than components the change is the
    least-squares compromise, in the directions that move the (scaled)
    measurements at least :data:`GAP_RCOND` as much as the strongest.
    """
    J = np.asarray(jacobian, np.float64) / scale[:, None]
    g = np.asarray(gap, np.float64) / scale
    return np.linalg.lstsq(J, g, rcond=GAP_RCOND)[0]


def follow_factor(slopes: np.ndarray, cov: np.ndarray, given, follow) -> np.ndarray:
    """Factor of the metric in which the exact solver's steps are shortest.

    Among the bodies that meet some measurements, the nearest to the linear
    answer is, in plain standard deviations of shape, one that may move a
    measurement nobody asked for far from what people with the requested
    values measure (with many measurements in the model, a cheap way to
    shed a girth is to grow taller).  The metric also counts how far each
    followed measurement moves, in its spread among the people who share
    the given values: ``M = I + G^T G``, ``G = D^-1 slopes[follow]``,
    ``D`` their conditional standard deviations.

    Parameters
    ----------
    slopes : (p, k) float
        Each attribute's change per standard deviation of each component
        (the inverse regression's coefficients times the stdevs).
    cov : (p, p) float
        The attributes' covariance.
    given, follow : sequence of int
        The requested attributes; the attributes that follow the trend.

    Returns
    -------
    (k, k) float64
        Upper-triangular ``R`` with ``R^T R = M``.
    """
    k = slopes.shape[1]
    follow = list(follow)
    if not follow:
        return np.eye(k)
    g = list(given)
    S = np.asarray(cov, np.float64)
    var = np.diag(S)[follow].copy()
    if g:
        s_fg = S[np.ix_(follow, g)]
        var -= np.einsum("ij,ji->i", s_fg @ np.linalg.pinv(S[np.ix_(g, g)]), s_fg.T)
    # A followed attribute the given ones nearly pin (a tiny spread) must
    # not freeze the shape: at least a tenth of its own spread.
    sd = np.sqrt(np.maximum(var, 0.01 * np.diag(S)[follow]))
    G = np.asarray(slopes, np.float64)[follow] / np.maximum(sd, 1e-12)[:, None]
    return np.linalg.cholesky(np.eye(k) + G.T @ G).T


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
