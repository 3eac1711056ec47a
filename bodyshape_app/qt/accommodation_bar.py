"""Design limits typed beside the sliders, and the share of the population inside them."""

from __future__ import annotations

import re

from PySide6 import QtCore, QtWidgets

from ..population.accommodation import accommodation
from ..population.limits import parse_limits
from ..core.errors import BodyShapeError
from ..population.family import SEXES
from ..population.statistics import Population, load_population
from ..app.state import AppState
from ..core.units import SYSTEMS, UNITS

#: Survey re-estimates behind the bar's standard error: fewer than the
#: command's, so that Enter answers at once; the figure is a rough guide.
BAR_SURVEY_DRAWS = 60


def sexes_of(model) -> list[str]:
    """The sexes a model speaks for: its own, or both for a combined model."""
    sex = str(model.metadata.get("sex"))
    return [sex] if sex in SEXES else list(SEXES)


class AccommodationBar(QtWidgets.QWidget):
    """A line of limits (``stature<=190, hip_breadth<=32``) and who fits inside them.

    Values are typed in the state's display units (cm and kg, or in and lb);
    the share is the population statistics' (per sex of the state's model,
    and a 50/50 mix for the combined one), recomputed on Enter and when the
    model or the units change.

    Signals
    -------
    computed()
        After each new figure (or error) is shown.
    """

    computed = QtCore.Signal()

    def __init__(self, state: AppState, population: Population | None = None, parent=None):
        super().__init__(parent)
        self.state = state
        self.population = population or load_population()
        self.edit = QtWidgets.QLineEdit()
        self.edit.setObjectName("accommodation_limits")
        self.edit.setClearButtonEnabled(True)
        self.result = QtWidgets.QLabel()
        self.result.setObjectName("accommodation_result")
        self.result.setWordWrap(True)
        self.result.setToolTip("The share of the population inside every limit, on the "
                               "survey statistics' multivariate normal, with its standard "
                               "error from the survey's size")
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 4)
        lay.addWidget(QtWidgets.QLabel("<b>Accommodation</b>"))
        lay.addWidget(self.edit)
        lay.addWidget(self.result)
        self.shares = []
        self.edit.editingFinished.connect(self.compute)
        self.unbind = state.events.connect(model=lambda _m: self.compute(),
                                           units=self._on_units)
        self._on_units(state.units)

    def _units(self) -> tuple[str, str]:
        table = SYSTEMS[self.state.units]
        return table["m"], table["kg"]

    def _on_units(self, _system: str) -> None:
        length, mass = self._units()
        # The example in the units typed: "stature<=190" read as inches is 4.8 m.
        tall, wide = (round(UNITS[length].from_si(v)) for v in (1.90, 0.32))
        self.edit.setPlaceholderText(f"limits, e.g. stature<={tall}, hip_breadth<={wide} "
                                     f"({length}, {mass})")
        self.compute()

    def compute(self) -> None:
        """Read the limits and show the share inside them (or what is wrong)."""
        texts = [t for t in re.split(r"[,;]", self.edit.text()) if t.strip()]
        self.shares = []
        if not texts:
            self.result.setText("")
            self.computed.emit()
            return
        length, mass = self._units()
        try:
            limits = parse_limits(texts, self.population, length, mass, option="the unit")
            self.shares = accommodation(self.population, sexes_of(self.state.model), limits,
                                        survey_draws=BAR_SURVEY_DRAWS)
        except BodyShapeError as exc:
            self.result.setStyleSheet("color: #b00;")
            self.result.setText(str(exc))
            self.computed.emit()
            return
        words = {"female": "women", "male": "men", "mixed": "mixed 50/50"}
        self.result.setStyleSheet("color: #070;")
        self.result.setText("inside: " + ", ".join(
            f"{words.get(s.who, s.who)} {100 * s.share:.1f} % (SE {100 * s.survey_se:.1f})"
            for s in self.shares))
        self.computed.emit()
