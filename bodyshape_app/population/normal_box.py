"""The probability of a box under a multivariate normal: closed form, Genz's algorithm or plain quasi-Monte Carlo.

:mod:`bodyshape_app.population.accommodation` asks for the share of a population (a
multivariate normal) inside design limits (a box, open on some sides).  One
dimension has a closed form; two and three, up to :data:`GENZ_DIMENSIONS`,
Genz's algorithm (``scipy.stats.multivariate_normal.cdf``), whose error target
of 1e-5 is met ever more slowly as dimensions are added (10 limits took 16 s,
40 band limits 239 s); beyond, plain randomised quasi-Monte Carlo: scrambled Sobol
points (``scipy.stats.qmc``) mapped through the normal's square root, the
share the fraction of them inside, a fixed amount of work whatever the
dimension, its standard error the spread of independent scrambles.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr, ndtri

#: Seeded repeats of the quasi-Monte Carlo integration (three or more
#: dimensions): their spread is its standard error.
REPEATS = 8
#: Up to this many limited dimensions Genz's algorithm integrates the share
#: (as it always did: the same figures); beyond, plain quasi-Monte Carlo.
#: Genz's time with the 200 survey draws, one sex: 4 dimensions 1.9 s, 6
#: 4.6 s; both sexes from the command line: 10 limits 16 s, 16 limits 66 s,
#: 40 band limits 239 s, 59 over 240 s (benchmarks/bench_accommodate.py).
GENZ_DIMENSIONS = 3
#: Scrambled Sobol points per repeat of the plain quasi-Monte Carlo share
#: (a power of two, for the points' balance): with :data:`REPEATS` of them
#: its standard error is at most sqrt(0.25 / 2**19) = 7e-4, in practice less.
QMC_POINTS = 2 ** 16
#: Points shared by every survey draw (common random numbers: the draws'
#: shares then differ by the people whom the changed statistics move across
#: a limit, not by sampling noise).
SURVEY_POINTS = 2 ** 13
#: Points transformed at once: bounds the memory to a few MB at 59 dimensions.
CHUNK = 2 ** 13


def genz_share(mu: np.ndarray, cov: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               rng: np.random.Generator, repeats: int = REPEATS,
               abseps: float = 1e-5) -> tuple[float, float]:
    """Normal probability of the box ``[lo, hi]`` ``(d,)`` and its integration error
    (SE; 0 for a single run): closed form in one dimension, Genz's algorithm above."""
    if len(mu) == 1:
        sd = math.sqrt(cov[0, 0])
        return float(ndtr((hi[0] - mu[0]) / sd) - ndtr((lo[0] - mu[0]) / sd)), 0.0
    # Deferred on purpose: scipy.stats costs ~0.9 s to import; only
    # multi-dimensional shares need it.
    from scipy.stats import multivariate_normal

    values = [float(multivariate_normal.cdf(hi, mu, cov, lower_limit=lo, abseps=abseps,
                                            rng=np.random.default_rng(rng.integers(2**63))))
              for _ in range(repeats)]
    se = float(np.std(values, ddof=1) / math.sqrt(repeats)) if repeats > 1 else 0.0
    return float(np.mean(values)), se


def factor(cov: np.ndarray) -> np.ndarray:
    """A square root ``L`` ``(d, d)`` of ``cov`` (``L L^T = cov``): its Cholesky factor,
    or, for a matrix rounding has left a little short of positive definite, the
    symmetric root of its clipped eigen-decomposition."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
        return vec * np.sqrt(np.clip(lam, 0.0, None))


def normal_points(d: int, n: int, rng: np.random.Generator):
    """Scrambled Sobol points of a ``d``-dimensional standard normal, ``CHUNK`` rows
    ``(CHUNK, d)`` at a time, ``n`` in all (a multiple of ``CHUNK``)."""
    from scipy.stats import qmc  # deferred: see genz_share

    sampler = qmc.Sobol(d, scramble=True, rng=np.random.default_rng(rng.integers(2**63)))
    tiny = np.finfo(float).eps
    for _ in range(max(n // CHUNK, 1)):
        # A scrambled point is never 0 or 1 in practice; the clip keeps the
        # normal's quantile finite if one were.
        yield ndtri(np.clip(sampler.random(CHUNK), tiny, 1.0 - tiny))


def count_inside(z: np.ndarray, mu: np.ndarray, root: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray) -> int:
    """How many of the standard normal points ``z`` ``(n, d)``, mapped to
    ``mu + root z``, lie in the box ``[lo, hi]`` ``(d,)``."""
    x = z @ root.T + mu
    return int(np.count_nonzero(np.all((x >= lo) & (x <= hi), axis=1)))


def qmc_share(mu: np.ndarray, cov: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              rng: np.random.Generator, repeats: int = REPEATS, points: int = QMC_POINTS,
              tick=None) -> tuple[float, float]:
    """The box's probability by plain randomised quasi-Monte Carlo: the mean share
    inside of ``repeats`` independent scrambles of ``points`` Sobol points, and its
    standard error (their spread over sqrt(repeats)).  ``tick()`` after each."""
    root, values = factor(cov), []
    for _ in range(repeats):
        count = sum(count_inside(z, mu, root, lo, hi)
                    for z in normal_points(len(mu), points, rng))
        values.append(count / (max(points // CHUNK, 1) * CHUNK))
        if tick:
            tick()
    se = float(np.std(values, ddof=1) / math.sqrt(repeats)) if repeats > 1 else 0.0
    return float(np.mean(values)), se


def method_of(n_dims: int) -> str:
    """How a share of ``n_dims`` limited dimensions is integrated, in words."""
    if n_dims == 1:
        return "normal CDF (closed form)"
    if n_dims == 2:
        return "Genz's bivariate normal CDF (scipy.stats.multivariate_normal.cdf)"
    if n_dims <= GENZ_DIMENSIONS:
        return (f"Genz's quasi-Monte Carlo (scipy.stats.multivariate_normal.cdf), "
                f"{REPEATS} seeded repeats")
    return (f"plain quasi-Monte Carlo over the normal (scrambled Sobol, scipy.stats.qmc), "
            f"{REPEATS} seeded scrambles of {QMC_POINTS} points")
