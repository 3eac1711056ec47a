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


def default_attributes(sex: str) -> list[str]:
    """The measurements and age, plus ``sex`` for the combined model."""
    return list(MEASUREMENT_NAMES) + ["age"] + (["sex"] if sex == "all" else [])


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
        (``age``); default: the measurements and age (plus ``sex`` for ``all``).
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
    names = attributes or default_attributes(sex)
    if len(set(names)) != len(names):
        raise BodyShapeError("an attribute is listed twice")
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
