"""The fit's last stage: its accuracy, whether it converged, and the fit report file.

The one home of the fit report (a JSON object, one per fitted scan, written
beside the fitted mesh): :func:`fit_report` builds it, :func:`fit_report_text`
and :func:`write_fit_report` write it.  Nothing reads it back (a folder
fit's resume only checks that it is there).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bodyshape_app.core.atomic import write_text
from bodyshape_app.rig.skeleton import load_rig
from bodyshape_app.fitting.align import Alignment
from bodyshape_app.fitting.correspond import point_to_mesh_distance
from bodyshape_app.fitting.register import Registration

#: A fit whose last iteration still moved 1% of the vertices more (metres)
#: has not settled.
MAX_LAST_STEP = 0.005
#: Less of the template matched than this share: the wrong body, or no scan.
MIN_ACCEPTED = 0.4
#: Scan-to-surface mean over this (metres): the surface misses the scan.
MAX_SCAN_TO_SURFACE = 0.01
#: A landmark this far (metres) from its marker: the markers were not met.
MAX_MARKER_MISS = 0.05
#: Without markers: a fit leaving more than this share of the scan's points
#: over UNCOVERED_DISTANCE (metres) from its surface has missed a part of
#: the body (a limb held away from where the shape model puts it).
MAX_UNCOVERED_SHARE = 0.01
UNCOVERED_DISTANCE = 0.02


@dataclass
class FitResult:
    """A fitted body and how well it fits.

    Attributes
    ----------
    vertices : (V, 3) float
        The fitted body in the body frame: metres, the template's axes, floor
        at y = 0.
    scan_vertices : (V, 3) float
        The fitted body in the scan's frame and units.
    converged : bool
    report : dict
        The fit report (:func:`fit_report`).
    accepted : (V,) bool
        Vertices matched to the scan in the last iteration; the others (holes,
        hidden parts) were filled by the template.
    pose : FittedPose or None
        Without markers, the pose the scan was fitted in
        (:class:`~bodyshape_app.fitting.articulated.FittedPose`): ``vertices``
        are unposed from it, ``scan_vertices`` are in it.
    """

    vertices: np.ndarray
    scan_vertices: np.ndarray
    converged: bool
    report: dict
    accepted: np.ndarray
    pose: object = None


def stats_mm(d: np.ndarray) -> dict:
    """Mean, 95th percentile and maximum of (n,) distances in metres, as millimetres."""
    d = np.asarray(d, float) * 1000.0
    return {"mean_mm": round(float(d.mean()), 3), "p95_mm": round(float(np.percentile(d, 95)), 3),
            "max_mm": round(float(d.max()), 3)}


#: The report's body regions: the rig's bone whose subtree holds them (the
#: torso is what none of them holds).
REGIONS = {"head and neck": "neck01", "left arm": "clavicle.L", "right arm": "clavicle.R",
           "left leg": "upperleg01.L", "right leg": "upperleg01.R"}


def vertex_regions(rig_name: str = "default") -> tuple[list[str], np.ndarray]:
    """Each template vertex's body region, by its dominant bone: (names, (V,) int index)."""
    rig = load_rig(rig_name)
    bone = rig.dominant_bone()
    names = [*REGIONS, "torso"]
    label = np.full(len(bone), len(REGIONS), np.int64)
    for i, root in enumerate(REGIONS.values()):
        label[rig.subtree(root)[bone]] = i
    return names, label


def region_stats(points: np.ndarray, s2f: np.ndarray, vertices: np.ndarray,
                 accepted: np.ndarray) -> dict:
    """Per body region: the scan's distance to the fit (points (n, 3) assigned to
    the region of their nearest fitted vertex) and the share of the region's
    vertices matched to the scan (its coverage; the rest came from the start)."""
    from scipy.spatial import cKDTree

    names, label = vertex_regions()
    _, nearest = cKDTree(vertices).query(points, k=1, workers=-1)
    point_region = label[nearest]
    out = {}
    for i, name in enumerate(names):
        here = point_region == i
        out[name] = {"scan_to_surface": stats_mm(s2f[here]) if here.any() else None,
                     "coverage": round(float(accepted[label == i].mean()), 4)}
    return out



def not_converged_because(last_step: float, accepted: np.ndarray, scan_to_surface: np.ndarray,
                          marker_miss: np.ndarray) -> list[str]:
    """Why a fit has not converged (empty if it has).

    Parameters
    ----------
    last_step : float
        99th percentile of the last iteration's vertex moves, metres.
    accepted : (V,) bool
    scan_to_surface : (n,) float
        Metres.
    marker_miss : (m,) float
        Distance of each landmark from its marker, metres.
    """
    reasons = []
    if last_step > MAX_LAST_STEP:
        reasons.append(f"the last iteration still moved 1% of the vertices over "
                       f"{1000 * last_step:.1f} mm")
    if accepted.mean() < MIN_ACCEPTED:
        reasons.append(f"only {100 * accepted.mean():.0f}% of the template matched the scan")
    if np.mean(scan_to_surface) > MAX_SCAN_TO_SURFACE:
        reasons.append(f"mean scan-to-surface distance {1000 * np.mean(scan_to_surface):.1f} mm")
    if len(marker_miss) and marker_miss.max() > MAX_MARKER_MISS:
        reasons.append(f"a landmark ended {1000 * marker_miss.max():.0f} mm from its marker")
    uncovered = float(np.mean(np.asarray(scan_to_surface) > UNCOVERED_DISTANCE))
    if not len(marker_miss) and uncovered > MAX_UNCOVERED_SHARE:
        reasons.append(f"{100 * uncovered:.1f} % of the scan lies over "
                       f"{1000 * UNCOVERED_DISTANCE:.0f} mm from the fit: a part of the body "
                       "(a limb posed away from the template's) was missed; give --markers")
    return reasons


def fit_report(reg: Registration, alignment: Alignment, points: np.ndarray, border: np.ndarray,
               faces: np.ndarray, landmarks: dict, names: list[str], markers: np.ndarray,
               start: str, notes: list, truth: np.ndarray | None = None,
               check_points: int = 20_000, seed: int = 0) -> dict:
    """The fit report of a registration, all distances in the work frame (metres).

    Parameters
    ----------
    reg : Registration
    alignment : Alignment
    points : (N, 3) float
        The scan, work frame.
    border : (N,) bool
        Scan points on a hole's border.
    faces : (F, 3) int
    landmarks : dict of str to int
        The template's landmarks.
    names : list of str
        The markers' names, in the order of ``markers``.
    markers : (n, 3) float
        Work frame.
    start : str
        What the fit started from.
    notes : list of str
    truth : (V, 3) float, optional
        The true body, work frame: adds correspondence and landmark errors.
    check_points : int
        Scan points sampled (with ``seed``) for the scan-to-surface distance.

    Returns
    -------
    dict
        JSON-ready; ``converged`` and ``not_converged_because`` say whether
        the fit can be used.
    """
    x, accepted = reg.vertices, reg.accepted
    rng = np.random.default_rng(seed)
    sel = rng.choice(len(points), size=min(check_points, len(points)), replace=False)
    s2f = point_to_mesh_distance(points[sel], x, faces)
    lm_idx = np.array([landmarks[n] for n in names], dtype=np.int64)
    lm_fit = np.linalg.norm(x[lm_idx] - np.reshape(markers, (-1, 3)), axis=1)
    rep = {
        "unit": alignment.unit, "scale_to_metres": alignment.factor,
        "similarity": {"scale": round(float(alignment.body_scale), 5),
                       "rotation": alignment.rotation.round(6).tolist(),
                       "translation_scan_units": alignment.translation.round(6).tolist()},
        "start": start,
        "n_points": int(len(points)), "n_markers": len(names),
        "missing_markers": sorted(set(landmarks) - set(names)),
        "border_points": int(border.sum()),
        "accepted_vertices": int(accepted.sum()),
        "accepted_fraction": round(float(accepted.mean()), 4),
        "scan_to_surface": stats_mm(s2f),
        "regions": region_stats(points[sel], s2f, x, accepted),
        "marker_to_landmark": stats_mm(lm_fit) if len(lm_fit) else None,
        "iterations": reg.history,
        "notes": notes,
    }
    if truth is not None:
        err = np.linalg.norm(x - truth, axis=1)
        all_lm = list(landmarks.values())
        rep["truth"] = {
            "correspondence": stats_mm(err),
            "correspondence_unscanned": stats_mm(err[~accepted]) if (~accepted).any() else None,
            "landmarks": stats_mm(np.linalg.norm(x[all_lm] - truth[all_lm], axis=1)),
            "scan_to_true_surface": stats_mm(point_to_mesh_distance(points[sel], truth, faces)),
        }
    reasons = not_converged_because(reg.last_step, accepted, s2f, lm_fit)
    rep["converged"] = not reasons
    rep["not_converged_because"] = reasons
    return rep


def fit_report_text(report: dict) -> str:
    """A fit report as the file holds it: indented JSON, one trailing newline."""
    return json.dumps(report, indent=1) + "\n"


def write_fit_report(path: str | Path, report: dict) -> Path:
    """Write a fit report (:func:`fit_report`, plus the files fitted) atomically."""
    write_text(path, fit_report_text(report))
    return Path(path)
