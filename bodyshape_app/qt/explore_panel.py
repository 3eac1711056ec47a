"""The Explore panel: how measurements, demographics and shape relate, live."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from PySide6 import QtCore, QtWidgets

from ..population import explore
from ..app.state import AppState
from ..core.units import axis_label, display_unit

#: The training bodies, muted; the current body, the one thing in red.
TRAIN_COLOUR = "#7a8fa6"
BODY_COLOUR = "#c0392b"


def _label(model, name: str, system: str) -> str:
    return axis_label(name, model.attribute(name).unit, system)


def _shown(model, name: str, values, system: str):
    """Values in the display units of ``system`` (View > Units)."""
    return display_unit(model.attribute(name).unit, system).from_si(values)


class _Plot(QtWidgets.QWidget):
    """A matplotlib canvas with a row of controls above it, showing ``state``."""

    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.state = state
        self.figure = Figure(figsize=(4.2, 3.4), dpi=90, layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.ax = self.figure.add_subplot(111)
        self.controls = QtWidgets.QHBoxLayout()
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addLayout(self.controls)
        lay.addWidget(self.canvas, 1)

    @property
    def system(self) -> str:
        """The unit system of the axes: the state's (View > Units)."""
        return self.state.units

    def draw(self) -> None:
        """Redraw on the next pass of the event loop, if the plot can be seen
        (a hidden canvas has no size to lay the axes out in)."""
        if self.isVisible():
            self.canvas.draw_idle()

    def showEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        super().showEvent(event)
        self.canvas.draw_idle()


class ScatterTab(_Plot):
    """Any two attributes over the training bodies, their line, the current body."""

    def __init__(self, state: AppState, parent=None):
        super().__init__(state, parent)
        self.x_box, self.y_box = QtWidgets.QComboBox(), QtWidgets.QComboBox()
        self.x_box.setObjectName("scatter_x")
        self.y_box.setObjectName("scatter_y")
        self.controls.addWidget(QtWidgets.QLabel("x"))
        self.controls.addWidget(self.x_box, 1)
        self.controls.addWidget(QtWidgets.QLabel("y"))
        self.controls.addWidget(self.y_box, 1)
        self.x_box.currentTextChanged.connect(lambda _t: self.rebuild())
        self.y_box.currentTextChanged.connect(lambda _t: self.rebuild())
        self.marker = None
        self.set_model()

    def set_model(self) -> None:
        names = self.state.model.attribute_names
        for box, default in ((self.x_box, "stature"), (self.y_box, "weight")):
            with QtCore.QSignalBlocker(box):
                box.clear()
                box.addItems(names)
                box.setCurrentText(default if default in names else names[0])
        self.rebuild()

    def rebuild(self) -> None:
        m = self.state.model
        x, y = self.x_box.currentText(), self.y_box.currentText()
        if not x or not y:
            return
        ax = self.ax
        ax.clear()
        xs, ys = explore.column(m, x), explore.column(m, y)
        sy = self.system
        ax.scatter(_shown(m, x, xs, sy), _shown(m, y, ys, sy), s=9, color=TRAIN_COLOUR,
                   alpha=0.7, label=f"{m.metadata['n_subjects']} training bodies")
        fit = explore.attribute_fit(m, x, y)
        line_x = np.linspace(xs.min(), xs.max(), 2)
        ax.plot(_shown(m, x, line_x, sy), _shown(m, y, fit(line_x), sy), color="#2c3e50",
                lw=1.2, label=f"regression, R² = {fit.r2:.2f}")
        (self.marker,) = ax.plot([], [], marker="*", ms=14, color=BODY_COLOUR, ls="",
                                 label="current body")
        ax.set_xlabel(_label(m, x, sy))
        ax.set_ylabel(_label(m, y, sy))
        ax.legend(fontsize=7, loc="best")
        self.update_marker()

    def marker_position(self) -> tuple[float, float]:
        """Where the current body is drawn, in display units."""
        m, st = self.state.model, self.state
        x, y = self.x_box.currentText(), self.y_box.currentText()
        return (float(_shown(m, x, st.measured[x], self.system)),
                float(_shown(m, y, st.measured[y], self.system)))

    def update_marker(self) -> None:
        if self.marker is None:
            return
        px, py = self.marker_position()
        self.marker.set_data([px], [py])
        self.draw()


class ComponentTab(_Plot):
    """The paper's Fig. 2: a principal component's weight against an attribute."""

    def __init__(self, state: AppState, parent=None):
        super().__init__(state, parent)
        self.pc = QtWidgets.QSpinBox()
        self.pc.setObjectName("component")
        self.attr = QtWidgets.QComboBox()
        self.attr.setObjectName("component_attribute")
        self.controls.addWidget(QtWidgets.QLabel("component"))
        self.controls.addWidget(self.pc)
        self.controls.addWidget(QtWidgets.QLabel("against"))
        self.controls.addWidget(self.attr, 1)
        self.pc.valueChanged.connect(lambda _v: self.rebuild())
        self.attr.currentTextChanged.connect(lambda _t: self.rebuild())
        self.marker = None
        self.set_model()

    def set_model(self) -> None:
        m = self.state.model
        with QtCore.QSignalBlocker(self.pc), QtCore.QSignalBlocker(self.attr):
            self.pc.setRange(1, m.n_components)
            self.pc.setValue(1)
            self.attr.clear()
            self.attr.addItems(m.attribute_names)
            self.attr.setCurrentText("stature")
        self.rebuild()

    def rebuild(self) -> None:
        m = self.state.model
        name, j = self.attr.currentText(), self.pc.value() - 1
        if not name:
            return
        ax = self.ax
        ax.clear()
        xs = explore.column(m, name)
        ax.scatter(_shown(m, name, xs, self.system), m.train_weights[:, j], s=9,
                   color=TRAIN_COLOUR, alpha=0.7)
        fit = explore.component_fit(m, j, name)
        line_x = np.linspace(xs.min(), xs.max(), 2)
        ax.plot(_shown(m, name, line_x, self.system), fit(line_x), color="#2c3e50", lw=1.2,
                label=f"fit, R² = {fit.r2:.2f}")
        (self.marker,) = ax.plot([], [], marker="*", ms=14, color=BODY_COLOUR, ls="",
                                 label="current body")
        share = m.metadata.get("explained_variance_ratio", [0] * (j + 1))[j]
        ax.set_title(f"component {j + 1} ({100 * share:.1f} % of the shape variance)",
                     fontsize=9)
        ax.set_xlabel(_label(m, name, self.system))
        ax.set_ylabel(f"weight of component {j + 1}")
        ax.legend(fontsize=7)
        self.update_marker()

    def update_marker(self) -> None:
        if self.marker is None:
            return
        m, st = self.state.model, self.state
        name, j = self.attr.currentText(), self.pc.value() - 1
        self.marker.set_data([float(_shown(m, name, st.measured[name], self.system))],
                             [st.weights[j]])
        self.draw()


class CorrelationTab(_Plot):
    """The correlation matrix of the model's attributes."""

    def __init__(self, state: AppState, parent=None):
        super().__init__(state, parent)
        self.controls.addWidget(QtWidgets.QLabel("Pearson correlation over the training bodies"))
        self.set_model()

    def set_model(self) -> None:
        m = self.state.model
        self.figure.clear()
        # Rotated tick labels on a small canvas: constrained layout copes
        # where tight_layout warns.
        self.figure.set_layout_engine("constrained")
        ax = self.figure.add_subplot(111)
        c = explore.correlation_matrix(m)
        im = ax.imshow(c, vmin=-1, vmax=1, cmap="RdBu_r")
        short = [n.replace("_circumference", " girth").replace("_", " ") for n in m.attribute_names]
        ax.set_xticks(range(len(short)), short, rotation=70, fontsize=6)
        ax.set_yticks(range(len(short)), short, fontsize=6)
        for i in range(len(c)):
            for j in range(len(c)):
                ax.text(j, i, f"{c[i, j]:.1f}", ha="center", va="center", fontsize=5)
        self.figure.colorbar(im, ax=ax, shrink=0.8)
        self.draw()

    def update_marker(self) -> None:
        pass


class TypicalTab(QtWidgets.QWidget):
    """Expected value and spread of every attribute given the held ones."""

    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.state = state
        self.note = QtWidgets.QLabel()
        self.note.setWordWrap(True)
        self.table = QtWidgets.QTableWidget()
        self.table.setObjectName("typical_table")
        self.table.setColumnCount(4)
        self.table.setHorizontalHeaderLabels(["attribute", "expected", "± sd", "explains"])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(self.note)
        lay.addWidget(self.table, 1)
        self.set_model()

    def set_model(self) -> None:
        m = self.state.model
        self._explains = {n: explore.shape_variance_explained(m, n) for n in m.attribute_names}
        self.update_marker()

    def update_marker(self) -> None:
        m = self.state.model
        given = self.state.held_values
        mean, sd = explore.conditional(m, given)
        self.note.setText(
            "Typical values given the held attributes (" + (", ".join(given) or "none held")
            + "); 'explains': share of the shape variance that attribute alone accounts for. "
            "A linear model: a rough approximation of the population.")
        self.table.setRowCount(len(m.attribute_names))
        for i, a in enumerate(m.attributes):
            unit = display_unit(a.unit, self.state.units)
            cells = [a.name + (" (demographic)" if not a.measured else ""),
                     unit.format(mean[a.name]),
                     "given" if a.name in given else unit.number(sd[a.name]),
                     f"{100 * self._explains[a.name]:.0f} %"]
            for j, text in enumerate(cells):
                self.table.setItem(i, j, QtWidgets.QTableWidgetItem(text))
        self.table.resizeColumnsToContents()


class ExplorePanel(QtWidgets.QDockWidget):
    """Scatter, Fig. 2, correlations and typical values, bound to the state.

    While hidden it does not follow the state; it catches up when shown.
    """

    def __init__(self, state: AppState, parent=None):
        super().__init__("Explore", parent)
        self.setObjectName("explore_panel")
        self.state = state
        self.tabs = QtWidgets.QTabWidget()
        self.scatter = ScatterTab(state)
        self.component = ComponentTab(state)
        self.correlation = CorrelationTab(state)
        self.typical = TypicalTab(state)
        self.tabs.addTab(self.scatter, "Scatter")
        self.tabs.addTab(self.component, "Components")
        self.tabs.addTab(self.correlation, "Correlations")
        self.tabs.addTab(self.typical, "Typical")
        self.setWidget(self.tabs)
        # unbind() (the window is closing) disconnects just these.
        self.unbind = state.events.connect(model=self._on_model, measured=self._on_values,
                                           holds=self._on_values, units=self._on_units)

    def _on_model(self, _model) -> None:
        if self.isVisible():  # a hidden panel is rebuilt when it is shown
            self.refresh(rebuild=True)

    def _on_values(self, _value) -> None:
        if self.isVisible():
            self.refresh()

    def _on_units(self, _system: str) -> None:
        """Lengths and masses in the state's unit system: cm/kg or in/lb."""
        if self.isVisible():
            # Redrawn in place: the chosen axes and component stay.
            self.scatter.rebuild()
            self.component.rebuild()
            self.typical.update_marker()

    def refresh(self, rebuild: bool = False) -> None:
        for tab in (self.scatter, self.component, self.correlation, self.typical):
            if rebuild:
                tab.set_model()
            else:
                tab.update_marker()

    def showEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        super().showEvent(event)
        self.refresh(rebuild=True)
