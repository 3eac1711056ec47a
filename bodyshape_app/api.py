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

Values are SI (metres, kilograms) unless ``units`` says otherwise; masses
stay kilograms whatever ``units`` is.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from .errors import BodyShapeError
from .measure import measure as _measure_vertices
from .meshes import read_body
from .model import ShapeModel
from .synth import Body, edit_body, to_si
from .synth import synthesize as _synthesize
from .template import load_template

def load_model(name_or_path: str | os.PathLike | None = None) -> ShapeModel:
    """A shape model: a bundled one by name (``"male"``, ``"female"``, ``"all"``) or a file.

    Raises
    ------
    BodyShapeError
        Naming what is wrong with a missing or damaged file.
    """
    return ShapeModel.load(name_or_path)


def _vertices_of(body) -> np.ndarray:
    """(V, 3) float64 vertices of a mesh file, an array, a Trimesh or a Body."""
    if isinstance(body, Body):
        return np.asarray(body.vertices, dtype=np.float64)
    if isinstance(body, trimesh.Trimesh):
        return np.asarray(body.vertices, dtype=np.float64)
    if isinstance(body, (str, os.PathLike)):
        return read_body(Path(body))
    if isinstance(body, np.ndarray):
        return np.asarray(body, dtype=np.float64)
    raise BodyShapeError(
        f"expected a mesh path, a (V, 3) array, a trimesh.Trimesh or a Body, "
        f"not {type(body).__name__}")


def synthesize(model: ShapeModel, values: dict[str, float] | None = None, *,
               exact: bool = False, others: str = "trend", units: str = "m",
               **measurements: float) -> Body:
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

    Returns
    -------
    Body
        ``vertices`` (V, 3), ``faces`` (F, 3), ``weights`` (k,),
        ``measurements`` (every attribute measured on the mesh).
    """
    request = {**(values or {}), **measurements}
    return _synthesize(model, to_si(model, request, units), others=others, exact=exact)


def edit(model: ShapeModel, body, changes: dict[str, float], *,
         hold: list[str] | tuple[str, ...] = (), exact: bool = False,
         units: str = "m") -> Body:
    """An individual with some measurements changed, keeping its own detail.

    Parameters
    ----------
    model : ShapeModel
    body : path, (V, 3) array, trimesh.Trimesh or Body
        The individual, in template topology (a fitted scan, an exported body).
    changes : dict
        Attribute name -> new value.
    hold : sequence of str
        Attributes kept at the individual's current values.
    exact : bool
        Make the changed and held measurements exact on the result's mesh.
    units : {"m", "cm", "mm", "in"}
        Unit of the length values in ``changes``.
    """
    return edit_body(model, _vertices_of(body), to_si(model, dict(changes), units),
                     hold=tuple(hold), exact=exact)


def measure(body) -> dict[str, float]:
    """Every measurement of a body in template topology, name -> value (SI units).

    ``body`` is a mesh file, a (V, 3) array, a :class:`trimesh.Trimesh` or a
    :class:`Body`.
    """
    v = load_template().check_body(_vertices_of(body), "body")
    return _measure_vertices(v)
