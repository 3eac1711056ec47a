"""Population statistics of the project's measurements, derived from ANSUR II.

The offline builder reads the ANSUR II public working databases (one CSV per
sex), converts the columns named in :data:`bodyshape_app.vocabulary.MEASUREMENTS`
to SI units, and writes the means, covariances and percentiles of the twelve
measurements plus age to a small JSON file (``assets/population/ansur2.json``).
Only that derived file ships with the project; the survey's own files never do.

:func:`load_population` reads the JSON back into a :class:`Population`, whose
:meth:`Population.sample` (a multivariate normal fitted to the survey) and
:meth:`Population.conditional` (the Gaussian conditional given some
measurements) feed the corpus generator and the application.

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
``ddof=1``; floats are rounded to six significant digits.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from bodyshape_app import atomic
from bodyshape_app.errors import BodyShapeError
from bodyshape_app.readers import MiB, load_json, read_bytes_capped
from bodyshape_app.vocabulary import BY_NAME, MEASUREMENT_NAMES, MEASUREMENTS

logger = logging.getLogger(__name__)

#: Version of the JSON layout written by :func:`write_population`.
FORMAT_VERSION = 1

#: ANSUR II column holding the subject's age in years.
AGE_COLUMN = "Age"

#: Name, unit and definition of the age variable.
AGE_NAME = "age"
AGE_UNIT = "year"
AGE_DEFINITION = "Age in whole years at the time of measurement."

#: Variables of the statistics, in order: the measurements, then age.
VARIABLES: tuple[str, ...] = MEASUREMENT_NAMES + (AGE_NAME,)

#: Percentile levels stored in the JSON (keys are their string forms).
PERCENTILES: tuple[int, ...] = (1, 5, 10, 25, 50, 75, 90, 95, 99)

#: Sexes of the ANSUR II survey, in the order they are written.
SEXES: tuple[str, ...] = ("male", "female")

#: Significant digits kept for every float in the JSON.
SIGNIFICANT_DIGITS = 6

#: An ANSUR II table (~4,000 subjects x 108 columns) is under 2 MiB.
ANSUR_LIMIT = 256 * MiB

#: The shipped statistics are a few kB; other surveys with more variables
#: stay far below this.
POPULATION_LIMIT = 16 * MiB

_SEX_KEYS = ("n", "mean", "std", "covariance", "correlation", "percentiles",
             "min", "max")
_TOP_KEYS = ("format_version", "source", "variables", "units", "definitions",
             "sexes")


# --------------------------------------------------------------------------
# Reading the survey
# --------------------------------------------------------------------------

def _decode(raw: bytes, path: Path) -> str:
    """Decode a CSV file's bytes: UTF-8 (BOM allowed), else Latin-1."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        logger.info("%s is not valid UTF-8; reading it as Latin-1", path)
        return raw.decode("latin-1")


def _find_column(header: list[str], column: str) -> int | None:
    """Index of ``column`` in ``header``: exact match, else a unique
    case-insensitive match (ANSUR II spells ``subjectid`` both ways)."""
    if column in header:
        return header.index(column)
    folded = [i for i, h in enumerate(header) if h.casefold() == column.casefold()]
    if len(folded) == 1:
        return folded[0]
    return None


def read_ansur_table(path: str | Path) -> dict[str, np.ndarray]:
    """Read an ANSUR-II-style CSV file and convert its measurements to SI units.

    Parameters
    ----------
    path : str or Path
        CSV file with a header row (UTF-8, optionally with a byte-order mark;
        Latin-1 is accepted as a fallback).  It must hold every column listed
        in the ``ansur`` field of :data:`bodyshape_app.vocabulary.MEASUREMENTS`
        and the ``Age`` column; other columns are ignored (their cells may be
        empty).  Column names match exactly, or else case-insensitively.

    Returns
    -------
    dict of str to numpy.ndarray
        One float64 array of length ``n`` (the number of data rows) per
        measurement name, in :data:`~bodyshape_app.vocabulary.MEASUREMENT_NAMES`
        order: the sum of the measurement's ANSUR columns times its
        ``ansur_scale`` (metres, or kilograms for ``weight``), then ``"age"``
        in years.

    Raises
    ------
    BodyShapeError
        If the file cannot be read (missing, a folder or device, over
        :data:`ANSUR_LIMIT`), is empty, lacks a needed column (named, with the
        file), has a row that is too short, an empty, non-numeric,
        non-finite cell in a needed column, or a zero or negative
        measurement (row, line and column named), or has no data rows.
    """
    path = Path(path)
    text = _decode(read_bytes_capped(path, ANSUR_LIMIT, "ANSUR table"), path)

    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        while header is not None and not any(h.strip() for h in header):
            header = next(reader, None)  # skip leading blank lines
    except csv.Error as exc:
        raise BodyShapeError(f"{path}: malformed CSV header: {exc}") from None
    if header is None:
        raise BodyShapeError(f"ANSUR table {path} is empty: no header row")
    header = [h.strip() for h in header]

    needed: list[str] = []
    for info in MEASUREMENTS:
        for col in info.ansur:
            if col not in needed:
                needed.append(col)
    needed.append(AGE_COLUMN)

    index: dict[str, int] = {}
    missing = []
    for col in needed:
        i = _find_column(header, col)
        if i is None:
            missing.append(col)
        else:
            index[col] = i
    if missing:
        cols = ", ".join(repr(c) for c in missing)
        word = "column" if len(missing) == 1 else "columns"
        raise BodyShapeError(f"ANSUR table {path} lacks the {word} {cols}")

    width = max(index.values()) + 1
    values: dict[str, list[float]] = {col: [] for col in needed}
    row_number = 0
    try:
        for fields in reader:
            if not any(f.strip() for f in fields):
                continue  # blank line
            row_number += 1
            line = reader.line_num
            where = f"row {row_number} (line {line}) of {path}"
            if len(fields) < width:
                raise BodyShapeError(
                    f"{where} has {len(fields)} fields; the header has {len(header)}")
            for col in needed:
                cell = fields[index[col]].strip()
                if not cell:
                    raise BodyShapeError(f"empty cell in column {col!r} at {where}")
                try:
                    value = float(cell)
                except ValueError:
                    raise BodyShapeError(
                        f"non-numeric value {cell!r} in column {col!r} at {where}") from None
                if not math.isfinite(value):
                    raise BodyShapeError(
                        f"non-finite value {cell!r} in column {col!r} at {where}")
                if value <= 0 and col != AGE_COLUMN:
                    # A zero or negative length (a missing value coded as 0
                    # or -1) would pull the statistics toward impossible bodies.
                    raise BodyShapeError(f"implausible value {cell!r} in column {col!r} at "
                                         f"{where}: measurements must be positive")
                values[col].append(value)
    except csv.Error as exc:
        raise BodyShapeError(f"{path}: malformed CSV at line {reader.line_num}: {exc}") from None
    if row_number == 0:
        raise BodyShapeError(f"ANSUR table {path} has a header but no data rows")

    columns = {col: np.asarray(v, dtype=np.float64) for col, v in values.items()}
    table: dict[str, np.ndarray] = {}
    for info in MEASUREMENTS:
        total = np.zeros(row_number)
        for col in info.ansur:
            total = total + columns[col]
        table[info.name] = total * info.ansur_scale
    table[AGE_NAME] = columns[AGE_COLUMN]
    logger.debug("read %d rows from %s", row_number, path)
    return table


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 digest of a file's bytes.

    Raises
    ------
    BodyShapeError
        If the file cannot be read.
    """
    path = Path(path)
    digest = hashlib.sha256()
    try:
        with path.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                digest.update(chunk)
    except OSError as exc:
        raise BodyShapeError(f"cannot read {path}: {exc.strerror or exc}") from None
    return digest.hexdigest()


def describe_source(male_csv: str | Path, female_csv: str | Path) -> str:
    """The ``source`` line for statistics read from two ANSUR II files.

    Names the files by base name and SHA-256 (never by absolute path, so the
    result does not depend on where the survey was stored).
    """
    male_csv, female_csv = Path(male_csv), Path(female_csv)
    return ("ANSUR II (2012 US Army Anthropometric Survey) public working data; "
            f"male: {male_csv.name} (sha256 {file_sha256(male_csv)}); "
            f"female: {female_csv.name} (sha256 {file_sha256(female_csv)})")


# --------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------

def _round(x: float) -> float:
    """Round a float to :data:`SIGNIFICANT_DIGITS` significant digits."""
    x = float(x)
    if x == 0.0 or not math.isfinite(x):
        return 0.0 if x == 0.0 else x
    return float(f"{x:.{SIGNIFICANT_DIGITS}g}")


def _rounded(a: np.ndarray) -> list:
    """Nested lists of rounded floats from an array."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        return _round(a)  # type: ignore[return-value]
    return [_rounded(x) if a.ndim > 1 else _round(x) for x in a]


def _table_matrix(table: Mapping[str, np.ndarray], label: str) -> np.ndarray:
    """Stack a table's variables into an (n, p) array, validating it."""
    missing = [v for v in VARIABLES if v not in table]
    if missing:
        raise BodyShapeError(f"{label} table lacks {', '.join(missing)}")
    cols = []
    n = None
    for v in VARIABLES:
        col = np.asarray(table[v], dtype=np.float64)
        if col.ndim != 1:
            raise BodyShapeError(f"{label} table: {v!r} is not one-dimensional")
        if n is None:
            n = col.shape[0]
        elif col.shape[0] != n:
            raise BodyShapeError(
                f"{label} table: {v!r} has {col.shape[0]} values, expected {n}")
        if not np.all(np.isfinite(col)):
            raise BodyShapeError(f"{label} table: {v!r} has non-finite values")
        cols.append(col)
    data = np.column_stack(cols)
    if data.shape[0] < 2:
        raise BodyShapeError(
            f"{label} table has {data.shape[0]} rows; at least 2 are needed")
    if data.shape[0] <= data.shape[1]:
        logger.warning("%s table has only %d rows for %d variables; "
                       "its covariance is singular", label, data.shape[0], data.shape[1])
    return data


def _sex_statistics(data: np.ndarray) -> dict[str, Any]:
    """Statistics of one sex's (n, p) data matrix, JSON-ready."""
    n = data.shape[0]
    mean = data.mean(axis=0)
    cov = np.cov(data, rowvar=False, ddof=1)
    std = np.sqrt(np.diag(cov))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(std, std)
    corr = np.where(np.outer(std, std) > 0, corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    corr = np.clip(corr, -1.0, 1.0)
    pct = np.percentile(data, PERCENTILES, axis=0)
    return {
        "n": int(n),
        "mean": _rounded(mean),
        "std": _rounded(std),
        "covariance": _rounded(cov),
        "correlation": _rounded(corr),
        "percentiles": {str(q): _rounded(row) for q, row in zip(PERCENTILES, pct)},
        "min": _rounded(data.min(axis=0)),
        "max": _rounded(data.max(axis=0)),
    }


def population_statistics(male_table: Mapping[str, np.ndarray],
                          female_table: Mapping[str, np.ndarray],
                          source: str = "unspecified") -> dict[str, Any]:
    """Means, covariances and percentiles of both sexes, as a JSON-ready dict.

    Parameters
    ----------
    male_table, female_table : mapping of str to numpy.ndarray
        Tables as returned by :func:`read_ansur_table`: one 1-D array (SI
        units, years for ``age``) per variable of :data:`VARIABLES`, all of
        one length (at least 2).  Extra keys are ignored.
    source : str, optional
        Description of the input (see :func:`describe_source`).

    Returns
    -------
    dict
        ``format_version``, ``source``, ``variables`` (the twelve measurement
        names, then ``"age"``), ``units``, ``definitions`` and ``sexes``,
        whose ``"male"`` and ``"female"`` entries hold ``n``, ``mean``,
        ``std`` (ddof=1), ``covariance`` (ddof=1), ``correlation``,
        ``percentiles`` (keys ``"1"`` ... ``"99"``), ``min`` and ``max``.
        Floats are rounded to six significant digits.

    Raises
    ------
    BodyShapeError
        If a table lacks a variable, has columns of different lengths,
        non-finite values, or fewer than two rows.
    """
    units = {name: BY_NAME[name].unit for name in MEASUREMENT_NAMES}
    units[AGE_NAME] = AGE_UNIT
    definitions = {name: BY_NAME[name].definition for name in MEASUREMENT_NAMES}
    definitions[AGE_NAME] = AGE_DEFINITION
    sexes = {}
    for sex, table in zip(SEXES, (male_table, female_table)):
        sexes[sex] = _sex_statistics(_table_matrix(table, sex))
    return {
        "format_version": FORMAT_VERSION,
        "source": str(source),
        "variables": list(VARIABLES),
        "units": units,
        "definitions": definitions,
        "sexes": sexes,
    }


# --------------------------------------------------------------------------
# The loaded statistics
# --------------------------------------------------------------------------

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
        """Validate a dict in the layout of :func:`population_statistics`.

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
        from bodyshape_app.explore import gaussian_conditional

        stats = self._stats(sex)
        known: dict[int, float] = {}
        for name, value in given.items():
            i = self.index(name)
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise BodyShapeError(f"given value for {name!r} is not a number: {value!r}") from None
            if not math.isfinite(v):
                raise BodyShapeError(f"given value for {name!r} is not finite: {value!r}")
            known[i] = v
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
    """Path of the shipped ``ansur2.json`` (see :mod:`bodyshape_app.assets_path`)."""
    from bodyshape_app.assets_path import asset_path

    return asset_path("population", "ansur2.json")


def load_population(path: str | Path | None = None) -> Population:
    """Read and validate population statistics written by :func:`write_population`.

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


# --------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------

def _dumps(obj: Any, indent: int = 0) -> str:
    """JSON text with objects indented and lists of numbers on one line."""
    pad = "  " * (indent + 1)
    end = "  " * indent
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{pad}{json.dumps(str(k))}: {_dumps(v, indent + 1)}"
                 for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + end + "}"
    if isinstance(obj, (list, tuple)):
        if all(not isinstance(x, (dict, list, tuple)) for x in obj):
            return "[" + ", ".join(json.dumps(x) for x in obj) + "]"
        items = [pad + _dumps(x, indent + 1) for x in obj]
        return "[\n" + ",\n".join(items) + "\n" + end + "]"
    return json.dumps(obj, allow_nan=False)


def write_population(stats: Mapping[str, Any], path: str | Path) -> None:
    """Validate ``stats`` and write them as JSON, atomically.

    Parameters
    ----------
    stats : dict
        As returned by :func:`population_statistics`.
    path : str or Path
        Destination; its folder is created if needed.  On any failure an
        existing file there is left untouched.

    Raises
    ------
    BodyShapeError
        If ``stats`` does not have the expected layout, or the file cannot
        be written.
    """
    path = Path(path)
    Population.from_dict(dict(stats))
    try:
        text = _dumps(stats) + "\n"
    except (TypeError, ValueError) as exc:
        raise BodyShapeError(f"population statistics are not JSON-serialisable: {exc}") from None
    try:
        atomic.write_text(path, text)
    except OSError as exc:
        raise BodyShapeError(f"cannot write {path}: {exc.strerror or exc}") from None


# --------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------

def add_population_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``MALE_CSV FEMALE_CSV -o OUTPUT`` to an argparse parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        Typically the ``population`` sub-command's parser.

    Returns
    -------
    argparse.ArgumentParser
        The same parser.
    """
    parser.add_argument("male_csv", type=Path, metavar="MALE_CSV",
                        help="ANSUR II male table (CSV, mm and 0.1 kg)")
    parser.add_argument("female_csv", type=Path, metavar="FEMALE_CSV",
                        help="ANSUR II female table (CSV, mm and 0.1 kg)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.json",
                        help="population statistics to write (JSON), e.g. "
                             "assets/population/ansur2.json")
    return parser


def main_population(args: argparse.Namespace) -> int:
    """Build population statistics from two ANSUR II tables and write them.

    Parameters
    ----------
    args : argparse.Namespace
        With ``male_csv``, ``female_csv`` and ``output`` (paths), as set up
        by :func:`add_population_arguments`.

    Returns
    -------
    int
        0 on success.

    Raises
    ------
    BodyShapeError
        On bad input or a failed write; ``output`` is then left as it was.
    """
    male_csv, female_csv, output = Path(args.male_csv), Path(args.female_csv), Path(args.output)
    male = read_ansur_table(male_csv)
    female = read_ansur_table(female_csv)
    stats = population_statistics(male, female, source=describe_source(male_csv, female_csv))
    write_population(stats, output)
    i_st, i_w = VARIABLES.index("stature"), VARIABLES.index("weight")
    summary = ", ".join(
        f"{sex} n={s['n']} (stature {s['mean'][i_st]:.3f} m, weight {s['mean'][i_w]:.1f} kg)"
        for sex, s in stats["sexes"].items())
    logger.info("wrote population statistics to %s: %s", output, summary)
    return 0
