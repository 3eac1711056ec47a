"""The Family window and the accommodation bar, driven with pytest-qt under a virtual display."""

import math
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

    win = MainWindow(ShapeModel.load("female"))
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    yield win
    win.close()


@pytest.mark.slow
def test_family_window_draws_the_family_and_opens_a_member(qtbot, window, tmp_path):
    window.exact_box.setChecked(False)  # the regression's bodies: quick
    dialog = window.open_family()
    qtbot.addWidget(dialog)
    errors = []
    dialog.show_error = lambda title, message: errors.append(message)
    with qtbot.waitSignal(dialog.drawn, timeout=20000):
        pass  # the first family is drawn once the window has its size
    assert [m.point.role for m in dialog.members] == ["centre", "pc1+", "pc1-", "pc2+", "pc2-"]
    assert dialog.table.rowCount() == 5
    assert dialog.table.item(1, 2).text().endswith(" cm")
    # Every member is in the view: five bodies beside the floor and ruler.
    assert len([a for a in dialog.plotter.renderer.actors if a.startswith("body")]) == 5
    # Open the tall, heavy one in the main window: its key values held.
    tall = dialog.members[1]
    dialog.table.cellDoubleClicked.emit(1, 0)
    st = window.state
    assert st.holds == {"stature", "weight"}
    assert st.measured["stature"] == pytest.approx(tall.measured["stature"], abs=1e-6)
    assert st.source == "family female_pc1_plus"
    assert window.population.currentText() == "female"
    # An ellipse of three dimensions is refused; the family stays.
    dialog.dims.setText("stature,weight,hip_breadth")
    dialog.method.setCurrentText("ellipse")
    assert not dialog.draw()
    assert "two-dimensional ellipse" in errors[-1]
    assert len(dialog.members) == 5
    # Both sexes, points around the ellipse: each sex its own.
    dialog.who.setCurrentText("all")
    dialog.dims.setText("stature,weight")
    dialog.points.setValue(3)
    with qtbot.waitSignal(dialog.drawn, timeout=20000):
        assert dialog.draw()
    assert [m.sex for m in dialog.members] == ["female"] * 3 + ["male"] * 3
    dialog.save(tmp_path / "fam")
    assert (tmp_path / "fam" / "family.png").exists()
    dialog.close()


def test_the_accommodation_bar_shows_the_share_inside_the_limits(qtbot, window):
    from bodyshape_app.population.statistics import load_population

    bar = window.accommodation
    pop = load_population()
    mu, sd = pop.mean("female")[0], math.sqrt(pop.cov("female")[0, 0])
    with qtbot.waitSignal(bar.computed):
        bar.edit.setText(f"stature<={100 * (mu + sd):.4f}")  # in cm, as the sliders show
        bar.edit.editingFinished.emit()
    (share,) = bar.shares
    assert share.share == pytest.approx(0.8413, abs=1e-4)
    assert bar.result.text().startswith("inside: women 84.1 %")
    # A combined model: both sexes and their mix.
    window.set_population("all")
    assert [s.who for s in bar.shares] == ["female", "male", "mixed"]
    assert bar.shares[2].share == pytest.approx(np.mean([s.share for s in bar.shares[:2]]))
    # Imperial: typed in inches; a slip is said, not computed.
    window.set_units("imperial")
    with qtbot.waitSignal(bar.computed):
        bar.edit.setText("stature<=190")
        bar.edit.editingFinished.emit()
    assert bar.shares == [] and "did you mean" in bar.result.text()
