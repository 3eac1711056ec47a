"""Fit the template to a scan: align, shape-model start, register, report.

Each stage is a function of its own module (:mod:`.align`, :mod:`.prior`,
:mod:`.register`, :mod:`.report`); :func:`fit_scan` runs them in order.
The work frame of every stage is metres and the template's axes and origin;
the alignment maps the scan into it and the result back.
"""

from __future__ import annotations

import time

import numpy as np

from bodyshape_app.mesh.template import Template, load_template
from model_builder.fitting.align import align, check_markers
from model_builder.fitting.correspond import TANGENT_TOL, ScanTarget
from model_builder.fitting.prior import ShapePrior, load_prior, start_label, start_shape
from model_builder.fitting.register import DEFAULT_SCHEDULE, register
from model_builder.fitting.report import FitResult, fit_report
from model_builder.fitting.scan import as_scan_points


def fit_scan(points: np.ndarray, markers: dict, normals: np.ndarray | None = None,
             template: Template | None = None, truth: np.ndarray | None = None,
             schedule=DEFAULT_SCHEDULE, notes: list | None = None,
             progress=None, check_points: int = 20_000, seed: int = 0,
             tangent_tol: float = TANGENT_TOL, warp: bool = True, prior="default") -> FitResult:
    """Fit the template to a scan.

    Parameters
    ----------
    points : (N, 3) float
        Scan points, any frame, metres / centimetres / millimetres.
    markers : dict of str to (3,) float
        Landmark name (the template's) to marker position, scan frame.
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
        See :func:`~model_builder.fitting.correspond.match_scan`.
    warp : bool
        Without a prior, thin-plate warp the template to the markers.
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
    M = al.to_work(mk)
    scan = ScanTarget.build(al.to_work(pts),
                            None if normals is None else al.directions_to_work(normals))
    if not scan.oriented:
        notes.append("the scan has no normals: estimated from neighbours (unoriented)")

    rest = start_shape(template.vertices, template.faces, lm_idx, M, al.body_scale, prior,
                       scan, warp=warp)
    reg = register(rest, template.faces, lm_idx, M, scan, schedule, tangent_tol, progress)

    tw = None if truth is None else al.to_work(template.check_vertices(truth, "truth"))
    rep = fit_report(reg, al, scan.points, scan.border, template.faces, template.landmarks,
                     names, M, start_label(prior, warp), notes, truth=tw,
                     check_points=check_points, seed=seed)
    body = reg.vertices.copy()
    body[:, 1] -= body[:, 1].min()
    rep["run_time_s"] = round(time.monotonic() - t0, 2)
    return FitResult(body, al.to_scan(reg.vertices), rep["converged"], rep, reg.accepted)
