"""The bundled models rebuilt: ``bodyshape-build default-models`` (male, female and combined)."""

from __future__ import annotations

import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Callable

from bodyshape_app.core.atomic import check_writable
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.population.statistics import load_population
from model_builder.build import build_model, write_model
from model_builder.corpus import DEFAULT_N, generate_corpus, load_corpus
from model_builder.corpus.work import WorkFolder, work_folder_for

log = logging.getLogger(__name__)

#: The bundled models, in the order they are built ...
SEXES = ("male", "female", "all")
#: ... and the order they are looked for and checked writable in (the
#: combined one, the app's default, first).
CHECKED = ("all", "male", "female")


def build_default_models(out: str | Path, force: bool = False, corpus: str | Path | None = None,
                         n_male: int = DEFAULT_N, n_female: int = DEFAULT_N, seed: int = 0,
                         jobs: int | None = None, twins: str | Path | None = None,
                         work: str | Path | None = None, n_components: int | None = None,
                         progress: Callable[[str], Callable[[int, int], None]] | None = None
                         ) -> list[Path]:
    """``male.npz``, ``female.npz`` and ``all.npz`` in ``out``, from the default corpus.

    Without ``corpus``, the corpus of measurement twins is generated first
    (into a temporary folder; its work folder, ``work`` or beside ``out``,
    outlives it, so an interrupted run, started again, keeps the bodies
    already solved, and is removed once the models are written).

    Parameters
    ----------
    out : path-like
        The folder (in a checkout, ``assets/models``: the app's own models).
    force : bool
        Replace models already there.
    progress : callable, optional
        ``progress(label)`` -> a ``(done, total)`` callback for that stage.

    Returns
    -------
    list of Path
        The model files written.

    Raises
    ------
    BodyShapeError
        Models already there without ``force``; an unwritable ``out``
        (both before any work).
    """
    out = Path(out)
    existing = [f"{sex}.npz" for sex in CHECKED if os.path.lexists(out / f"{sex}.npz")]
    if existing and not force:
        raise BodyShapeError(f"{out} already holds {', '.join(existing)}; pass --force to "
                             "replace them, or choose another -o")
    for sex in CHECKED:
        check_writable(out / f"{sex}.npz")   # before minutes of corpus and PCA
    bar = progress or (lambda label: None)
    t0 = time.monotonic()
    work = Path(work) if work else work_folder_for(out)
    written = []
    with tempfile.TemporaryDirectory(prefix="bodyshape-corpus-") as tmp:
        folder = corpus
        if folder is None:
            folder = Path(tmp) / "corpus"
            generate_corpus(folder, n_male=n_male, n_female=n_female, seed=seed, jobs=jobs,
                            twins_path=twins, work=work, keep_work=True,
                            progress=bar("corpus"))
        bodies = load_corpus(folder, progress=bar("reading corpus"))
        t1 = time.monotonic()
        population = load_population()
        for sex in SEXES:
            built = build_model(bodies, sex=sex, n_components=n_components,
                                population=population if sex != "all" else None)
            written.append(write_model(out / f"{sex}.npz", built))
            log.info("wrote %s (%d subjects, %d components)", out / f"{sex}.npz",
                     built.metadata["n_subjects"], built.n_components)
    if corpus is None:
        WorkFolder(work, 0).remove()
    log.info("models built in %.1f s (%.1f s in all, corpus included)",
             time.monotonic() - t1, time.monotonic() - t0)
    return written
