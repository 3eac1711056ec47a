"""The application's state: one body being edited, without Qt.

Widgets bind to an :class:`AppState`: they call its methods and listen for
its ``changed`` callbacks; everything here is testable without a display.

Editing follows the paper (Fig. 3): the attribute being moved takes its new
value, *held* attributes keep theirs, the others follow the population
trend.  With ``exact`` on (the default) the body's measured values are made
the requested and held ones (:mod:`bodyshape_app.solve`); off, the update is
the paper's linear ``w + M (a' - a)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import BodyShapeError
from .model import ShapeModel
from .readers import is_number, load_json

SESSION_FORMAT = 1

#: A session holds ~40 weights and at most a body's offsets (~1 MB of JSON).
SESSION_LIMIT = 256 << 20
MAX_SESSION_WEIGHTS = 10_000
#: Farther than this many standard deviations on any component (or from an
#: attribute's mean) is no body the model was made from: a damaged file.
MAX_SESSION_SD = 10.0
#: A loaded individual's detail outside the model is millimetres to
#: centimetres; metres are a damaged file.
MAX_OFFSET_M = 1.0


@dataclass
class Snapshot:
    """What undo restores: the body and what the user asked for."""

    weights: np.ndarray
    requested: dict
    holds: frozenset
    offset: np.ndarray | None


@dataclass
class AppState:
    """The body being edited and how.

    Attributes
    ----------
    model : ShapeModel
    weights : (k,) float64
        The body's PCA weights.
    offset : (V, 3) float64 or None
        A loaded individual's detail outside the model (kept through edits).
    requested : dict
        Attribute -> value the user set (SI units).
    holds : set of str
        Attributes kept while others are edited.
    exact : bool
    measured : dict
        Every attribute of the current body (measured on the mesh where
        measurable, predicted from the shape otherwise).
    message : str
        The last solver warning ('' when every request was met).
    """

    model: ShapeModel
    exact: bool = True
    weights: np.ndarray = field(init=False)
    offset: np.ndarray | None = field(init=False, default=None)
    requested: dict = field(init=False, default_factory=dict)
    holds: set = field(init=False, default_factory=set)
    measured: dict = field(init=False, default_factory=dict)
    message: str = field(init=False, default="")
    measured_stale: bool = field(init=False, default=False)
    source: str = field(init=False, default="average")

    def __post_init__(self):
        self.timings = {"solve": 0.0, "measure": 0.0}
        self._listeners: list[Callable[[str], None]] = []
        self._undo: list[Snapshot] = []
        self._redo: list[Snapshot] = []
        self.weights = self.model.predict_weights({})
        self._remeasure()

    # ------------------------------------------------------------------
    def subscribe(self, callback: Callable[[str], None]) -> None:
        """Call ``callback(what)`` after every change; ``what`` is ``"body"``,
        ``"holds"``, ``"model"`` or ``"measured"`` (readouts only)."""
        self._listeners.append(callback)

    def _emit(self, what: str) -> None:
        for cb in list(self._listeners):
            cb(what)

    def vertices(self, resolution: str = "base") -> np.ndarray:
        """The current body's vertices (V, 3) (or the fine mesh's)."""
        v = self.model.vertices(self.weights)
        if self.offset is not None:
            v = v + self.offset
        if resolution == "fine":
            return self.model.fine.apply(v)
        return v

    def faces(self, resolution: str = "base") -> np.ndarray:
        return self.model.fine.faces if resolution == "fine" else self.model.faces

    @property
    def typicality(self) -> float:
        """Share of the population whose measurements are nearer the average
        than this body's (0-1): how unusual the combination is."""
        return self.model.attribute_typicality(self.measured)

    def _remeasure(self) -> None:
        self.measured = self.model.attributes_of(self.weights, self.vertices())
        self.measured_stale = False

    # ------------------------------------------------------------------
    def _snapshot(self) -> Snapshot:
        return Snapshot(self.weights.copy(), dict(self.requested), frozenset(self.holds),
                        None if self.offset is None else self.offset.copy())

    def _restore(self, s: Snapshot) -> None:
        self.weights, self.requested = s.weights.copy(), dict(s.requested)
        self.holds, self.offset = set(s.holds), s.offset
        self._remeasure()
        self._emit("body")

    def begin_edit(self) -> None:
        """Mark an undo point (a slider press, a typed value)."""
        self._undo.append(self._snapshot())
        self._redo.clear()
        del self._undo[:-200]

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

    # ------------------------------------------------------------------
    def set_value(self, name: str, value: float, undoable: bool = False,
                  remeasure: bool = True) -> None:
        """Give attribute ``name`` a new value; held ones stay, the others follow.

        ``remeasure=False`` (while a slider is being dragged) leaves the
        readouts of :attr:`measured` to a later :meth:`remeasure`, except the
        values the solver measured anyway; :attr:`measured_stale` says so.
        """
        import time

        if undoable:
            self.begin_edit()
        t0 = time.perf_counter()
        changes = self.model.check_values({name: value})
        hold = [h for h in self.holds if h != name]
        # The edit's baseline a is what was asked for, where something was:
        # w' = w + M (a' - a) then chains exactly along a drag.
        current = dict(self.measured)
        current.update({k: v for k, v in self.requested.items() if k in current})
        w = self.model.edit(self.weights, changes, current, hold=hold)
        self.message = ""
        if self.exact:
            from .solve import MET, solve_exact

            # Held values are hard constraints: what was asked for where the
            # body meets it (no drift along a drag), else what it measures.
            held = {}
            for h in hold:
                asked, now = self.requested.get(h), self.measured[h]
                unit = self.model.attribute(h).unit
                met = asked is not None and abs(asked - now) <= MET.get(unit, 0.0)
                held[h] = asked if met else now
            targets = {k: v for k, v in {**held, **changes}.items()
                       if self.model.attribute(k).measured}
            # The change starts from the current body; the wall is the
            # population's for a body made from measurements, centred on
            # the individual for a loaded one.
            res = solve_exact(self.model, targets, w, offset=self.offset,
                              hold=[h for h in held if h in targets], origin=self.weights,
                              reference=None if self.offset is not None
                              else np.zeros_like(self.weights))
            w, self.message = res.weights, res.message
            solved = res.achieved
        else:
            solved = {}
        self.weights = w
        self.requested[name] = changes[name]
        # Attributes that are neither held nor just set follow the trend:
        # their old requests no longer apply.
        for k in list(self.requested):
            if k != name and k not in self.holds:
                del self.requested[k]
        t1 = time.perf_counter()
        if remeasure:
            self._remeasure()
        else:
            self.measured.update(solved)
            self.measured_stale = True
        #: Seconds spent finding the body (regression and solver, synthesis
        #: included) and measuring it, for the frame benchmark.
        self.timings = {"solve": t1 - t0, "measure": time.perf_counter() - t1}
        self._emit("body")

    def remeasure(self) -> None:
        """Bring :attr:`measured` up to date (after edits with ``remeasure=False``)."""
        if self.measured_stale:
            self._remeasure()
            self._emit("measured")

    def set_hold(self, name: str, held: bool) -> None:
        self.model.attribute(name)
        if held:
            self.holds.add(name)
            self.requested.setdefault(name, self.measured[name])
        else:
            self.holds.discard(name)
        self._emit("holds")

    def set_exact(self, exact: bool) -> None:
        self.exact = bool(exact)

    def reset(self) -> None:
        """Back to the population's average body (undoable)."""
        self.begin_edit()
        self.weights = self.model.predict_weights({})
        self.offset = None
        self.requested.clear()
        self.holds.clear()
        self.source = "average"
        self.message = ""
        self._remeasure()
        self._emit("body")

    def set_model(self, model: ShapeModel) -> None:
        """Switch population: the body keeps its measured values where the new
        model has them (a new start, so undo history is cleared)."""
        keep = {k: v for k, v in self.measured.items()
                if k in model.attribute_names and model.attribute(k).measured}
        old_holds = {h for h in self.holds if h in model.attribute_names}
        self.model = model
        self.offset = None
        self.weights = model.predict_weights(keep)
        self.requested = {h: keep[h] for h in old_holds if h in keep}
        self.holds = old_holds
        self._undo.clear()
        self._redo.clear()
        self._remeasure()
        self._emit("model")

    def load_individual(self, path: str | Path) -> None:
        """Start from a mesh in template topology: project it, keep its detail."""
        from .meshes import read_body

        v = read_body(path, self.model.template)   # any format, base or fine
        self.begin_edit()
        w = self.model.project(v)
        self.weights = w
        self.offset = v - self.model.vertices(w)
        self.requested.clear()
        self.source = Path(path).name
        self._remeasure()
        self._emit("body")

    def export(self, path: str | Path, resolution: str = "base") -> Path:
        from .meshes import write_mesh

        return write_mesh(path, self.vertices(), self.model.faces, resolution=resolution)

    # ------------------------------------------------------------------
    def session(self) -> dict:
        """What :meth:`load_session` restores: model, body, requests, holds."""
        from .model import BUNDLED, resolve_model_path

        model = self.model.name
        path = self.model.path
        if path is not None and not (model in BUNDLED
                                     and path.resolve() == resolve_model_path(model).resolve()):
            model = str(path.resolve())  # a user's own model: by path
        return {
            "format": "bodyshape-session", "format_version": SESSION_FORMAT,
            "model": model,
            "exact": self.exact,
            "weights": self.weights.tolist(),
            "offset": None if self.offset is None else np.round(self.offset, 7).tolist(),
            "requested": self.requested, "holds": sorted(self.holds), "source": self.source,
        }

    def save_session(self, path: str | Path) -> None:
        from .atomic import write_text

        try:
            text = json.dumps(self.session(), allow_nan=False)
        except ValueError:
            # Not reachable through the state's own methods, which refuse
            # non-finite input; a file that could not be opened is worse.
            raise BodyShapeError(f"{path}: the body has non-finite values; not saved") from None
        write_text(path, text + "\n")

    @staticmethod
    def read_session(path: str | Path) -> dict:
        """Read and check a session file (every field's type; values against
        the model are checked by :meth:`load_session`).

        Raises
        ------
        BodyShapeError
            Missing, a folder or device, too large, not UTF-8 JSON, not a
            session, from a newer BodyShape, or a field of the wrong type.
        """
        doc = load_json(path, SESSION_LIMIT, "session file", max_depth=8)
        try:
            _check_session_types(doc)
        except BodyShapeError as exc:
            raise BodyShapeError(f"{path}: {exc}") from None
        return doc

    def load_session(self, doc: dict, model: ShapeModel | None = None) -> None:
        """Restore a session (its model already loaded, or this state's).

        Everything is checked, and the restored body measured, before any
        state changes: a bad session leaves the body, its undo history and
        the model as they were.
        """
        model = model or self.model
        _check_session_types(doc)
        w = np.asarray(doc["weights"], dtype=float)
        if w.shape != (model.n_components,):
            raise BodyShapeError(f"session has {w.size} weights; model {model.name} has "
                                 f"{model.n_components}")
        sd = np.abs(w) / model.stdev
        if not np.isfinite(w).all() or sd.max() > MAX_SESSION_SD:
            raise BodyShapeError(f"session's body is {sd.max():.3g} standard deviations from the "
                                 f"average on a component; at most {MAX_SESSION_SD} is a body")
        offset = doc.get("offset")
        if offset is not None:
            try:
                offset = np.asarray(offset, dtype=float)
            except (TypeError, ValueError):
                raise BodyShapeError("session's individual is not an array of numbers") from None
            if offset.shape != (model.n_vertices, 3):
                raise BodyShapeError("session's individual does not match the model's topology")
            if not np.isfinite(offset).all() or np.abs(offset).max() > MAX_OFFSET_M:
                raise BodyShapeError("session's individual has non-finite or implausible "
                                     f"offsets (over {MAX_OFFSET_M} m)")
        requested = model.check_values(doc.get("requested", {}))
        for name, x in requested.items():
            a = model.attribute(name)
            spread = MAX_SESSION_SD * max(a.std, a.max - a.min, 1e-9)
            if not a.mean - spread <= x <= a.mean + spread:
                raise BodyShapeError(f"session requests {name} = {x:g} {a.unit}, outside what "
                                     f"model {model.name} can make")
        holds = set(doc.get("holds", []))
        for name in holds:
            model.attribute(name)
        vertices = model.vertices(w) + (0 if offset is None else offset)
        measured = model.attributes_of(w, vertices)
        # Validated: commit.
        self.model, self.weights, self.offset = model, w, offset
        self.requested, self.holds = requested, holds
        self.exact = bool(doc.get("exact", True))
        self.source = str(doc.get("source", "session"))
        self._undo.clear()
        self._redo.clear()
        self.measured, self.measured_stale = measured, False
        self._emit("model")


def _check_session_types(doc) -> None:
    """Raise BodyShapeError naming the first session field of the wrong type."""
    if not isinstance(doc, dict) or doc.get("format") != "bodyshape-session":
        raise BodyShapeError("not a BodyShape session file")
    version = doc.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise BodyShapeError(f"session format_version must be a positive integer, "
                             f"not {repr(version)[:20]}")
    if version > SESSION_FORMAT:
        raise BodyShapeError("session from a newer BodyShape; upgrade to open it")
    model = doc.get("model")
    if not isinstance(model, str) or not model:
        raise BodyShapeError(f"session's model must be a name or a path, not "
                             f"{repr(model)[:40]}")
    w = doc.get("weights")
    if not isinstance(w, list) or not all(is_number(x) for x in w):
        raise BodyShapeError("session's weights must be a list of finite numbers")
    if len(w) > MAX_SESSION_WEIGHTS:
        raise BodyShapeError(f"session has {len(w)} weights; models have at most "
                             f"{MAX_SESSION_WEIGHTS}")
    offset = doc.get("offset")
    if offset is not None and (not isinstance(offset, list) or not all(
            isinstance(r, list) and len(r) == 3 and all(is_number(x) for x in r)
            for r in offset)):
        raise BodyShapeError("session's offset must be null or a list of [x, y, z] numbers")
    requested = doc.get("requested", {})
    if not isinstance(requested, dict) or not all(is_number(v) for v in requested.values()):
        raise BodyShapeError("session's requested values must map attributes to finite numbers")
    holds = doc.get("holds", [])
    if not isinstance(holds, list) or not all(isinstance(h, str) for h in holds):
        raise BodyShapeError("session's holds must be a list of attribute names")
    if not isinstance(doc.get("exact", True), bool):
        raise BodyShapeError("session's exact must be true or false")
    if not isinstance(doc.get("source", ""), str):
        raise BodyShapeError("session's source must be a string")
