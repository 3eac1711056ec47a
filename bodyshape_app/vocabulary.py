"""The project's measurement vocabulary: names, units, definitions, ANSUR II columns.

These names (SI units: metres, kilograms) are used in every file, command
and widget.  The geometry that computes them lives in :mod:`bodyshape_app.measure`.
"""

from __future__ import annotations

from dataclasses import dataclass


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
