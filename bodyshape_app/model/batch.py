"""Batches: a CSV of requests read a row at a time, one body per row written into an output folder."""

from __future__ import annotations

import csv
import gc
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import LISTED_BY_INFO, BodyShapeError, short_repr, some_names
from ..core.readers import CSV_LIMIT, SAFE_ID, iter_csv, parse_number, read_text
from ..core.units import parse_typed
from ..io.meshes import mesh_format, write_mesh
from ..io.output_folder import atomic_dir
from ..rig.poses import parse_pose
from .shape_model import ShapeModel
from .synthesis import body_warning, synthesize, to_si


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
