"""Headless synthesis and editing: what ``bodyshape synth`` and ``edit`` do.

Qt-free; the app's window calls the same functions.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_dir
from .errors import BodyShapeError
from .model import ShapeModel
from .readers import SAFE_ID, parse_number, read_csv_rows
from .units import LENGTH_UNITS, values_to_si  # noqa: F401 (LENGTH_UNITS: old name)


def to_si(model: ShapeModel, values: dict[str, float], units: str = "m") -> dict[str, float]:
    """Convert lengths given in ``units`` to metres (masses stay kilograms),
    refusing unit slips (:func:`bodyshape_app.units.values_to_si`)."""
    return values_to_si(model, values, units)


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
    values are the requested ones (:func:`bodyshape_app.solve.solve_exact`),
    within the population's range: a request beyond it stops short.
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
    ``exact``, the changed measurements of the resulting mesh are made the
    requested ones and the held ones keep their current values exactly; the
    plausibility wall is centred on the individual, so it limits how far the
    change goes, never what is held.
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

        held = {n: current[n] for n in hold if n not in changes}
        targets = _measurable(model, {**held, **changes})
        res = solve_exact(model, targets, w2, offset=offset,
                          hold=[n for n in held if n in targets], origin=w)
        w2, message = res.weights, res.message
    v = model.vertices(w2) + offset
    return Body(w2, v, dict(changes), model.attributes_of(w2, v), message)


def read_requests(path: str | Path, model: ShapeModel, units: str = "m"
                  ) -> list[tuple[str, dict[str, float]]]:
    """Rows of a batch CSV: an optional ``id`` column, a column per attribute.

    Blank cells are "not requested".  Returns ``[(id, values), ...]``.
    """
    path = Path(path)
    table = read_csv_rows(path, "batch CSV")
    cols = table.header
    unknown = [c for c in cols if c != "id" and c not in model.attribute_names]
    if unknown:
        raise BodyShapeError(f"{path}: unknown column(s) {', '.join(unknown)}; the model's "
                             f"attributes are {', '.join(model.attribute_names)}")
    rows = []
    seen = set()
    for n, (line, cells) in enumerate(table.rows, start=1):
        row = dict(zip(cols, cells))
        rid = row.get("id") or f"body{n:04d}"
        if not SAFE_ID.fullmatch(rid):
            raise BodyShapeError(f"{path}: line {line}: id {rid[:40]!r} is not a safe file name "
                                 "(letters, digits, '.', '_', '-'; not starting with '.')")
        if rid in seen:
            raise BodyShapeError(f"{path}: line {line}: duplicate id {rid!r}")
        seen.add(rid)
        values = {c: parse_number(row[c], f"{path}: line {line}, column {c}")
                  for c in cols if c != "id" and row[c]}
        try:
            values = model.check_values(to_si(model, values, units))
        except BodyShapeError as exc:
            raise BodyShapeError(f"{path}: line {line}: {exc}") from None
        rows.append((rid, values))
    if not rows:
        raise BodyShapeError(f"{path}: no rows")
    return rows


def synthesize_batch(model: ShapeModel, requests, out_dir: str | Path, fmt: str = "ply",
                     resolution: str = "base", others: str = "trend", force: bool = False,
                     exact: bool = False, progress=None) -> list[Body]:
    """One body per request into ``out_dir``, plus ``achieved.csv``.

    ``achieved.csv`` has the measured attributes under their names and the
    demographic ones, predicted from the shape, as ``<name>_predicted``.

    Built in a temporary folder and renamed into place: a failure leaves
    ``out_dir`` as it was.
    """
    from .meshes import mesh_format, write_mesh

    fmt = mesh_format(f"x.{fmt}")
    bodies = []
    with atomic_dir(out_dir, force=force) as tmp:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        # Demographics are predicted from the shape, not achieved: say so.
        w.writerow(["id", *(n if model.attribute(n).measured else f"{n}_predicted"
                            for n in model.attribute_names)])
        for i, (rid, values) in enumerate(requests):
            body = synthesize(model, values, others=others, exact=exact)
            write_mesh(tmp / f"{rid}.{fmt}", body.vertices, model.faces, resolution=resolution)
            w.writerow([rid, *(f"{body.achieved[n]:.6g}" for n in model.attribute_names)])
            bodies.append(body)
            if progress:
                progress(i + 1, len(requests))
        (tmp / "achieved.csv").write_text(buf.getvalue(), encoding="utf-8")
    return bodies
