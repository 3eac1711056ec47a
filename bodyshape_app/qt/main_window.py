"""The main window: a live 3D body beside one slider per attribute."""

from __future__ import annotations

import time

from PySide6 import QtCore, QtGui, QtWidgets
from pyvistaqt import QtInteractor

from ..core.errors import BodyShapeError
from ..model.model_file import BUNDLED
from ..model.shape_model import ShapeModel
from ..render.scene import VIEWS, BodyScene
from ..app.plausibility import plausibility_of
from ..app.state import AppState
from .accommodation_bar import AccommodationBar
from .explore_panel import ExplorePanel
from .file_actions import FileActions
from .family_window import FamilyWindow
from .pose_controls import PoseControls
from .sliders import SliderPanel
from .trend_dialog import TrendDialog

#: The plausibility label's colour for each level of :class:`bodyshape_app.app.state.Plausibility`.
PLAUSIBILITY_COLOURS = {"typical": "#070", "unusual": "#b60", "far": "#b00"}

#: The View > Units entries: unit system -> menu text.
UNIT_SYSTEMS = {"metric": "Metric (cm, kg)", "imperial": "Imperial (in, lb)"}


class MainWindow(FileActions, QtWidgets.QMainWindow):
    """BodyShape's window.

    Its widgets are bound to :attr:`state` (an :class:`AppState`): they
    connect to its fields' signals when made and disconnect when the window
    closes.  Slider events are coalesced: the latest requested value is
    applied by a zero-delay timer, so however fast events arrive, at most
    one solve and one render happen per pass of the event loop.

    Parameters
    ----------
    model : ShapeModel, optional
        The bundled combined model by default.

    Signals
    -------
    frame_rendered()
        After each render of the 3D view.
    """

    frame_rendered = QtCore.Signal()

    def __init__(self, model: ShapeModel | None = None, parent=None):
        super().__init__(parent)
        self.setWindowTitle("BodyShape")
        self.resize(1280, 860)
        self.state = AppState(model or ShapeModel.load("all"))
        self.resolution = "base"
        self.frame_times: list[dict] = []  # per-frame costs, for the benchmark
        self._pending: dict[str, float] = {}
        self._apply_timer = QtCore.QTimer(self)
        self._apply_timer.setSingleShot(True)
        self._apply_timer.setInterval(0)
        self._apply_timer.timeout.connect(self._apply_pending)
        # While a slider is dragged the readouts on show are re-measured at
        # most this often (the body itself is live); the rest once it stops.
        self._measure_timer = QtCore.QTimer(self)
        self._measure_timer.setSingleShot(True)
        self._measure_timer.setInterval(120)
        self._measure_timer.timeout.connect(self._remeasure)
        self._applying = False
        self._plausibility_colour = None

        central = QtWidgets.QWidget()
        lay = QtWidgets.QHBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        # No multi-sampling and no auto-update timer: both cost several
        # renders' worth per frame on a software renderer (STACK-NOTES).
        self.plotter = QtInteractor(central, multi_samples=0, auto_update=False)
        lay.addWidget(self.plotter.interactor, 1)
        self.panel = SliderPanel(self.state)
        self.panel.value_requested.connect(self.request_value)
        side = QtWidgets.QVBoxLayout()  # the sliders, and design limits beneath them
        side.addWidget(self.panel, 1)
        self.accommodation = AccommodationBar(self.state)
        side.addWidget(self.accommodation)
        lay.addLayout(side)
        self.setCentralWidget(central)

        self.scene = BodyScene(self.plotter, self.state.vertices(), self.state.faces())
        self.scene.set_view("front")
        # Made when first asked for: its plots redraw with every slider move.
        self.explore = None
        self.trend_dialog = self.family_window = None
        self._build_actions()
        self._build_toolbar()
        self._bind()
        self._render()

    # ------------------------------------------------------------------
    # Construction
    def _action(self, text, slot, shortcut=None, checkable=False, checked=False, tip=None):
        act = QtGui.QAction(text, self)
        if shortcut:
            act.setShortcut(QtGui.QKeySequence(shortcut))
        act.setCheckable(checkable)
        if checkable:
            act.setChecked(checked)
            act.toggled.connect(slot)
        else:
            act.triggered.connect(slot)
        if tip:
            act.setStatusTip(tip)
        return act

    def _build_actions(self) -> None:
        mb = self.menuBar()
        f = mb.addMenu("&File")
        self.act_open_individual = self._action(
            "Open &individual…", self.open_individual_dialog, "Ctrl+O",
            tip="Start from a mesh in template topology (a fitted scan, an export)")
        f.addAction(self.act_open_individual)
        f.addAction(self._action("Open s&can…", self.open_scan_dialog, "Ctrl+Shift+I",
                                 tip="Fit a raw scan (any pose, no markers) and edit the person"))
        f.addAction(self._action("Open &model…", self.open_model_dialog, "Ctrl+M"))
        f.addSeparator()
        f.addAction(self._action("&Export mesh…", self.export_dialog, "Ctrl+E"))
        f.addAction(self._action("Save &session…", self.save_session_dialog, "Ctrl+S"))
        f.addAction(self._action("Open s&ession…", self.open_session_dialog, "Ctrl+Shift+O"))
        f.addAction(self._action("Screens&hot…", self.screenshot_dialog, "Ctrl+P"))
        f.addSeparator()
        f.addAction(self._action("&Quit", self.close, "Ctrl+Q"))

        e = mb.addMenu("&Edit")
        self.act_undo = self._action("&Undo", self.undo, QtGui.QKeySequence.StandardKey.Undo)
        self.act_redo = self._action("&Redo", self.redo, QtGui.QKeySequence.StandardKey.Redo)
        e.addAction(self.act_undo)
        e.addAction(self.act_redo)
        e.addAction(self._action("Reset to &average", self.reset, "Ctrl+R"))
        e.addAction(self._action("Release all &holds", self.release_holds, "Ctrl+H"))

        v = mb.addMenu("&View")
        for i, name in enumerate(VIEWS, start=1):
            v.addAction(self._action(name.capitalize(), lambda _=False, n=name: self.set_view(n),
                                     str(i)))
        v.addSeparator()
        self.act_explore = self._action("&Explore panel", self.show_explore, "F2",
                                        checkable=True, checked=False)
        v.addAction(self.act_explore)
        v.addAction(self._action("&Trend strip…", self.open_trend, "Ctrl+T",
                                 tip="Bodies along one attribute, the held ones fixed"))
        v.addAction(self._action("Manikin &family…", self.open_family, "Ctrl+Shift+F",
                                 tip="Boundary manikins covering a share of the population"))
        v.addSeparator()
        self.act_ruler = self._action("Height &ruler", self.scene_show_ruler, "Ctrl+L",
                                      checkable=True, checked=True)
        v.addAction(self.act_ruler)
        units = v.addMenu("&Units")
        group = QtGui.QActionGroup(self)
        self.unit_actions: dict[str, QtGui.QAction] = {}
        for system, label in UNIT_SYSTEMS.items():
            act = self._action(label, lambda on, s=system: on and self.set_units(s),
                               checkable=True, checked=(system == self.state.units))
            group.addAction(act)
            units.addAction(act)
            self.unit_actions[system] = act

    def _build_toolbar(self) -> None:
        tb = self.addToolBar("Main")
        tb.setObjectName("main_toolbar")
        tb.addWidget(QtWidgets.QLabel(" Population: "))
        self.population = QtWidgets.QComboBox()
        self.population.setObjectName("population")
        self.population.addItems(["male", "female", "all"])
        self.population.setCurrentText(self.state.model.name
                                       if self.state.model.name in BUNDLED else "all")
        self.population.setToolTip("Switch between the bundled male, female and combined models")
        self.population.activated.connect(lambda _i: self.set_population(
            self.population.currentText()))
        tb.addWidget(self.population)
        tb.addSeparator()
        self.exact_box = QtWidgets.QCheckBox("exact")
        self.exact_box.setObjectName("exact")
        self.exact_box.setChecked(self.state.exact)
        self.exact_box.setToolTip("Make the measured values exactly the requested and held "
                                  "ones (off: the paper's linear regression)")
        self.exact_box.toggled.connect(self._exact_toggled)
        tb.addWidget(self.exact_box)
        tb.addSeparator()
        tb.addWidget(QtWidgets.QLabel(" Export: "))
        self.resolution_box = QtWidgets.QComboBox()
        self.resolution_box.setObjectName("resolution")
        self.resolution_box.addItems(["base", "fine"])
        self.resolution_box.setToolTip("base: the template's 13k vertices; fine: one Loop "
                                       "subdivision, 53k vertices (also shown in the view)")
        self.resolution_box.currentTextChanged.connect(self.set_resolution)
        tb.addWidget(self.resolution_box)
        tb.addSeparator()
        self.poses = PoseControls(tb, self.scene, self)
        self.poses.changed.connect(self._redraw)
        tb.addSeparator()
        self.plausibility = QtWidgets.QLabel()
        self.plausibility.setObjectName("plausibility")
        self.plausibility.setToolTip(
            "How typical the body's combination of measurements is for the model's "
            "population: the share of the training population whose measurements are "
            "nearer the average (Mahalanobis distance, chi-square) on the measurements you "
            "set or hold, or on all of them for the average or a loaded individual")
        # As wide as its longest line, fixed: a new text each frame of a drag
        # then repaints the label, not the toolbar's and the window's layout.
        metrics = self.plausibility.fontMetrics()
        longest = max((plausibility_of(t).text for t in (0.5, 0.99, 0.99999)), key=len)
        self.plausibility.setFixedSize(
            metrics.horizontalAdvance(f" Plausibility: {longest} ") + 16,
            self.plausibility.sizeHint().height())
        tb.addWidget(self.plausibility)
        self.source_label = QtWidgets.QLabel()
        self.statusBar().addPermanentWidget(self.source_label)

    def _bind(self) -> None:
        """Follow the state: each widget is updated from the field it shows."""
        self._unbind = self.state.events.connect(
            body=self._on_body, measured=self._show_plausibility, model=self._show_model,
            holds=self._show_plausibility,     # plausibility judges what is set and held
            source=self._show_source, exact=self._show_exact, units=self._show_units,
            message=self._show_message, history=self._show_history)
        self._show_plausibility(self.state.measured)
        self._show_source(self.state.source)
        self._show_history((self.state.can_undo, self.state.can_redo))

    # ------------------------------------------------------------------
    # Editing
    def request_value(self, name: str, value: float) -> None:
        """Queue a value; the latest per attribute is applied on the next pass."""
        self._pending[name] = value
        if not self._apply_timer.isActive():
            self._apply_timer.start()

    def _apply_pending(self) -> None:
        pending, self._pending = self._pending, {}
        self._applying = True
        dragging = self.panel.dragging
        try:
            for name, value in pending.items():
                self.state.set_value(name, value, remeasure=not dragging)
        except BodyShapeError as exc:
            self.show_error("Cannot make that body", str(exc))
        finally:
            self._applying = False
        # One redraw for the whole batch of coalesced events.
        self._redraw(timed=True)
        if self.state.measured_stale and not self._measure_timer.isActive():
            self._measure_timer.start()

    def _remeasure(self) -> None:
        if self.panel.dragging:
            self.state.remeasure(self.panel.visible_names() + sorted(self.state.holds))
        else:
            self.state.remeasure()

    def _exact_toggled(self, on: bool) -> None:
        # The box already shows it: only the state's other listeners hear it.
        with self.state.events.exact.blocked(self._show_exact):
            self.state.set_exact(on)

    # ------------------------------------------------------------------
    # Following the state
    def _on_body(self, _weights) -> None:
        if not self._applying:  # else _apply_pending redraws once for the batch
            self._redraw()

    def _show_plausibility(self, _measured) -> None:
        p = self.state.plausibility
        self.plausibility.setText(f" Plausibility: {p.text} ")
        colour = PLAUSIBILITY_COLOURS[p.level]
        if colour != self._plausibility_colour:
            # Style sheets re-polish the widget: only when the colour changes.
            self.plausibility.setStyleSheet(f"color: {colour};")
            self._plausibility_colour = colour

    def _show_model(self, model: ShapeModel) -> None:
        with QtCore.QSignalBlocker(self.population):
            self.population.setCurrentText(model.name if model.name in BUNDLED else "all")
        self._show_source(self.state.source)

    def _show_source(self, source: str) -> None:
        self.source_label.setText(f"{self.state.model.name} model · start: {source}")

    def _show_exact(self, exact: bool) -> None:
        with QtCore.QSignalBlocker(self.exact_box):
            self.exact_box.setChecked(exact)

    def _show_units(self, system: str) -> None:
        act = self.unit_actions[system]
        with QtCore.QSignalBlocker(act):
            act.setChecked(True)

    def _show_message(self, message: str) -> None:
        if message:
            self.statusBar().showMessage(message, 8000)
        else:
            self.statusBar().clearMessage()

    def _show_history(self, history: tuple[bool, bool]) -> None:
        can_undo, can_redo = history
        self.act_undo.setEnabled(can_undo)
        self.act_redo.setEnabled(can_redo)

    # ------------------------------------------------------------------
    # Rendering
    def _render(self) -> None:
        self.plotter.render()
        self.frame_rendered.emit()

    def _redraw(self, timed: bool = False) -> None:
        """Show the state's body (the camera stays where the user left it)."""
        t0 = time.perf_counter()
        v, faces = self.poses.shown(self.state.vertices(), self.state.faces(), self.resolution,
                                    quick=self.panel.dragging)
        if faces is None:               # the rest pose: the state's own mesh
            v, faces = self.state.vertices(self.resolution), self.state.faces(self.resolution)
        self.scene.update(v, faces)
        t1 = time.perf_counter()
        self.plotter.render()
        t2 = time.perf_counter()
        if timed:
            self.frame_times.append(dict(self.state.timings, mesh=t1 - t0, render=t2 - t1))
            del self.frame_times[:-500]
        self.frame_rendered.emit()

    def undo(self) -> None:
        self.state.undo()

    def redo(self) -> None:
        self.state.redo()

    def reset(self) -> None:
        self.state.reset()

    def release_holds(self) -> None:
        self.state.release_holds()

    # ------------------------------------------------------------------
    # View
    def show_explore(self, on: bool = True) -> None:
        """Show (creating it the first time) or hide the Explore panel."""
        if on and self.explore is None:
            self.explore = ExplorePanel(self.state, self)
            self.addDockWidget(QtCore.Qt.DockWidgetArea.BottomDockWidgetArea, self.explore)
            # Closing the dock with its own button unticks the menu entry.
            self.explore.visibilityChanged.connect(
                lambda vis: self.act_explore.setChecked(vis) if not vis else None)
        if self.explore is not None:
            self.explore.setVisible(on)

    def open_trend(self):
        self.trend_dialog = TrendDialog(self.state, self)
        self.trend_dialog.show()
        return self.trend_dialog

    def open_family(self):
        self.family_window = FamilyWindow(self.state, self.accommodation.population, self)
        self.family_window.show()
        return self.family_window

    def set_view(self, view: str) -> None:
        self.scene.set_view(view)
        self._render()

    def scene_show_ruler(self, on: bool) -> None:
        self.scene.show_ruler(on)
        self._render()

    def set_units(self, system: str) -> None:
        """Show values in ``system`` ("metric" or "imperial") everywhere."""
        self.state.set_units(system)

    def set_resolution(self, resolution: str) -> None:
        self.resolution = resolution
        self._redraw()

    def set_population(self, name: str) -> None:
        try:
            model = ShapeModel.load(name)
        except BodyShapeError as exc:
            self.show_error("Cannot open the model", str(exc))
            return
        self.state.set_model(model)

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        self._apply_timer.stop()
        self._measure_timer.stop()
        self._unbind()
        self.panel.unbind()
        if self.explore is not None:
            self.explore.unbind()
        self.accommodation.unbind()
        for dialog in (self.trend_dialog, self.family_window):
            if dialog is not None:
                dialog.close()
        self.plotter.close()
        super().closeEvent(event)
