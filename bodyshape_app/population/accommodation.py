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

import math
import re
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import minimize

from ..core.errors import BodyShapeError
from .keydims import KeyPoint, moments
from .normal_box import (GENZ_DIMENSIONS, REPEATS, SURVEY_POINTS, count_inside, factor,
                         genz_share, method_of, normal_points, qmc_share)
from .statistics import Population
from ..core.units import MASS_UNITS, fmt, mass_unit_of, parse_typed, typed_to_si

_LIMIT = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=)\s*([^\s<>=]+)\s*")
#: Statistics re-estimated for the survey's standard error: 200 give it to
#: about 5 % of itself.
SURVEY_DRAWS = 200
#: A mix's weights must sum to 1 within this.
MIX_TOLERANCE = 1e-6
#: Seeds are numpy's: a whole number from 0 up.
MAX_SEED = 2 ** 128


@dataclass(frozen=True)
class Limit:
    """One design limit: ``name <= value`` or ``name >= value`` (SI units).

    Attributes
    ----------
    name : str
    op : str
        ``"<="`` or ``">="``.
    value : float
    """

    name: str
    op: str
    value: float

    @property
    def upper(self) -> bool:
        """Whether the limit is a largest value (``<=``)."""
        return self.op == "<="

    def __str__(self) -> str:
        return f"{self.name} {self.op} {self.value:g}"


class _Variable:
    """A population variable as :func:`bodyshape_app.core.units.check_plausible` reads an
    attribute: its name, SI unit and percentiles (the sexes' widest)."""

    def __init__(self, population: Population, name: str):
        self.name, self.unit = name, population.units[name]
        i = population.index(name)
        self._levels = {q: [population.percentile(s, q)[i] for s in population.sexes]
                        for q in (1, 50, 99)}

    def percentile(self, q) -> float:
        values = self._levels[int(q)]
        return float(min(values) if int(q) < 50 else max(values) if int(q) > 50
                     else np.mean(values))


def parse_limit(text: str, population: Population, length_unit: str = "m",
                mass_unit: str | None = None, option: str = "--units") -> Limit:
    """``"stature<=1.90"`` -> ``Limit("stature", "<=", 1.9)``.

    Parameters
    ----------
    text : str
        ``NAME<=VALUE`` or ``NAME>=VALUE``; lengths in ``length_unit``,
        masses in ``mass_unit``, other variables (age) in their own unit.
    population : Population
        Knows the names and, through their percentiles, what is plausible
        (a length in the wrong unit is refused with a hint).
    length_unit : str
        A key of :data:`bodyshape_app.core.units.LENGTH_UNITS`.
    mass_unit : str, optional
        A key of :data:`bodyshape_app.core.units.MASS_UNITS`: pounds with inches,
        else kilograms, by default (:func:`~bodyshape_app.core.units.mass_unit_of`).
        A value may carry its own unit (``weight<=180lb``, ``stature<=180cm``).
    option : str
        What sets the units, named in a unit slip's hint.

    Raises
    ------
    BodyShapeError
        For text of another form, an unknown name, a value that is not a
        finite positive number, or an implausible one.
    """
    m = _LIMIT.fullmatch(str(text))
    if not m:
        raise BodyShapeError(f"--limit expects NAME<=VALUE or NAME>=VALUE (e.g. "
                             f"stature<=1.90), got {str(text)[:60]!r}")
    name, op, raw = m.groups()
    population.index(name)  # a clear error naming the known variables
    value, unit = parse_typed(raw, f"--limit {name}{op}")
    if not math.isfinite(value) or value <= 0:
        raise BodyShapeError(f"--limit {name}{op}{raw}: the value must be a positive number")
    mass_unit = mass_unit or mass_unit_of(length_unit)
    if mass_unit not in MASS_UNITS:
        raise BodyShapeError(f"unknown mass unit {mass_unit!r}; use one of "
                             f"{', '.join(MASS_UNITS)}")
    var = _Variable(population, name)
    return Limit(name, op, typed_to_si(var, value, unit, length_unit, mass_unit, option))


def check_limits(limits: Sequence[Limit]) -> tuple[Limit, ...]:
    """The limits, refusing none, two of one kind on one dimension, or an empty interval.

    Raises
    ------
    BodyShapeError
    """
    limits = tuple(limits)
    if not limits:
        raise BodyShapeError("give at least one --limit NAME<=VALUE or NAME>=VALUE")
    seen: dict[tuple[str, str], Limit] = {}
    for lim in limits:
        if (lim.name, lim.op) in seen:
            raise BodyShapeError(f"{lim.name} has two limits {lim.op}: "
                                 f"{seen[lim.name, lim.op]} and {lim}; give one")
        seen[lim.name, lim.op] = lim
    for (name, op), lim in seen.items():
        other = seen.get((name, ">="))
        if op == "<=" and other is not None and other.value >= lim.value:
            raise BodyShapeError(f"the limits {other} and {lim} leave no one inside")
    return limits


def parse_limits(texts: Sequence[str], population: Population, length_unit: str = "m",
                 mass_unit: str | None = None, option: str = "--units") -> tuple[Limit, ...]:
    """Every ``--limit`` parsed (:func:`parse_limit`) and checked (:func:`check_limits`)."""
    return check_limits([parse_limit(t, population, length_unit, mass_unit, option)
                         for t in texts or ()])


def box(limits: Sequence[Limit]) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """The limited dimensions, in first-limited order, and their bounds ``(d,)``
    (``-inf`` / ``inf`` where a side is open)."""
    names = tuple(dict.fromkeys(lim.name for lim in limits))
    lo, hi = np.full(len(names), -np.inf), np.full(len(names), np.inf)
    for lim in limits:
        (hi if lim.upper else lo)[names.index(lim.name)] = lim.value
    return names, lo, hi


def parse_mix(text: str | None, sexes: Sequence[str]) -> dict[str, float]:
    """``"male=0.5,female=0.5"`` -> ``{"male": 0.5, "female": 0.5}``.

    None gives equal shares of ``sexes``.  A sex left out has share 0.

    Raises
    ------
    BodyShapeError
        For another form, an unknown or repeated sex, a share that is not a
        number from 0 to 1, or shares that do not sum to 1.
    """
    if text is None:
        return {s: 1.0 / len(sexes) for s in sexes}
    mix: dict[str, float] = {}
    for part in str(text).split(","):
        sex, eq, raw = part.partition("=")
        sex = sex.strip()
        if not eq or not sex:
            raise BodyShapeError(f"--mix expects SEX=SHARE,... (e.g. male=0.5,female=0.5), "
                                 f"got {str(text)[:60]!r}")
        if sex not in sexes:
            raise BodyShapeError(f"--mix: unknown sex {sex!r}; use {', '.join(sexes)}")
        if sex in mix:
            raise BodyShapeError(f"--mix: {sex} is given twice")
        try:
            share = float(raw)
        except ValueError:
            raise BodyShapeError(f"--mix {sex}: not a number: {raw.strip()[:40]!r}") from None
        if not 0.0 <= share <= 1.0:
            raise BodyShapeError(f"--mix {sex}={raw.strip()}: a share is from 0 to 1")
        mix[sex] = share
    total = sum(mix.values())
    if abs(total - 1.0) > MIX_TOLERANCE:
        raise BodyShapeError(f"--mix shares sum to {total:g}, not 1")
    # Within the tolerance, the shares are what was meant: scaled to sum to
    # exactly 1, so the reported ones do (0.5000005 twice read 1.000001).
    return {s: mix.get(s, 0.0) / total for s in sexes}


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


def check_seed(seed) -> int:
    """The seed as an int, refusing anything but a whole number from 0 to 2**128.

    Raises
    ------
    BodyShapeError
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) \
            or not 0 <= int(seed) < MAX_SEED:
        raise BodyShapeError(f"--seed must be a whole number from 0 to 2**128 - 1, "
                             f"got {str(seed)[:40]}")
    return int(seed)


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
