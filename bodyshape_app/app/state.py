"""The evented application state: one body being edited, without Qt.

Widgets bind to an :class:`AppState`: they call its methods and connect to
the signals of the fields they show (``state.events.body``, ``.measured``,
...: :data:`FIELDS`); everything here is testable without a display.

Editing follows the paper (Fig. 3): the attribute being moved takes its new
value, *held* attributes keep theirs, the others follow the population
trend.  With ``exact`` on (the default) the body's measured values are made
the requested and held ones (:mod:`bodyshape_app.model.solver`); off, the update is
the paper's linear ``w + M (a' - a)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import BodyShapeError
from ..core.events import Events
from ..io.meshes import read_body, write_mesh
from ..model.edit import EditRequest, Individual, edit
from ..model.shape_model import ShapeModel
from .session import Session, session_document, validate_session, write_session
from ..model.synthesis import fine_twin
from ..core.units import SYSTEMS

#: The state's fields that signal their changes, with the value each emits:
#: ``body`` (weights) the shape changed; ``measured`` (dict) the readouts;
#: ``holds`` (frozenset); ``model`` (ShapeModel) a new population: widgets
#: rebuild; ``units`` (str) the unit system shown; ``exact`` (bool);
#: ``message`` (str) a solver warning, after every edit that warns and when
#: it clears; ``source`` (str) where the body started; ``history``
#: ((can_undo, can_redo)).
FIELDS = ("body", "measured", "holds", "model", "units", "exact", "message", "source",
          "history")

#: Undo steps kept: a long drag session, a few hundred KB of weights.
UNDO_DEPTH = 200

#: Below this share of people further from the average than the body, it is
#: outside what the data (a few thousand people) can speak for.
FAR_OUTSIDE_SHARE = 0.001
#: Below this share, the body is unusual (the conventional 5 % tail).
UNUSUAL_SHARE = 0.05


@dataclass(frozen=True)
class Plausibility:
    """How typical the body's combination of measurements is.

    Attributes
    ----------
    level : str
        ``"typical"``, ``"unusual"`` or ``"far"`` (outside the data).
    further : float
        Share of the population at least as far from the average (0-1).
    text : str
        One line for the user.
    """

    level: str
    further: float
    text: str


def plausibility_of(typicality: float) -> Plausibility:
    """The :class:`Plausibility` of a body whose typicality is ``typicality``.

    ``typicality`` is the share of people whose measurements are nearer the
    average; ``1 - typicality`` are at least as far from it as the body.
    """
    further = 1.0 - typicality
    if further < FAR_OUTSIDE_SHARE:
        return Plausibility("far", further, "far outside the data: fewer than 0.1 % of "
                            "people are this far from the average")
    if further < UNUSUAL_SHARE:
        return Plausibility("unusual", further, f"unusual: only {100 * further:.1f} % of "
                            "people are this far from the average")
    return Plausibility("typical", further, f"typical: {100 * further:.0f} % of people are "
                        "further from the average")


@dataclass
class Snapshot:
    """What undo restores: the body and what the user asked for."""

    weights: np.ndarray
    requested: dict
    holds: frozenset
    offset: np.ndarray | None
    reference: np.ndarray | None


class AppState:
    """The body being edited and how.

    Change it through its methods (or the ``exact`` and ``units``
    properties): each change emits the signals of the fields it changed,
    after the whole state is consistent.

    Parameters
    ----------
    model : ShapeModel
    exact : bool

    Attributes
    ----------
    model : ShapeModel
    events : Events
        One :class:`~bodyshape_app.core.events.Signal` per name in :data:`FIELDS`.
    weights : (k,) float64
        The body's PCA weights.
    offset : (V, 3) float64 or None
        A loaded individual's detail outside the model (kept through edits).
    reference : (k,) float64 or None
        The loaded individual's weights: the centre of the exact solver's
        plausibility wall while it is edited (None: the population's average).
    requested : dict
        Attribute -> value the user set (SI units).
    holds : set of str
        Attributes kept while others are edited.
    measured : dict
        Every attribute of the current body (measured on the mesh where
        measurable, predicted from the shape otherwise).
    measured_stale : bool
        Only the solved values of :attr:`measured` are current (a drag).
    message : str
        The last solver warning ('' when every request was met).
    source : str
        Where the body started: "average", a file name, "session".
    timings : dict
        Seconds the last edit spent finding the body ("solve", regression
        and solver, synthesis included) and measuring it ("measure").
    """

    def __init__(self, model: ShapeModel, exact: bool = True):
        self.events = Events(*FIELDS)
        self.model = model
        self._exact = bool(exact)
        self._units = "metric"
        self.offset: np.ndarray | None = None
        self.reference: np.ndarray | None = None
        self.requested: dict = {}
        self.holds: set = set()
        self.measured: dict = {}
        self.measured_stale = False
        self.message = ""
        self.source = "average"
        self.timings = {"solve": 0.0, "measure": 0.0}
        self._undo: list[Snapshot] = []
        self._redo: list[Snapshot] = []
        self.weights = self.model.predict_weights({})
        self._remeasure()

    def _emit(self, *names: str) -> None:
        """Emit the named fields' signals, in order, with their values."""
        values = {"body": lambda: self.weights, "measured": lambda: self.measured,
                  "holds": lambda: frozenset(self.holds), "model": lambda: self.model,
                  "units": lambda: self._units, "exact": lambda: self._exact,
                  "message": lambda: self.message, "source": lambda: self.source,
                  "history": lambda: (self.can_undo, self.can_redo)}
        for name in names:
            getattr(self.events, name).emit(values[name]())

    # ------------------------------------------------------------------
    # Settings
    @property
    def exact(self) -> bool:
        """Whether edits meet the requested values exactly (the solver) or
        follow the paper's linear update."""
        return self._exact

    @exact.setter
    def exact(self, exact: bool) -> None:
        self.set_exact(exact)

    def set_exact(self, exact: bool) -> None:
        exact = bool(exact)
        if exact != self._exact:
            self._exact = exact
            self._emit("exact")

    @property
    def units(self) -> str:
        """The unit system values are shown in: ``"metric"`` or ``"imperial"``."""
        return self._units

    @units.setter
    def units(self, system: str) -> None:
        self.set_units(system)

    def set_units(self, system: str) -> None:
        """Show values in ``system`` (a key of :data:`bodyshape_app.core.units.SYSTEMS`)."""
        if system not in SYSTEMS:
            raise BodyShapeError(f"unknown unit system {system!r}; use one of "
                                 f"{', '.join(SYSTEMS)}")
        if system != self._units:
            self._units = system
            self._emit("units")

    # ------------------------------------------------------------------
    # The body
    def vertices(self, resolution: str = "base") -> np.ndarray:
        """The current body's vertices (V, 3) (or the fine mesh's)."""
        v = self.model.vertices(self.weights)
        if self.offset is not None:
            v = v + self.offset
        if resolution == "fine":
            return self.model.fine.apply(v)
        return v

    def faces(self, resolution: str = "base") -> np.ndarray:
        """The triangles (F, 3) of the base or fine mesh."""
        return self.model.fine.faces if resolution == "fine" else self.model.faces

    @property
    def typicality(self) -> float:
        """Share of the population whose measurements are nearer the average
        than this body's (0-1): how unusual the combination is.

        Judged on what the user set (requested and held attributes), as the
        body measures them; on every attribute when nothing is set (the
        average) or when the body is a loaded individual's (its unset
        measurements are its own).  On a body of the model the measurements
        nobody set follow the trend of the ones set, so they add nothing to
        its distance from the average, but with every attribute as a degree
        of freedom even a 188 cm man would read "more typical than 100 % of
        people"."""
        chosen = set(self.requested) | set(self.holds)
        values = ({n: v for n, v in self.measured.items() if n in chosen}
                  if chosen and self.reference is None else self.measured)
        return self.model.attribute_typicality(values)

    @property
    def plausibility(self) -> Plausibility:
        """How typical the body is, as a level and a line for the user."""
        return plausibility_of(self.typicality)

    @property
    def held_values(self) -> dict:
        """Held attribute -> the value it is held at (asked for, else measured)."""
        return {h: self.requested.get(h, self.measured[h]) for h in self.holds}

    def _remeasure(self, vertices: np.ndarray | None = None) -> None:
        """Measure every attribute of the body (whose base ``vertices`` may be known)."""
        v = self.vertices() if vertices is None else vertices
        self.measured = self.model.attributes_of(self.weights, v)
        self.measured_stale = False

    # ------------------------------------------------------------------
    # Undo
    def _snapshot(self) -> Snapshot:
        return Snapshot(self.weights.copy(), dict(self.requested), frozenset(self.holds),
                        None if self.offset is None else self.offset.copy(),
                        None if self.reference is None else self.reference.copy())

    def _restore(self, s: Snapshot) -> None:
        holds = set(self.holds)
        self.weights, self.requested = s.weights.copy(), dict(s.requested)
        self.holds, self.offset, self.reference = set(s.holds), s.offset, s.reference
        self._remeasure()
        self._emit("body", "measured", *(["holds"] if self.holds != holds else []),
                   "history")

    def begin_edit(self) -> None:
        """Mark an undo point (a slider press, a typed value)."""
        self._undo.append(self._snapshot())
        self._redo.clear()
        del self._undo[:-UNDO_DEPTH]
        self._emit("history")

    def undo(self) -> bool:
        if not self._undo:
            return False
        self._redo.append(self._snapshot())
        self._restore(self._undo.pop())
        return True

    def redo(self) -> bool:
        if not self._redo:
            return False
        self._undo.append(self._snapshot())
        self._restore(self._redo.pop())
        return True

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def _clear_history(self) -> None:
        self._undo.clear()
        self._redo.clear()

    # ------------------------------------------------------------------
    # Edits
    def set_value(self, name: str, value: float, undoable: bool = False,
                  remeasure: bool = True) -> None:
        """Give attribute ``name`` a new value; held ones stay, the others follow.

        ``remeasure=False`` (while a slider is being dragged) leaves the
        readouts of :attr:`measured` to a later :meth:`remeasure`, except the
        values the solver measured anyway; :attr:`measured_stale` says so.
        """
        if undoable:
            self.begin_edit()
        t0 = time.perf_counter()
        start = Individual(self.weights, self.offset, self.reference, self.measured,
                           self.requested)
        body = edit(self.model, EditRequest(start, {name: value}, tuple(self.holds),
                                            self.exact), measure_all=False)
        old_message, self.message = self.message, body.message
        self.weights = body.weights
        self.requested[name] = body.requested[name]
        # Attributes that are neither held nor just set follow the trend:
        # their old requests no longer apply.
        for k in list(self.requested):
            if k != name and k not in self.holds:
                del self.requested[k]
        t1 = time.perf_counter()
        if remeasure:
            self._remeasure(body.vertices)
        else:
            self.measured.update(body.achieved)   # what the solver measured
            self.measured_stale = True
        self.timings = {"solve": t1 - t0, "measure": time.perf_counter() - t1}
        warned = self.message or self.message != old_message
        self._emit("body", "measured", *(["message"] if warned else []))

    def remeasure(self, names: list[str] | tuple[str, ...] | None = None) -> None:
        """Bring :attr:`measured` up to date (after edits with ``remeasure=False``).

        With ``names`` (the rows on show, while a slider is dragged) only
        those are measured and :attr:`measured_stale` stays set for the rest.
        """
        if not self.measured_stale:
            return
        if names is None:
            self._remeasure()
        else:
            self.measured.update(self.model.attributes_of(
                self.weights, self.vertices(), names=[n for n in names if n in self.measured]))
        self._emit("measured")

    def set_hold(self, name: str, held: bool) -> None:
        """Keep ``name`` at its value (asked for, else measured) while others change."""
        self.model.attribute(name)
        if held:
            self.holds.add(name)
            self.requested.setdefault(name, self.measured[name])
        else:
            self.holds.discard(name)
        self._emit("holds")

    def release_holds(self) -> None:
        """Let every attribute follow the trend again (one ``holds`` signal)."""
        if self.holds:
            self.holds.clear()
            self._emit("holds")

    def reset(self) -> None:
        """Back to the population's average body (undoable)."""
        self.begin_edit()
        holds = bool(self.holds)
        self.weights = self.model.predict_weights({})
        self.offset = self.reference = None
        self.requested.clear()
        self.holds.clear()
        self.source = "average"
        old_message, self.message = self.message, ""
        self._remeasure()
        self._emit("body", "measured", *(["holds"] if holds else []),
                   *(["message"] if old_message else []), "source")

    def set_model(self, model: ShapeModel) -> None:
        """Switch population: the body keeps its measured values where the new
        model has them (a new start, so undo history is cleared)."""
        keep = {k: v for k, v in self.measured.items()
                if k in model.attribute_names and model.attribute(k).measured}
        old_holds = {h for h in self.holds if h in model.attribute_names}
        self.model = model
        self.offset = self.reference = None
        self.weights = model.predict_weights(keep)
        self.requested = {h: keep[h] for h in old_holds if h in keep}
        self.holds = old_holds
        self._clear_history()
        self._remeasure()
        # The model first: widgets rebuild for its attributes before the rest.
        self._emit("model", "holds", "body", "measured", "source", "history")

    def load_individual(self, path: str | Path) -> None:
        """Start from a mesh in template topology: project it, keep its detail.

        Its projected weights become :attr:`reference`, the centre of the
        exact solver's plausibility wall for every edit of it.
        """
        v = read_body(path, self.model.template)   # any format, base or fine
        self.begin_edit()
        w = self.model.project(v)
        self.weights = w
        self.reference = w.copy()
        self.offset = v - self.model.vertices(w)
        self.requested.clear()
        self.source = Path(path).name
        self._remeasure()
        self._emit("body", "measured", "source")

    def export(self, path: str | Path, resolution: str = "base", rig: str | None = None,
               pose=None) -> Path:
        """Write the current body (base or fine mesh; a rig and pose, see ``write_mesh``).

        With :attr:`exact`, a fine file measures what the window shows on the
        attributes set or held (:func:`bodyshape_app.model.synthesis.fine_twin`).
        """
        v = self.vertices()
        if resolution == "fine" and self.exact:
            reference = (self.reference if self.reference is not None
                         else np.zeros_like(self.weights))
            v = fine_twin(self.model, self.weights, self.offset, [*self.requested, *self.holds],
                          reference)
        return write_mesh(path, v, self.model.faces, resolution=resolution, rig=rig, pose=pose)

    # ------------------------------------------------------------------
    # Sessions (the format: bodyshape_app.app.session)
    def session(self) -> dict:
        """What :meth:`load_session` restores: model, body, requests, holds."""
        return session_document(self.model, self.weights, self.offset, self.reference,
                                self.requested, self.holds, self.exact, self.source)

    def save_session(self, path: str | Path) -> None:
        write_session(path, self.session())

    def load_session(self, doc: dict, model: ShapeModel | None = None) -> None:
        """Restore a session document (its model already loaded, or this state's).

        Everything is checked (:func:`bodyshape_app.app.session.validate_session`),
        and the restored body measured, before any state changes: a bad
        session leaves the body, its undo history and the model as they were.
        """
        self.apply_session(validate_session(doc, model or self.model))

    def apply_session(self, s: Session) -> None:
        """Make the state the validated session ``s`` (a new start: no undo history)."""
        vertices = s.model.vertices(s.weights) + (0 if s.offset is None else s.offset)
        measured = s.model.attributes_of(s.weights, vertices)
        # Measured: commit.
        exact_changed = s.exact != self._exact
        self.model, self.weights, self.offset, self.reference = (
            s.model, s.weights, s.offset, s.reference)
        self.requested, self.holds = dict(s.requested), set(s.holds)
        self._exact = s.exact
        self.source = s.source
        self._clear_history()
        self.measured, self.measured_stale = measured, False
        self._emit("model", "holds", "body", "measured", "source", "history",
                   *(["exact"] if exact_changed else []))
