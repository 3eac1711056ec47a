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
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..core.errors import BodyShapeError
from ..core.events import Events
from ..io.meshes import read_body_file, write_mesh
from ..io.seen_file import unseen_of_file
from ..model.edit import EditRequest, Individual, edit, wall_centre
from ..model.shape_model import ShapeModel
from ..core.readonly import frozen_array, frozen_mapping
from .history import History, Snapshot
from .plausibility import Plausibility, plausibility_of
from .session import Session, session_document, validate_session, write_session
from ..model.synthesis import fine_twin
from ..core.units import SYSTEMS

#: The state's fields that signal their changes, with the value each emits:
#: ``body`` (weights) the shape changed; ``measured`` (dict) the readouts;
#: ``holds`` (frozenset); ``model`` (ShapeModel) a new population: widgets
#: rebuild; ``units`` (str) the unit system shown; ``exact`` (bool);
#: ``message`` (str) a solver warning, after every edit that warns and when
#: it clears; ``source`` (str) where the body started; ``unseen`` (dict)
#: the measurements a fitted scan did not see; ``history`` ((can_undo,
#: can_redo)).
FIELDS = ("body", "measured", "holds", "model", "units", "exact", "message", "source",
          "unseen", "history")

#: The order signals go out in when one change sets several fields: the
#: model first (widgets rebuild for its attributes), then what is held, the
#: body and its readouts, and the rest.
EMIT_ORDER = ("model", "holds", "body", "measured", "message", "source", "unseen", "units",
              "exact", "history")
#: Attributes whose assignment is a change of a field (attribute -> field).
_EVENTED = {"model": "model", "holds": "holds", "weights": "body", "offset": "body",
            "measured": "measured", "message": "message", "source": "source", "unseen": "unseen",
            "_units": "units", "_exact": "exact"}


def _read_only(name: str, value):
    """What a field holds: read-only, so a change always goes through the state."""
    if name in ("weights", "offset", "reference"):
        return frozen_array(value)
    if name in ("measured", "requested", "unseen"):
        return frozen_mapping(value)
    if name == "holds":
        return frozenset(value)
    return value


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
    unseen : mapping of str to float
        For a fitted scan's individual, the measurements resting mainly on
        surface the scan did not see (name -> that share,
        :mod:`bodyshape_app.measurement.unseen`); empty otherwise.
    timings : dict
        Seconds the last edit spent finding the body ("solve", regression
        and solver, synthesis included) and measuring it ("measure").
    """

    def __init__(self, model: ShapeModel, exact: bool = True):
        # Set before any field: __setattr__ reads them.
        object.__setattr__(self, "_changes", None)
        object.__setattr__(self, "_vertices", None)
        self.events = Events(*FIELDS)
        self.history = History()
        with self._changing():
            self.model = model
            self._exact = bool(exact)
            self._units = "metric"
            self.offset = None
            self.reference = None
            self.requested = {}
            self.holds = frozenset()
            self.measured = {}
            self.measured_stale = False
            self.message = ""
            self.source = "average"
            self.unseen = {}
            self.timings = {"solve": 0.0, "measure": 0.0}
            self.weights = self.model.predict_weights({})
            self._remeasure()
            self._changes.clear()     # a new state announces nothing

    # ------------------------------------------------------------------
    # Fields: assigning one is its change (napari's evented model), read-only
    def __setattr__(self, name: str, value) -> None:
        value = _read_only(name, value)
        field = _EVENTED.get(name)
        if field is not None:
            old = self.__dict__.get(name, _UNSET)
            if name in ("weights", "offset", "model"):
                object.__setattr__(self, "_vertices", None)
                changed = value is not old
            elif name == "message":
                changed = bool(value) or value != old   # every warning is shown again
            else:
                changed = not (old is not _UNSET and old == value)
        object.__setattr__(self, name, value)
        if field is not None and changed:
            if self._changes is None:
                self._emit(field)
            else:
                self._changes.add(field)

    @contextmanager
    def _changing(self):
        """Collect the fields set inside; emit each once, in :data:`EMIT_ORDER`, after
        the whole state is consistent (and nothing if the change fails)."""
        if self._changes is not None:     # nested: the outer change emits
            yield
            return
        history = (self.history.can_undo, self.history.can_redo)
        object.__setattr__(self, "_changes", set())
        try:
            yield
            changes = self._changes
        finally:
            object.__setattr__(self, "_changes", None)
        if (self.history.can_undo, self.history.can_redo) != history:
            changes.add("history")
        self._emit(*(f for f in EMIT_ORDER if f in changes))

    def _emit(self, *names: str) -> None:
        """Emit the named fields' signals, in order, with their (read-only) values."""
        values = {"body": lambda: self.weights, "measured": lambda: self.measured,
                  "holds": lambda: self.holds, "model": lambda: self.model,
                  "units": lambda: self._units, "exact": lambda: self._exact,
                  "message": lambda: self.message, "source": lambda: self.source,
                  "unseen": lambda: self.unseen,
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
        self._exact = bool(exact)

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
        self._units = system

    # ------------------------------------------------------------------
    # The body
    def vertices(self, resolution: str = "base") -> np.ndarray:
        """The current body's vertices (V, 3), read-only (or the fine mesh's)."""
        v = self._vertices
        if v is None:      # synthesised once per body, not once per reader
            v = self.model.vertices(self.weights)
            if self.offset is not None:
                v = v + self.offset
            v.flags.writeable = False
            object.__setattr__(self, "_vertices", v)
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
    # Undo (the stacks: bodyshape_app.app.history)
    def _snapshot(self) -> Snapshot:
        return Snapshot(self.weights, self.requested, self.holds, self.offset, self.reference,
                        self.source, self.unseen)

    def _restore(self, s: Snapshot) -> None:
        with self._changing():
            self.weights, self.requested = s.weights, s.requested
            self.holds, self.offset, self.reference = s.holds, s.offset, s.reference
            self.source, self.unseen = s.source, s.unseen
            self._remeasure()

    def begin_edit(self) -> None:
        """Mark an undo point (a slider press, a typed value)."""
        with self._changing():
            self.history.mark(self._snapshot())

    def undo(self) -> bool:
        with self._changing():
            s = self.history.undo(self._snapshot())
            if s is not None:
                self._restore(s)
        return s is not None

    def redo(self) -> bool:
        with self._changing():
            s = self.history.redo(self._snapshot())
            if s is not None:
                self._restore(s)
        return s is not None

    @property
    def can_undo(self) -> bool:
        return self.history.can_undo

    @property
    def can_redo(self) -> bool:
        return self.history.can_redo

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
        with self._changing():
            self.weights = body.weights
            object.__setattr__(self, "_vertices", body.vertices)   # already made
            # Attributes that are neither held nor just set follow the trend:
            # their old requests no longer apply.
            self.requested = {**{k: v for k, v in self.requested.items()
                                 if k != name and k in self.holds},
                              name: body.requested[name]}
            t1 = time.perf_counter()
            if remeasure:
                self._remeasure(body.vertices)
            else:
                self.measured = {**self.measured, **body.achieved}   # what the solver measured
                self.measured_stale = True
            self.message = body.message
            self.timings = {"solve": t1 - t0, "measure": time.perf_counter() - t1}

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
            self.measured = {**self.measured, **self.model.attributes_of(
                self.weights, self.vertices(), names=[n for n in names if n in self.measured])}

    def set_hold(self, name: str, held: bool) -> None:
        """Keep ``name`` at its value (asked for, else measured) while others change."""
        self.model.attribute(name)
        with self._changing():
            if held:
                self.requested = {name: self.measured[name], **self.requested}
                self.holds = self.holds | {name}
            else:
                self.holds = self.holds - {name}
            self._changes.add("holds")     # a click is answered, changed or not

    def release_holds(self) -> None:
        """Let every attribute follow the trend again (one ``holds`` signal)."""
        self.holds = frozenset()

    def reset(self) -> None:
        """Back to the population's average body (undoable)."""
        self.begin_edit()
        with self._changing():
            self.weights = self.model.predict_weights({})
            self.offset = self.reference = None
            self.requested = {}
            self.holds = frozenset()
            self.source = "average"
            self.unseen = {}
            if self.message:
                self.message = ""
            self._remeasure()
            self._changes.update({"body", "source"})

    def set_model(self, model: ShapeModel) -> None:
        """Switch population: the body keeps its measured values where the new
        model has them (a new start, so undo history is cleared)."""
        keep = {k: v for k, v in self.measured.items()
                if k in model.attribute_names and model.attribute(k).measured}
        old_holds = {h for h in self.holds if h in model.attribute_names}
        with self._changing():
            self.model = model
            self.offset = self.reference = None
            self.weights = model.predict_weights(keep)
            self.requested = {h: keep[h] for h in old_holds if h in keep}
            self.holds = old_holds
            self.unseen = {}
            self.history.clear()
            self._remeasure()
            self._changes.update({"holds", "measured", "source", "history"})

    def load_individual(self, path: str | Path) -> str | None:
        """Start from a mesh in template topology: project it, keep its detail.

        Its projected weights become :attr:`reference`, the centre of the
        exact solver's plausibility wall for every edit of it.  A fitted
        scan's seen file beside it (:mod:`bodyshape_app.io.seen_file`) sets
        :attr:`unseen`.

        Returns
        -------
        str or None
            Why a seen file beside the mesh was not used (stale, damaged).
        """
        found = read_body_file(path, self.model.template)   # any format, base or fine
        unseen, note = unseen_of_file(path, found, self.model.measurer)
        self.load_individual_vertices(found.vertices, Path(path).name, unseen)
        return note

    def load_individual_vertices(self, vertices: np.ndarray, source: str,
                                 unseen: Mapping[str, float] | None = None) -> None:
        """Start from a body (V, 3) in template topology (a file read, a scan fitted).

        Projected, its detail kept and measured as ``bs.edit`` starts from a
        file; one undo point.  ``unseen``: a fitted scan's measurements it
        did not see (:attr:`unseen`).
        """
        start = Individual.from_vertices(self.model, vertices)
        self.begin_edit()
        with self._changing():
            self.weights, self.reference, self.offset = start.weights, start.reference, start.offset
            self.requested = {}
            self.source = source
            self.unseen = dict(unseen or {})
            self.measured, self.measured_stale = start.measured, False
            self._changes.update({"measured", "source"})

    def export(self, path: str | Path, resolution: str = "base", rig: str | None = None,
               pose=None) -> Path:
        """Write the current body (base or fine mesh; a rig and pose, see ``write_mesh``).

        With :attr:`exact`, a fine file measures what the window shows on the
        attributes set or held (:func:`bodyshape_app.model.synthesis.fine_twin`).
        """
        v = self.vertices()
        if resolution == "fine" and self.exact:
            v = fine_twin(self.model, self.weights, self.offset, [*self.requested, *self.holds],
                          wall_centre(self.reference, self.weights))
        return write_mesh(path, v, self.model.faces, resolution=resolution, rig=rig, pose=pose)

    # ------------------------------------------------------------------
    # Sessions (the format: bodyshape_app.app.session)
    def session(self) -> dict:
        """What :meth:`load_session` restores: model, body, requests, holds."""
        return session_document(self.model, self.weights, self.offset, self.reference,
                                dict(self.requested), self.holds, self.exact, self.source)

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
        with self._changing():
            self.model, self.weights, self.offset, self.reference = (
                s.model, s.weights, s.offset, s.reference)
            self.requested, self.holds = s.requested, s.holds
            self._exact = s.exact
            self.source = s.source
            self.unseen = {}
            self.history.clear()
            self.measured, self.measured_stale = measured, False
            self._changes.update({"model", "holds", "body", "measured", "source", "history"})


#: No value yet (a field's first assignment).
_UNSET = object()
