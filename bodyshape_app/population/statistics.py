"""The shipped population statistics (``assets/population/ansur2.json``): read and validate.

The offline builder (``bodyshape-build population``) derives them from the ANSUR II
survey tables and writes them; this module owns their layout, and the
builder validates what it writes here.  :func:`load_population` reads the
JSON into a :class:`Population`, whose :meth:`Population.sample` (a
multivariate normal fitted to the survey) and :meth:`Population.conditional`
(the Gaussian conditional given some measurements) feed the corpus generator
and the application.

JSON layout (``format_version`` 1)::

    {
      "format_version": 1,
      "source": "ANSUR II ...; male: NAME.csv (sha256 ...), female: ...",
      "variables": ["stature", ..., "thigh_circumference", "age"],
      "units": {"stature": "m", ..., "weight": "kg", "age": "year"},
      "definitions": {"stature": "...", ..., "age": "..."},
      "sexes": {
        "male":   {"n": int, "mean": [p], "std": [p], "covariance": [[p]*p],
                   "correlation": [[p]*p],
                   "percentiles": {"1": [p], "5": [p], ..., "99": [p]},
                   "min": [p], "max": [p]},
        "female": {...}
      }
    }

All values are in SI units (m, kg) and years; ``std`` and ``covariance`` use
``ddof=1``; the builder rounds floats to six significant digits.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..core.assets_path import asset_path
from ..core.errors import BodyShapeError
from ..core.readers import MiB, load_json, parse_number
from ..model.regression import gaussian_conditional

#: Version of the JSON layout; the reader accepts exactly this one.
FORMAT_VERSION = 1

#: The shipped statistics are a few kB; other surveys with more variables
#: stay far below this.
POPULATION_LIMIT = 16 * MiB

# The keys of the top level and of each sex's entry, all required.
_TOP_KEYS = ("format_version", "source", "variables", "units", "definitions",
             "sexes")
_SEX_KEYS = ("n", "mean", "std", "covariance", "correlation", "percentiles",
             "min", "max")


@dataclass(frozen=True)
class SexStatistics:
    """Statistics of one sex (read-only arrays, SI units and years).

    Attributes
    ----------
    n : int
        Number of subjects.
    mean, std, min, max : numpy.ndarray
        Shape ``(p,)``.
    covariance, correlation : numpy.ndarray
        Shape ``(p, p)``.
    percentiles : dict of float to numpy.ndarray
        Percentile level (e.g. ``5.0``) to values, shape ``(p,)``.
    """

    n: int
    mean: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    percentiles: dict[float, np.ndarray]
    min: np.ndarray
    max: np.ndarray


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Population:
    """Population statistics read from one JSON file (see :func:`load_population`).

    Attributes
    ----------
    variables : tuple of str
        Variable names, in the order of every array (``p`` of them).
    units, definitions : dict of str to str
        Unit and one-line definition of each variable.
    source : str
        Where the statistics came from.
    statistics : dict of str to SexStatistics
        Per sex (``"male"``, ``"female"``).
    path : Path or None
        The file they were read from.
    """

    variables: tuple[str, ...]
    units: dict[str, str]
    definitions: dict[str, str]
    source: str
    statistics: dict[str, SexStatistics]
    path: Path | None = None

    @classmethod
    def from_dict(cls, data: Any, path: Path | None = None) -> "Population":
        """Validate a dict in this module's layout (what the builder writes).

        Raises
        ------
        BodyShapeError
            Naming the first missing key, wrong type or wrong shape found.
        """
        where = str(path) if path is not None else "population statistics"

        def fail(msg: str) -> BodyShapeError:
            return BodyShapeError(f"{where}: {msg}")

        if not isinstance(data, dict):
            raise fail("top level is not a JSON object")
        for key in _TOP_KEYS:
            if key not in data:
                raise fail(f"missing key {key!r}")
        if (not isinstance(data["format_version"], int) or isinstance(data["format_version"], bool)
                or data["format_version"] != FORMAT_VERSION):
            raise fail(f"unsupported format_version {data['format_version']!r} "
                       f"(expected {FORMAT_VERSION})")
        if not isinstance(data["source"], str):
            raise fail("'source' is not a string")
        variables = data["variables"]
        if (not isinstance(variables, list) or not variables
                or not all(isinstance(v, str) for v in variables)):
            raise fail("'variables' is not a non-empty list of strings")
        if len(set(variables)) != len(variables):
            raise fail("'variables' has duplicate names")
        p = len(variables)
        for key in ("units", "definitions"):
            table = data[key]
            if not isinstance(table, dict):
                raise fail(f"{key!r} is not an object")
            for v in variables:
                if not isinstance(table.get(v), str):
                    raise fail(f"{key!r} has no string entry for {v!r}")
        sexes = data["sexes"]
        if not isinstance(sexes, dict) or not sexes:
            raise fail("'sexes' is not a non-empty object")

        def array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
            try:
                # No dtype forced: strings ("1.5"), booleans and nulls stay
                # what they are and are refused, instead of being converted.
                a = np.array(value)
            except (TypeError, ValueError):
                raise fail(f"{name} is not numeric") from None
            if a.dtype.kind not in "iuf":
                raise fail(f"{name} is not numeric")
            a = a.astype(np.float64)
            if a.shape != shape:
                raise fail(f"{name} has shape {a.shape}, expected {shape}")
            if not np.all(np.isfinite(a)):
                raise fail(f"{name} has non-finite values")
            return _readonly(a)

        statistics: dict[str, SexStatistics] = {}
        for sex, entry in sexes.items():
            label = f"sexes.{sex}"
            if not isinstance(entry, dict):
                raise fail(f"{label} is not an object")
            for key in _SEX_KEYS:
                if key not in entry:
                    raise fail(f"{label} is missing key {key!r}")
            n = entry["n"]
            if not isinstance(n, int) or isinstance(n, bool) or n < 2:
                raise fail(f"{label}.n is not an integer >= 2")
            vec = {k: array(entry[k], (p,), f"{label}.{k}")
                   for k in ("mean", "std", "min", "max")}
            mat = {k: array(entry[k], (p, p), f"{label}.{k}")
                   for k in ("covariance", "correlation")}
            cov = mat["covariance"]
            scale = max(float(np.max(np.abs(cov))), 1e-300)
            if not np.allclose(cov, cov.T, rtol=1e-4, atol=1e-9 * scale):
                raise fail(f"{label}.covariance is not symmetric")
            if np.any(np.diag(cov) < 0) or np.any(vec["std"] < 0):
                raise fail(f"{label}: negative variance")
            pct_in = entry["percentiles"]
            if not isinstance(pct_in, dict) or not pct_in:
                raise fail(f"{label}.percentiles is not a non-empty object")
            pct: dict[float, np.ndarray] = {}
            for key, row in pct_in.items():
                try:
                    q = float(key)
                except ValueError:
                    raise fail(f"{label}.percentiles has a non-numeric key {key!r}") from None
                if not 0.0 <= q <= 100.0:
                    raise fail(f"{label}.percentiles key {key!r} is outside 0..100")
                pct[q] = array(row, (p,), f"{label}.percentiles[{key!r}]")
            pct = dict(sorted(pct.items()))
            statistics[str(sex)] = SexStatistics(
                n=n, mean=vec["mean"], std=vec["std"], covariance=cov,
                correlation=mat["correlation"], percentiles=pct,
                min=vec["min"], max=vec["max"])
        return cls(variables=tuple(variables),
                   units={v: data["units"][v] for v in variables},
                   definitions={v: data["definitions"][v] for v in variables},
                   source=data["source"], statistics=statistics, path=path)

    def marginal(self, names) -> "Population":
        """The statistics of some variables alone (a Gaussian's marginal)."""
        idx = [self.index(n) for n in names]
        ix = np.ix_(idx, idx)
        stats = {sex: SexStatistics(
            n=s.n, mean=s.mean[idx], std=s.std[idx], covariance=s.covariance[ix],
            correlation=s.correlation[ix], min=s.min[idx], max=s.max[idx],
            percentiles={q: row[idx] for q, row in s.percentiles.items()})
            for sex, s in self.statistics.items()}
        return Population(variables=tuple(names), units={n: self.units[n] for n in names},
                          definitions={n: self.definitions[n] for n in names},
                          source=self.source, statistics=stats, path=self.path)

    # -- accessors -----------------------------------------------------------

    @property
    def sexes(self) -> tuple[str, ...]:
        """The sexes with statistics (``("male", "female")``)."""
        return tuple(self.statistics)

    def _stats(self, sex: str) -> SexStatistics:
        try:
            return self.statistics[sex]
        except (KeyError, TypeError):
            raise BodyShapeError(
                f"no population statistics for sex {sex!r}; "
                f"known: {', '.join(self.statistics)}") from None

    def index(self, name: str) -> int:
        """Position of variable ``name`` in every array.

        Raises
        ------
        BodyShapeError
            If ``name`` is not a variable.
        """
        try:
            return self.variables.index(name)
        except ValueError:
            raise BodyShapeError(
                f"unknown population variable {name!r}; "
                f"known: {', '.join(self.variables)}") from None

    def n(self, sex: str) -> int:
        """Number of subjects behind the statistics of ``sex``."""
        return self._stats(sex).n

    def mean(self, sex: str) -> np.ndarray:
        """Mean vector of ``sex``, shape ``(p,)``."""
        return self._stats(sex).mean.copy()

    def cov(self, sex: str) -> np.ndarray:
        """Covariance matrix of ``sex`` (ddof=1), shape ``(p, p)``."""
        return self._stats(sex).covariance.copy()

    def std(self, sex: str) -> np.ndarray:
        """Standard deviations of ``sex`` (ddof=1), shape ``(p,)``."""
        return self._stats(sex).std.copy()

    def correlation(self, sex: str) -> np.ndarray:
        """Correlation matrix of ``sex``, shape ``(p, p)``."""
        return self._stats(sex).correlation.copy()

    def percentile(self, sex: str, q: float | int | str) -> np.ndarray:
        """Empirical ``q``-th percentile of every variable, shape ``(p,)``.

        Parameters
        ----------
        sex : str
            ``"male"`` or ``"female"``.
        q : float, int or str
            One of the stored levels (1, 5, 10, 25, 50, 75, 90, 95, 99);
            0 and 100 give the observed minimum and maximum.

        Raises
        ------
        BodyShapeError
            If ``q`` is not a stored level.
        """
        stats = self._stats(sex)
        try:
            level = float(q)
        except (TypeError, ValueError):
            raise BodyShapeError(f"percentile level {q!r} is not a number") from None
        if level in stats.percentiles:
            return stats.percentiles[level].copy()
        if level == 0.0:
            return stats.min.copy()
        if level == 100.0:
            return stats.max.copy()
        known = ", ".join(f"{k:g}" for k in stats.percentiles)
        raise BodyShapeError(
            f"percentile {q!r} is not stored; available: 0, {known}, 100")

    def sample(self, sex: str, n: int,
               rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Draw ``n`` vectors from the multivariate normal fitted to ``sex``.

        Parameters
        ----------
        sex : str
            ``"male"`` or ``"female"``.
        n : int
            Number of vectors (0 or more).
        rng : numpy.random.Generator, int or None
            Random generator, or a seed for :func:`numpy.random.default_rng`.
            The same seed gives the same draws.

        Returns
        -------
        numpy.ndarray
            Shape ``(n, p)``, columns in :attr:`variables` order.

        Notes
        -----
        The normal is an approximation: age and weight are right-skewed in
        the survey, so rare draws may fall outside the observed range
        (compare with :meth:`percentile` 0 and 100).
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise BodyShapeError(f"sample size must be a non-negative integer, got {n!r}")
        stats = self._stats(sex)
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        factor = _cov_factor(stats.covariance)
        z = gen.standard_normal((int(n), len(self.variables)))
        return stats.mean + z @ factor.T

    def conditional(self, sex: str,
                    given: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """Gaussian conditional distribution of all variables given some.

        Parameters
        ----------
        sex : str
            ``"male"`` or ``"female"``.
        given : mapping of str to float
            Known values (SI units, years for ``age``) by variable name.

        Returns
        -------
        mean : numpy.ndarray
            Shape ``(p,)``: ``mu_a + S_ab S_bb^-1 (x_b - mu_b)`` for the free
            variables ``a``; the given ones hold their given values exactly.
        cov : numpy.ndarray
            Shape ``(p, p)``: ``S_aa - S_ab S_bb^-1 S_ba`` on the free
            variables, zero in the rows and columns of the given ones.

        Raises
        ------
        BodyShapeError
            If a name is unknown or a value is not a finite number.
        """
        stats = self._stats(sex)
        known: dict[int, float] = {}
        for name, value in given.items():
            known[self.index(name)] = parse_number(value, f"given value for {name!r}")
        return gaussian_conditional(stats.mean, stats.covariance, known)


def _cov_factor(cov: np.ndarray) -> np.ndarray:
    """A matrix ``L`` with ``L @ L.T == cov``: Cholesky, or a clipped
    eigen-factor when rounding has left ``cov`` not quite positive definite."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(0.5 * (cov + cov.T))
        return v * np.sqrt(np.clip(w, 0.0, None))


def default_population_path() -> Path:
    """Path of the shipped ``ansur2.json`` (see :mod:`bodyshape_app.core.assets_path`)."""
    return asset_path("population", "ansur2.json")


def load_population(path: str | Path | None = None) -> Population:
    """Read and validate population statistics (as ``bodyshape-build population`` writes them).

    Parameters
    ----------
    path : str or Path, optional
        JSON file; defaults to the shipped ``assets/population/ansur2.json``
        (see :func:`default_population_path`).

    Returns
    -------
    Population

    Raises
    ------
    BodyShapeError
        If the file is missing or unreadable, is not valid JSON, or lacks a
        key / has an array of the wrong shape (the message names it).
    """
    path = default_population_path() if path is None else Path(path)
    data = load_json(path, POPULATION_LIMIT, "population statistics")
    return Population.from_dict(data, path=path)
