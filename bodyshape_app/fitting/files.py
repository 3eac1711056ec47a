"""Fit from files to files: read scan and markers, fit, write the mesh and its report together."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bodyshape_app.core.atomic import staged_files
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import mesh_format, read_mesh, write_mesh
from bodyshape_app.io.seen_file import seen_document, seen_path
from bodyshape_app.mesh.template import Template, load_template
from bodyshape_app.fitting.fit import fit_scan
from bodyshape_app.fitting.prior import load_prior
from bodyshape_app.fitting.register import DEFAULT_SCHEDULE
from bodyshape_app.fitting.report import FitResult, fit_report_text
from bodyshape_app.fitting.scan import read_markers, read_scan

FRAMES = ("body", "scan")
#: What a simulated scan's ground truth is called beside it (``simulate-scan --truth``).
TRUTH_SUFFIX = "_truth.ply"


def truth_beside(scan: str | Path) -> Path | None:
    """The ground-truth body written beside a simulated scan (``scan_truth.ply``
    for ``scan.ply``), if there is one: a fit of it reports its error against it."""
    scan = Path(scan)
    guess = scan.with_name(scan.stem + TRUTH_SUFFIX)
    return guess if guess.is_file() else None


def fit_scan_file(scan, markers=None, unit: str | None = None, progress=None,
                  prior="default") -> FitResult:
    """Read a scan (a file, or its (N, 3) points) and its markers (a CSV, a dict or None), fit.

    What the window's Open scan and ``bs.fit_scan`` do: nothing is written.

    Raises
    ------
    BodyShapeError
        What :func:`~bodyshape_app.fitting.fit.fit_scan` refuses, and a fit
        that did not converge (why, in one line).
    """
    notes, normals = [], None
    if isinstance(scan, (str, Path)):
        s = read_scan(scan)
        points, normals, notes = s.points, s.normals, s.notes
    elif isinstance(scan, np.ndarray):
        points = scan
    else:
        raise BodyShapeError(f"scan must be a path or an (N, 3) array of points, "
                             f"not {type(scan).__name__}")
    if isinstance(markers, (str, Path)):
        markers = read_markers(markers, notes)
    elif markers is not None and not isinstance(markers, dict):
        raise BodyShapeError("markers must be a CSV path or a dict, name -> (x, y, z)")
    res = fit_scan(points, markers or None, normals, notes=notes, progress=progress,
                   unit=unit, prior=prior)
    if not res.converged:
        raise BodyShapeError(f"{scan if isinstance(scan, (str, Path)) else 'the scan'}: the "
                             "fit did not converge ("
                             + "; ".join(res.report["not_converged_because"]) + ")")
    return res


def fit_files(scan: str | Path, markers: str | Path | None, output: str | Path | None = None,
              report: str | Path | None = None, truth: str | Path | None = None,
              frame: str = "body", progress=None, template: Template | None = None,
              prior="default", schedule=DEFAULT_SCHEDULE, unit: str | None = None,
              posed: str | Path | None = None, pose_out: str | Path | None = None) -> FitResult:
    """Fit a scan file (with its marker CSV, or without); write the fitted body (if converged) and report.

    A fit that does not converge is not written; the report (if asked for)
    is, and a BodyShapeError says why.

    Parameters
    ----------
    scan, markers : str or Path
        The scan (:func:`~bodyshape_app.fitting.scan.read_scan`) and its
        markers CSV; None: no markers (the scan is oriented from its points:
        :func:`~bodyshape_app.fitting.orient.orient`).
    output : str or Path, optional
        The fitted mesh (any format :mod:`bodyshape_app.io.meshes` writes),
        and beside it what the scan saw (``OUTPUT.seen.json``,
        :mod:`bodyshape_app.io.seen_file`).
    report : str or Path, optional
        The fit report (JSON).
    truth : str or Path, optional
        The true body (simulated scans), scan frame.
    frame : {"body", "scan"}
        Write the body upright in metres, or in the scan's frame and units.
    progress, schedule : see :func:`~bodyshape_app.fitting.fit.fit_scan`
    prior : "default", a model file path, a ShapePrior or None
    unit : {"m", "cm", "mm"}, optional
        Without markers, the scan's unit (else from the body's height).
    posed : str or Path, optional
        Without markers: the fit in the pose the scan was taken in (a GLB
        carries the default rig's skeleton in that pose, bound to the rest
        body; other formats the posed positions), metres, +Y up, feet on
        y = 0; with ``frame="scan"`` a PLY/OBJ/STL is in the scan's frame
        and units, over the scan.
    pose_out : str or Path, optional
        Without markers: the recovered pose as a pose file (the project's
        schema, :mod:`bodyshape_app.rig.poses`), which poses any body.

    Returns
    -------
    FitResult
    """
    template = template or load_template()
    if frame not in FRAMES:
        raise BodyShapeError(f"frame must be body or scan, not {frame!r}")
    out_fmt = mesh_format(output) if output is not None else None
    posed_fmt = mesh_format(posed) if posed is not None else None
    if markers is not None and (posed is not None or pose_out is not None):
        raise BodyShapeError("--posed and --pose-out come from a fit without --markers (a "
                             "marker fit is made in the template's pose)")
    if pose_out is not None and Path(pose_out).suffix.lower() != ".json":
        raise BodyShapeError(f"{pose_out}: a pose file is JSON (.json)")
    s = read_scan(scan)
    mk = read_markers(markers, s.notes) if markers is not None else None
    tv = None
    if truth is not None:
        # In the scan's frame and units (a Z-up scan in millimetres has a
        # truth so too): template topology, not a body standing in metres.
        tv = template.check_vertices(read_mesh(truth, what="true body")[0], str(truth))
    if isinstance(prior, (str, Path)) and str(prior) != "default":
        prior = load_prior(prior)
    # Stage both outputs before the fit (minutes): an unwritable output or
    # report fails now, and the mesh and its report land together.
    with staged_files() as staged:
        tmp_out = staged.add(output) if output is not None else None
        # What the scan saw travels with the mesh (bodyshape measure flags
        # what the model filled in); a stale one from an earlier fit is replaced.
        tmp_seen = staged.add(seen_path(output)) if output is not None else None
        tmp_report = staged.add(report) if report is not None else None
        tmp_posed = staged.add(posed) if posed is not None else None
        tmp_pose = staged.add(pose_out) if pose_out is not None else None
        res = fit_scan(s.points, mk, s.normals, template=template, truth=tv, notes=s.notes,
                       progress=progress, prior=prior, schedule=schedule, unit=unit)
        res.report.update({"scan": str(scan),
                           "markers": None if markers is None else str(markers),
                           "truth_file": None if truth is None else str(truth),
                           "output": None, "frame": frame})
        if tmp_out is not None:
            if res.converged:
                write_mesh(tmp_out, res.vertices if frame == "body" else res.scan_vertices,
                           template.faces, fmt=out_fmt, dtype=np.float64)
                res.report["output"] = str(output)
                doc = seen_document(res.accepted, tmp_out, scan=str(scan))
                tmp_seen.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
                res.report["seen_output"] = str(seen_path(output))
            else:
                staged.drop(tmp_out)
                staged.drop(tmp_seen)
        for tmp in (tmp_posed, tmp_pose):
            if tmp is not None and not res.converged:
                staged.drop(tmp)
        if tmp_posed is not None and res.converged:
            if frame == "scan" and posed_fmt != "glb":
                write_mesh(tmp_posed, res.scan_vertices, template.faces, fmt=posed_fmt,
                           dtype=np.float64)
            else:
                write_mesh(tmp_posed, res.vertices, template.faces, fmt=posed_fmt,
                           dtype=np.float64, rig="default" if posed_fmt == "glb" else None,
                           pose=res.pose.pose())
            res.report["posed_output"] = str(posed)
        if tmp_pose is not None and res.converged:
            doc = res.pose.pose_document(f"the pose of {Path(scan).name}, fitted by BodyShape")
            tmp_pose.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
            res.report["pose_output"] = str(pose_out)
        if tmp_report is not None:
            tmp_report.write_text(fit_report_text(res.report), encoding="utf-8")
    if not res.converged:
        raise BodyShapeError(f"{scan}: the fit did not converge "
                             f"({'; '.join(res.report['not_converged_because'])}); "
                             "nothing written" + (f", see {report}" if report else ""))
    return res
