"""One edit path: a body changed towards requested values, held ones kept.

The window (:class:`~bodyshape_app.app.state.AppState`), ``bodyshape edit``
and :func:`bodyshape_app.edit` all call :func:`edit`, so the same request
gives the same body wherever it is made.  An edit follows the paper
(Fig. 3): the body's weights ``w`` move by the model's linearity,
``w' = w + M (a' - a)``; with ``exact`` the solver then makes the measured
values the requested and held ones, inside the plausibility wall centred on
the individual being edited (a loaded scan) or on the population (a body
made from measurements).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.readonly import frozen_array, frozen_mapping
from ..core.units import check_demographic
from .body import Body
from .shape_model import ShapeModel
from .solver import MET, solve_exact
from .synthesis import measurable, measurer_for


@dataclass(frozen=True)
class Individual:
    """The body an edit starts from (read-only).

    Attributes
    ----------
    weights : (k,) float64
        Its PCA weights.
    offset : (V, 3) float64 or None
        Its detail outside the model (a loaded scan's), kept through edits;
        None for a body of the model.
    reference : (k,) float64 or None
        Centre of the exact solver's plausibility wall: the individual as
        loaded; None for the population's average (a body made from
        measurements).
    measured : mapping
        Every attribute of the body as it is (SI units).
    asked : mapping
        What was asked of it so far (SI units): a held value that the body
        meets stays what was asked, so a drag does not drift.
    """

    weights: np.ndarray
    offset: np.ndarray | None
    reference: np.ndarray | None
    measured: Mapping[str, float]
    asked: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "weights", frozen_array(self.weights))
        object.__setattr__(self, "offset", frozen_array(self.offset))
        object.__setattr__(self, "reference", frozen_array(self.reference))
        object.__setattr__(self, "measured", frozen_mapping(self.measured))
        object.__setattr__(self, "asked", frozen_mapping(self.asked))

    @classmethod
    def from_vertices(cls, model: ShapeModel, vertices: np.ndarray,
                      resolution: str = "base") -> "Individual":
        """An individual's mesh (V, 3) in template topology: projected into the
        model, its detail kept as the offset, the wall centred on it, measured
        at ``resolution``."""
        v0 = model.template.check_body(vertices, "individual")
        w = model.project(v0)
        offset = v0 - model.vertices(w)
        measured = model.attributes_of(w, v0, measurer=measurer_for(model, resolution))
        return cls(w, offset, w, measured)


@dataclass(frozen=True)
class EditRequest:
    """What an edit asks: new values for some attributes, others held.

    Attributes
    ----------
    start : Individual
    changes : mapping
        Attribute -> new value (SI units).
    hold : tuple of str
        Attributes kept at their values (asked for where met, else measured).
    exact : bool
        Meet the measured values exactly (the solver), else the paper's
        linear update alone.
    resolution : {"base", "fine"}
        The mesh measured and met.
    """

    start: Individual
    changes: Mapping[str, float]
    hold: tuple[str, ...] = ()
    exact: bool = False
    resolution: str = "base"

    def __post_init__(self):
        object.__setattr__(self, "changes", frozen_mapping(self.changes))
        object.__setattr__(self, "hold", tuple(self.hold))


def wall_centre(reference: np.ndarray | None, weights: np.ndarray) -> np.ndarray:
    """Centre (k,) of the exact solver's plausibility wall for an edit: the
    individual as loaded, or the population's average (zeros) for a body of
    the model (``reference`` None)."""
    return reference if reference is not None else np.zeros_like(weights)


def held_targets(model: ShapeModel, start: Individual, hold) -> dict[str, float]:
    """Held attribute -> the value it is held at: what was asked for where the
    body meets it within :data:`~bodyshape_app.model.solver.MET` (no drift
    along a drag), else what it measures."""
    held = {}
    for h in hold:
        asked, now = start.asked.get(h), start.measured[h]
        met = asked is not None and abs(asked - now) <= MET.get(model.attribute(h).unit, 0.0)
        held[h] = asked if met else now
    return held


def edit(model: ShapeModel, request: EditRequest, measure_all: bool = True) -> Body:
    """The body of ``request``: its start changed, held values kept.

    Parameters
    ----------
    model : ShapeModel
    request : EditRequest
    measure_all : bool
        Measure every attribute of the result (:attr:`Body.achieved`); False
        (the window while a slider is dragged) leaves only what the solver
        measured.

    Returns
    -------
    Body
        Its vertices are the model body plus the start's offset, so a
        fitted scan keeps its own details.
    """
    start = request.start
    changes = model.check_values(dict(request.changes))
    for name, value in changes.items():   # one rule for demographic ranges
        check_demographic(model.attribute(name), value)
    hold = [h for h in request.hold if h not in changes]
    measurer = measurer_for(model, request.resolution)
    # The edit's baseline a is what was asked for, where something was:
    # w' = w + M (a' - a) then chains exactly along a drag.
    current = dict(start.measured)
    current.update({k: v for k, v in start.asked.items() if k in current})
    # A body made from measurements stands for what was asked (its gap
    # shift follows); an individual keeps its own shape.
    prior = tuple(start.asked) if start.offset is None else None
    w = model.edit(start.weights, changes, current, hold=hold, prior=prior)
    message, solved = "", {}
    if request.exact:
        held = held_targets(model, start, hold)
        targets = measurable(model, {**held, **changes})
        # The change starts from the start's body; the wall is centred on the
        # individual as loaded (asking again for what it could not reach
        # goes no further), or on the population for a body of the model.
        res = solve_exact(model, targets, w, offset=start.offset,
                          hold=[h for h in held if h in targets], origin=start.weights,
                          reference=wall_centre(start.reference, start.weights),
                          measurer=measurer)
        w, message, solved = res.weights, res.message, res.achieved
    v = model.vertices(w)
    if start.offset is not None:
        v = v + start.offset
    achieved = model.attributes_of(w, v, measurer=measurer) if measure_all else dict(solved)
    return Body(w, v, dict(changes), achieved, message, model.faces, request.resolution)


def edit_body(model: ShapeModel, vertices: np.ndarray, changes: dict[str, float],
              hold: list[str] | tuple[str, ...] = (), exact: bool = False,
              resolution: str = "base") -> Body:
    """Edit an individual's mesh (V, 3): :func:`edit` from
    :meth:`Individual.from_vertices` (``bodyshape edit`` and the API).

    With ``exact``, the changed measurements of the resulting mesh are made
    the requested ones and the held ones keep their current values exactly;
    the plausibility wall is centred on the individual, so it limits how far
    the change goes, never what is held.  ``resolution`` is the mesh measured
    and given (a fine file's individual is measured, held and met on its
    fine mesh).
    """
    start = Individual.from_vertices(model, vertices, resolution)
    return edit(model, EditRequest(start, changes, tuple(hold), exact, resolution))
