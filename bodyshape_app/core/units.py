"""The one unit table: SI in files and APIs, cm or inches and kg or lb on screen.

Every place that converts a value for a person (the CLI's tables and
warnings, the sliders, the Explore panel, the trend strip) or reads one from
a person (``--set``, a batch CSV) goes through this module, so a length is
shown with the same label and decimals everywhere.

It also catches unit slips: ``--set stature=180`` with the default unit
(metres) is no human stature, but 180 cm is; :func:`check_plausible`
refuses such a value and names the unit that would make it plausible.
And it holds the one rule for demographic values (:func:`check_demographic`):
an age among the ages of the model's people, a sex in its coding.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from .errors import BodyShapeError

#: Length units a person may type (``--units``), as metres per unit.
LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}

#: Mass units, as kilograms per unit (the international avoirdupois pound).
MASS_UNITS = {"kg": 1.0, "lb": 0.45359237}

#: A typed value and its optional unit: ``1.8``, ``180cm``, ``165 lb``.
_TYPED = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:inf|nan))"
                    r"\s*([A-Za-z]*)\s*", re.IGNORECASE)


def mass_unit_of(length_unit: str) -> str:
    """The mass unit that goes with a typed length unit: pounds with inches, else kilograms.

    One flag sets both (``--units in``: lengths in inches, weights in
    pounds), so an imperial user's 165 is never taken for 165 kg.
    """
    return "lb" if length_unit == "in" else "kg"


def parse_typed(text, what: str = "value") -> tuple[float, str | None]:
    """A typed value and the unit written after it, if any.

    ``"180cm"`` -> ``(180.0, "cm")``; ``"1.8"`` -> ``(1.8, None)``; a number
    (not text) -> ``(number, None)``.

    Raises
    ------
    BodyShapeError
        Not a number, or a unit that is neither a length nor a mass unit.
    """
    if not isinstance(text, str):
        return float(text), None
    m = _TYPED.fullmatch(text)
    if not m:
        shown = text if len(text) <= 40 else text[:40] + "..."
        raise BodyShapeError(f"{what}: not a number: {shown!r}")
    unit = m.group(2).lower() or None
    if unit is not None and unit not in LENGTH_UNITS and unit not in MASS_UNITS:
        raise BodyShapeError(f"{what}: unknown unit {m.group(2)[:10]!r}; write a length in "
                             f"{', '.join(LENGTH_UNITS)} or a mass in {', '.join(MASS_UNITS)}")
    return float(m.group(1)), unit


@dataclass(frozen=True)
class Unit:
    """How values of one SI unit are shown in one display unit.

    Attributes
    ----------
    label : str
        Written after the number ("cm"; "" for dimensionless values).
    scale : float
        Display units per SI unit (100 for cm).
    decimals : int
        Decimals shown: about a millimetre, a tenth of a kilogram.
    """

    label: str
    scale: float
    decimals: int

    def from_si(self, value):
        """SI value(s) -> display units (a float or an array, as given)."""
        if np.ndim(value):
            return np.asarray(value, dtype=float) * self.scale
        return float(value) * self.scale

    def to_si(self, value):
        """Display value(s) -> SI units."""
        if np.ndim(value):
            return np.asarray(value, dtype=float) / self.scale
        return float(value) / self.scale

    def number(self, si_value: float) -> str:
        """The number alone, at this unit's decimals ("180.0")."""
        return f"{self.from_si(si_value):.{self.decimals}f}"

    def format(self, si_value: float) -> str:
        """Number and label ("180.0 cm"; "0.92" when dimensionless)."""
        return f"{self.number(si_value)} {self.label}".rstrip()


#: Every display unit, by the name a person types or the model file uses.
UNITS = {
    "m": Unit("m", 1.0, 3),
    "cm": Unit("cm", 100.0, 1),
    "mm": Unit("mm", 1000.0, 0),
    # 0.01 in is a quarter millimetre: two decimals keep typed values exact
    # to the sliders' step.
    "in": Unit("in", 1.0 / LENGTH_UNITS["in"], 2),
    "kg": Unit("kg", 1.0, 1),
    "lb": Unit("lb", 1.0 / MASS_UNITS["lb"], 1),
    "year": Unit("y", 1.0, 1),
    "1": Unit("", 1.0, 2),
}

#: Display unit of each SI unit in each unit system (View > Units).
SYSTEMS = {
    "metric": {"m": "cm", "kg": "kg"},
    "imperial": {"m": "in", "kg": "lb"},
}

#: A value is plausible for an attribute from half its population's 1st
#: percentile to twice its 99th: wide enough for any adult the model can
#: extrapolate to, narrow enough that a length typed in the wrong unit
#: (factors of 2.54 and more apart) falls outside.
PLAUSIBLE_FACTOR = 2.0


def display_unit(si_unit: str, system: str = "metric") -> Unit:
    """The :class:`Unit` showing values of ``si_unit`` in a unit ``system``.

    Units the table does not know are shown as they are, with two decimals.
    """
    if system not in SYSTEMS:
        raise BodyShapeError(f"unknown unit system {system!r}; use one of {', '.join(SYSTEMS)}")
    name = SYSTEMS[system].get(si_unit, si_unit)
    return UNITS.get(name, Unit(si_unit, 1.0, 2))


def system_of(length_unit: str) -> str:
    """The display system matching a typed length unit (inches: imperial)."""
    return "imperial" if length_unit == "in" else "metric"


def fmt(si_value: float, si_unit: str, system: str = "metric") -> str:
    """``fmt(1.8, "m")`` -> ``"180.0 cm"``; ``fmt(75, "kg", "imperial")`` -> ``"165.3 lb"``."""
    return display_unit(si_unit, system).format(si_value)


def fmt_range(lo: float, hi: float, si_unit: str, system: str = "metric") -> str:
    """``fmt_range(1.51, 1.88, "m")`` -> ``"151.0-188.0 cm"``: one label, same decimals."""
    u = display_unit(si_unit, system)
    return f"{u.number(lo)}-{u.number(hi)} {u.label}".rstrip()


def axis_label(name: str, si_unit: str, system: str = "metric") -> str:
    """A plot axis label: ``"hip breadth (cm)"``; no brackets when dimensionless."""
    label = display_unit(si_unit, system).label
    text = name.replace("_", " ")
    return f"{text} ({label})" if label else text


def plausible_range(attribute) -> tuple[float, float] | None:
    """(low, high) SI values a person could mean for ``attribute``, or None
    where the population's values reach zero (sex: no ratio to judge by)."""
    lo, hi = attribute.percentile(1), attribute.percentile(99)
    if not lo > 0:
        return None
    return lo / PLAUSIBLE_FACTOR, hi * PLAUSIBLE_FACTOR


def demographic_range(attribute) -> tuple[float, float] | None:
    """(low, high) a demographic attribute's value may take, or None for a measured one.

    The range of the model's own people (``attribute.min`` to ``.max``): for
    age the adult ages of the survey the model was built from (18-56 y for
    the shipped models), for sex its coding, 0 (female) to 1 (male).  The
    regression is linear in them, so beyond it the body is no person's: a
    sex of 5 made a 230 cm, 212 kg body, an age of -40 a shape no one has.
    """
    if attribute.measured:
        return None
    return float(attribute.min), float(attribute.max)


def check_demographic(attribute, value: float) -> float:
    """``value`` if it lies in :func:`demographic_range` (always for a measured attribute).

    The one range rule for demographic values wherever they are typed or
    read: ``--set``, a batch CSV, ``edit``, the Python API, the window's
    sliders (and a session's requests: :mod:`bodyshape_app.app.session`).

    Raises
    ------
    BodyShapeError
        Naming the value and the range (and, for sex, its coding).
    """
    rng = demographic_range(attribute)
    if rng is None or rng[0] <= value <= rng[1]:
        return value
    name, (lo, hi) = attribute.name, rng
    if name == "sex":
        raise BodyShapeError(f"sex = {value:g} is outside its coding, {lo:g} (female) to "
                             f"{hi:g} (male); values between blend the two")
    label = UNITS.get(attribute.unit, Unit(attribute.unit, 1.0, 2)).label
    raise BodyShapeError(f"{name} = {value:g} {label} is outside the range of this model's "
                         f"people ({lo:g}-{hi:g} {label}); it makes no body beyond it")


def check_plausible(attribute, value: float, unit: str = "m", option: str = "--units",
                    mass_unit: str | None = None) -> float:
    """Convert a typed value to SI, refusing one no body has.

    Parameters
    ----------
    attribute : bodyshape_app.model.shape_model.Attribute
    value : float
        As typed: in ``unit`` for lengths, ``mass_unit`` for masses, in the
        attribute's own unit otherwise.
    unit : str
        A key of :data:`LENGTH_UNITS`; it applies to lengths only.
    option : str
        The option that sets the unit, named in the hint.
    mass_unit : str, optional
        A key of :data:`MASS_UNITS`; :func:`mass_unit_of` ``unit`` by default.

    Returns
    -------
    float
        The value in SI units.

    Raises
    ------
    BodyShapeError
        When the value is outside :func:`plausible_range`, with the hint
        ``did you mean --units cm?`` where another length unit makes it
        plausible.
    """
    if unit not in LENGTH_UNITS:
        raise BodyShapeError(f"unknown unit {unit!r}; use one of {', '.join(LENGTH_UNITS)}")
    mass_unit = mass_unit or mass_unit_of(unit)
    if mass_unit not in MASS_UNITS:
        raise BodyShapeError(f"unknown mass unit {mass_unit!r}; use one of "
                             f"{', '.join(MASS_UNITS)}")
    is_length, is_mass = attribute.unit == "m", attribute.unit == "kg"
    factors = LENGTH_UNITS if is_length else MASS_UNITS if is_mass else {}
    typed_unit = unit if is_length else mass_unit if is_mass else None
    si = value * factors[typed_unit] if typed_unit else value
    rng = plausible_range(attribute)
    if rng is None or not math.isfinite(si) or si <= 0 or rng[0] <= si <= rng[1]:
        # Non-finite and non-positive values are the model's to refuse, with
        # their own messages.
        return si
    label = typed_unit or UNITS.get(attribute.unit, Unit("", 1, 2)).label
    typed = f"{value:g} {label}"
    message = (f"{attribute.name} = {typed.rstrip()} is not a plausible {attribute.name} "
               f"(the population's 1st-99th percentiles are "
               f"{fmt_range(attribute.percentile(1), attribute.percentile(99), attribute.unit)})")
    if is_length:
        median = attribute.percentile(50)
        others = [u for u, f in factors.items()
                  if u != typed_unit and rng[0] <= value * f <= rng[1]]
        if others:
            # Of several units that fit, the one nearest the typical value.
            best = min(others, key=lambda u: abs(math.log(value * factors[u] / median)))
            message += f"; did you mean {option} {best}?"
    raise BodyShapeError(message)


def typed_to_si(attribute, value: float, unit: str | None, length_unit: str = "m",
                mass_unit: str | None = None, option: str = "--units") -> float:
    """A typed value of ``attribute`` in SI: in its own ``unit`` if written
    (``180cm``), else in the default length or mass unit.

    Raises
    ------
    BodyShapeError
        A unit of the wrong kind (``weight=180cm``), or an implausible value.
    """
    if unit is None:
        return check_plausible(attribute, value, length_unit, option, mass_unit)
    kind = "length" if unit in LENGTH_UNITS else "mass"
    want = {"m": "length", "kg": "mass"}.get(attribute.unit)
    if kind != want:
        raise BodyShapeError(f"{attribute.name} = {value:g}{unit}: {unit} is a {kind} unit, and "
                             f"{attribute.name} is {'a ' + want if want else 'not one'}")
    if kind == "length":
        return check_plausible(attribute, value, unit, f"{value:g}", "kg")
    return check_plausible(attribute, value, length_unit, option, unit)


def values_to_si(model, values: dict, units: str = "m",
                 option: str = "--units", mass_unit: str | None = None) -> dict[str, float]:
    """Typed attribute values -> SI.

    ``values`` maps names to numbers, or to ``(number, unit)`` for a value
    typed with its unit (:func:`parse_typed`); a number is in ``units`` for
    a length and ``mass_unit`` (:func:`mass_unit_of` ``units``) for a mass.
    Each value is validated by the model and checked by
    :func:`check_demographic` and :func:`check_plausible`.
    """
    numbers = {k: v[0] if isinstance(v, tuple) else v for k, v in values.items()}
    typed = {k: v[1] for k, v in values.items() if isinstance(v, tuple)}
    numbers = model.check_values(numbers)
    for k, v in numbers.items():
        check_demographic(model.attribute(k), v)
    return {k: typed_to_si(model.attribute(k), v, typed.get(k), units, mass_unit, option)
            for k, v in numbers.items()}
