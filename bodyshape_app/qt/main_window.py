"""The main window: a live 3D body beside one slider per attribute."""

from __future__ import annotations

import time
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from ..errors import BodyShapeError
from ..model import BUNDLED, ShapeModel
from ..render import VIEWS, BodyScene
from ..state import AppState
from .sliders import SliderPanel

MESH_FILTER = "Meshes (*.ply *.obj *.glb *.stl);;All files (*)"


class MainWindow(QtWidgets.QMainWindow):
    """BodyShape's window.

    Slider events are coalesced: the latest requested value is applied by a
    zero-delay timer, so however fast events arrive, at most one solve and
    one render happen per pass of the event loop.

    Parameters
    ----------
    model : ShapeModel, optional
        The bundled combined model by default.
    """

    def __init__(self, model: ShapeModel | None = None, parent=None):
        super().__init__(parent)
        from pyvistaqt import QtInteractor

        self.setWindowTitle("BodyShape")
        self.resize(1280, 860)
        self.state = AppState(model or ShapeModel.load("all"))
        self.system = "metric"
        self.resolution = "base"
        self.frame_times: list[dict] = []  # per-frame costs, for the benchmark
        self._pending: dict[str, float] = {}
        self._apply_timer = QtCore.QTimer(self)
        self._apply_timer.setSingleShot(True)
        self._apply_timer.setInterval(0)
        self._apply_timer.timeout.connect(self._apply_pending)
        # While a slider is dragged the readouts are re-measured at most this
        # often (a full measurement is ~10 ms; the body itself is live).
        self._measure_timer = QtCore.QTimer(self)
        self._measure_timer.setSingleShot(True)
        self._measure_timer.setInterval(120)
        self._measure_timer.timeout.connect(self.state_remeasure)

        central = QtWidgets.QWidget()
        lay = QtWidgets.QHBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        # No multi-sampling and no auto-update timer: both cost several
        # renders' worth per frame on a software renderer (STACK-NOTES).
        self.plotter = QtInteractor(central, multi_samples=0, auto_update=False)
        lay.addWidget(self.plotter.interactor, 1)
        self.panel = SliderPanel()
        lay.addWidget(self.panel)
        self.setCentralWidget(central)

        self.scene = BodyScene(self.plotter, self.state.vertices(), self.state.faces())
        self.scene.set_view("front")
        # Made when first asked for: its plots redraw with every slider move.
        self.explore = None
        self.trend_dialog = None
        self._build_actions()
        self._build_toolbar()
        self._build_panel()
        self.state.subscribe(self._on_state)
        self._refresh_widgets()
        self.plotter.render()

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
        v.addSeparator()
        self.act_ruler = self._action("Height &ruler", self.scene_show_ruler, "Ctrl+L",
                                      checkable=True, checked=True)
        v.addAction(self.act_ruler)
        units = v.addMenu("&Units")
        group = QtGui.QActionGroup(self)
        for system, label in (("metric", "Metric (cm, kg)"), ("imperial", "Imperial (in, lb)")):
            act = self._action(label, lambda on, s=system: on and self.set_units(s),
                               checkable=True, checked=(system == "metric"))
            group.addAction(act)
            units.addAction(act)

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
        self.exact_box.toggled.connect(self.state.set_exact)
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
        self.plausibility = QtWidgets.QLabel()
        self.plausibility.setObjectName("plausibility")
        self.plausibility.setToolTip(
            "How typical the body's combination of measurements is for the model's "
            "population: the share of the training population whose measurements are "
            "nearer the average (Mahalanobis distance, chi-square)")
        tb.addWidget(self.plausibility)
        self.source_label = QtWidgets.QLabel()
        self.statusBar().addPermanentWidget(self.source_label)

    def _build_panel(self) -> None:
        self.panel.build(self.state.model.attributes, self.system)
        for row in self.panel.rows.values():
            row.edit_started.connect(lambda _n: self.state.begin_edit())
            row.value_requested.connect(self.request_value)
            row.hold_toggled.connect(self.state.set_hold)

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
        dragging = any(r._dragging for r in self.panel.rows.values())
        try:
            for name, value in pending.items():
                self.state.set_value(name, value, remeasure=not dragging)
        except BodyShapeError as exc:
            self.show_error("Cannot make that body", str(exc))
        finally:
            self._applying = False
        # One redraw for the whole batch of coalesced events.
        self._redraw(timed=True)
        self._refresh_widgets()
        if self.state.measured_stale and not self._measure_timer.isActive():
            self._measure_timer.start()

    def state_remeasure(self) -> None:
        """Update the readouts after a drag's deferred measurements."""
        self.state.remeasure()

    def _on_state(self, what: str) -> None:
        if what == "model":
            self._build_panel()
            # The camera stays where the user left it (presets re-frame).
            self.scene.update(self.state.vertices(self.resolution), self.state.faces(self.resolution))
        if getattr(self, "_applying", False):
            return  # _apply_pending redraws once for the whole batch
        if what != "measured":
            self._redraw()
        self._refresh_widgets()

    def _redraw(self, timed: bool = False) -> None:
        t0 = time.perf_counter()
        v = self.state.vertices(self.resolution)
        self.scene.update(v, self.state.faces(self.resolution))
        t1 = time.perf_counter()
        self.plotter.render()
        t2 = time.perf_counter()
        if timed:
            self.frame_times.append(dict(self.state.timings, mesh=t1 - t0, render=t2 - t1))
            del self.frame_times[:-500]

    def _refresh_widgets(self) -> None:
        st = self.state
        for name, row in self.panel.rows.items():
            row.show_value(st.requested.get(name), st.measured[name], name in st.holds)
        # typicality p: the share of people whose measurements are nearer the
        # average; 1 - p are at least as far from it as this body.
        further = 1.0 - st.typicality
        if further < 0.001:
            text, colour = ("far outside the data: fewer than 0.1 % of people are this far "
                            "from the average"), "#b00"
        elif further < 0.05:
            text, colour = (f"unusual: only {100 * further:.1f} % of people are this far "
                            "from the average"), "#b60"
        else:
            text, colour = (f"typical: {100 * further:.0f} % of people are further from the "
                            "average"), "#070"
        self.plausibility.setText(f" Plausibility: {text} ")
        if colour != getattr(self, "_plausibility_colour", None):
            # Style sheets re-polish the widget: only when the colour changes.
            self.plausibility.setStyleSheet(f"color: {colour};")
            self._plausibility_colour = colour
        self.source_label.setText(f"{st.model.name} model · start: {st.source}")
        self.act_undo.setEnabled(st.can_undo)
        self.act_redo.setEnabled(st.can_redo)
        if st.message:
            self.statusBar().showMessage(st.message, 8000)

    def undo(self) -> None:
        self.state.undo()

    def redo(self) -> None:
        self.state.redo()

    def reset(self) -> None:
        self.state.reset()

    def release_holds(self) -> None:
        for h in list(self.state.holds):
            self.state.set_hold(h, False)
        self._refresh_widgets()

    # ------------------------------------------------------------------
    # View
    def show_explore(self, on: bool = True) -> None:
        """Show (creating it the first time) or hide the Explore panel."""
        if on and self.explore is None:
            from .explore_panel import ExplorePanel

            self.explore = ExplorePanel(self.state, self, system=self.system)
            self.addDockWidget(QtCore.Qt.DockWidgetArea.BottomDockWidgetArea, self.explore)
            # Closing the dock with its own button unticks the menu entry.
            self.explore.visibilityChanged.connect(
                lambda vis: self.act_explore.setChecked(vis) if not vis else None)
        if self.explore is not None:
            self.explore.setVisible(on)

    def open_trend(self):
        from .trend_dialog import TrendDialog

        self.trend_dialog = TrendDialog(self.state, self, system=self.system)
        self.trend_dialog.show()
        return self.trend_dialog

    def set_view(self, view: str) -> None:
        self.scene.set_view(view)
        self.plotter.render()

    def scene_show_ruler(self, on: bool) -> None:
        self.scene.show_ruler(on)
        self.plotter.render()

    def set_units(self, system: str) -> None:
        self.system = system
        for row in self.panel.rows.values():
            row.set_units(system)
        if self.explore is not None:
            self.explore.set_units(system)
        if self.trend_dialog is not None and self.trend_dialog.isVisible():
            self.trend_dialog.set_units(system)
        self._refresh_widgets()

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

    # ------------------------------------------------------------------
    # Files
    def show_error(self, title: str, message: str) -> None:
        """A dialog saying what went wrong; the window keeps working."""
        QtWidgets.QMessageBox.critical(self, title, message)

    def _ask_open(self, title, filt):
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, title, "", filt)
        return path or None

    def _ask_save(self, title, filt, default):
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, title, default, filt)
        return path or None

    def open_individual_dialog(self) -> None:
        path = self._ask_open("Open individual", MESH_FILTER)
        if path:
            self.open_individual(path)

    def open_individual(self, path: str | Path) -> bool:
        try:
            self.state.load_individual(path)
        except BodyShapeError as exc:
            st = self.state
            # Reassure only where there is an edit to keep: not over the
            # untouched average body the window starts with.
            edited = st.can_undo or st.requested or st.holds or st.source != "average"
            self.show_error("Cannot open the individual", str(exc) + (
                "\n\nThe body you were editing is unchanged." if edited else ""))
            return False
        self.statusBar().showMessage(f"Editing {Path(path).name}", 5000)
        return True

    def open_model_dialog(self) -> None:
        path = self._ask_open("Open model", "BodyShape models (*.npz);;All files (*)")
        if path:
            self.open_model(path)

    def open_model(self, path: str | Path) -> bool:
        try:
            model = ShapeModel.load(path)
        except BodyShapeError as exc:
            self.show_error("Cannot open the model", str(exc))
            return False
        self.state.set_model(model)
        with QtCore.QSignalBlocker(self.population):
            self.population.setCurrentText(model.name if model.name in BUNDLED else "all")
        return True

    def export_dialog(self) -> None:
        path = self._ask_save("Export mesh", "PLY (*.ply);;OBJ (*.obj);;GLB (*.glb);;STL (*.stl)",
                              "body.ply")
        if path:
            self.export(path)

    def export(self, path: str | Path) -> bool:
        try:
            self.state.export(path, resolution=self.resolution)
        except BodyShapeError as exc:
            self.show_error("Cannot export", str(exc))
            return False
        self.statusBar().showMessage(f"Exported {path} ({self.resolution})", 5000)
        return True

    def save_session_dialog(self) -> None:
        path = self._ask_save("Save session", "BodyShape sessions (*.json)", "session.json")
        if path:
            self.save_session(path)

    def save_session(self, path: str | Path) -> bool:
        try:
            self.state.save_session(path)
        except (BodyShapeError, OSError) as exc:
            self.show_error("Cannot save the session", str(exc))
            return False
        return True

    def open_session_dialog(self) -> None:
        path = self._ask_open("Open session", "BodyShape sessions (*.json);;All files (*)")
        if path:
            self.open_session(path)

    def open_session(self, path: str | Path) -> bool:
        try:
            doc = AppState.read_session(path)
            model = ShapeModel.load(doc.get("model"))
            self.state.load_session(doc, model)
        except BodyShapeError as exc:
            self.show_error("Cannot open the session", str(exc))
            return False
        self.exact_box.setChecked(self.state.exact)
        return True

    def screenshot_dialog(self) -> None:
        path = self._ask_save("Screenshot", "PNG images (*.png)", "bodyshape.png")
        if path:
            self.screenshot(path)

    def screenshot(self, path: str | Path) -> bool:
        from ..atomic import atomic_path

        try:
            with atomic_path(path, suffix=".png") as tmp:
                if not self.grab().save(str(tmp), "PNG"):
                    raise OSError("the image could not be encoded")
        except OSError as exc:
            self.show_error("Cannot save the screenshot", f"{path}: {exc}")
            return False
        return True

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        self.plotter.close()
        super().closeEvent(event)
