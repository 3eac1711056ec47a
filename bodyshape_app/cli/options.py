"""What the commands' options mean: ``--set NAME=VALUE`` lists and the options both CLIs share."""

from __future__ import annotations

from ..core.errors import BodyShapeError, short_repr
from ..core.units import parse_typed


def _cut(name: str, n: int = 40) -> str:
    """A typed name for a message, cut to ``n`` characters (an argument may be 128 kB)."""
    return name if len(name) <= n else name[:n] + "..."


def parse_assignments(items: list[str] | None) -> dict[str, float | tuple[float, str]]:
    """``["stature=1.80", "weight=165lb"]`` -> ``{"stature": 1.8, "weight": (165.0, "lb")}``.

    A value typed with its unit (``180cm``, ``165lb``) keeps it, for
    :func:`bodyshape_app.core.units.values_to_si`; a bare number is in the
    command's ``--units``.
    """
    out: dict = {}
    for item in items or []:
        if "=" not in item:
            raise BodyShapeError(f"--set expects NAME=VALUE, got {short_repr(item)}")
        name, value = (s.strip() for s in item.split("=", 1))
        if name in out:
            raise BodyShapeError(f"--set {_cut(name)} is given twice; give each attribute once")
        number, unit = parse_typed(value, f"--set {_cut(name)}")
        out[name] = number if unit is None else (number, unit)
    return out
