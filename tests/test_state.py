"""The app's state without Qt: what the window binds to."""

import numpy as np
import pytest

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import write_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.app.session import read_session
from bodyshape_app.app.state import AppState


@pytest.fixture()
def state():
    return AppState(ShapeModel.load("male"))


def test_follow_hold_and_exact(state):
    events = []
    state.events.body.connect(lambda _weights: events.append("body"))
    st0 = state.measured["stature"]
    state.set_value("weight", 100.0)
    assert events[-1] == "body"
    assert state.measured["weight"] == pytest.approx(100.0, abs=0.1)
    assert state.measured["stature"] > st0 + 0.01  # followed the trend
    state.set_hold("stature", True)
    held = state.measured["stature"]
    state.set_value("weight", 70.0)
    assert abs(state.measured["stature"] - held) < 1e-3
    assert state.requested == {"stature": pytest.approx(held), "weight": 70.0}


def test_deferred_measurement(state):
    state.set_value("stature", 1.85, remeasure=False)
    assert state.measured_stale
    assert state.measured["stature"] == pytest.approx(1.85, abs=1e-3)  # the solver's
    state.remeasure()
    assert not state.measured_stale


def test_undo_redo_and_reset(state):
    w0 = state.weights.copy()
    state.set_value("hip_breadth", 0.30, undoable=True)
    w1 = state.weights.copy()
    assert state.undo() and np.allclose(state.weights, w0)
    assert state.redo() and np.allclose(state.weights, w1)
    state.reset()
    assert np.allclose(state.weights, w0) and state.can_undo


def test_individual_keeps_its_detail_and_session_roundtrip(state, tmp_path):
    model = state.model
    v = model.vertices(model.stdev * 0.5)
    v[200] += [0, 0, 0.01]  # a detail outside the model
    path = tmp_path / "person.ply"
    write_mesh(path, v, model.faces)
    state.load_individual(path)
    np.testing.assert_allclose(state.vertices(), v, atol=1e-5)
    state.set_value("waist_circumference", state.measured["waist_circumference"] + 0.03)
    assert state.vertices()[200, 2] - model.vertices(state.weights)[200, 2] == \
        pytest.approx(0.01, abs=1e-3)
    state.save_session(tmp_path / "s.json")
    other = AppState(ShapeModel.load("male"))
    other.load_session(read_session(tmp_path / "s.json"))
    np.testing.assert_allclose(other.vertices(), state.vertices(), atol=1e-6)


def test_bad_input_changes_nothing(state, tmp_path):
    w = state.weights.copy()
    with pytest.raises(BodyShapeError):
        state.set_value("stature", float("nan"))
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(BodyShapeError, match="not a BodyShape session"):
        read_session(tmp_path / "bad.json")
    np.testing.assert_allclose(state.weights, w)


def test_switch_population_keeps_measurements(state):
    state.set_value("stature", 1.70)
    state.set_model(ShapeModel.load("female"))
    assert state.model.name == "female"
    assert state.measured["stature"] == pytest.approx(1.70, abs=0.01)


def test_each_field_has_its_own_signal(state):
    seen = []
    for signal in state.events:
        signal.connect(lambda value, n=signal.name: seen.append(n))
    state.set_exact(False)
    assert seen == ["exact"]
    state.set_exact(False)  # no change, no signal
    state.units = "imperial"
    assert seen == ["exact", "units"]
    with pytest.raises(BodyShapeError, match="unknown unit system"):
        state.set_units("cubits")
    seen.clear()
    state.set_hold("stature", True)
    state.set_value("weight", 80.0, undoable=True)
    assert seen == ["holds", "history", "body", "measured"]
    seen.clear()
    state.undo()
    assert seen == ["body", "measured", "history"]
    seen.clear()
    state.set_model(ShapeModel.load("female"))
    assert seen[0] == "model" and "body" in seen and "measured" in seen


def test_disconnect_and_block(state):
    got = []
    state.events.body.connect(got.append)
    state.set_value("weight", 80.0)
    assert len(got) == 1 and got[0] is state.weights
    with state.events.body.blocked():
        state.set_value("weight", 82.0)
    assert len(got) == 1
    state.events.body.disconnect(got.append)
    state.events.body.disconnect(got.append)  # not connected: nothing happens
    state.set_value("weight", 84.0)
    assert len(got) == 1


def test_plausibility_comes_from_the_state(state):
    p = state.plausibility
    assert p.level == "typical" and p.text.startswith("typical: ")
    assert p.further == pytest.approx(1 - state.typicality)
    state.set_exact(False)
    for name, value in (("stature", 1.95), ("hip_breadth", 0.24), ("waist_circumference", 1.25)):
        state.set_hold(name, True)
        state.set_value(name, value)
    assert state.plausibility.level == "far"
    assert state.plausibility.text.startswith("far outside the data")


def test_a_writer_blocks_only_its_own_handler(state):
    mine, theirs = [], []
    state.events.exact.connect(mine.append)
    state.events.exact.connect(theirs.append)
    with state.events.exact.blocked(mine.append):
        state.set_exact(False)
    assert mine == [] and theirs == [False]
    state.set_exact(True)
    assert mine == [True] and theirs == [False, True]
    state.events.disconnect(mine.append)
    state.set_exact(False)
    assert mine == [True]


def test_a_widget_binding_disconnects_just_what_it_connected(state):
    ours, other = [], []
    state.events.units.connect(other.append)
    unbind = state.events.connect(units=ours.append, exact=ours.append)
    state.set_units("imperial")
    state.set_exact(False)
    assert ours == ["imperial", False] and other == ["imperial"]
    unbind()
    state.set_units("metric")
    state.set_exact(True)
    assert ours == ["imperial", False] and other == ["imperial", "metric"]


def test_plausibility_judges_what_the_user_set(state):
    """A tall man of average weight is one in ten, not "more typical than everyone":
    the measurements nobody set follow the trend and are not counted."""
    model = state.model
    a = model.attribute("stature")
    state.set_hold("weight", True)
    state.set_value("stature", a.percentile(95))
    m = state.measured
    assert state.typicality == pytest.approx(model.attribute_typicality(
        {"stature": m["stature"], "weight": m["weight"]}))
    assert model.attribute_typicality(m) < 0.01 < 0.5 < state.typicality < 0.99
    assert state.plausibility.level == "typical"
    state.release_holds()
    state.reset()
    assert state.typicality == pytest.approx(model.attribute_typicality(state.measured))


def test_an_edited_individual_is_judged_on_all_its_measurements(state, tmp_path):
    """Its unset measurements are its own, not the trend's: they count."""
    model = state.model
    odd = int(np.argmax([model.typicality(w) for w in model.train_weights]))
    path = tmp_path / "odd.ply"
    write_mesh(path, model.vertices(model.train_weights[odd]), model.faces)
    state.load_individual(path)
    assert state.typicality == pytest.approx(model.attribute_typicality(state.measured))
    state.set_value("stature", state.measured["stature"] + 0.01)
    assert state.typicality == pytest.approx(model.attribute_typicality(state.measured))
    assert state.plausibility.level != "typical"


def test_state_cannot_go_stale(state):
    # What the state hands out is read-only: a change goes through the state,
    # which signals it (napari's evented model); a failed change signals nothing.
    seen = []
    for signal in state.events:
        signal.connect(lambda value, n=signal.name: seen.append((n, value)))
    with pytest.raises(AttributeError):
        state.holds.add("stature")
    with pytest.raises(TypeError):
        state.measured["stature"] = 2.0
    with pytest.raises(TypeError):
        state.requested["stature"] = 2.0
    with pytest.raises(ValueError, match="read-only"):
        state.weights[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        state.vertices()[0, 0] = 1.0
    assert seen == []
    with pytest.raises(BodyShapeError):
        state.set_value("stature", -1.0)
    assert seen == []
    state.source = "a scan"             # assigning a field is its change
    assert seen == [("source", "a scan")]
    seen.clear()
    state.set_value("weight", 80.0)
    names = [n for n, _ in seen]
    assert names == ["body", "measured"]
    body, measured = seen[0][1], seen[1][1]
    assert not body.flags.writeable
    with pytest.raises(TypeError):
        measured["weight"] = 1.0
    assert measured["weight"] == pytest.approx(80.0, abs=0.1)
    # The body shown is the one measured: vertices follow every change.
    np.testing.assert_allclose(state.vertices(), state.model.vertices(state.weights))
