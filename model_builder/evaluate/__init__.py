"""How good is a shape model?  ``bodyshape-build evaluate``: metrics, plots, report.

``bodyshape-build evaluate MODEL CORPUS_DIR -o REPORT_DIR`` measures a model
built by ``bodyshape-build model`` against the corpus it was built from (the
subjects of the model's sex): :mod:`~model_builder.evaluate.metrics` computes
the statistics, :mod:`~model_builder.evaluate.report` renders them as
``report.json`` and ``report.md``, :mod:`~model_builder.evaluate.plots` draws
the PNG plots the Markdown embeds.  With ``--ansur-male`` / ``--ansur-female``
(the corpus is then optional) it also synthesizes the survey's held-out
people and sets the bodies beside a linear regression on the survey
(:mod:`~model_builder.evaluate.fidelity`).

The report folder is written in a temporary folder beside it and renamed into
place at the end, so a failure leaves an older report as it was.
"""

from __future__ import annotations

import logging
import shlex
import time
from pathlib import Path

import numpy as np

from bodyshape_app.core.atomic import check_writable
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.io.output_folder import atomic_dir
from model_builder.corpus import Corpus, load_corpus
from model_builder.evaluate.fidelity import fidelity, read_survey
from model_builder.evaluate.metrics import (DEFAULT_KS, N_SAMPLES, Evaluation, compactness,
                                            fit_line, loo_reconstruction, measurement_control,
                                            pc1_stature, specificity, synthesize_held_out)
from model_builder.evaluate.plots import PLOTS, write_plots
from model_builder.evaluate.posed import posed_dict, posed_fidelity
from model_builder.evaluate.report import REPORT_JSON, REPORT_MD, json_text, markdown, report_dict

__all__ = ["DEFAULT_KS", "MIN_SUBJECTS", "N_SAMPLES", "evaluate", "fidelity", "fit_line",
           "loo_reconstruction", "measurement_control", "read_survey", "specificity",
           "synthesize_held_out"]

log = logging.getLogger(__name__)

#: Fewest subjects of the model's sex the evaluation accepts (leave-one-out
#: needs >= 3, the held-out split >= 3 to train on and >= 1 to test).
MIN_SUBJECTS = 5


def _check_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise BodyShapeError(f"{out_dir}: exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / REPORT_JSON).is_file():
        raise BodyShapeError(f"{out_dir}: folder is not empty and holds no earlier report; "
                             "refusing to replace it (choose another -o)")


def _load_model(model_path: Path) -> tuple[ShapeModel, np.ndarray]:
    """The model and its ``explained_variance_ratio`` (n - 1,), checked."""
    if not model_path.is_file():
        raise BodyShapeError(f"{model_path}: no such model file")
    model = ShapeModel.load(model_path)
    sex = str(model.metadata["sex"])
    if sex not in ("male", "female", "all"):
        raise BodyShapeError(f"{model_path}: model sex {sex!r} is not male, female or all")
    ratio = np.asarray(model.metadata.get("explained_variance_ratio", []), float)
    if ratio.ndim != 1 or ratio.size < model.n_components or not np.isfinite(ratio).all():
        raise BodyShapeError(f"{model_path}: metadata lacks a valid 'explained_variance_ratio'")
    return model, ratio


def _load_corpus(corpus_dir, model: ShapeModel) -> tuple[Corpus, np.ndarray]:
    """The corpus (in the model's topology) and its rows of the model's sex."""
    log.info("reading corpus %s", corpus_dir)
    try:
        corpus = load_corpus(corpus_dir, template=model.template)
    except BodyShapeError as exc:
        raise BodyShapeError(f"corpus does not fit the model: {exc}") from None
    sex = str(model.metadata["sex"])
    rows = np.flatnonzero(corpus.sex == sex) if sex != "all" else np.arange(len(corpus.ids))
    if len(rows) < MIN_SUBJECTS:
        who = "" if sex == "all" else f" {sex}"
        raise BodyShapeError(f"{corpus_dir}: {len(rows)}{who} subject(s); the evaluation of the "
                             f"{sex} model needs at least {MIN_SUBJECTS}")
    return corpus, rows


def _usable_ks(ks, k_model: int, n: int) -> list[int]:
    """The ks (default :data:`DEFAULT_KS` and the model's) that leave-one-out allows."""
    wanted = DEFAULT_KS + (k_model,) if ks is None else tuple(ks)
    usable = sorted({int(k) for k in wanted if 1 <= int(k) <= n - 2})
    if not usable:
        raise BodyShapeError(f"no usable k among {list(wanted)} for {n} subjects "
                             f"(leave-one-out allows 1..{n - 2})")
    dropped = sorted({int(k) for k in wanted} - set(usable))
    if dropped:
        log.info("k = %s left out: %d subjects allow k <= %d", dropped, n, n - 2)
    return usable


def _loo_progress(done: int, total: int) -> None:
    if done % 25 == 0 or done == total:
        log.info("  leave-one-out %d/%d", done, total)


def _fidelity_progress(done: int, total: int) -> None:
    if done * 10 // total != (done - 1) * 10 // total:
        log.info("  held-out survey people %d/%d", done, total)


def evaluate(model_path, corpus_dir, out_dir, holdout: float = 0.2, seed: int = 0, *,
             ks=None, n_samples: int = N_SAMPLES, survey: dict | None = None,
             exact: bool = False, max_people: int | None = None) -> dict:
    """Evaluate a shape model against its corpus and the survey; write the report folder.

    Parameters
    ----------
    model_path : path-like
        A model file of ``bodyshape-build model``.
    corpus_dir : path-like or None
        The corpus (``bodyshape-build corpus`` output); its subjects of the
        model's sex are used.  None: only what needs no corpus's bodies
        (compactness, the paper's Fig. 2, and the fidelity on ``survey``).
    out_dir : path-like
        Report folder: ``report.md``, ``report.json`` and PNG plots.  An
        earlier report there is replaced at the end; any other non-empty
        folder is refused.
    holdout : float
        Share of the subjects held out for measurement control (0 < h < 1).
    seed : int
        Seeds the held-out split and the specificity samples.
    ks : sequence of int, optional
        Numbers of components for generalization and specificity (default
        1, 2, 5, 10, 20, 40 and the model's k, those the corpus allows).
    n_samples : int
        Random bodies per k for specificity.
    survey : dict, optional
        ``{"male": csv, "female": csv}``, ANSUR II tables (either may be
        left out): the model synthesizes their held-out people
        (:func:`model_builder.evaluate.fidelity.fidelity`).
    exact : bool
        The held-out people's bodies go through the exact solver.
    max_people : int, optional
        At most this many held-out survey people (a quick run).

    Returns
    -------
    dict
        What ``report.json`` holds.

    Raises
    ------
    BodyShapeError
        A missing or invalid model, a corpus that is missing, of another
        topology or with too few subjects of the model's sex, a bad holdout.
    """
    t0 = time.monotonic()
    if corpus_dir is None and not survey:
        raise BodyShapeError("nothing to evaluate against: give a corpus folder or survey "
                             "tables (--ansur-male, --ansur-female)")
    if not (isinstance(holdout, (int, float)) and 0.0 < holdout < 1.0):
        raise BodyShapeError(f"holdout must be between 0 and 1 (exclusive), got {holdout}")
    if n_samples < 1:
        raise BodyShapeError(f"need at least one specificity sample, got {n_samples}")
    out_dir, model_path = Path(out_dir), Path(model_path)
    _check_out_dir(out_dir)
    check_writable(out_dir)
    model, ratio = _load_model(model_path)
    surveyed = read_survey(survey) if survey else None
    stats = _corpus_statistics(model, corpus_dir, holdout, seed, ks, n_samples)
    fid = None
    if surveyed is not None:
        log.info("fidelity: synthesizing the held-out survey people%s",
                 " (exact solver)" if exact else "")
        fid = fidelity(model, surveyed, exact=exact, max_people=max_people,
                       progress=_fidelity_progress)
    ev = Evaluation(
        model={"path": str(model_path), "name": model.name, "sex": str(model.metadata["sex"]),
               "k": model.n_components, "n_subjects": int(model.metadata["n_subjects"]),
               "corpus_sha256": model.metadata["provenance"].get("corpus_sha256")},
        compactness=compactness(ratio, model.n_components), pc1_stature=pc1_stature(model),
        **stats)
    report = report_dict(ev, fid)
    report["posed"] = None
    if surveyed is not None:
        log.info("seated and reach: the held-out survey people posed")
        try:
            report["posed"] = posed_dict(posed_fidelity(model, survey, exact=exact,
                                                        max_people=max_people))
        except BodyShapeError as exc:
            # A survey table without the seated and reach columns: the rest stands.
            log.warning("seated and reach measurements not evaluated: %s", exc)
    report["command"] = _command(model_path, corpus_dir, out_dir, holdout, seed, survey,
                                 exact, max_people)
    # Write everything in a folder beside out_dir, then swap it in (an
    # earlier report is replaced, anything else was refused above).
    with atomic_dir(out_dir, force=True, known=[REPORT_JSON, REPORT_MD, *PLOTS.values()]) as tmp:
        log.info("plotting")
        pc1 = ev.pc1_stature
        write_plots(tmp, report, *((pc1.stature, pc1.w1) if pc1 is not None else ()))
        report["run_time_s"] = time.monotonic() - t0
        (tmp / REPORT_JSON).write_text(json_text(report), encoding="utf-8")
        (tmp / REPORT_MD).write_text(markdown(report) + "\n", encoding="utf-8")
        _check_out_dir(out_dir)
    log.info("wrote %s in %.1f s", out_dir / REPORT_MD, report["run_time_s"])
    return report


def _command(model_path, corpus_dir, out_dir, holdout, seed, survey, exact, max_people) -> str:
    """The ``bodyshape-build evaluate`` command line that reruns this evaluation."""
    words = ["bodyshape-build", "evaluate", str(model_path)]
    if corpus_dir is not None:
        words += [str(corpus_dir), "--holdout", f"{holdout:g}", "--seed", str(seed)]
    for sex, path in (survey or {}).items():
        words += [f"--ansur-{sex}", str(path)]
    words += ["--exact"] * bool(exact)
    words += ["--max-people", str(max_people)] if max_people is not None else []
    return shlex.join(words + ["-o", str(out_dir)])


def _corpus_statistics(model: ShapeModel, corpus_dir, holdout, seed, ks, n_samples) -> dict:
    """The :class:`Evaluation` fields that need the corpus's bodies (None without one)."""
    if corpus_dir is None:
        return {"corpus": None, "ids": [], "generalization": None, "specificity": None,
                "measurement_control": None}
    corpus, rows = _load_corpus(corpus_dir, model)
    X = corpus.vertices[rows]
    matches = model.metadata["provenance"].get("corpus_sha256") == corpus.sha256
    if not matches:
        log.warning("the model was built from another corpus (sha256 differs); "
                    "evaluating against %s anyway", corpus_dir)
    eval_ks = _usable_ks(ks, model.n_components, len(rows))
    log.info("generalization: leave-one-out over %d subjects, k = %s", len(rows), eval_ks)
    loo = loo_reconstruction(X, eval_ks, progress=_loo_progress)
    log.info("specificity: %d samples per k", n_samples)
    spec = specificity(X, eval_ks, n_samples=n_samples, seed=seed)
    control = measurement_control(model, corpus, rows, holdout, seed)
    return {"corpus": {"path": str(corpus_dir), "sha256": corpus.sha256,
                       "n_subjects": int(len(rows)), "matches_model": bool(matches)},
            "ids": list(corpus.ids[rows]), "generalization": loo, "specificity": spec,
            "measurement_control": control}
