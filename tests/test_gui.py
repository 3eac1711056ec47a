"""The real window, driven with pytest-qt under a virtual display (xvfb-run)."""

import os

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(
    not os.environ.get("DISPLAY"),
    reason="GUI tests need a display: run the suite under xvfb-run (the README's command)")


@pytest.fixture()
def window(qtbot):
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.qt.main_window import MainWindow

    win = MainWindow(ShapeModel.load("male"))
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    errors = []
    win.show_error = lambda title, message: errors.append((title, message))
    win.errors = errors
    yield win
    win.close()


def drag(qtbot, win, name, value):
    """Move a slider as a user would: press, move, release; wait for the frame."""
    row = win.panel.rows[name]
    before = len(win.frame_times)
    with qtbot.waitSignal(win.frame_rendered, timeout=5000):
        row.slider.sliderPressed.emit()
        assert row.dragging and win.panel.dragging
        row.slider.setValue(row._to_slider(value))
        row.slider.sliderReleased.emit()
        assert not row.dragging
    assert len(win.frame_times) > before and not win._pending


def test_slider_reshapes_the_body_and_the_readout(qtbot, window):
    st = window.state
    top_before = float(window.scene.mesh.points[:, 1].max())
    drag(qtbot, window, "stature", 1.90)
    assert st.measured["stature"] == pytest.approx(1.90, abs=0.003)  # slider steps ~0.5 mm
    assert float(window.scene.mesh.points[:, 1].max()) > top_before + 0.1
    label = window.panel.rows["stature"].measured_label.text()
    assert label.startswith("measured 19") and label.endswith("cm")
    # The others followed the population trend: a taller man is heavier.
    assert st.measured["weight"] > 86
    assert window.frame_times[-1]["render"] > 0


def test_held_attribute_stays(qtbot, window):
    st = window.state
    stature = st.measured["stature"]
    window.panel.rows["stature"].hold.setChecked(True)
    assert "stature" in st.holds
    drag(qtbot, window, "weight", 100.0)
    assert st.measured["weight"] == pytest.approx(100.0, abs=0.3)
    assert abs(st.measured["stature"] - stature) < 1e-3
    # With exact control off (the paper's linear update), within 3 mm.
    window.exact_box.setChecked(False)
    drag(qtbot, window, "weight", 70.0)
    assert abs(st.measured["stature"] - stature) < 3e-3


def test_undo_redo(qtbot, window):
    w0 = window.state.weights.copy()
    drag(qtbot, window, "hip_breadth", 0.30)
    w1 = window.state.weights.copy()
    assert not np.allclose(w0, w1)
    window.act_undo.trigger()
    np.testing.assert_allclose(window.state.weights, w0)
    window.act_redo.trigger()
    np.testing.assert_allclose(window.state.weights, w1)


@pytest.mark.slow
def test_open_individual_export_and_reload(qtbot, window, tmp_path):
    from bodyshape_app.measurement.measurer import measure
    from bodyshape_app.io.meshes import read_mesh, write_mesh
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.model.synthesis import synthesize

    model = ShapeModel.load("male")
    person = synthesize(model, {"stature": 1.70, "weight": 90.0}).vertices
    person = person + np.random.default_rng(0).normal(scale=1e-3, size=person.shape)
    src = tmp_path / "person.ply"
    write_mesh(src, person, model.faces)
    assert window.open_individual(src)
    truth = measure(read_mesh(src)[0])
    for name in ("stature", "weight", "waist_circumference"):
        assert window.state.measured[name] == pytest.approx(truth[name], rel=1e-4)
    # The individual's own detail is kept.
    np.testing.assert_allclose(window.state.vertices(), read_mesh(src)[0], atol=1e-5)
    drag(qtbot, window, "waist_circumference", truth["waist_circumference"] - 0.05)
    out = tmp_path / "edited.obj"
    assert window.export(out)
    back, faces = read_mesh(out)
    np.testing.assert_allclose(back, window.state.vertices(), atol=1e-5)
    assert measure(back)["waist_circumference"] == pytest.approx(
        truth["waist_circumference"] - 0.05, abs=3e-3)
    window.resolution_box.setCurrentText("fine")
    fine = tmp_path / "fine.ply"
    assert window.export(fine)
    assert len(read_mesh(fine)[0]) == 53514
    assert not window.errors


def test_render_contains_a_body(qtbot, window, tmp_path):
    path = tmp_path / "shot.png"
    assert window.screenshot(path)
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    view = img[60:-40, : img.shape[1] * 2 // 3]  # the 3D view, left of the sliders
    skin = (np.abs(view - [212, 173, 143]).sum(axis=2) < 90)
    assert view.std() > 10  # not a blank or black image
    assert 0.03 < skin.mean() < 0.6  # a body, not nothing and not everything


def test_bad_files_give_a_dialog_and_change_nothing(qtbot, window, tmp_path):
    import trimesh

    w = window.state.weights.copy()
    box = tmp_path / "box.ply"
    trimesh.creation.box().export(box)
    assert not window.open_individual(box)
    assert "8 vertices" in window.errors[-1][1]
    junk = tmp_path / "model.npz"
    junk.write_bytes(b"PK\x03\x04 truncated")
    assert not window.open_model(junk)
    assert "truncated or damaged" in window.errors[-1][1]
    assert not window.export("/proc/no/such/dir/body.ply")
    assert window.errors[-1][0] == "Cannot export"
    assert not window.open_session(tmp_path / "nothing.json")
    np.testing.assert_allclose(window.state.weights, w)
    assert window.state.model.name == "male"
    # ... and the window keeps working.
    drag(qtbot, window, "stature", 1.80)
    assert window.state.measured["stature"] == pytest.approx(1.80, abs=0.003)


def test_session_roundtrip_and_units(qtbot, window, tmp_path):
    window.panel.rows["weight"].hold.setChecked(True)
    drag(qtbot, window, "stature", 1.85)
    path = tmp_path / "s.json"
    assert window.save_session(path)
    measured = dict(window.state.measured)
    window.reset()
    assert window.state.measured["stature"] != pytest.approx(measured["stature"], abs=0.01)
    assert window.open_session(path)
    assert window.state.holds == {"weight"}
    assert window.state.measured["stature"] == pytest.approx(measured["stature"], abs=1e-6)
    window.set_units("imperial")
    row = window.panel.rows["stature"]
    assert row.unit_label.text() == "in"
    assert row.spin.value() == pytest.approx(1.85 / 0.0254, abs=0.1)


def test_population_switch(qtbot, window):
    window.set_population("female")
    assert window.state.model.name == "female"
    assert "cupsize" not in window.panel.rows  # rows rebuilt from the new model
    assert set(window.panel.rows) == set(window.state.model.attribute_names)


def test_plausibility_warns_far_outside_the_data(qtbot, window):
    assert window.plausibility.text().startswith(" Plausibility: typical")
    window.exact_box.setChecked(False)
    for name, value in (("stature", 1.95), ("hip_breadth", 0.24), ("waist_circumference", 1.25)):
        window.panel.rows[name].hold.setChecked(True)
        drag(qtbot, window, name, value)
    assert "far outside the data" in window.plausibility.text()


@pytest.mark.slow
def test_explore_plots_follow_the_sliders(qtbot, window):
    window.act_explore.trigger()
    qtbot.waitUntil(window.explore.isVisible)
    scatter = window.explore.scatter
    scatter.x_box.setCurrentText("stature")
    scatter.y_box.setCurrentText("weight")
    x0, y0 = scatter.marker.get_data()
    drag(qtbot, window, "stature", 1.88)
    x1, y1 = scatter.marker.get_data()
    assert x1[0] == pytest.approx(188.0, abs=0.5) and x1[0] > x0[0] + 5
    assert y1[0] > y0[0]  # a taller man, following the trend, is heavier
    comp = window.explore.component
    assert comp.marker.get_data()[1][0] == pytest.approx(window.state.weights[0])
    # The typical values follow the holds.
    window.panel.rows["stature"].hold.setChecked(True)
    table = window.explore.typical.table
    row = window.state.model.attribute_names.index("stature")
    assert table.item(row, 2).text() == "given"


@pytest.mark.slow
def test_trend_strip_window(qtbot, window, tmp_path):
    window.panel.rows["weight"].hold.setChecked(True)
    dialog = window.open_trend()
    qtbot.addWidget(dialog)
    with qtbot.waitSignal(dialog.drawn, timeout=10000):
        pass  # the first strip is drawn once the dialog has its size
    assert len(dialog.bodies) == 5
    weights = [window.state.model.measurer(v)["weight"] for _, v in dialog.bodies]
    assert max(weights) - min(weights) < 1.0  # weight held along the strip
    out = tmp_path / "strip.png"
    dialog.save(out)
    from PIL import Image

    img = Image.open(out)
    assert img.width > img.height  # a strip
    dialog.close()


def test_session_names_a_bundled_model_by_name(window, tmp_path):
    import json

    assert window.save_session(tmp_path / "s.json")
    assert json.loads((tmp_path / "s.json").read_text())["model"] == "male"


@pytest.mark.slow
def test_camera_never_moves_on_update(qtbot, window):
    window.plotter.camera.azimuth = 30
    before = window.plotter.camera_position
    drag(qtbot, window, "stature", 1.92)
    window.set_population("female")
    window.state.reset()
    assert window.plotter.camera_position == before


@pytest.mark.slow
def test_imperial_units_reach_the_explore_panel_and_the_trend_strip(qtbot, window):
    from PySide6 import QtGui

    imperial = next(a for a in window.findChildren(QtGui.QAction)
                    if a.text() == "Imperial (in, lb)")
    imperial.trigger()  # View > Units > Imperial
    window.act_explore.trigger()
    qtbot.waitUntil(window.explore.isVisible)
    scatter = window.explore.scatter
    scatter.x_box.setCurrentText("stature")
    scatter.y_box.setCurrentText("weight")
    assert scatter.ax.get_xlabel() == "stature (in)"
    assert scatter.ax.get_ylabel() == "weight (lb)"
    x, y = scatter.marker.get_data()
    assert x[0] == pytest.approx(window.state.measured["stature"] / 0.0254, rel=1e-6)
    assert y[0] == pytest.approx(window.state.measured["weight"] / 0.45359237, rel=1e-6)
    assert window.explore.component.ax.get_xlabel() == "stature (in)"
    table = window.explore.typical.table
    cells = [table.item(r, 1).text() for r in range(table.rowCount())]
    names = window.state.model.attribute_names
    assert cells[names.index("stature")].endswith(" in")
    assert cells[names.index("weight")].endswith(" lb")
    assert not any("cm" in c or "kg" in c for c in cells)
    # Back to metric: the chosen axes stay, in cm.
    window.set_units("metric")
    assert scatter.x_box.currentText() == "stature"
    assert scatter.ax.get_xlabel() == "stature (cm)"
    window.set_units("imperial")
    dialog = window.open_trend()
    qtbot.addWidget(dialog)
    with qtbot.waitSignal(dialog.drawn, timeout=10000):
        pass  # the first strip is drawn once the dialog has its size
    assert len(dialog.bodies) == 5
    assert all(label.endswith(" in") for label, _ in dialog.bodies
               if label.startswith("stature"))
    assert all(" cm" not in label for label, _ in dialog.bodies)
    dialog.close()


def test_plausibility_label_says_how_many_are_further_out(qtbot, window):
    import re

    text = window.plausibility.text()
    m = re.fullmatch(r" Plausibility: typical: (\d+) % of people are further from the average ",
                     text)
    assert m, text
    assert int(m.group(1)) == round(100 * (1 - window.state.typicality))


def test_bad_individual_mentions_the_edit_only_when_there_is_one(qtbot, window, tmp_path):
    import trimesh

    box = tmp_path / "box.ply"
    trimesh.creation.box().export(box)
    assert not window.open_individual(box)  # nothing edited yet
    assert "unchanged" not in window.errors[-1][1]
    drag(qtbot, window, "stature", 1.85)
    assert not window.open_individual(box)
    assert "The body you were editing is unchanged." in window.errors[-1][1]


def test_pose_chooser_skeleton_overlay_and_rigged_export(qtbot, window, tmp_path):
    import pygltflib

    stature = window.state.measured["stature"]
    standing = float(np.ptp(window.scene.mesh.points[:, 1]))
    with qtbot.waitSignal(window.frame_rendered, timeout=5000):
        window.poses.pose_box.setCurrentText("seated")
    pts = np.asarray(window.scene.mesh.points)
    assert pts[:, 1].min() == pytest.approx(0.0, abs=1e-3) and np.ptp(pts[:, 1]) < 0.8 * standing
    assert window.state.measured["stature"] == stature          # measured at rest
    with qtbot.waitSignal(window.frame_rendered, timeout=5000):
        window.poses.skeleton_box.setChecked(True)
    assert window.poses.skeleton_actor is not None
    out = tmp_path / "seated.glb"
    assert window.export(out, rig="mixamo") and not window.errors
    g = pygltflib.GLTF2().load(str(out))
    assert g.nodes[g.skins[0].skeleton].name == "mixamorig:Hips"
    with qtbot.waitSignal(window.frame_rendered, timeout=5000):
        window.poses.pose_box.setCurrentText("a-pose")
    with qtbot.waitSignal(window.frame_rendered, timeout=5000):
        window.poses.skeleton_box.setChecked(False)
    assert window.poses.skeleton_actor is None
    np.testing.assert_allclose(window.scene.mesh.points, window.state.vertices(), atol=1e-6)


def test_a_drag_touches_only_the_rows_on_show_and_never_relayouts(qtbot, window):
    # While a slider is dragged, only the rows on show change their widgets
    # and nothing lays the window out again (a frame repaints what moved);
    # the rows out of sight catch up on the release.
    from PySide6 import QtCore, QtWidgets

    panel, st = window.panel, window.state
    hidden = panel.rows["chest_breadth"]          # a collapsed group's row
    assert "chest_breadth" not in panel.visible_names()
    layouts = []

    class Spy(QtCore.QObject):
        def eventFilter(self, obj, event):
            if event.type() == QtCore.QEvent.Type.LayoutRequest:
                layouts.append((type(obj).__name__, obj.objectName(), type(obj.parent()).__name__ if obj.parent() else None))
            return False

    spy = Spy()
    row = panel.rows["stature"]
    qtbot.wait(50)          # the window's first layout passes, before the drag
    row.slider.sliderPressed.emit()
    touched = []
    real_show = hidden.show_value
    hidden.show_value = lambda *a: touched.append(a)
    app = QtWidgets.QApplication.instance()
    app.installEventFilter(spy)
    try:
        for value in (1.80, 1.84, 1.88):
            with qtbot.waitSignal(window.frame_rendered, timeout=5000):
                row.slider.setValue(row._to_slider(value))
            qtbot.wait(20)     # the frame's paint and any layout pass
    finally:
        app.removeEventFilter(spy)
    assert layouts == []
    assert touched == []                       # out of sight: not even asked
    hidden.show_value = real_show
    with qtbot.waitSignal(window.frame_rendered, timeout=5000):
        row.slider.sliderReleased.emit()
    qtbot.waitUntil(lambda: not st.measured_stale, timeout=5000)
    unit = "cm"
    assert hidden.measured_label.text() == \
        f"measured {100 * st.measured['chest_breadth']:.1f} {unit}"   # caught up


def _posed_scan_file(tmp_path, n_points=120_000):
    """A simulated scan of a man standing with his arms and head turned (no markers)."""
    from bodyshape_app.fitting.scan import write_point_cloud
    from bodyshape_app.mesh.template import load_template
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.model.synthesis import synthesize
    from model_builder.fitting.simulate import simulate_scan
    from model_builder.fitting.simulate_pose import pose_person

    truth = synthesize(ShapeModel.load("male"), {"stature": 1.84, "weight": 80.0}).vertices
    posed = pose_person(truth, {"shoulder_abduction.L": 18.0, "shoulder_abduction.R": -12.0,
                                "elbow_flexion.R": 25.0, "head_turn": 9.0})
    tpl = load_template()
    sc = simulate_scan(posed, tpl.faces, tpl.landmarks, n_points=n_points, seed=5)
    path = tmp_path / "scan.ply"
    write_point_cloud(path, sc.points, sc.normals)
    return path


@pytest.mark.slow
def test_open_scan_fits_in_the_background_and_opens_the_person(qtbot, window, tmp_path):
    path = _posed_scan_file(tmp_path)
    job = window.open_scan(path)
    assert job.isRunning()                       # the window is not blocked ...
    qtbot.waitUntil(lambda: window.scan_dialog.maximum() > 0, timeout=60_000)  # ... it counts
    qtbot.waitUntil(lambda: job.isFinished(), timeout=180_000)
    qtbot.waitUntil(lambda: window.state.source == "scan.ply (fitted)", timeout=10_000)
    assert not window.errors
    assert window.state.measured["stature"] == pytest.approx(1.84, abs=0.01)
    assert window.state.measured["weight"] == pytest.approx(80.0, abs=1.5)
    assert "fitted in" in window.statusBar().currentMessage()
    # The crown the scan did not see: stature is marked the model's, the waist not.
    assert "stature" in window.state.unseen
    assert window.panel.rows["stature"].label.text().endswith("°")
    assert "°" not in window.panel.rows["waist_circumference"].label.text()
    drag(qtbot, window, "weight", 90.0)          # the person, edited
    assert window.state.measured["weight"] == pytest.approx(90.0, abs=1.0)
    window.undo()
    assert window.state.measured["weight"] == pytest.approx(80.0, abs=1.5)


def test_an_individual_with_its_seen_file_marks_what_its_scan_missed(qtbot, window, tmp_path):
    from bodyshape_app.io.meshes import write_mesh
    from bodyshape_app.io.seen_file import seen_document, seen_path
    import json

    model = window.state.model
    person = model.vertices(np.zeros(model.n_components))
    src = tmp_path / "fitted.ply"
    write_mesh(src, person, model.faces)
    seen = np.ones(len(person), bool)
    seen[person[:, 1] > person[:, 1].max() - 0.03] = False          # the crown
    seen[person[:, 1] < 0.02] = False                                # the soles
    seen_path(src).write_text(json.dumps(seen_document(seen, src)))
    assert window.open_individual(src)
    row = window.panel.rows["stature"]
    assert row.label.text().endswith("°") and "did not see" in row.toolTip()
    assert "did not see" not in window.panel.rows["waist_circumference"].toolTip()
    assert "come from the model" in window.statusBar().currentMessage()
    assert "°" not in window.panel.rows["waist_circumference"].label.text()
    window.undo()                                # back to the average: nothing marked
    assert window.state.source == "average" and not window.state.unseen
    assert not row.label.text().endswith("°")
    window.redo()
    assert window.state.source == "fitted.ply" and row.label.text().endswith("°")
    assert not window.errors


@pytest.mark.slow
def test_cancel_stops_the_fit_and_keeps_the_body(qtbot, window, tmp_path):
    path = _posed_scan_file(tmp_path, n_points=60_000)
    w = window.state.weights.copy()
    job = window.open_scan(path)
    qtbot.waitUntil(lambda: window.scan_dialog.value() > 0, timeout=60_000)
    from PySide6 import QtWidgets

    window.scan_dialog.findChild(QtWidgets.QPushButton).click()      # the dialog's Cancel
    qtbot.waitUntil(lambda: job.isFinished(), timeout=60_000)
    qtbot.wait(100)
    assert not window.errors
    assert "cancelled" in window.statusBar().currentMessage()
    np.testing.assert_allclose(window.state.weights, w)


def test_a_raw_scan_is_no_individual_but_the_error_says_open_scan(qtbot, window, tmp_path):
    from bodyshape_app.fitting.scan import write_point_cloud

    path = tmp_path / "cloud.ply"
    write_point_cloud(path, np.random.default_rng(0).normal(size=(5000, 3)))
    assert not window.open_individual(path)
    assert "Open scan" in window.errors[-1][1]
