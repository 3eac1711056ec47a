"""Headless synthesis and editing: what ``bodyshape synth`` and ``edit`` do.

Qt-free; the app's window calls the same functions.
"""

from __future__ import annotations

import csv
import gc
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_dir
from .errors import BodyShapeError
from .model import ShapeModel

#: Length units accepted on the command line and in CSVs -> factor to metres.
LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def to_si(model: ShapeModel, values: dict[str, float], units: str = "m") -> dict[str, float]:
    """Convert lengths given in ``units`` to metres (masses stay kilograms)."""
    if units not in LENGTH_UNITS:
        raise BodyShapeError(f"unknown unit {units!r}; use one of {', '.join(LENGTH_UNITS)}")
    f = LENGTH_UNITS[units]
    return {k: v * f if model.attribute(k).unit == "m" else v for k, v in values.items()}


def parse_assignments(items: list[str] | None) -> dict[str, float]:
    """``["stature=1.80", "weight=75"]`` -> ``{"stature": 1.8, "weight": 75.0}``."""
    out: dict[str, float] = {}
    for item in items or []:
        if "=" not in item:
            raise BodyShapeError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = (s.strip() for s in item.split("=", 1))
        try:
            out[name] = float(value)
        except ValueError:
            raise BodyShapeError(f"--set {name}: not a number: {value!r}") from None
    return out


@dataclass
class Body:
    """A synthesized or edited body.

    Attributes
    ----------
    weights : (k,) float64
    vertices : (V, 3) float64
    requested : dict
        What was asked (SI units).
    achieved : dict
        Every attribute of the result, measured on its mesh where measurable.
    """

    weights: np.ndarray
    vertices: np.ndarray
    requested: dict
    achieved: dict
    message: str = ""


def _measurable(model: ShapeModel, values: dict) -> dict:
    return {k: v for k, v in values.items() if model.attribute(k).measured}


def synthesize(model: ShapeModel, values: dict[str, float], others: str = "trend",
               exact: bool = False) -> Body:
    """The body with the given attribute values (SI units).

    With ``exact``, the regression's body is refined until its measured
    values are the requested ones (:func:`bodyshape_app.solve.solve_exact`).
    """
    w = model.predict_weights(values, others=others)
    message = ""
    if exact:
        from .solve import solve_exact

        res = solve_exact(model, _measurable(model, values), w)
        w, message = res.weights, res.message
    v = model.vertices(w)
    return Body(w, v, dict(values), model.attributes_of(w, v), message)


def edit_body(model: ShapeModel, vertices: np.ndarray, changes: dict[str, float],
              hold: list[str] | tuple[str, ...] = (), exact: bool = False) -> Body:
    """Edit an individual's attributes, keeping what the model cannot represent.

    The body is projected into the model (its weights ``w``), edited there
    (``w' = w + M (a' - a)``), and the *change* of the model body is added to
    the original mesh, so a fitted scan keeps its own details.  With
    ``exact``, the changed and held measurements of the resulting mesh are
    then made exactly the requested and current ones.
    """
    v0 = model.template.check_vertices(vertices, "individual")
    w = model.project(v0)
    model_body = model.vertices(w)
    offset = v0 - model_body
    current = model.attributes_of(w, v0)
    w2 = model.edit(w, changes, current, hold=hold)
    message = ""
    if exact:
        from .solve import solve_exact

        targets = {n: current[n] for n in hold if n not in changes}
        targets.update(changes)
        res = solve_exact(model, _measurable(model, targets), w2, offset=offset)
        w2, message = res.weights, res.message
    v = model.vertices(w2) + offset
    return Body(w2, v, dict(changes), model.attributes_of(w2, v), message)


class BatchRequests:
    """The rows of a batch CSV, checked in full up front and then read one at a time.

    Iterating yields ``(id, values)`` (values in SI units) and reads the
    file again row by row, so a batch of any length costs the memory of one
    row (plus the set of ids, to refuse duplicates). Made by
    :func:`read_requests`.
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
        try:
            fh = open(path, encoding="utf-8-sig", newline="")
        except FileNotFoundError:
            raise BodyShapeError(f"{path}: no such file") from None
        except OSError as exc:
            raise BodyShapeError(f"{path}: cannot read ({exc.strerror or exc})") from None
        with fh:
            reader = csv.DictReader(fh)
            try:
                fieldnames = reader.fieldnames
            except (UnicodeDecodeError, csv.Error) as exc:
                raise BodyShapeError(f"{path}: not a CSV file ({exc})") from None
            if not fieldnames:
                raise BodyShapeError(f"{path}: empty CSV (no header row)")
            cols = [c.strip() for c in fieldnames]
            unknown = [c for c in cols if c != "id" and c not in model.attribute_names]
            if unknown:
                raise BodyShapeError(
                    f"{path}: unknown column(s) {', '.join(unknown)}; the model's "
                    f"attributes are {', '.join(model.attribute_names)}")
            seen = set()
            line = 1
            while True:
                try:
                    row = next(reader)
                except StopIteration:
                    return
                except (UnicodeDecodeError, csv.Error) as exc:
                    raise BodyShapeError(f"{path}: line {line + 1}: not CSV ({exc})") from None
                line += 1
                yield self._parse(row, line, cols, seen)

    def _parse(self, row, line, cols, seen):
        path, model = self.path, self._model
        row = {(k or "").strip(): (v if isinstance(v, str) else "").strip()
               for k, v in row.items()}
        rid = row.get("id") or f"body{line - 1:04d}"
        if not rid.replace("-", "").replace("_", "").replace(".", "").isalnum() \
                or rid.startswith("."):
            raise BodyShapeError(f"{path}: line {line}: id {rid!r} is not a safe file name")
        if rid in seen:
            raise BodyShapeError(f"{path}: line {line}: duplicate id {rid!r}")
        seen.add(rid)
        values = {}
        for c in cols:
            if c == "id" or not row.get(c):
                continue
            try:
                values[c] = float(row[c])
            except ValueError:
                raise BodyShapeError(f"{path}: line {line}, column {c}: not a number: "
                                     f"{row[c]!r}") from None
        try:
            values = model.check_values(to_si(model, values, self._units))
        except BodyShapeError as exc:
            raise BodyShapeError(f"{path}: line {line}: {exc}") from None
        return rid, values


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
        ``(id, message)`` for each body the exact solve could not finish.
    """

    n_bodies: int
    warnings: list


def synthesize_batch(model: ShapeModel, requests, out_dir: str | Path, fmt: str = "ply",
                     resolution: str = "base", others: str = "trend", force: bool = False,
                     exact: bool = False, progress=None) -> BatchResult:
    """One body per request into ``out_dir``, plus ``achieved.csv``.

    Streams: each body is written as soon as it is made and only its
    ``achieved.csv`` row is kept (on disk), so memory stays flat in the
    number of requests. Built in a staging folder and moved into place by
    :func:`bodyshape_app.atomic.atomic_dir`: a failure leaves ``out_dir`` as
    it was.

    Parameters
    ----------
    requests : iterable of (str, dict)
        ``(id, values)`` pairs, e.g. :func:`read_requests`; ``len()`` is
        used for progress if it has one.
    """
    from .meshes import mesh_format, write_mesh

    fmt = mesh_format(f"x.{fmt}")
    try:
        total = len(requests)
    except TypeError:
        total = None
    warnings = []
    n = 0
    with atomic_dir(out_dir, force=force) as tmp:
        with open(tmp / "achieved.csv", "w", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["id", *model.attribute_names])
            for rid, values in requests:
                body = synthesize(model, values, others=others, exact=exact)
                write_mesh(tmp / f"{rid}.{fmt}", body.vertices, model.faces,
                           resolution=resolution)
                w.writerow([rid, *(f"{body.achieved[n_]:.6g}" for n_ in model.attribute_names)])
                if body.message:
                    warnings.append((rid, body.message))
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
