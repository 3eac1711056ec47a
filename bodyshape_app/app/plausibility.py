"""How typical a body is: a level and a line for the user, from its typicality."""

from __future__ import annotations

from dataclasses import dataclass

#: Below this share of people further from the average than the body, it is
#: outside what the data (a few thousand people) can speak for.
FAR_OUTSIDE_SHARE = 0.001
#: Below this share, the body is unusual (the conventional 5 % tail).
UNUSUAL_SHARE = 0.05


@dataclass(frozen=True)
class Plausibility:
    """How typical the body's combination of measurements is.

    Attributes
    ----------
    level : str
        ``"typical"``, ``"unusual"`` or ``"far"`` (outside the data).
    further : float
        Share of the population at least as far from the average (0-1).
    text : str
        One line for the user.
    """

    level: str
    further: float
    text: str


def plausibility_of(typicality: float) -> Plausibility:
    """The :class:`Plausibility` of a body whose typicality is ``typicality``.

    ``typicality`` is the share of people whose measurements are nearer the
    average; ``1 - typicality`` are at least as far from it as the body.
    """
    further = 1.0 - typicality
    if further < FAR_OUTSIDE_SHARE:
        return Plausibility("far", further, "far outside the data: fewer than 0.1 % of "
                            "people are this far from the average")
    if further < UNUSUAL_SHARE:
        return Plausibility("unusual", further, f"unusual: only {100 * further:.1f} % of "
                            "people are this far from the average")
    return Plausibility("typical", further, f"typical: {100 * further:.0f} % of people are "
                        "further from the average")
