"""What an accommodation is asked: design limits (``stature<=1.90``), the sexes' mix, the seed; parsed and checked."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..core.errors import BodyShapeError
from ..core.units import MASS_UNITS, mass_unit_of, parse_typed, typed_to_si
from .statistics import Population

_LIMIT = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=)\s*([^\s<>=]+)\s*")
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
