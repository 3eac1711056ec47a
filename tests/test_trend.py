"""The body measures what the people it stands for measure: the trend in measurement space."""

import numpy as np
import pytest

from bodyshape_app.model import regression
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.model_file import save_model
from bodyshape_app.app.state import AppState
from bodyshape_app.model.edit import edit_body
from bodyshape_app.model.synthesis import synthesize
from model_builder.build import curvature, curvature_model_file

GIRTHS = ("chest_circumference", "waist_circumference", "hip_circumference",
          "neck_circumference", "thigh_circumference")


def _arrays(model, **changes):
    out = dict(mean=model.mean, components=model.components, stdev=model.stdev,
               faces=model.faces, train_weights=model.train_weights,
               train_attributes=model.train_attributes, metadata=model.metadata)
    return {**out, **changes}


@pytest.fixture(scope="module")
def male():
    """The bundled male model as a file without curvature has it."""
    return ShapeModel.from_arrays(**_arrays(ShapeModel.load("male")))


@pytest.fixture(scope="module")
def curved(male):
    """The same model with its measurements' curvature (as the builder writes it)."""
    return ShapeModel.from_arrays(**_arrays(male, curvature=curvature(male)))


def _shortfall(model, people, given, shift=True):
    """Mean over people of (the body's girths - their conditional expectation), m."""
    out = []
    for a in people:
        values = {n: a[model.attribute_names.index(n)] for n in given}
        expected, _ = model.conditional(values)
        w = model.predict_weights(values)
        if not shift:
            w = w - model.gap_shift(sorted(values, key=model.attribute_names.index))
        got = model.measurer(model.vertices(w))
        out.append([got[g] - expected[model.attribute_names.index(g)] for g in GIRTHS])
    return dict(zip(GIRTHS, np.mean(out, axis=0)))


@pytest.mark.slow
@pytest.mark.parametrize("given", [[], ["stature", "weight"]])
def test_the_unrequested_girths_measure_their_conditional_expectation(curved, given):
    people = curved.train_attributes[::9]
    before = _shortfall(curved, people, given, shift=False)
    after = _shortfall(curved, people, given)
    # An average of shapes has a smaller waist than the average waist ...
    assert before["waist_circumference"] < -0.005
    # ... which the shift adds back.
    for g in GIRTHS:
        assert abs(after[g]) < 0.003, (g, after[g])
        assert abs(after[g]) <= abs(before[g]) + 0.001, g


def test_the_average_body_measures_the_average(male, curved):
    for model in (male, curved):
        body = synthesize(model, {})
        for g in GIRTHS:
            assert body.achieved[g] == pytest.approx(model.attribute(g).mean, abs=0.003), g


def test_requests_are_met_and_edits_stay_linear(curved):
    body = synthesize(curved, {"stature": 1.82, "weight": 84.0})
    assert body.achieved["stature"] == pytest.approx(1.82, abs=0.005)
    assert body.achieved["weight"] == pytest.approx(84.0, abs=1.5)
    # The shift depends only on what is given: an edit is the paper's
    # w + M (a' - a), and lands on the body synthesized for the new values.
    w = curved.edit(body.weights, {"weight": 90.0}, {"stature": 1.82, "weight": 84.0},
                    hold=["stature"])
    again = synthesize(curved, {"stature": 1.82, "weight": 90.0})
    np.testing.assert_allclose(w, again.weights, atol=1e-9)
    exact = synthesize(curved, {"stature": 1.82, "weight": 84.0}, exact=True)
    assert exact.achieved["stature"] == pytest.approx(1.82, abs=1e-3) and not exact.message
    assert exact.achieved["weight"] == pytest.approx(84.0, abs=0.1)


def test_an_exact_edit_keeps_holds(curved):
    start = synthesize(curved, {"stature": 1.76, "weight": 80.0})
    edited = edit_body(curved, start.vertices, {"weight": 86.0}, hold=["stature"], exact=True)
    assert edited.achieved["weight"] == pytest.approx(86.0, abs=0.1)
    assert edited.achieved["stature"] == pytest.approx(start.achieved["stature"], abs=1e-3)


def test_the_app_drag_follows_the_trend_in_measurement_space(curved):
    state = AppState(curved)
    held = state.measured["weight"]
    state.set_hold("weight", True)
    for stature in np.linspace(1.74, 1.86, 4):
        state.set_value("stature", float(stature), remeasure=False)
    state.remeasure()
    assert state.measured["stature"] == pytest.approx(1.86, abs=1e-3)
    assert state.measured["weight"] == pytest.approx(held, abs=0.1)
    values = {"stature": 1.86, "weight": state.measured["weight"]}
    fresh = synthesize(curved, values, exact=True)
    expected, cov = curved.conditional(values)
    for g in GIRTHS:
        i = curved.attribute_names.index(g)
        sd = np.sqrt(cov[i, i])
        # The drag ends where a body synthesized for its values starts ...
        assert abs(state.measured[g] - fresh.achieved[g]) < 0.25 * sd, g
        # ... among the girths people of those values have.
        assert abs(state.measured[g] - expected[i]) < 0.5 * sd, g


@pytest.mark.slow
def test_curvature_round_trips_and_old_files_still_load(male, curved, tmp_path):
    path = save_model(tmp_path / "c.npz", **_arrays(curved, curvature=curved.curvature))
    again = ShapeModel.load(path)
    np.testing.assert_allclose(again.curvature, curved.curvature, rtol=1e-6,
                               atol=1e-6 * np.abs(curved.curvature).max())
    np.testing.assert_allclose(again.predict_weights({"stature": 1.8}),
                               curved.predict_weights({"stature": 1.8}), atol=1e-4)
    old = ShapeModel.load(save_model(tmp_path / "old.npz", **_arrays(male)))
    assert old.curvature is None
    np.testing.assert_allclose(old.predict_weights({"stature": 1.8}),
                               male.predict_weights({"stature": 1.8}), atol=1e-4)
    assert curvature_model_file(tmp_path / "old.npz", tmp_path / "new.npz").is_file()
    assert ShapeModel.load(tmp_path / "new.npz").curvature.shape == curved.curvature.shape


@pytest.mark.parametrize("bad, message", [
    (lambda h: h[:-1], "'curvature' has shape"),
    (lambda h: np.where(h == h.max(), np.nan, h), "'curvature' contains NaN"),
])
def test_a_bad_curvature_is_refused_by_name(curved, tmp_path, bad, message):
    with pytest.raises(BodyShapeError, match=message):
        save_model(tmp_path / "bad.npz", **_arrays(curved, curvature=bad(curved.curvature)))


def test_too_few_bodies_for_a_shift(male):
    few = ShapeModel.from_arrays(**_arrays(male, train_weights=male.train_weights[:20],
                                           train_attributes=male.train_attributes[:20]))
    np.testing.assert_array_equal(few.gap_shift(["stature"]), 0.0)


def test_the_gap_shrinks_with_the_curvature_left():
    # Two shape directions, the measurement curved along the first only:
    # pinning the first leaves no gap, pinning the second all of it.
    H = np.array([[[2.0, 0.0], [0.0, 0.0]]])
    full = np.eye(2)
    first_pinned, second_pinned = np.diag([0.0, 1.0]), np.diag([1.0, 0.0])
    gap = np.array([0.01])
    assert regression.average_gap(gap, first_pinned, full, H) == pytest.approx(0.0)
    assert regression.average_gap(gap, second_pinned, full, H) == pytest.approx(0.01)
    # Without curvature: the share of shape variance left.
    assert regression.average_gap(gap, second_pinned, full) == pytest.approx(0.005)
    # The residual covariance of a shape that is an attribute is zero there.
    rng = np.random.default_rng(4)
    Z = rng.normal(size=(200, 2))
    cov = regression.residual_cov(Z, Z[:, :1] * 3.0 + 1.0, [0])
    assert cov[0, 0] == pytest.approx(0.0, abs=1e-12) and cov[1, 1] > 0.5


def test_the_gap_step_adds_the_gap_in_the_strong_directions():
    J = np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.001]])
    gap = np.array([0.5, 0.3, 0.2])
    step = regression.gap_step(J, gap, np.ones(3))
    # The first two are met; the third moves with a direction too weak to use.
    np.testing.assert_allclose((J @ step)[:2], gap[:2], atol=1e-12)
    assert step[2] == 0.0
