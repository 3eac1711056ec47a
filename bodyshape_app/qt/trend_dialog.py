"""A strip of bodies along one attribute (the paper's Fig. 3), in a 3D view."""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets
from pyvistaqt import QtInteractor

from ..population import explore
from ..core.errors import BodyShapeError
from ..render.scene import render_strip
from ..app.state import AppState
from ..core.units import fmt


class TrendDialog(QtWidgets.QDialog):
    """Bodies from an attribute's 5th to 95th percentile, the held ones fixed.

    The held attributes are the main window's holds, at their current values;
    the others follow the population trend.  The labels follow the state's
    unit system (connected while the dialog is open).
    """

    #: After each strip is drawn.
    drawn = QtCore.Signal()

    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Trend strip")
        self.resize(1200, 620)
        self.state = state
        self.attr = QtWidgets.QComboBox()
        self.attr.setObjectName("trend_attribute")
        self.attr.addItems([n for n in state.model.attribute_names if n not in state.holds])
        self.count = QtWidgets.QSpinBox()
        self.count.setRange(2, 9)
        self.count.setValue(5)
        self.held = QtWidgets.QLabel()
        draw = QtWidgets.QPushButton("Draw")
        save = QtWidgets.QPushButton("Save PNG…")
        top = QtWidgets.QHBoxLayout()
        for w in (QtWidgets.QLabel("vary"), self.attr, QtWidgets.QLabel("bodies"), self.count,
                  self.held, draw, save):
            top.addWidget(w)
        top.insertStretch(5, 1)
        self.plotter = QtInteractor(self, multi_samples=0, auto_update=False)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(self.plotter.interactor, 1)
        draw.clicked.connect(self.draw)
        save.clicked.connect(self.save_dialog)
        self.bodies = []
        state.events.units.connect(self._on_units)
        # Draw once the dialog has its size: the camera framing depends on it.
        QtCore.QTimer.singleShot(0, self.draw)

    def draw(self) -> None:
        name = self.attr.currentText()
        hold = self.state.held_values
        self.held.setText("held: " + (", ".join(hold) or "none (the others follow the trend)"))
        try:
            bodies = explore.trend_bodies(self.state.model, name, n=self.count.value(),
                                          hold=hold, exact=self.state.exact)
        except BodyShapeError as exc:
            QtWidgets.QMessageBox.critical(self, "Cannot draw the strip", str(exc))
            return
        unit = self.state.model.attribute(name).unit
        self.bodies = [(f"{name}\n{fmt(v, unit, self.state.units)}", verts)
                       for v, verts in bodies]
        self.plotter.clear_actors()  # clear() would also drop the lights
        render_strip(self.bodies, self.state.model.faces, None, plotter=self.plotter,
                     system=self.state.units)
        self.plotter.render()
        self.drawn.emit()

    def _on_units(self, _system: str) -> None:
        """Label the strip in the state's new unit system (redraws it)."""
        if self.isVisible():
            self.draw()

    def save(self, path) -> None:
        render_strip(self.bodies, self.state.model.faces, path, system=self.state.units)

    def save_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save strip", "strip.png",
                                                        "PNG images (*.png)")
        if path:
            try:
                self.save(path)
            except (OSError, BodyShapeError) as exc:
                QtWidgets.QMessageBox.critical(self, "Cannot save the strip", str(exc))

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        self.state.events.units.disconnect(self._on_units)
        self.plotter.close()
        super().closeEvent(event)
