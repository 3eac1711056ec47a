"""Accommodation: the share of a population inside design limits, and the manikins on those limits.

A design accommodates a person when each of their key dimensions is within
its limits (``stature <= 1.90``, ``hip_breadth <= 0.42``, ``>=`` alike).  The
share is computed on the shipped population statistics (each sex's
multivariate normal of the survey's means and covariances, as the corpus
was drawn from; not the survey's people, whose weights are skewed a little
to the right): in closed form for one dimension, with Genz's algorithm
(``scipy.stats.multivariate_normal.cdf``) for two and three, and beyond
:data:`GENZ_DIMENSIONS` by plain randomised quasi-Monte Carlo: scrambled
Sobol points (``scipy.stats.qmc``) mapped through the normal's Cholesky
factor, the share the fraction inside the box.  Genz's work grows steeply
with the dimensions (its error target of 1e-5 is met ever more slowly: 10
limits took 16 s, 40 band limits 239 s); the plain estimate costs a fixed number of
points (:data:`QMC_POINTS`, :data:`REPEATS` scrambles) whatever the
dimension, and its error, stated with it, is that of any share of so many
draws (a few 1e-4: well below the survey's).  Two standard errors come with
the share: the *integration*'s (zero in closed form and for Genz's
bivariate method; the spread of seeded repeats, Genz's or the scrambles,
otherwise) and the *survey*'s (the spread of the share over statistics
re-estimated from samples of the survey's size: a parametric bootstrap,
seeded), which is what the statistics can tell.

The *manikins nearest each limit* are, for each limit, the most likely
point (highest density) on its face of the accommodated box: its dimension
at the limit, the other limited dimensions where the density peaks within
their limits; :mod:`bodyshape_app.population.family` sets every other variable to its
conditional expectation given those.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import minimize

from .keydims import KeyPoint, moments
from .normal_box import (GENZ_DIMENSIONS, REPEATS, SURVEY_POINTS, count_inside, factor,
                         genz_share, method_of, normal_points, qmc_share)
from .statistics import Population
from ..core.units import fmt
from .limits import Limit, box, check_limits, check_seed, parse_mix

#: Statistics re-estimated for the survey's standard error: 200 give it to
#: about 5 % of itself.
SURVEY_DRAWS = 200


@dataclass(frozen=True)
class Share:
    """The share of one sex (or of a mix) inside all limits.

    Attributes
    ----------
    who : str
        ``"female"``, ``"male"`` or ``"mixed"``.
    share : float
        0-1.
    se : float
        Standard error of the integration (0: closed form or deterministic).
    survey_se : float
        Standard error from the survey's size (parametric bootstrap).
    method : str
        How the share was integrated.
    n : int
        Subjects behind the statistics (the sum, for a mix).
    """

    who: str
    share: float
    se: float
    survey_se: float
    method: str
    n: int


def work_of(n_dims: int, survey_draws: int = SURVEY_DRAWS) -> int:
    """The steps :func:`share_inside` reports to its ``progress`` for ``n_dims``."""
    return (REPEATS if n_dims > GENZ_DIMENSIONS else 1) + survey_draws


def share_inside(population: Population, sex: str, limits: Sequence[Limit],
                 seed: int = 0, survey_draws: int = SURVEY_DRAWS, progress=None) -> Share:
    """The share of ``sex`` inside every limit, with both standard errors.

    Parameters
    ----------
    population : Population
    sex : str
    limits : sequence of Limit
        Checked by :func:`check_limits`.
    seed : int
        Seeds the integration's repeats and the survey bootstrap: the same
        seed gives the same figures (:func:`check_seed`).
    survey_draws : int
        Re-estimated statistics behind the survey's standard error (0: none).
    progress : callable, optional
        Called with no argument after each of :func:`work_of`'s steps.

    Raises
    ------
    BodyShapeError
        For bad limits or a bad seed.
    """
    names, lo, hi = box(check_limits(limits))
    mu, cov = moments(population, sex, names)
    rng = np.random.default_rng(check_seed(seed))
    tick = progress or (lambda: None)
    d = len(names)
    genz = d <= GENZ_DIMENSIONS
    if genz:
        share, se = genz_share(mu, cov, lo, hi, rng)
        tick()
    else:
        share, se = qmc_share(mu, cov, lo, hi, rng, tick=tick)
    n = population.n(sex)
    draws = []
    if survey_draws:
        from scipy.stats import wishart  # deferred: see normal_box.genz_share

        means = rng.multivariate_normal(mu, cov / n, size=survey_draws)
        covs = wishart(df=n - 1, scale=cov / (n - 1)).rvs(survey_draws, random_state=rng)
        covs = np.asarray(covs).reshape(survey_draws, d, d)
        if genz:
            # One coarser integration each: its error (1e-4) is far below the
            # survey's (1e-3 and more).
            for m, c in zip(means, covs):
                draws.append(genz_share(m, c, lo, hi, rng, repeats=1, abseps=1e-4)[0])
                tick()
        else:
            z = np.concatenate(list(normal_points(d, SURVEY_POINTS, rng)))
            for m, c in zip(means, covs):
                draws.append(count_inside(z, m, factor(c), lo, hi) / len(z))
                tick()
    survey_se = float(np.std(draws, ddof=1)) if len(draws) > 1 else 0.0
    return Share(sex, share, se, survey_se, method_of(d), n)


def accommodation(population: Population, sexes: Sequence[str], limits: Sequence[Limit],
                  mix: Mapping[str, float] | None = None, seed: int = 0,
                  survey_draws: int = SURVEY_DRAWS, progress=None) -> list[Share]:
    """The share of each sex inside the limits and, for several, of their mix.

    Parameters
    ----------
    sexes : sequence of str
    mix : mapping of str to float, optional
        Each sex's share of the users (summing to 1); equal by default.
    seed : int
        A whole number from 0 (:func:`check_seed`); sex ``i`` uses ``seed + i``.
    progress : callable, optional
        ``progress(done, total)`` after each step of the work (repeats and
        survey draws, every sex's).

    Returns
    -------
    list of Share
        One per sex, then ``"mixed"`` (``sum w_s p_s``, its errors
        ``sqrt(sum w_s^2 se_s^2)``: the sexes' statistics are independent)
        when there are several sexes.
    """
    limits = check_limits(limits)
    seed = check_seed(seed)
    total = len(sexes) * work_of(len(box(limits)[0]), survey_draws)
    done = 0

    def tick():
        nonlocal done
        done += 1
        if progress:
            progress(done, total)

    shares = [share_inside(population, s, limits, seed + i, survey_draws, tick)
              for i, s in enumerate(sexes)]
    if len(shares) < 2:
        return shares
    w = parse_mix(None, sexes) if mix is None else dict(mix)
    ws = np.array([w.get(s.who, 0.0) for s in shares])
    mixed = Share("mixed", float(ws @ [s.share for s in shares]),
                  float(np.sqrt(ws ** 2 @ [s.se ** 2 for s in shares])),
                  float(np.sqrt(ws ** 2 @ [s.survey_se ** 2 for s in shares])),
                  shares[0].method, sum(s.n for s in shares))
    return shares + [mixed]


def limit_id(limit: Limit) -> str:
    """A manikin's name for its limit: ``stature_max`` for ``stature <= ...``."""
    return f"{limit.name}_{'max' if limit.upper else 'min'}"


def boundary_points(population: Population, sex: str, limits: Sequence[Limit],
                    system: str = "metric") -> list[KeyPoint]:
    """The most likely point of ``sex`` on each limit's face of the accommodated box.

    For the limit on dimension ``i``: ``x_i`` at the limit and the other
    limited dimensions at the mode of the normal given ``x_i`` within their
    own limits (the conditional expectation when that lies inside them;
    else the constrained maximum of the density, a small bounded quadratic
    programme).

    Parameters
    ----------
    system : str
        Unit system of each point's role (``"stature <= 175.0 cm"``; inches
        and pounds for ``"imperial"``): the units its table shows.

    Returns
    -------
    list of KeyPoint
        One per limit, in the limits' order, in every limited dimension.
    """
    names, lo, hi = box(check_limits(limits))
    mu, cov = moments(population, sex, names)
    prec = np.linalg.inv(cov)
    out = []
    for lim in limits:
        i = names.index(lim.name)
        free = [j for j in range(len(names)) if j != i]
        x = mu.copy()
        x[i] = lim.value
        if free:
            # The conditional expectation given x_i ...
            x[free] = mu[free] + cov[free, i] / cov[i, i] * (lim.value - mu[i])
            if np.any(x[free] < lo[free]) or np.any(x[free] > hi[free]):
                x[free] = _constrained_mode(mu, prec, i, lim.value, free, lo, hi, x[free])
        role = f"{lim.name} {lim.op} {fmt(lim.value, population.units[lim.name], system)}"
        out.append(KeyPoint(f"{sex}_{limit_id(lim)}", sex, role,
                            dict(zip(names, x.tolist()))))
    return out


def _constrained_mode(mu, prec, i, value, free, lo, hi, start):
    """... or, outside the other limits, the density's maximum within them:
    minimise the squared Mahalanobis distance over the free coordinates, bounded."""
    def f(y):
        x = mu.copy()
        x[i], x[free] = value, y
        d = x - mu
        g = 2.0 * prec @ d
        return float(d @ prec @ d), g[free]

    bounds = [(None if not np.isfinite(lo[j]) else lo[j],
               None if not np.isfinite(hi[j]) else hi[j]) for j in free]
    res = minimize(f, np.clip(start, lo[free], hi[free]), jac=True, method="L-BFGS-B",
                   bounds=bounds, options={"ftol": 1e-15, "gtol": 1e-12})
    return res.x
