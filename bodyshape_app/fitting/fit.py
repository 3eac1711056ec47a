"""Fit the template to a scan: align, shape-model start, register, report.

Each stage is a function of its own module (:mod:`.align`, :mod:`.prior`,
:mod:`.register`, :mod:`.report`); :func:`fit_scan` runs them in order.
The work frame of every stage is metres and the template's axes and origin;
the alignment maps the scan into it and the result back.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.mesh.template import Template, load_template
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.fitting.align import Alignment, align, check_markers
from bodyshape_app.fitting.articulated import ITERATIONS, fit_articulated, fitted_pose, unpose
from bodyshape_app.fitting.posed_model import Articulated
from bodyshape_app.fitting.correspond import TANGENT_TOL, ScanTarget
from bodyshape_app.fitting.orient import orient
from bodyshape_app.fitting.prior import ShapePrior, load_prior, start_label, start_shape
from bodyshape_app.fitting.register import DEFAULT_SCHEDULE, register
from bodyshape_app.fitting.report import FitResult, fit_report
from bodyshape_app.measurement.unseen import unseen_measurements
from bodyshape_app.fitting.scan import as_scan_points

log = logging.getLogger(__name__)


def fit_scan(points: np.ndarray, markers: dict, normals: np.ndarray | None = None,
             template: Template | None = None, truth: np.ndarray | None = None,
             schedule=DEFAULT_SCHEDULE, notes: list | None = None,
             progress=None, check_points: int = 20_000, seed: int = 0,
             tangent_tol: float = TANGENT_TOL, warp: bool = True, prior="default",
             unit: str | None = None) -> FitResult:
    """Fit the template to a scan.

    Parameters
    ----------
    points : (N, 3) float
        Scan points, any frame, metres / centimetres / millimetres.
    markers : dict of str to (3,) float, or None
        Landmark name (the template's) to marker position, scan frame.
        Without markers (None or empty) the scan is oriented from its points
        (:func:`~bodyshape_app.fitting.orient.orient`: up, unit, floor,
        loose parts, heading) and the start is the shape model fitted to it.
    normals : (N, 3) float, optional
        Outward unit normals of the points; estimated (unoriented) if absent.
    template : Template, optional
    truth : (V, 3) float, optional
        The true body in the scan's frame (simulated scans): adds
        correspondence and landmark errors to the report.
    schedule : sequence of Stage
    notes : list of str, optional
        Notes from reading the scan, carried into the report.
    progress : callable(done, total), optional
    check_points : int
        Scan points sampled (with ``seed``) for the scan-to-surface distance.
    tangent_tol : float
        See :func:`~bodyshape_app.fitting.correspond.match_scan`.
    warp : bool
        Without a prior, thin-plate warp the template to the markers.
    unit : {"m", "cm", "mm"}, optional
        Without markers, the scan's unit when known (else from its height).
    prior : ShapePrior, tuple (mean, components, stdev[, path]), "default" or None
        A PCA shape model whose body, fitted to the markers and the scan, is
        the starting shape ("default": the bundled combined model); None
        starts from the bare template, thin-plate warped to the markers.

    Returns
    -------
    FitResult

    Raises
    ------
    BodyShapeError
        No or too few markers, unknown marker names, markers on a plane or
        a line, markers that imply no plausible unit, too few scan points.
    """
    t0 = time.monotonic()
    template = template or load_template()
    notes = list(notes or [])
    pts = as_scan_points(points)
    if markers is None:
        # Without markers the start is the shape model's, fitted to the scan
        # alone in each heading the points allow.
        if prior is None:
            raise BodyShapeError("a scan without markers needs the shape-model start "
                                 "(drop --no-prior, or give --markers)")
        if isinstance(prior, str) and prior == "default":
            # The bundled models all: the sexes' own make a person of one sex
            # closer than the combined one (seed 501: 6.0 -> 5.0 mm).
            priors = [load_prior(name) for name in START_MODELS]
        else:
            priors = [ShapePrior(*prior)]
        start_progress = None
        if progress is not None:
            # One count over the start's rounds and the registration's.
            report_to = progress
            total = ITERATIONS + sum(stage.iterations for stage in schedule)
            start_progress = lambda done, _: report_to(done, total)           # noqa: E731
            progress = lambda done, _: report_to(ITERATIONS + done, total)    # noqa: E731
        al, keep, art, scan, model, prior = _markerless_start(
            pts, normals, priors, template, unit, notes, progress=start_progress)
        rest = art.posed
        pts = pts[keep]
        names, mk, lm_idx = [], np.zeros((0, 3)), np.zeros(0, np.int64)
    else:
        # Bad markers are refused before the prior is loaded or anything fitted.
        names, mk = check_markers(markers, template.landmarks)
        if isinstance(prior, str) and prior == "default":
            prior = load_prior()
        prior = None if prior is None else ShapePrior(*prior)
        lm_idx = np.array([template.landmarks[n] for n in names])
        base = template.vertices if prior is None else prior.mean.reshape(-1, 3)
        al = align(base[lm_idx], mk, names)
        if al.unit != "m":
            notes.append(f"scan in {al.unit}: scaled by {al.factor:g} to metres")
        scan = ScanTarget.build(al.to_work(pts),
                                None if normals is None else al.directions_to_work(normals))
        rest = art = None
    M = al.to_work(mk)
    if not scan.oriented:
        notes.append("the scan has no normals: estimated from neighbours (unoriented)")
    if rest is None:
        rest = start_shape(template.vertices, template.faces, lm_idx, M, al.body_scale, prior,
                           scan, warp=warp)
    t_start = time.monotonic()
    reg = register(rest, template.faces, lm_idx, M, scan, schedule, tangent_tol, progress)

    t_register = time.monotonic()
    tw = None if truth is None else al.to_work(template.check_vertices(truth, "truth"))
    rep = fit_report(reg, al, scan.points, scan.border, template.faces, template.landmarks,
                     names, M, start_label(prior, warp) + ("" if len(names) else ", no markers"),
                     notes, truth=tw,
                     check_points=check_points, seed=seed)
    if art is None:
        body = reg.vertices.copy()
        pose = None
    else:
        # The registration is in the scan's pose: unposed by the pose the
        # articulated start found, the body stands as the template does.
        body = unpose(model, reg.vertices, art.rotations, art.translation, art.rest)
        pose = fitted_pose(model, body, art)
        rep["pose"] = pose.report()
    body[:, 1] -= body[:, 1].min()
    # What the model, not the scan, gave the individual.
    rep["unseen_measurements"] = unseen_measurements(body, reg.accepted)
    t_end = time.monotonic()
    rep["run_time_s"] = round(t_end - t0, 2)
    rep["timings_s"] = {"align_and_start": round(t_start - t0, 2),
                        "register": round(t_register - t_start, 2),
                        "report": round(t_end - t_register, 2)}
    return FitResult(body, al.to_scan(reg.vertices), rep["converged"], rep, reg.accepted,
                     pose=pose)


#: Without markers and without a prior given, the bundled models tried as
#: the start (the one that fits a subsample best is kept).
START_MODELS = ("all", "male", "female")
#: Scan points each heading candidate is tried on, the articulated fit's
#: rounds (pose and placement only) and scan samples for the trial (the
#: chosen one is fitted in full).
TRIAL_POINTS = 20_000
TRIAL_ITERATIONS = 6
TRIAL_SCAN_SAMPLES = 3000
#: The crown of the head a scanner's horizontal heads barely see (metres):
#: the scan's height falls short of the stature by about this.
CROWN_UNSEEN = 0.01
#: Matches farther than this (metres) are ignored in a trial's score.
TRIAL_CUTOFF = 0.05


def _markerless_start(pts, normals, priors: list, template: Template, unit, notes,
                      progress=None):
    """Orient a scan without markers and fit the posed shape model to it.

    Each heading :func:`~bodyshape_app.fitting.orient.orient` allows, with
    each of ``priors`` (ShapePrior), is tried on a subsample (the shape
    model and its placement fitted to it, the pose held, scored by the mean
    capped distance of the scan's points to the body); the best is kept
    and the articulated start
    (:func:`~bodyshape_app.fitting.articulated.fit_articulated`: shape, pose
    and placement) fitted in full.

    Returns
    -------
    (Alignment, keep (N,) bool, ArticulatedFit, ScanTarget, Articulated, ShapePrior)
    """
    o = orient(pts, unit)
    notes.extend(o.notes)
    body = pts[o.keep]
    nb = None if normals is None else np.asarray(normals, float)[o.keep]
    height = float(np.ptp(o.candidates[0].to_work(body)[:, 1])) + CROWN_UNSEEN
    rng = np.random.default_rng(0)
    sub = rng.choice(len(body), size=min(TRIAL_POINTS, len(body)), replace=False)
    best = None
    for prior in priors:
        # The start: the model's body of the scan's height (the regression
        # on stature), not its average one.  Only the start: the prior stays
        # the population's, since the scan's height misses the unseen crown
        # by an amount no constant knows, and a prior centred on a guess
        # keeps its bias.
        try:
            w0 = ShapeModel.load(prior.path).predict_weights({"stature": height})
        except (BodyShapeError, OSError):
            w0 = np.zeros(len(prior.components))   # a bare PCA: its mean body
        model = Articulated(prior.mean, prior.components, prior.stdev, template.faces)
        mean = model.rest(w0)
        # The mean body's own placement: feet on the floor, its middle.
        anchor = np.array([np.median(mean[:, 0]), mean[:, 1].min(), np.median(mean[:, 2])])
        for cand in o.candidates:
            al = Alignment(cand.scale, cand.rotation,
                           cand.translation - cand.rotation @ (anchor / cand.factor),
                           cand.unit, cand.factor)
            trial = ScanTarget.build(al.to_work(body[sub]),
                                     None if nb is None else al.directions_to_work(nb[sub]))
            fit = fit_articulated(model, trial, w0, floor=anchor[1],
                                  iterations=TRIAL_ITERATIONS, shape_only=TRIAL_ITERATIONS,
                                  scan_samples=TRIAL_SCAN_SAMPLES)
            d, _ = cKDTree(fit.posed).query(trial.points, k=1, workers=-1)
            score = float(np.mean(np.minimum(d, TRIAL_CUTOFF)))
            log.debug("%s, heading candidate: mean capped distance %.2f mm", prior.path,
                      1000 * score)
            if best is None or score < best[0]:
                best = (score, al, model, w0, anchor, prior)
    _, al, model, w0, anchor, prior = best
    if len(priors) > 1:
        notes.append(f"the shape model that fits the scan best: {Path(prior.path).stem}")
    scan = ScanTarget.build(al.to_work(body), None if nb is None else al.directions_to_work(nb))
    fit = fit_articulated(model, scan, w0, floor=anchor[1], progress=progress)
    return al, o.keep, fit, scan, model, prior
