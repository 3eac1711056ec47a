"""The project's measurement vocabulary: names, units, definitions, ANSUR II columns.

These names (SI units: metres, kilograms) are used in every file, command
and widget.  The geometry that computes them lives in :mod:`bodyshape_app.measure`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerance:
    """How closely the two measurement solvers meet a kind of measurement (SI units).

    Attributes
    ----------
    exact : float
        Residual scale of the runtime exact solver (:mod:`bodyshape_app.solve`):
        a user's request is met to a fraction of it.
    met : float
        What the exact solver reports as met.
    corpus : float
        Residual scale of the corpus generator's modifier solver
        (:mod:`model_builder.corpus.generate`).
    """

    exact: float
    met: float
    corpus: float


#: Per measurement kind: the exact solver works to 0.1 mm and 10 g, so that
#: a request is met well within what it reports as met (1 mm, 0.1 kg); the
#: corpus solver weighs a 1 mm miss of a length or breadth, 2 mm of a girth
#: and 0.2 kg of weight alike.
TOLERANCE: dict[str, Tolerance] = {
    "length": Tolerance(exact=1e-4, met=1e-3, corpus=1e-3),
    "breadth": Tolerance(exact=1e-4, met=1e-3, corpus=1e-3),
    "girth": Tolerance(exact=1e-4, met=1e-3, corpus=2e-3),
    "mass": Tolerance(exact=0.01, met=0.1, corpus=0.2),
}


@dataclass(frozen=True)
class MeasurementInfo:
    """What a measurement is, independent of how it is computed.

    Attributes
    ----------
    name : str
        Identifier used in files, commands and the app (``stature``).
    unit : str
        SI unit of the value: ``"m"`` or ``"kg"``.
    kind : str
        ``"length"`` (heights, point-to-point lengths), ``"breadth"``,
        ``"girth"`` (tape circumference) or ``"mass"``.
    definition : str
        One line a user can read in a tooltip.
    ansur : tuple of str
        ANSUR II column(s) whose sum is this measurement, in the survey's
        units (mm; ``weightkg`` in 0.1 kg).
    ansur_scale : float
        Factor from the summed ANSUR units to SI units.
    """

    name: str
    unit: str
    kind: str
    definition: str
    ansur: tuple[str, ...]
    ansur_scale: float = 1e-3

    @property
    def tolerance(self) -> Tolerance:
        """The solvers' residual scales for this measurement's kind."""
        return TOLERANCE[self.kind]


MEASUREMENTS: tuple[MeasurementInfo, ...] = (
    MeasurementInfo(
        "stature", "m", "length",
        "Height from the floor to the top of the head, standing.",
        ("stature",)),
    MeasurementInfo(
        "head_breadth", "m", "breadth",
        "Greatest side-to-side breadth of the head above the ears.",
        ("headbreadth",)),
    MeasurementInfo(
        "shoulder_breadth", "m", "breadth",
        "Biacromial breadth: distance between the left and right acromion.",
        ("biacromialbreadth",)),
    MeasurementInfo(
        "arm_length", "m", "length",
        "Acromion to radiale plus radiale to stylion (shoulder to wrist along the arm).",
        ("acromionradialelength", "radialestylionlength")),
    MeasurementInfo(
        "hip_breadth", "m", "breadth",
        "Bi-cristale breadth: distance between the left and right iliac crests.",
        ("bicristalbreadth",)),
    MeasurementInfo(
        "leg_length", "m", "length",
        "Crotch height: from the floor to the crotch, standing.",
        ("crotchheight",)),
    MeasurementInfo(
        "weight", "kg", "mass",
        "Body mass: the closed surface's volume times a body density of 1010 kg/m^3.",
        ("weightkg",), 0.1),
    MeasurementInfo(
        "chest_circumference", "m", "girth",
        "Tape girth of the torso, horizontal, at the bust points (arms excluded).",
        ("chestcircumference",)),
    MeasurementInfo(
        "waist_circumference", "m", "girth",
        "Tape girth of the torso, horizontal, at the navel (omphalion).",
        ("waistcircumference",)),
    MeasurementInfo(
        "hip_circumference", "m", "girth",
        "Tape girth around the buttocks, horizontal, at their greatest protrusion.",
        ("buttockcircumference",)),
    MeasurementInfo(
        "neck_circumference", "m", "girth",
        "Tape girth of the neck just below the larynx, perpendicular to the neck.",
        ("neckcircumference",)),
    MeasurementInfo(
        "thigh_circumference", "m", "girth",
        "Tape girth of the left thigh, horizontal, just below the gluteal furrow.",
        ("thighcircumference",)),
)

#: Measurement names in their canonical order.
MEASUREMENT_NAMES: tuple[str, ...] = tuple(m.name for m in MEASUREMENTS)

#: Name -> :class:`MeasurementInfo`.
BY_NAME: dict[str, MeasurementInfo] = {m.name: m for m in MEASUREMENTS}

#: Body density used to turn volume into mass (kg/m^3); whole-body density of
#: adults lies around 1.01-1.07 with breath held, ~1.01 at normal lung volume.
BODY_DENSITY = 1010.0
