"""The measurements nobody requested follow the trend in measurement space, and the body measures them."""

import numpy as np
import pytest

from bodyshape_app import regression
from bodyshape_app.errors import BodyShapeError
from bodyshape_app.model import ShapeModel
from bodyshape_app.model_file import save_model
from bodyshape_app.state import AppState
from bodyshape_app.synth import edit_body, synthesize
from model_builder.build import fit_calibration

GIRTHS = ("chest_circumference", "waist_circumference", "hip_circumference",
          "neck_circumference", "thigh_circumference")


def _arrays(model, **changes):
    out = dict(mean=model.mean, components=model.components, stdev=model.stdev,
               faces=model.faces, train_weights=model.train_weights,
               train_attributes=model.train_attributes, metadata=model.metadata)
    return {**out, **changes}


@pytest.fixture(scope="module")
def plain():
    """The bundled male model without a calibration (as built before calibrations)."""
    model = ShapeModel.load("male")
    return ShapeModel.from_arrays(**_arrays(model))


@pytest.fixture(scope="module")
def calibrated(plain):
    """The same model, calibrated on 60 of its training bodies (two passes: quick)."""
    calibration, summary = fit_calibration(plain, passes=2, max_bodies=60)
    assert calibration.shape == (regression.calibration_rows(plain.attribute_names),
                                 len(plain.attribute_names))
    assert summary["bodies"] == 60
    return ShapeModel.from_arrays(**_arrays(plain, calibration=calibration))


def _shortfall(model, people, given):
    """Mean over people of (the body's girths - their conditional expectation), m."""
    out = []
    for a in people:
        values = {n: a[model.attribute_names.index(n)] for n in given}
        expected, _ = model.conditional(values)
        body = synthesize(model, values)
        out.append([body.achieved[g] - expected[model.attribute_names.index(g)]
                    for g in GIRTHS])
    return dict(zip(GIRTHS, np.mean(out, axis=0)))


def test_without_calibration_the_trend_is_the_papers_regression(plain):
    # The full regression at the conditional mean of the others is the
    # regression on the given attributes alone: the identity calibration
    # reproduces the paper's Fig. 3a.
    names = plain.attribute_names
    identity = ShapeModel.from_arrays(
        **_arrays(plain, calibration=plain.calibration_basis.identity()))
    for given in (["stature"], ["stature", "weight"], names[:7]):
        x = [plain.attribute(n).percentile(75) for n in given]
        np.testing.assert_allclose(identity.trend_weights(given, x),
                                   plain.regression(given) @ np.append(x, 1.0),
                                   rtol=1e-6, atol=1e-6 * plain.stdev.max())


def test_the_unrequested_girths_measure_their_conditional_expectation(plain, calibrated):
    people = plain.train_attributes[::9]
    before = _shortfall(plain, people, ["stature", "weight"])
    after = _shortfall(calibrated, people, ["stature", "weight"])
    # An average of shapes has a smaller waist than the average waist ...
    assert before["waist_circumference"] < -0.005
    # ... which the calibration asks for on top.
    for g in GIRTHS:
        assert abs(after[g]) < 0.003, (g, after[g])
        assert abs(after[g]) <= abs(before[g]) + 0.001, g


def test_the_average_body_measures_the_average(calibrated):
    body = synthesize(calibrated, {})
    for g in GIRTHS:
        assert body.achieved[g] == pytest.approx(calibrated.attribute(g).mean, abs=0.004), g


def test_requested_values_are_met_and_edits_chain(calibrated):
    body = synthesize(calibrated, {"stature": 1.82, "weight": 84.0})
    assert body.achieved["stature"] == pytest.approx(1.82, abs=0.005)
    assert body.achieved["weight"] == pytest.approx(84.0, abs=1.5)
    # The edit adds what the population's body gains between the values: from
    # the synthesized body it lands on the body synthesized for the new ones.
    w = calibrated.edit(body.weights, {"weight": 90.0}, {"stature": 1.82, "weight": 84.0},
                        hold=["stature"])
    again = synthesize(calibrated, {"stature": 1.82, "weight": 90.0})
    np.testing.assert_allclose(w, again.weights, atol=1e-9)
    exact = synthesize(calibrated, {"stature": 1.82, "weight": 84.0}, exact=True)
    assert exact.achieved["stature"] == pytest.approx(1.82, abs=1e-3) and not exact.message
    assert exact.achieved["weight"] == pytest.approx(84.0, abs=0.1)


def test_an_exact_edit_keeps_holds_with_a_calibrated_model(calibrated):
    start = synthesize(calibrated, {"stature": 1.76, "weight": 80.0})
    edited = edit_body(calibrated, start.vertices, {"weight": 86.0}, hold=["stature"],
                       exact=True)
    assert edited.achieved["weight"] == pytest.approx(86.0, abs=0.1)
    assert edited.achieved["stature"] == pytest.approx(start.achieved["stature"], abs=1e-3)


def test_the_app_drag_follows_the_trend_in_measurement_space(calibrated):
    state = AppState(calibrated)
    held = state.measured["weight"]
    state.set_hold("weight", True)
    for stature in np.linspace(1.74, 1.86, 4):
        state.set_value("stature", float(stature), remeasure=False)
    state.remeasure()
    assert state.measured["stature"] == pytest.approx(1.86, abs=1e-3)
    assert state.measured["weight"] == pytest.approx(held, abs=0.1)
    # The drag lands where a fresh synthesis of its values does ...
    values = {"stature": 1.86, "weight": state.measured["weight"]}
    fresh = synthesize(calibrated, values, exact=True)
    expected, cov = calibrated.conditional(values)
    for g in GIRTHS:
        assert state.measured[g] == pytest.approx(fresh.achieved[g], abs=0.0015), g
        # ... near the girths people of those values have, on average.
        i = calibrated.attribute_names.index(g)
        assert abs(state.measured[g] - expected[i]) < 0.25 * np.sqrt(cov[i, i]), g


def test_the_calibration_round_trips_and_old_files_still_load(plain, calibrated, tmp_path):
    path = save_model(tmp_path / "c.npz", **_arrays(calibrated, calibration=calibrated.calibration))
    again = ShapeModel.load(path)
    np.testing.assert_array_equal(again.calibration, calibrated.calibration)
    w = again.predict_weights({"stature": 1.8})
    np.testing.assert_allclose(w, calibrated.predict_weights({"stature": 1.8}), atol=1e-4)
    old = ShapeModel.load(save_model(tmp_path / "old.npz", **_arrays(plain)))
    assert old.calibration is None
    np.testing.assert_allclose(old.predict_weights({"stature": 1.8}),
                               plain.regression(["stature"]) @ [1.8, 1.0], atol=1e-4)


@pytest.mark.parametrize("bad, message", [
    (lambda c: c[:-1], "'calibration' has shape"),
    (lambda c: np.where(np.eye(*c.shape, dtype=bool), np.nan, c), "'calibration' contains NaN"),
])
def test_a_bad_calibration_is_refused_by_name(calibrated, tmp_path, bad, message):
    with pytest.raises(BodyShapeError, match=message):
        save_model(tmp_path / "bad.npz", **_arrays(calibrated,
                                                   calibration=bad(calibrated.calibration)))


def test_too_few_bodies_for_a_calibration(plain):
    few = ShapeModel.from_arrays(**_arrays(plain, train_weights=plain.train_weights[:20],
                                           train_attributes=plain.train_attributes[:20]))
    assert fit_calibration(few) == (None, {})


def test_a_combined_models_calibration_varies_with_sex():
    # Two groups whose shortfalls grow differently: the features repeat, times sex.
    rng = np.random.default_rng(2)
    A = np.column_stack([rng.normal(1.7, 0.1, 40), rng.integers(0, 2, 40).astype(float)])
    names = ["stature", "sex"]
    basis = regression.CalibrationBasis.of(A, names)
    F = basis.features(A)
    assert F.shape == (40, regression.calibration_rows(names)) == (40, 8)
    np.testing.assert_array_equal(F[A[:, 1] == 0, 4:], 0.0)
    np.testing.assert_allclose(F[A[:, 1] == 1, 4:], F[A[:, 1] == 1, :4])
    assert regression.calibration_rows(["stature"]) == 3
    np.testing.assert_array_equal(basis.identity()[:2], np.eye(2))
    # A shortfall that only one group has is fitted exactly in one step.
    measured = A - np.column_stack([0.01 * A[:, 1] * (A[:, 0] - 1.7), np.full(40, np.nan)])
    C = regression.calibration_step(A, measured, basis.identity(), basis)
    np.testing.assert_allclose(F @ C[:, :1] - A[:, :1], (A - measured)[:, :1], atol=1e-12)


def test_an_older_model_file_can_be_calibrated(tmp_path):
    from bodyshape_app.model import resolve_model_path
    from model_builder.build import calibrate_model_file

    out = calibrate_model_file(resolve_model_path("female"), tmp_path / "f.npz", passes=1,
                               max_bodies=45)
    model = ShapeModel.load(out)
    assert model.calibration is not None and model.metadata["calibration"]["bodies"] == 45
    np.testing.assert_array_equal(model.train_attributes,
                                  ShapeModel.load("female").train_attributes)
