"""Raw scans -> a corpus of fitted bodies -> a shape model.

``bodyshape-build model --from-scans SCAN_DIR -o MODEL.npz`` fits every scan
in ``SCAN_DIR`` (``<name>.ply``, with ``<name>_markers.csv`` or a CAESAR-style
``<name>.lnd`` beside it or,
without, oriented from its points: :mod:`bodyshape_app.fitting.orient`) on a
dask.distributed cluster (a local cluster of worker processes, or an existing
one given by its scheduler address), writes each fitted body into a work
folder as it arrives, skips and reports scans that fail, and on a rerun fits
only what is not there yet.  The fitted bodies are then measured and written
as a corpus folder (:mod:`model_builder.corpus.schema`) for the ordinary
builder.

Sex and age come from ``SCAN_DIR/subjects.csv`` (``id,sex[,age]``).  It is
checked before any fit starts (:func:`check_subjects`): every subject needs a
sex; an attribute asked for (``--attributes ...,age``) needs a value for
every subject of the model, and the default attributes leave age out, with a
note, when some subject has none.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bodyshape_app import __version__
from bodyshape_app.core.atomic import write_text
from bodyshape_app.core.errors import BodyShapeError, missing_extra
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.io.meshes import read_body, write_mesh
from bodyshape_app.io.output_folder import atomic_dir
from bodyshape_app.core.readers import MiB, read_csv_rows
from bodyshape_app.mesh.template import load_template
from bodyshape_app.core.vocabulary import ESSENTIAL_NAMES
from bodyshape_app.model.model_file import check_model_path
from model_builder.build import BuiltModel, model_from_corpus, select_attributes
from model_builder.corpus.schema import (ATTRIBUTES, FORMAT_VERSION, MANIFEST, CorpusRow,
                                         measurement_record, write_corpus)
from bodyshape_app.fitting import fit_files
from bodyshape_app.fitting.report import write_fit_report

log = logging.getLogger(__name__)

#: subjects.csv: a short row per scanned subject.
SUBJECTS_LIMIT = 64 * MiB

SCAN_SUFFIXES = (".ply", ".obj", ".stl")
_NOT_SCANS = ("_truth", "_fit", "_fitted")


@dataclass
class FolderFit:
    """What :func:`fit_folder` did.

    Attributes
    ----------
    fitted : list of str
        Names with a fitted body in the work folder (new and resumed).
    resumed : list of str
        Names found already fitted.
    failed : dict of str to str
        Name -> why it failed (not in the corpus).
    corpus : Path
        The corpus folder written.
    """

    fitted: list = field(default_factory=list)
    resumed: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)
    corpus: Path | None = None


def find_scans(folder: str | Path) -> list[tuple[str, Path, Path]]:
    """(name, scan, markers) for every scan in ``folder``, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BodyShapeError(f"{folder}: not a folder of scans")
    out = []
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in SCAN_SUFFIXES or p.name.startswith("."):
            continue
        if any(p.stem.endswith(s) for s in _NOT_SCANS):
            continue
        # Its markers: our CSV, else a survey's CAESAR-style landmark file.
        csv, lnd = p.with_name(p.stem + "_markers.csv"), p.with_suffix(".lnd")
        out.append((p.stem, p, lnd if lnd.is_file() and not csv.is_file() else csv))
    if not out:
        raise BodyShapeError(f"{folder}: no scans (.ply/.obj/.stl, with <name>_markers.csv, "
                             "<name>.lnd "
                             "or without)")
    return out


def _fit_task(scan: str, markers: str | None, truth: str | None, prior):
    """Run on a worker: fit one scan; returns (vertices, report) or (None, error text)."""
    try:
        res = fit_files(scan, markers, None, truth=truth, prior=prior)
    except BodyShapeError as exc:
        return None, str(exc)
    return res.vertices, res.report


def read_subjects(folder: Path) -> dict[str, dict]:
    """``subjects.csv`` (id, sex[, age]) of a scan folder, or {}.

    Returns
    -------
    dict
        Id -> the row as ``{column: cell}``.

    Raises
    ------
    BodyShapeError
        A malformed or unreadable file, no ``id`` column, a duplicate id, or
        an age that is not a number of 0-150 years (blank or ``nan``: unknown).
    """
    path = Path(folder) / "subjects.csv"
    if not path.exists():
        return {}
    table = read_csv_rows(path, "subjects.csv", limit=SUBJECTS_LIMIT)
    if "id" not in table.header:
        raise BodyShapeError(f"{path}: needs an 'id' column (and 'sex', optionally 'age')")
    out: dict[str, dict] = {}
    for line, cells in table.rows:
        row = dict(zip(table.header, cells))
        sid = row["id"]
        if not sid:
            raise BodyShapeError(f"{path}: line {line}: empty id")
        if sid in out:
            raise BodyShapeError(f"{path}: line {line}: id {sid!r} is listed twice")
        # A sex other than male/female is left to check_subjects, which names
        # every subject the chosen model lacks one for (scans without a row too).
        age = row.get("age", "").strip()
        if age.lower() not in ("", "nan"):   # blank: unknown (the model may do without)
            try:
                value = float(age)
            except ValueError:
                value = math.nan
            if math.isnan(value):
                raise BodyShapeError(f"{path}: line {line}: age of {sid} is not a number: "
                                     f"{age[:20]!r}")
            if not 0 <= value <= 150:
                raise BodyShapeError(f"{path}: line {line}: age of {sid} ({age[:20]!r}) is "
                                     "not 0-150 years")
        out[sid] = row
    return out


def _to_fit(scans, work: Path) -> list[str]:
    """Names of the scans that will be in the corpus if their fits succeed."""
    return [name for name, _, _ in scans]     # with markers or without


def _fitted(work: Path, name: str) -> bool:
    return (work / f"{name}.ply").is_file() and (work / f"{name}.json").is_file()


def _check_sex(names: list[str], subjects: dict, scan_dir: Path) -> None:
    unknown = [n for n in names
               if (subjects.get(n, {}).get("sex") or "").strip().lower() not in ("male", "female")]
    if unknown:
        raise BodyShapeError(
            f"{len(unknown)} subject(s) have no sex (male or female) in "
            f"{scan_dir / 'subjects.csv'} ({', '.join(unknown[:5])}"
            f"{', ...' if len(unknown) > 5 else ''}): the model builder needs one; give it "
            "with columns id,sex[,age]")


def _ages(names: list[str], subjects: dict, path: Path) -> np.ndarray:
    """(n,) float ages, NaN where blank or absent."""
    out = np.full(len(names), np.nan)
    for i, name in enumerate(names):
        text = (subjects.get(name, {}).get("age") or "").strip()
        if text.lower() in ("", "nan"):
            continue
        try:
            out[i] = float(text)
        except ValueError:
            raise BodyShapeError(f"{path}: age of {name} is not a number: {text!r}") from None
        if not np.isfinite(out[i]):
            raise BodyShapeError(f"{path}: age of {name} is not a number: {text!r}")
    return out


def check_subjects(scan_dir: str | Path, work: str | Path | None = None, sex: str = "all",
                   attributes: list[str] | None = None) -> tuple[list[str], list[str]]:
    """Check ``subjects.csv`` against a model's needs before any scan is fitted.

    Parameters
    ----------
    scan_dir, work : see :func:`fit_folder`
    sex : {"male", "female", "all"}
        The model to build.
    attributes : list of str, optional
        Regression attributes asked for; default: the measurements and age
        (plus sex for ``all``), without age when some subject has none.

    Returns
    -------
    attributes : list of str
        The attributes to build with.
    notes : list of str
        One line per default attribute left out.

    Raises
    ------
    BodyShapeError
        A subject without a sex, fewer than 3 subjects of the model's sex, an
        attribute that is neither a measurement nor sex nor age, or one asked
        for that some subject lacks: the message names them.
    """
    scan_dir = Path(scan_dir)
    work = Path(work) if work else scan_dir / "fits"
    names = _to_fit(find_scans(scan_dir), work)
    subjects = read_subjects(scan_dir)
    _check_sex(names, subjects, scan_dir)
    if sex not in ("male", "female", "all"):
        raise BodyShapeError(f"--sex must be male, female or all, not {sex!r}")
    known = {"sex", "age", *ESSENTIAL_NAMES}
    unknown = [a for a in (attributes or []) if a not in known]
    if unknown:
        raise BodyShapeError(
            f"attribute(s) {', '.join(map(repr, unknown))}: a corpus fitted from scans has "
            "the measurements, sex and age (from subjects.csv), no other columns")
    sexes = np.array([subjects[n]["sex"].strip().lower() for n in names])
    rows = np.flatnonzero(sexes == sex) if sex != "all" else np.arange(len(names))
    if len(rows) < 3:
        raise BodyShapeError(f"{scan_dir} has {len(rows)} {'' if sex == 'all' else sex + ' '}"
                             "subject(s) to fit; a model needs >= 3")
    path = scan_dir / "subjects.csv"
    table = {"id": np.array(names), "sex": sexes, "age": _ages(names, subjects, path)}
    return select_attributes(table, sex, attributes or None, rows=rows,
                             pending=ESSENTIAL_NAMES, source=path.name)


def write_fitted_corpus(work: Path, names: list[str], subjects: dict, out: Path,
                        scan_dir: Path | None = None, failed: dict | None = None) -> Path:
    """Measure the fitted bodies of ``work`` and write them as the corpus folder ``out``.

    The corpus has the one schema (:mod:`model_builder.corpus.schema`): the
    requested values are blank, as is the age of a subject without one;
    ``corpus.json`` names the scans, the fits and the scans left out.  An
    earlier corpus in ``out`` is replaced once the new one is complete.

    Parameters
    ----------
    work : Path
        The work folder holding ``<name>.ply`` per fitted body.
    names : list of str
        The subjects, in corpus order.
    subjects : dict
        :func:`read_subjects`' rows: sex and age.
    out : Path
    scan_dir : Path, optional
    failed : dict of str to str, optional
        Scans left out, and why.
    """
    ages = _ages(names, subjects, (scan_dir or work) / "subjects.csv")
    rows = [CorpusRow(name, (subjects.get(name, {}).get("sex") or "unknown").strip().lower(),
                      float(age), measure(read_body(work / f"{name}.ply"),
                                          names=ESSENTIAL_NAMES))
            for name, age in zip(names, ages)]
    manifest = {"format_version": FORMAT_VERSION,
                "generator": f"bodyshape-build model --from-scans {__version__}",
                "scans": str(scan_dir) if scan_dir else None, "fits": str(work),
                "subjects": list(names), "failed": dict(failed or {}),
                **measurement_record()}
    # An earlier corpus here holds these files only (fitted bodies come and go).
    known = [ATTRIBUTES, MANIFEST, *(p.name for p in work.glob("*.ply"))]
    with atomic_dir(out, force=True, known=known) as tmp:
        for name in names:
            shutil.copyfile(work / f"{name}.ply", tmp / f"{name}.ply")
        write_corpus(tmp, rows, manifest, age_format=".6g")   # ages as subjects.csv gives them
    return out


def fit_folder(scan_dir: str | Path, work: str | Path | None = None,
               scheduler: str | None = None, workers: int | None = None,
               prior="default", progress=None) -> FolderFit:
    """Fit every scan of a folder on dask.distributed, resuming, then write the corpus.

    Parameters
    ----------
    scan_dir : path-like
    work : path-like, optional
        Work folder for fitted bodies and reports (default ``SCAN_DIR/fits``);
        a rerun fits only the scans without a result there.
    scheduler : str, optional
        Address of an existing dask scheduler (``tcp://host:8786``); a local
        cluster of ``workers`` processes otherwise.
    prior : see :func:`bodyshape_app.fitting.fit_scan`
    progress : callable(done, total), optional

    Returns
    -------
    FolderFit

    Raises
    ------
    BodyShapeError
        Before any fit: no scans, or a subject without a sex in
        ``subjects.csv``; after the fits: none could be fitted.
    """
    scan_dir = Path(scan_dir)
    work = Path(work) if work else scan_dir / "fits"
    scans = find_scans(scan_dir)
    # The corpus needs a sex for every subject: say so before hours of fits.
    subjects = read_subjects(scan_dir)
    _check_sex(_to_fit(scans, work), subjects, scan_dir)
    work.mkdir(parents=True, exist_ok=True)
    result = FolderFit()
    todo = []
    for name, scan, markers in scans:
        if _fitted(work, name):
            result.resumed.append(name)
        else:
            # A scan without its markers file is fitted without markers.
            truth = scan.with_name(name + "_truth.ply")
            todo.append((name, str(scan), str(markers) if markers.is_file() else None,
                         str(truth) if truth.is_file() else None))
    if result.resumed:
        log.info("resuming: %d of %d scans already fitted in %s", len(result.resumed),
                 len(scans), work)
    faces = load_template().faces
    done = 0
    if progress:
        progress(0, max(len(todo), 1))
    if todo:
        # dask is imported only when there is something to fit: it is slow to
        # import, and a rerun with every scan fitted needs no cluster.
        try:
            from dask.distributed import Client, LocalCluster, as_completed
        except ModuleNotFoundError as exc:
            raise missing_extra(exc, "builder", "fitting scans") from None

        cluster = None
        if scheduler:
            client = Client(scheduler)
        else:
            n = workers or max(1, min(len(todo), os.cpu_count() or 1))
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        try:
            futures = {client.submit(_fit_task, s, m, t, prior, pure=False): name
                       for name, s, m, t in todo}
            for fut in as_completed(futures):
                name = futures[fut]
                try:
                    verts, rep = fut.result()
                except Exception as exc:      # a worker crashed: report, go on
                    verts, rep = None, f"{type(exc).__name__}: {exc}"
                if verts is None:
                    result.failed[name] = rep
                    write_text(work / f"{name}.failed.txt", rep + "\n")
                    log.warning("%s: failed: %s", name, rep)
                else:
                    write_mesh(work / f"{name}.ply", verts, faces, dtype=np.float64)
                    write_fit_report(work / f"{name}.json", rep)
                    (work / f"{name}.failed.txt").unlink(missing_ok=True)
                    result.fitted.append(name)
                done += 1
                if progress:
                    progress(done, len(todo))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    result.fitted = sorted(set(result.fitted) | set(result.resumed))
    if result.failed:
        log.warning("%d scan(s) failed and are left out: %s", len(result.failed),
                    ", ".join(sorted(result.failed)))
    if len(result.fitted) == 0:
        raise BodyShapeError(f"{scan_dir}: no scan could be fitted")
    result.corpus = write_fitted_corpus(work, result.fitted, subjects, work / "corpus",
                                        scan_dir=scan_dir, failed=result.failed)
    write_text(work / "summary.json", json.dumps(
        {"fitted": result.fitted, "resumed": result.resumed, "failed": result.failed},
        indent=1) + "\n")
    return result


def model_from_scans(scan_dir: str | Path, output: str | Path, sex: str = "all",
                     attributes: list[str] | None = None, work: str | Path | None = None,
                     scheduler: str | None = None, workers: int | None = None,
                     n_components: int | None = None, variance: float | None = None,
                     progress=None) -> tuple[FolderFit, "BuiltModel"]:
    """``bodyshape-build model --from-scans SCAN_DIR -o OUT``: scans to a model file.

    Checks ``output`` and ``subjects.csv`` against the model asked for (its
    notes logged) before hours of fits, fits every scan (:func:`fit_folder`,
    resuming), then builds the model from the fitted corpus.

    Parameters
    ----------
    progress : callable, optional
        ``progress(label)`` -> a ``(done, total)`` callback for that stage.

    Returns
    -------
    (FolderFit, BuiltModel)
    """
    check_model_path(output)   # before any scan is fitted
    bar = progress or (lambda label: None)
    attributes, notes = check_subjects(scan_dir, work=work, sex=sex, attributes=attributes)
    for note in notes:
        log.warning("%s", note)
    res = fit_folder(scan_dir, work=work, scheduler=scheduler, workers=workers,
                     progress=bar("fitting scans"))
    log.info("%d scans fitted (%d resumed), %d failed%s; corpus in %s", len(res.fitted),
             len(res.resumed), len(res.failed),
             (": " + ", ".join(sorted(res.failed))) if res.failed else "", res.corpus)
    built = model_from_corpus(res.corpus, output, sex=sex, n_components=n_components,
                              variance=variance, attributes=attributes,
                              progress=bar("reading corpus"))
    return res, built
