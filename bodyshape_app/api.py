"""The library's public face: load a model, make or edit a body, measure it, export it.

Everything here is re-exported by :mod:`bodyshape_app`::

    import bodyshape_app as bs

    model = bs.load_model("female")
    body = bs.synthesize(model, stature=1.65, weight=60, exact=True)
    body.measurements["waist_circumference"]      # metres, measured on the mesh
    body.export("body.glb", resolution="fine")
    mesh = body.to_trimesh()                       # a trimesh.Trimesh

    person = bs.edit(model, "scan_fitted.ply", {"weight": 70}, hold=["stature"], exact=True)
    bs.measure("body.ply")                         # every measurement of a mesh file
    bs.measure_posed("body.ply")                   # seated and reach, posed as the survey's

    me = bs.fit_scan("my_scan.ply")                # a scan, no markers, in its own pose
    me.report["scan_to_surface"], me.pose.report() # how well, and the pose it stood in
    bs.edit(model, me, {"weight": 70}, exact=True) # the scanned person, edited

Values are SI (metres, kilograms) unless ``units`` says otherwise; masses
stay kilograms whatever ``units`` is.

Every argument is checked here, so a wrong one (an unknown option value, a
flag that is not True or False, a value that is not a number, ``None`` where
a mapping is due) is a :class:`BodyShapeError` naming it and what is
allowed, never a ``TypeError`` or ``AttributeError`` from deep inside; a
bool is not a number (``stature=True`` is refused, not taken as 1 m).
"""

from __future__ import annotations

import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from .core.errors import BodyShapeError, short_repr, some_names
from .measurement.measurer import measure as _measure_vertices
from .measurement.fine import fine_measurer
from .io.meshes import read_body_file
from .model.shape_model import ShapeModel
from .model.body import Body
from .model.edit import Individual, edit_body
from .model.synthesis import to_si
from .model.synthesis import synthesize as _synthesize
from .mesh.template import load_template
from .posture.posed_measures import posed_measure
from .mesh.subdivision import RESOLUTIONS
from .core.units import LENGTH_UNITS

#: What ``others`` may be (:meth:`ShapeModel.predict_weights`).
OTHERS = ("trend", "mean")

def load_model(name_or_path: str | os.PathLike | None = None) -> ShapeModel:
    """A shape model: a bundled one by name (``"male"``, ``"female"``, ``"all"``) or a file.

    Raises
    ------
    BodyShapeError
        Naming what is wrong with a missing or damaged file, or an argument
        that is neither a name nor a path.
    """
    if not (name_or_path is None or isinstance(name_or_path, (str, os.PathLike))):
        raise BodyShapeError(f"a model is named by a string or a path, "
                             f"not {short_repr(name_or_path)}")
    return ShapeModel.load(name_or_path)


def _check_model(model) -> None:
    if not isinstance(model, ShapeModel):
        raise BodyShapeError(f"model must be a ShapeModel (bodyshape_app.load_model('male')), "
                             f"not {short_repr(model)}")


def _check_choice(name: str, value, allowed) -> None:
    if not (isinstance(value, str) and value in allowed):
        raise BodyShapeError(f"{name} must be one of {', '.join(map(repr, allowed))}, "
                             f"not {short_repr(value)}")


def _check_flag(name: str, value) -> None:
    if not isinstance(value, (bool, np.bool_)):
        raise BodyShapeError(f"{name} must be True or False, not {short_repr(value)}")


def _check_name(model: ShapeModel, name, what: str) -> str:
    """An attribute name of ``model``, else one line (the name cut short)."""
    if not (isinstance(name, str) and name in model.attribute_names):
        raise BodyShapeError(f"{what}: unknown attribute {short_repr(name)}; this model has: "
                             f"{some_names(model.attribute_names)}")
    return name


def _number(value, what: str) -> float:
    """A real number as a float; bool, strings, None and the rest refused."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise BodyShapeError(f"{what} must be a number, not {short_repr(value)}")
    try:
        return float(value)
    except (OverflowError, ValueError, TypeError):   # an int beyond float range
        raise BodyShapeError(f"{what} must be a finite number, not {short_repr(value)}") from None


def _check_values(model: ShapeModel, values, what: str) -> dict[str, float]:
    """Attribute name -> float of a mapping given to the API (None: nothing)."""
    if values is None:
        return {}
    if not isinstance(values, Mapping):
        raise BodyShapeError(f"{what} must be a dict, attribute name -> value, "
                             f"not {short_repr(values)}")
    return {_check_name(model, k, what): _number(v, f"{what}: {k}") for k, v in values.items()}


def _check_hold(model: ShapeModel, hold) -> tuple[str, ...]:
    """The held attribute names (None: none); a bare string is refused, not split
    into letters."""
    if hold is None:
        return ()
    if not isinstance(hold, (list, tuple, set, frozenset)):
        raise BodyShapeError(f"hold must be a list of attribute names, not {short_repr(hold)}")
    return tuple(_check_name(model, h, "hold") for h in hold)


def _vertices_of(body) -> np.ndarray:
    """(V, 3) float64 vertices of a mesh file, an array, a Trimesh or a Body."""
    if isinstance(body, Body):
        return np.asarray(body.vertices, dtype=np.float64)
    if isinstance(body, trimesh.Trimesh):
        return np.asarray(body.vertices, dtype=np.float64)
    if isinstance(body, (str, os.PathLike)):
        return read_body_file(Path(body)).vertices
    if isinstance(body, np.ndarray):
        if body.dtype.kind not in "biuf":
            raise BodyShapeError(f"a body's vertex array must hold numbers, not {body.dtype}")
        return np.asarray(body, dtype=np.float64)
    raise BodyShapeError(
        f"expected a mesh path, a (V, 3) array, a trimesh.Trimesh or a Body, "
        f"not {type(body).__name__}")


def _resolution_of(body, resolution) -> str:
    """The resolution a body is measured and given at: ``resolution`` if given,
    else a :class:`Body`'s own or a file's (a fine export is fine), else base."""
    if resolution is not None:
        _check_choice("resolution", resolution, RESOLUTIONS)
        return resolution
    if isinstance(body, Body):
        return body.resolution
    if isinstance(body, (str, os.PathLike)):
        return read_body_file(Path(body)).resolution
    return "base"


def synthesize(model: ShapeModel, values: dict[str, float] | None = None, *,
               exact: bool = False, others: str = "trend", units: str = "m",
               resolution: str = "base", **measurements: float) -> Body:
    """The body of the population with the given measurements.

    Parameters
    ----------
    model : ShapeModel
    values : dict, optional
        Attribute name -> value; keyword arguments add to it
        (``synthesize(model, stature=1.8, weight=75)``).
    exact : bool
        Refine the regression's body until its *measured* values are the
        requested ones (within the population's plausible range).
    others : {"trend", "mean"}
        Attributes not given follow the population trend, or stay at the mean.
    units : {"m", "cm", "mm", "in"}
        Unit of the length values given.
    resolution : {"base", "fine"}
        The mesh the body is (and :meth:`Body.export` writes by default):
        ``"fine"``, one Loop subdivision, measured and, with ``exact``, met
        on that finer mesh itself.

    Returns
    -------
    Body
        ``vertices`` (V, 3), ``faces`` (F, 3), ``weights`` (k,),
        ``measurements`` (every attribute measured on the mesh).

    Raises
    ------
    BodyShapeError
        A model that is not a :class:`ShapeModel`, an unknown attribute or
        option value, a value that is not a number (a bool is not), an
        implausible or non-finite value.
    """
    _check_model(model)
    _check_flag("exact", exact)
    _check_choice("others", others, OTHERS)
    _check_choice("units", units, tuple(LENGTH_UNITS))
    request = {**_check_values(model, values, "values"),
               **_check_values(model, measurements, "synthesize")}
    _check_choice("resolution", resolution, RESOLUTIONS)
    return _synthesize(model, to_si(model, request, units), others=others, exact=bool(exact),
                       resolution=resolution)


def edit(model: ShapeModel, body, changes: dict[str, float], *,
         hold: list[str] | tuple[str, ...] | None = (), exact: bool = False,
         units: str = "m", resolution: str | None = None) -> Body:
    """An individual with some measurements changed, keeping its own detail.

    Parameters
    ----------
    model : ShapeModel
    body : path, (V, 3) array, trimesh.Trimesh or Body
        The individual, in template topology (a fitted scan, an exported body).
    changes : dict
        Attribute name -> new value.
    hold : list, tuple or set of str, optional
        Attributes kept at the individual's current values (None: none).
    exact : bool
        Make the changed and held measurements exact on the result's mesh.
    units : {"m", "cm", "mm", "in"}
        Unit of the length values in ``changes``.
    resolution : {"base", "fine"}, optional
        The mesh measured, held, met and given: the body's own by default (a
        fine :class:`Body` or file is edited as the fine mesh it is).

    Raises
    ------
    BodyShapeError
        For any argument of the wrong type or value, and whatever the
        individual or the values fail (see :func:`synthesize`).
    """
    _check_model(model)
    _check_flag("exact", exact)
    _check_choice("units", units, tuple(LENGTH_UNITS))
    if changes is None:
        raise BodyShapeError("changes must be a dict, attribute name -> new value "
                             "(e.g. {'weight': 70})")
    changes = _check_values(model, changes, "changes")
    hold = _check_hold(model, hold)
    resolution = _resolution_of(body, resolution)
    return edit_body(model, _vertices_of(body), to_si(model, changes, units),
                     hold=hold, exact=bool(exact), resolution=resolution)


@dataclass(eq=False)
class FittedBody(Body):
    """A scan fitted: the person's body in the rest pose, and how it was found.

    Attributes
    ----------
    report : dict
        The fit report (:mod:`bodyshape_app.fitting.report`): scan-to-surface
        distance and coverage per body region, what was removed, timings.
    pose : FittedPose or None
        Without markers, the pose the scan stood in
        (:class:`~bodyshape_app.fitting.articulated.FittedPose`: ``report()``
        in degrees, ``pose()`` to pose any body with it).
    posed_vertices : (V, 3) float64 or None
        The fit in the scan's frame, units and pose.
    """

    report: dict = field(default_factory=dict)
    pose: object = None
    posed_vertices: np.ndarray | None = None


def fit_scan(scan, markers=None, *, model=None, units: str | None = None,
             progress=None) -> FittedBody:
    """Fit the template to a person's scan: their body, in the rest pose, ready to edit.

    Parameters
    ----------
    scan : path or (N, 3) array
        A scan file (PLY, OBJ, STL, GLB: a mesh or a point cloud; any up
        axis, heading and unit) or its points.
    markers : path or dict of str to (3,) float, optional
        Landmark markers (a CSV ``name,x,y,z``, or a dict) in the scan's
        frame and units.  Without them the scan is oriented from its points
        and the shape model is fitted to it with a pose (the person standing
        as they stood), then unposed.
    model : ShapeModel, optional
        The shape model whose individual the result is (its PCA weights and
        measurements); the bundled combined model by default.  The fit's
        start is whichever bundled model (combined, male, female) fits the
        scan best.
    units : {"m", "cm", "mm"}, optional
        Without markers, the scan's unit (else from the body's height).
    progress : callable(done, total), optional
        Called after each round of the start and of the registration.

    Returns
    -------
    FittedBody
        Its ``vertices`` in the body's frame (metres, +Y up, feet on y = 0).

    Raises
    ------
    BodyShapeError
        A scan that is no standing person, bad markers, or a fit that did
        not converge (why, in one line).
    """
    from .fitting.files import fit_scan_file

    if units is not None:
        _check_choice("units", units, ("m", "cm", "mm"))
    model = load_model() if model is None else model
    _check_model(model)
    if isinstance(scan, os.PathLike):
        scan = Path(scan)
    if isinstance(markers, os.PathLike):
        markers = Path(markers)
    elif isinstance(markers, Mapping):
        markers = dict(markers)
    res = fit_scan_file(scan, markers, unit=units, progress=progress)
    individual = Individual.from_vertices(model, res.vertices)
    return FittedBody(individual.weights, res.vertices, {}, dict(individual.measured),
                      faces=model.template.faces, report=res.report, pose=res.pose,
                      posed_vertices=res.scan_vertices)


def measure_posed(body) -> dict[str, float]:
    """The seated and reach measurements of a body, name -> metres.

    The body is posed as ANSUR II's measurers pose people (seated erect,
    an arm up, arms out or forward, arms hanging) and measured there
    (:mod:`bodyshape_app.posture`): ``sitting_height``, ``popliteal_height``,
    ``span``... Not yet true to the survey's people (README, "Seated and
    reach measurements").  ``body`` as for :func:`measure`.
    """
    return posed_measure(load_template().check_body(_vertices_of(body), "body"))


def measure(body) -> dict[str, float]:
    """Every measurement of a body in template topology, name -> value (SI units).

    ``body`` is a mesh file, a (V, 3) array, a :class:`trimesh.Trimesh` or a
    :class:`Body`.
    """
    v = load_template().check_body(_vertices_of(body), "body")
    if _resolution_of(body, None) == "fine":     # what the body or file shows
        return fine_measurer()(v)
    return _measure_vertices(v)
