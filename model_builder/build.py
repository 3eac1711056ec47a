"""Corpus -> shape model file: PCA of the bodies, their attributes for regression."""

from __future__ import annotations

import datetime as _dt
import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bodyshape_app import __version__
from bodyshape_app.errors import BodyShapeError
from bodyshape_app.meshes import read_mesh
from bodyshape_app.model_file import save_model
from bodyshape_app.readers import MiB, read_bytes_capped
from bodyshape_app.template import Template, load_template
from bodyshape_app.vocabulary import BY_NAME, MEASUREMENT_NAMES
from model_builder.corpus_report import ATTRIBUTES_LIMIT, read_attributes
from model_builder.pca import PCA

log = logging.getLogger(__name__)

PERCENTILES = ("1", "5", "10", "25", "50", "75", "90", "95", "99")
DEFAULT_COMPONENTS = 40

#: A body mesh in template topology is ~1 MB as binary PLY; ASCII at fine
#: resolution a few tens of MB.
MESH_LIMIT = 512 * MiB

# Non-measurement attributes a model can regress on, with their description.
DEMOGRAPHIC = {
    "sex": ("1", "Sex: 0 female, 1 male (the combined model's attribute)."),
    "age": ("year", "Age in years."),
}


@dataclass
class Corpus:
    """Bodies in correspondence and their attribute table.

    Attributes
    ----------
    ids : (n,) str
    sex : (n,) str
    vertices : (n, V, 3) float64
    table : dict of str to (n,) array
        Every column of ``attributes.csv``.
    sha256 : str
        Hash of ``attributes.csv`` and every mesh, in id order.
    template : Template
    """

    ids: np.ndarray
    sex: np.ndarray
    vertices: np.ndarray
    table: dict
    sha256: str
    template: Template
    path: Path


def load_corpus(folder: str | Path, template: Template | None = None,
                progress=None) -> Corpus:
    """Read a corpus folder: ``attributes.csv`` plus ``<id>.ply`` per subject."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BodyShapeError(f"{folder}: not a corpus folder")
    table = read_attributes(folder)
    template = template or load_template()
    # read_attributes has checked the ids: distinct, and safe file names (no
    # separators, no leading dot), so every <id>.ply is inside the folder.
    ids = table["id"]
    h = hashlib.sha256(read_bytes_capped(folder / "attributes.csv", ATTRIBUTES_LIMIT,
                                         "corpus attributes.csv"))
    verts = np.empty((len(ids), template.n_vertices, 3))
    for i, sid in enumerate(ids):
        path = folder / f"{sid}.ply"
        v, f = read_mesh(path)
        template.check_vertices(v, str(path))
        verts[i] = v
        h.update(read_bytes_capped(path, MESH_LIMIT, "corpus mesh"))
        if progress:
            progress(i + 1, len(ids))
    sex = np.asarray(table["sex"]).astype(str)
    unknown = sorted(set(sex) - {"male", "female"})
    if unknown:
        raise BodyShapeError(f"{folder}/attributes.csv: unknown sex value(s) {unknown}")
    return Corpus(np.asarray(ids).astype(str), sex, verts, table, h.hexdigest(), template, folder)


# Default attributes a corpus may lack for some subjects (age, from a scan
# folder's subjects.csv): the default model is then built without them.
OPTIONAL_DEFAULTS = ("age",)


def default_attributes(sex: str) -> list[str]:
    """The measurements and age, plus ``sex`` for the combined model."""
    return list(MEASUREMENT_NAMES) + ["age"] + (["sex"] if sex == "all" else [])


def _some(ids) -> str:
    ids = list(ids)
    return ", ".join(ids[:5]) + (", ..." if len(ids) > 5 else "")


def _lacking(table: dict, name: str, rows: np.ndarray) -> list[str]:
    """Ids of the rows whose ``name`` is absent, blank, not a number, NaN or infinite."""
    ids = np.asarray(table["id"]).astype(str)[rows]
    if name not in table:
        return list(ids)
    col = np.asarray(table[name])[rows]
    if col.dtype.kind not in "fiu":
        # read_attributes leaves a column as text when any value is not a
        # number: find which.
        def number(x):
            try:
                return float(x)
            except ValueError:
                return np.nan
        col = np.array([number(x) for x in col], dtype=float)
    return list(ids[~np.isfinite(col.astype(float))])


def select_attributes(table: dict, sex: str = "all", requested: list[str] | None = None,
                      rows: np.ndarray | None = None, pending=(),
                      source: str = "attributes.csv") -> tuple[list[str], list[str]]:
    """The regression attributes of a model, checked against the subjects it uses.

    An attribute asked for must have a value for every subject; a default
    one that some subject lacks (age) is left out, and a note says so.

    Parameters
    ----------
    table : dict of str to (n,) array
        Corpus columns (``attributes.csv``), ``id`` among them.
    sex : {"male", "female", "all"}
        The model's sex: picks the default attributes.
    requested : list of str, optional
        Attributes asked for (``--attributes``); default: :func:`default_attributes`.
    rows : (m,) int, optional
        The model's subjects (default all).
    pending : iterable of str
        Columns not measured yet (the measurements of scans still to be
        fitted): known, and not checked.
    source : str
        Where the values come from, for the messages.

    Returns
    -------
    names : list of str
    notes : list of str
        One line per default attribute left out.

    Raises
    ------
    BodyShapeError
        An attribute listed twice, unknown, not numeric, or without a value
        for some subject.
    """
    rows = np.arange(len(table["id"])) if rows is None else np.asarray(rows)
    pending = set(pending)
    explicit = requested is not None
    names = list(requested) if explicit else default_attributes(sex)
    if len(set(names)) != len(names):
        raise BodyShapeError("an attribute is listed twice")
    chosen, notes = [], []
    for name in names:
        if name == "sex" or name in pending:
            chosen.append(name)
            continue
        if name not in table and (explicit or name not in OPTIONAL_DEFAULTS):
            raise BodyShapeError(f"attribute {name!r} is not a column of {source}")
        lacking = _lacking(table, name, rows)
        if not lacking:
            chosen.append(name)
        elif not explicit and name in OPTIONAL_DEFAULTS:
            notes.append(f"no {name} for {len(lacking)} of {len(rows)} subjects in {source} "
                         f"({_some(lacking)}): building without {name}")
        elif name in table and len(lacking) == len(rows) and np.asarray(
                table[name]).dtype.kind not in "fiu":
            raise BodyShapeError(f"attribute {name!r} is not numeric")
        else:
            raise BodyShapeError(
                f"attribute {name!r} has no value for {len(lacking)} of {len(rows)} subjects "
                f"in {source} ({_some(lacking)}): give it for every subject, or leave it out "
                "of the attributes")
    return chosen, notes


def attribute_matrix(corpus: Corpus, names: list[str], rows: np.ndarray) -> np.ndarray:
    """(n, p) attribute values of the selected subjects."""
    cols = []
    for name in names:
        if name == "sex":
            cols.append((corpus.sex[rows] == "male").astype(float))
            continue
        if name not in corpus.table:
            raise BodyShapeError(f"attribute {name!r} is not a column of the corpus's "
                                 "attributes.csv")
        col = corpus.table[name]
        if col.dtype.kind not in "fiu":
            raise BodyShapeError(f"attribute {name!r} is not numeric")
        cols.append(col[rows].astype(float))
    return np.column_stack(cols)


def _attribute_meta(name: str, values: np.ndarray, sex: str, population) -> dict:
    if name in BY_NAME:
        info = BY_NAME[name]
        unit, kind, definition = info.unit, info.kind, info.definition
    else:
        unit, definition = DEMOGRAPHIC.get(name, ("", f"Corpus column {name}."))
        kind = "demographic"
    pct = {q: float(np.percentile(values, float(q))) for q in PERCENTILES}
    source = "corpus"
    if population is not None and sex in ("male", "female") and name in population.variables:
        pct = {q: float(population.percentile(sex, int(q))[population.index(name)])
               for q in PERCENTILES}
        source = "population"
    return {"name": name, "unit": unit, "kind": kind, "definition": definition,
            "mean": float(values.mean()), "std": float(values.std(ddof=1)),
            "min": float(values.min()), "max": float(values.max()),
            "percentiles": pct, "percentiles_source": source}


def _build_date() -> str:
    # SOURCE_DATE_EPOCH makes a rebuild byte-identical (reproducible builds).
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    when = (_dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc) if epoch
            else _dt.datetime.now(_dt.timezone.utc))
    return when.strftime("%Y-%m-%dT%H:%M:%SZ")


def build_model(corpus: Corpus, sex: str = "all", n_components: int | None = None,
                variance: float | None = None, attributes: list[str] | None = None,
                rows: np.ndarray | None = None, population=None, name: str | None = None
                ) -> dict:
    """PCA + attribute table of a corpus's subjects, ready for :func:`save_model`.

    Parameters
    ----------
    corpus : Corpus
    sex : {"male", "female", "all"}
    n_components, variance : optional
        How many components to keep (default 40, as in the paper).
    attributes : list of str, optional
        Regression attributes: measurement names or numeric corpus columns
        (``age``), each with a value for every subject; default: the
        measurements and age (plus ``sex`` for ``all``), without age (and a
        logged note) when some subject has none.  See :func:`select_attributes`.
    rows : (m,) int, optional
        Restrict to these subjects (cross-validation).
    population : Population, optional
        Source of the attributes' percentiles for a per-sex model.

    Returns
    -------
    dict
        Keyword arguments of :func:`bodyshape_app.model.save_model`, plus
        ``pca`` (the fitted PCA).
    """
    if sex not in ("male", "female", "all"):
        raise BodyShapeError(f"sex must be male, female or all, not {sex!r}")
    if n_components is None and variance is None:
        n_components = DEFAULT_COMPONENTS
    sel = np.arange(len(corpus.ids)) if rows is None else np.asarray(rows)
    if sex != "all":
        sel = sel[corpus.sex[sel] == sex]
    if len(sel) < 3:
        raise BodyShapeError(f"the corpus has {len(sel)} {sex} subject(s); a model needs >= 3")
    names, notes = select_attributes(corpus.table, sex, attributes or None, rows=sel,
                                     source=f"{corpus.path.name}/attributes.csv")
    for note in notes:
        log.warning("%s", note)
    A = attribute_matrix(corpus, names, sel)
    X = corpus.vertices[sel].reshape(len(sel), -1)
    pca = PCA(n_components=n_components, variance=variance).fit(X)
    meta = {
        "name": name or sex,
        "sex": sex,
        "attributes": [_attribute_meta(n, A[:, j], sex, population) for j, n in enumerate(names)],
        "landmarks": dict(corpus.template.landmarks),
        "n_subjects": int(len(sel)),
        "n_components": int(pca.components_.shape[0]),
        "explained_variance_ratio": [float(x) for x in pca.all_variance_ratio_],
        "subject_ids": corpus.ids[sel].tolist(),
        "units": "metres, kilograms; +Y up, +Z front, +X the body's left",
        "provenance": {
            "corpus": corpus.path.name,
            "corpus_sha256": corpus.sha256,
            "builder": f"bodyshape-build {__version__}",
            "date": _build_date(),
            "population": getattr(population, "source", None),
        },
    }
    return {"mean": pca.mean_, "components": pca.components_,
            "stdev": np.sqrt(pca.explained_variance_), "faces": corpus.template.faces,
            "train_weights": pca.weights_, "train_attributes": A, "metadata": meta,
            "pca": pca}


def write_model(path: str | Path, built: dict) -> Path:
    """Save the result of :func:`build_model`."""
    args = {k: v for k, v in built.items() if k != "pca"}
    return save_model(path, **args)
