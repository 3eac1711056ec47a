"""Headless synthesis and editing: what ``bodyshape synth`` and ``edit`` do.

Qt-free; the app's window calls the same functions.
"""

from __future__ import annotations

import csv
import gc
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..io.output_folder import atomic_dir
from ..core.errors import LISTED_BY_INFO, BodyShapeError, short_repr, some_names
from ..io.meshes import mesh_format, write_mesh
from .shape_model import ShapeModel
from ..rig.poses import Pose, parse_pose
from ..core.readers import CSV_LIMIT, SAFE_ID, iter_csv, parse_number, read_text
from ..measurement.fine import fine_measurer
from ..mesh.subdivision import RESOLUTIONS, at_resolution
from .solver import WALL_QUANTILE, solve_exact
from ..core.units import parse_typed, values_to_si


def to_si(model: ShapeModel, values: dict[str, float], units: str = "m") -> dict[str, float]:
    """Convert lengths given in ``units`` to metres (masses stay kilograms),
    refusing unit slips (:func:`bodyshape_app.core.units.values_to_si`)."""
    return values_to_si(model, values, units)


def _cut(name: str, n: int = 40) -> str:
    """A typed name for a message, cut to ``n`` characters (an argument may be 128 kB)."""
    return name if len(name) <= n else name[:n] + "..."


def parse_assignments(items: list[str] | None) -> dict[str, float | tuple[float, str]]:
    """``["stature=1.80", "weight=165lb"]`` -> ``{"stature": 1.8, "weight": (165.0, "lb")}``.

    A value typed with its unit (``180cm``, ``165lb``) keeps it, for
    :func:`bodyshape_app.core.units.values_to_si`; a bare number is in the
    command's ``--units``.
    """
    out: dict = {}
    for item in items or []:
        if "=" not in item:
            raise BodyShapeError(f"--set expects NAME=VALUE, got {short_repr(item)}")
        name, value = (s.strip() for s in item.split("=", 1))
        if name in out:
            raise BodyShapeError(f"--set {_cut(name)} is given twice; give each attribute once")
        number, unit = parse_typed(value, f"--set {_cut(name)}")
        out[name] = number if unit is None else (number, unit)
    return out


@dataclass
class Body:
    """A synthesized or edited body: its mesh, its PCA weights and its measurements.

    Attributes
    ----------
    weights : (k,) float64
    vertices : (V, 3) float64
    requested : dict
        What was asked (SI units).
    achieved : dict
        Every attribute of the result, measured on its mesh where measurable
        (also :attr:`measurements`).
    message : str
        The exact solver's note on requests it could not meet ('' if none).
    faces : (F, 3) int64
        The template's triangles.
    resolution : {"base", "fine"}
        The mesh the body is given as (:meth:`export`'s and
        :meth:`to_trimesh`'s default), and so the one :attr:`achieved`
        measures: at ``"fine"``, its Loop subdivision (which lies a little
        inside the base mesh), met exactly with ``exact``.
    """

    weights: np.ndarray
    vertices: np.ndarray
    requested: dict
    achieved: dict
    message: str = ""
    faces: np.ndarray | None = None
    resolution: str = "base"

    @property
    def measurements(self) -> dict[str, float]:
        """Every attribute of the body, name -> value (SI units)."""
        return self.achieved

    def to_trimesh(self, resolution: str | None = None):
        """The body as a :class:`trimesh.Trimesh` (``"fine"``: one Loop subdivision;
        the body's own :attr:`resolution` by default)."""
        resolution = self.resolution if resolution is None else resolution
        if not isinstance(resolution, str):
            # at_resolution's message would repr it (a ValueError for a huge int).
            raise BodyShapeError(f"unknown resolution {short_repr(resolution)}; use base or fine")
        v, f = at_resolution(self.vertices, self.faces, resolution)
        return trimesh.Trimesh(v, f, process=False)

    def export(self, path: str | Path, resolution: str | None = None, fmt: str | None = None,
               rig: str | None = None, pose=None) -> Path:
        """Write the mesh (OBJ, PLY, STL or GLB, from the suffix or ``fmt``), atomically.

        ``resolution`` is the body's own by default (the mesh its
        measurements are of); make the body at ``resolution="fine"`` for a
        fine file that measures what was asked.

        ``rig`` (``default``, ``game_engine``, ``mixamo``, ``cmu_mb``) puts a
        skeleton and skin into a GLB; ``pose`` (``a-pose``, ``t-pose``,
        ``seated`` or a pose file) poses it (:mod:`bodyshape_app.rig.poses`). The
        measurements stay the rest pose's.

        Raises
        ------
        BodyShapeError
            A path that is not a string or path, an unknown format,
            resolution, rig or pose; a failed write (nothing half-written).
        """
        if not isinstance(path, (str, os.PathLike)):
            raise BodyShapeError(f"export needs a file path, not {short_repr(path)}")
        resolution = self.resolution if resolution is None else resolution
        # The writer compares these with its tables: another type would be a
        # TypeError or AttributeError there, not a message.
        for name, value, kinds in (("resolution", resolution, (str,)),
                                   ("fmt", fmt, (str, type(None))),
                                   ("rig", rig, (str, type(None))),
                                   ("pose", pose, (str, os.PathLike, Pose, type(None)))):
            if not isinstance(value, kinds):
                raise BodyShapeError(f"export: {name} {short_repr(value)} is not a "
                                     f"{' or '.join(k.__name__ for k in kinds)}")
        return write_mesh(path, self.vertices, self.faces, fmt=fmt, resolution=resolution,
                          rig=rig, pose=pose)


def body_warning(model: ShapeModel, body: "Body", exact: bool) -> str:
    """What to warn of a synthesized body ('' if nothing): the exact solver's
    note on requests it could not meet, else, without ``exact``, that the
    regression extrapolated to a body less typical than
    :data:`~bodyshape_app.model.solver.WALL_QUANTILE` of people (many of a real
    person's measurements at once can: every attribute of the male model at
    the survey's male means gives a 55.5 cm neck for a 39.8 cm request)."""
    if body.message:
        return body.message
    if not exact and model.typicality(body.weights) > WALL_QUANTILE:
        return (f"the body is less typical than {100 * WALL_QUANTILE:g} % of people (the "
                "regression extrapolates from these values); --exact gives the closest "
                "plausible body")
    return ""


def _measurable(model: ShapeModel, values: dict) -> dict:
    return {k: v for k, v in values.items() if model.attribute(k).measured}


def _measurer(model: ShapeModel, resolution: str):
    """What measures a body given at ``resolution``: the model's own, or its fine mesh's."""
    if resolution not in RESOLUTIONS:
        raise BodyShapeError(f"unknown resolution {short_repr(resolution)}; use base or fine")
    return model.measurer if resolution == "base" else fine_measurer(model.measurer)


def synthesize(model: ShapeModel, values: dict[str, float], others: str = "trend",
               exact: bool = False, hold: tuple[str, ...] | list[str] = (),
               resolution: str = "base") -> Body:
    """The body with the given attribute values (SI units).

    With ``exact``, the regression's body is refined until its measured
    values are the requested ones (:func:`bodyshape_app.model.solver.solve_exact`),
    within the population's range: a request beyond it stops short.  The
    measurements named in ``hold`` (a manikin's key dimensions) are met
    first, as hard constraints, should the others not all be reachable.
    ``resolution`` is the mesh the body is given as: ``"fine"`` measures
    (and meets) on the Loop subdivision that a fine file holds.
    """
    measurer = _measurer(model, resolution)
    w = model.predict_weights(values, others=others)
    message = ""
    if exact:
        targets = _measurable(model, values)
        res = solve_exact(model, targets, w, hold=[h for h in hold if h in targets],
                          measurer=measurer)
        w, message = res.weights, res.message
    v = model.vertices(w)
    return Body(w, v, dict(values), model.attributes_of(w, v, measurer=measurer), message,
                model.faces, resolution)


def edit_body(model: ShapeModel, vertices: np.ndarray, changes: dict[str, float],
              hold: list[str] | tuple[str, ...] = (), exact: bool = False,
              resolution: str = "base") -> Body:
    """Edit an individual's attributes, keeping what the model cannot represent.

    The body is projected into the model (its weights ``w``), edited there
    (``w' = w + M (a' - a)``), and the *change* of the model body is added to
    the original mesh, so a fitted scan keeps its own details.  With
    ``exact``, the changed measurements of the resulting mesh are made the
    requested ones and the held ones keep their current values exactly; the
    plausibility wall is centred on the individual, so it limits how far the
    change goes, never what is held. ``resolution`` is the mesh measured and
    given (a fine file's individual is measured, held and met on its fine mesh).
    """
    measurer = _measurer(model, resolution)
    v0 = model.template.check_body(vertices, "individual")
    w = model.project(v0)
    model_body = model.vertices(w)
    offset = v0 - model_body
    current = model.attributes_of(w, v0, measurer=measurer)
    w2 = model.edit(w, changes, current, hold=hold)
    message = ""
    if exact:
        held = {n: current[n] for n in hold if n not in changes}
        targets = _measurable(model, {**held, **changes})
        res = solve_exact(model, targets, w2, offset=offset,
                          hold=[n for n in held if n in targets], origin=w, measurer=measurer)
        w2, message = res.weights, res.message
    v = model.vertices(w2) + offset
    return Body(w2, v, dict(changes), model.attributes_of(w2, v, measurer=measurer), message,
                model.faces, resolution)


def fine_twin(model: ShapeModel, weights: np.ndarray, offset: np.ndarray | None,
              names, reference: np.ndarray | None = None) -> np.ndarray:
    """Base vertices (V, 3) whose fine mesh measures ``names`` as the base body does.

    Loop subdivision shrinks a body a little (175.0 cm and 80.0 kg become
    174.9 cm and 79.4 kg): the window exports at fine resolution the body
    whose subdivision meets, exactly, what the shown body measures on the
    attributes the user set or held, the rest following as in any exact edit.
    """
    base = model.vertices(weights) + (0.0 if offset is None else offset)
    names = [n for n in names if model.attribute(n).measured]
    if not names:
        return base
    targets = dict(zip(names, model.measurer.evaluate(base, jacobian=False, names=names)[0]))
    res = solve_exact(model, targets, weights, offset=offset, hold=names, origin=weights,
                      reference=reference, measurer=fine_measurer(model.measurer))
    return model.vertices(res.weights) + (0.0 if offset is None else offset)


class BatchRequests:
    """The rows of a batch CSV, checked in full up front and then read one at a time.

    Iterating yields ``(id, values)`` (values in SI units), parsing the
    file again row by row (:func:`bodyshape_app.core.readers.iter_csv`), so a
    batch of any length holds one row at a time (plus its text, capped by
    :data:`bodyshape_app.core.readers.CSV_LIMIT`, and the set of ids, to refuse
    duplicates). Made by :func:`read_requests`.
    """

    def __init__(self, path: Path, model: ShapeModel, units: str):
        self.path, self._model, self._units = path, model, units
        n = 0
        for _ in self._rows():
            n += 1
        if not n:
            raise BodyShapeError(f"{path}: no rows")
        self._n = n

    def __len__(self) -> int:
        return self._n

    def __iter__(self):
        return self._rows()

    def _rows(self):
        path, model = self.path, self._model
        rows = iter_csv(read_text(path, CSV_LIMIT, "batch CSV"), path, "batch CSV")
        _, cols = next(rows)
        unknown = [c for c in cols if c != "id" and c not in model.attribute_names]
        if unknown:
            # A planted header may hold thousands of names, each megabytes long.
            raise BodyShapeError(f"{path}: unknown column(s) "
                                 f"{some_names(map(short_repr, unknown), 5)}; the model's "
                                 f"attributes are {some_names(model.attribute_names, hint=LISTED_BY_INFO)}")
        seen = set()
        for n, (line, cells) in enumerate(rows, start=1):
            row = dict(zip(cols, cells))
            rid = row.get("id") or f"body{n:04d}"
            if not SAFE_ID.fullmatch(rid):
                raise BodyShapeError(f"{path}: line {line}: id {rid[:40]!r} is not a safe file "
                                     "name (letters, digits, '.', '_', '-'; not starting with '.')")
            if rid in seen:
                raise BodyShapeError(f"{path}: line {line}: duplicate id {rid!r}")
            seen.add(rid)
            values = {}
            for c in cols:
                if c != "id" and row[c]:
                    number, unit = parse_typed(row[c], f"{path}: line {line}, column {c}")
                    parse_number(str(number), f"{path}: line {line}, column {c}")
                    values[c] = number if unit is None else (number, unit)
            try:
                values = model.check_values(to_si(model, values, self._units))
            except BodyShapeError as exc:
                raise BodyShapeError(f"{path}: line {line}: {exc}") from None
            yield rid, values


def read_requests(path: str | Path, model: ShapeModel, units: str = "m") -> BatchRequests:
    """Rows of a batch CSV: an optional ``id`` column, a column per attribute.

    Blank cells are "not requested". The whole file is checked here (a bad
    row is refused before anything is made); the returned
    :class:`BatchRequests` then yields ``(id, values)`` one row at a time.
    """
    return BatchRequests(Path(path), model, units)


@dataclass
class BatchResult:
    """What :func:`synthesize_batch` keeps of a batch: counts and warnings, not bodies.

    Attributes
    ----------
    n_bodies : int
    warnings : list of (str, str)
        ``(id, message)`` for each body with a :func:`body_warning`: the
        exact solve could not finish it, or (without ``exact``) it is an
        extrapolation less typical than nearly all people.
    """

    n_bodies: int
    warnings: list


def synthesize_batch(model: ShapeModel, requests, out_dir: str | Path, fmt: str = "ply",
                     resolution: str = "base", others: str = "trend", force: bool = False,
                     exact: bool = False, progress=None, rig: str | None = None,
                     pose=None) -> BatchResult:
    """One body per request into ``out_dir``, plus ``achieved.csv``.

    ``achieved.csv`` has the measured attributes under their names and the
    demographic ones, predicted from the shape, as ``<name>_predicted``.

    Streams: each body is written as soon as it is made and only its
    ``achieved.csv`` row is kept (on disk), so memory stays flat in the
    number of requests. Built in a staging folder and moved into place by
    :func:`bodyshape_app.core.atomic.atomic_dir`: a failure leaves ``out_dir`` as
    it was.

    Parameters
    ----------
    requests : iterable of (str, dict)
        ``(id, values)`` pairs, e.g. :func:`read_requests`; ``len()`` is
        used for progress if it has one.
    rig, pose
        As :meth:`Body.export`, for every body.
    """
    fmt = mesh_format(f"x.{fmt}")
    pose = parse_pose(pose)          # a pose file read once, before any body
    try:
        total = len(requests)
    except TypeError:
        total = None
    warnings = []
    n = 0
    with atomic_dir(out_dir, force=force) as tmp:
        with open(tmp / "achieved.csv", "w", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            # Demographics are predicted from the shape, not achieved: say so.
            w.writerow(["id", *(a if model.attribute(a).measured else f"{a}_predicted"
                                for a in model.attribute_names)])
            for rid, values in requests:
                body = synthesize(model, values, others=others, exact=exact,
                                  resolution=resolution)
                write_mesh(tmp / f"{rid}.{fmt}", body.vertices, model.faces,
                           resolution=resolution, rig=rig, pose=pose)
                w.writerow([rid, *(f"{body.achieved[a]:.6g}" for a in model.attribute_names)])
                note = body_warning(model, body, exact)
                if note:
                    warnings.append((rid, note))
                n += 1
                del body
                # trimesh meshes (the writer's, the girth slices') are reference
                # cycles; left to the full collections they pile up to hundreds
                # of MB over a batch. A young-generation pass per body (~0.1 ms)
                # frees them while they are young.
                gc.collect(1)
                if progress:
                    progress(n, total)
    return BatchResult(n, warnings)
