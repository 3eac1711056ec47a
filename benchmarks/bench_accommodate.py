"""Accommodation time and share by the current method beside Genz's algorithm (the old one) on the same limits.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_accommodate.py [--cases 3,10,16,band:20,59]
        [--old-max 10] [--sex female]

A case ``K`` puts ``K`` upper limits (each at the men's 95th percentile) on
the population's first ``K`` variables; ``band:K`` puts both a lower (the
women's 5th percentile) and an upper limit on each of the first ``K`` (``2K``
limits).  For each, one sex's share, its integration and survey standard
errors and the wall time of :func:`bodyshape_app.population.accommodation.share_inside`
(with its 200 survey draws), then the same by the old method, Genz's
algorithm in every dimension (``scipy.stats.multivariate_normal.cdf`` at
1e-5, 8 repeats, and one at 1e-4 per survey draw), only for cases of at most
``--old-max`` dimensions: beyond, it took minutes (from the command line,
both sexes: 16 limits 66 s, 40 band limits 239 s, 59 still running at 240 s).
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from bodyshape_app.population.accommodation import SURVEY_DRAWS, share_inside
from bodyshape_app.population.limits import box, parse_limits
from bodyshape_app.population.keydims import moments
from bodyshape_app.population.normal_box import REPEATS, genz_share
from bodyshape_app.population.statistics import load_population


def case_limits(population, case: str) -> list[str]:
    """The ``--limit`` texts of a case (see the module)."""
    band = case.startswith("band:")
    k = int(case[5:] if band else case)
    hi, lo = population.percentile("male", 95), population.percentile("female", 5)
    out = []
    for i, name in enumerate(population.variables[:k]):
        if band:
            out.append(f"{name}>={lo[i]:.6g}")
        out.append(f"{name}<={hi[i]:.6g}")
    return out


def old_share(population, sex, limits, seed=0, survey_draws=SURVEY_DRAWS):
    """The share as it was computed before: Genz's algorithm in every dimension."""
    from scipy.stats import wishart

    names, lo, hi = box(limits)
    mu, cov = moments(population, sex, names)
    rng = np.random.default_rng(seed)
    share, se = genz_share(mu, cov, lo, hi, rng, repeats=REPEATS)
    n, d = population.n(sex), len(names)
    means = rng.multivariate_normal(mu, cov / n, size=survey_draws)
    covs = np.asarray(wishart(df=n - 1, scale=cov / (n - 1)).rvs(survey_draws, random_state=rng))
    draws = [genz_share(m, c, lo, hi, rng, repeats=1, abseps=1e-4)[0]
             for m, c in zip(means, covs.reshape(survey_draws, d, d))]
    return share, se, float(np.std(draws, ddof=1))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default="3,10,16,band:20,59")
    ap.add_argument("--old-max", type=int, default=10,
                    help="run the old method for cases of at most this many dimensions")
    ap.add_argument("--sex", default="female")
    args = ap.parse_args()
    population = load_population()
    share_inside(population, args.sex, parse_limits(["stature<=1.8"], population))  # imports
    print(f"{platform.processor() or platform.machine()}, one sex ({args.sex}), "
          f"{SURVEY_DRAWS} survey draws")
    print(f"{'case':>8} {'limits':>6} {'dims':>4}  {'method':<7} {'share %':>8} "
          f"{'SE int %':>9} {'SE survey %':>11} {'time s':>7}")
    for case in args.cases.split(","):
        limits = parse_limits(case_limits(population, case), population)
        d = len(box(limits)[0])
        t = time.perf_counter()
        s = share_inside(population, args.sex, limits)
        new_t = time.perf_counter() - t
        rows = [("new", s.share, s.se, s.survey_se, new_t)]
        if d <= args.old_max:
            t = time.perf_counter()
            rows.append(("old", *old_share(population, args.sex, limits),
                         time.perf_counter() - t))
        for method, p, se, sse, secs in rows:
            print(f"{case:>8} {len(limits):>6} {d:>4}  {method:<7} {100 * p:8.3f} "
                  f"{100 * se:9.4f} {100 * sse:11.3f} {secs:7.2f}")
        if len(rows) == 2:
            gap = rows[0][1] - rows[1][1]
            print(f"{'':>8} new - old = {100 * gap:+.4f} % "
                  f"({gap / max(math.hypot(rows[0][2], rows[1][2]), 1e-12):+.1f} SE)")


if __name__ == "__main__":
    main()
