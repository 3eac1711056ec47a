"""The one unit table: conversions, display, and the unit-slip check."""

import pytest

from bodyshape_app.core.errors import BodyShapeError, one_line, printable
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.core.units import (LENGTH_UNITS, check_plausible, display_unit, fmt, fmt_range,
                                 values_to_si)


@pytest.fixture(scope="module")
def model():
    return ShapeModel.load("all")


def test_conversions_roundtrip_and_agree_with_definitions():
    # The inch and the pound are defined exactly in SI units.
    assert display_unit("m", "imperial").to_si(72.0) == pytest.approx(72 * 0.0254, rel=1e-12)
    assert display_unit("kg", "imperial").from_si(1.0) == pytest.approx(1 / 0.45359237)
    for system in ("metric", "imperial"):
        for si in ("m", "kg"):
            u = display_unit(si, system)
            assert u.to_si(u.from_si(1.2345)) == pytest.approx(1.2345)
    assert LENGTH_UNITS["cm"] * 180 == pytest.approx(1.80)


def test_formatting_names_the_unit_with_consistent_decimals():
    assert fmt(1.8, "m") == "180.0 cm"
    assert fmt(1.8, "m", "imperial") == "70.87 in"
    assert fmt(75, "kg", "imperial") == "165.3 lb"
    assert fmt(0.5, "1") == "0.50"  # dimensionless: no label
    # A range: both ends at the same decimals, the unit once.
    assert fmt_range(1.50967, 1.87857, "m") == "151.0-187.9 cm"


def test_stature_in_centimetres_with_default_metres_is_refused_with_the_hint(model):
    with pytest.raises(BodyShapeError, match=r"did you mean --units cm\?"):
        values_to_si(model, {"stature": 180.0}, "m")


def test_stature_in_metres_with_units_in_is_refused_with_the_hint(model):
    with pytest.raises(BodyShapeError, match=r"did you mean --units m\?"):
        values_to_si(model, {"stature": 1.7}, "in")


def test_inches_typed_as_centimetres_hint_inches(model):
    # 70 cm is no adult's stature; 70 in (178 cm) is.
    with pytest.raises(BodyShapeError, match=r"--units in\?"):
        check_plausible(model.attribute("stature"), 70.0, "cm")


def test_plausible_values_pass_in_every_unit(model):
    stature = model.attribute("stature")
    for unit, value in (("m", 1.8), ("cm", 180), ("mm", 1800), ("in", 70.87)):
        assert check_plausible(stature, value, unit) == pytest.approx(1.8, abs=1e-3)
    # Extrapolations a model can still make are not slips (they are warned about).
    assert check_plausible(stature, 2.3, "m") == pytest.approx(2.3)
    # Masses are kilograms whatever --units says.
    assert values_to_si(model, {"weight": 75.0, "stature": 180}, "cm") == \
        pytest.approx({"weight": 75.0, "stature": 1.8})


def test_implausible_in_every_unit_is_refused_without_a_hint(model):
    with pytest.raises(BodyShapeError) as info:
        values_to_si(model, {"weight": 400.0}, "m")
    assert "weight = 400 kg" in str(info.value) and "did you mean" not in str(info.value)


def test_model_checks_come_first(model):
    # NaN and negative values keep the model's own messages.
    with pytest.raises(BodyShapeError, match="finite"):
        values_to_si(model, {"stature": float("nan")}, "cm")
    with pytest.raises(BodyShapeError, match="positive"):
        values_to_si(model, {"stature": -170}, "cm")


def test_printable_escapes_terminal_controls_and_one_line_joins_lines():
    assert printable("a\x1b[31mb\x07") == "a\\x1b[31mb\\x07"
    assert printable("tab\tand\nnewline") == "tab\tand\nnewline"
    assert one_line("cannot do it:\n  shapes (3,) and\n  (4,)\n") == \
        "cannot do it: shapes (3,) and (4,)"
