"""A simulated whole-body range scanner: holes, noise and landmark markers.

What a Cyberware-style scanner (four heads around the subject, looking
horizontally, moving up the body) gives from a body in template topology:

- points resampled from the surface (not the template's vertices) with range
  noise along each head's line of sight;
- only what a head sees: a point is kept if it is the nearest surface along
  some head's viewing direction (a z-buffer per head) and faces that head at
  less than a grazing angle, so the armpits, the inner thighs, the top of the
  head and shoulders and the soles are missing, as on real scans;
- landmark markers (stickers placed by an operator) with a few millimetres of
  placement error, a few of them missing;
- optionally a rigid pose change and millimetre units, to exercise a fitter.

The true body stays known: it is written beside the scan, in the scan's frame
and units.  Files: the scan is a PLY point cloud with normals (``x y z nx ny
nz``, what a scanner's range grid gives), the markers a CSV ``name,x,y,z``,
both written by :mod:`bodyshape_app.fitting.scan`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.ndimage import maximum_filter
from scipy.spatial.transform import Rotation

from bodyshape_app.core.atomic import staged_files
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import mesh_format, read_body, write_mesh
from bodyshape_app.mesh.template import load_template
from bodyshape_app.core.units import LENGTH_UNITS
from bodyshape_app.fitting.scan import MIN_POINTS, write_markers, write_point_cloud

log = logging.getLogger(__name__)

UNITS = {u: LENGTH_UNITS[u] for u in ("m", "cm", "mm")}  # a scanner writes these


@dataclass
class SimulatedScan:
    """A simulated scan.

    Attributes
    ----------
    points : (N, 3) float
        Scan points, in the scan's frame and units.
    normals : (N, 3) float
        Unit outward normals of the points.
    markers : dict of str to (3,) float
        Landmark name to marker position (scan frame and units).
    truth : (V, 3) float
        The true body in the scan's frame and units.
    transform : (4, 4) float
        Body frame (metres) to scan frame: ``scan = T @ [x, 1]``.
    unit : str
        ``"m"``, ``"cm"`` or ``"mm"``.
    stats : dict
        Counts (candidates, visible, holes) for the log.
    """

    points: np.ndarray
    normals: np.ndarray
    markers: dict
    truth: np.ndarray
    transform: np.ndarray
    unit: str = "m"
    stats: dict = field(default_factory=dict)


def _camera_dirs(n: int) -> np.ndarray:
    """Unit directions from the body towards ``n`` heads around it (horizontal)."""
    az = np.radians(np.arange(n) * 360.0 / n)
    return np.stack([np.sin(az), np.zeros(n), np.cos(az)], axis=1)


def visible_from(points: np.ndarray, normals: np.ndarray, direction: np.ndarray,
                 pixel: float = 0.004, tolerance: float = 0.006,
                 grazing_deg: float = 72.0) -> np.ndarray:
    """Which dense surface samples one orthographic head sees.

    Parameters
    ----------
    points, normals : (N, 3) float
        Dense samples of the closed surface (metres) and their outward normals.
    direction : (3,) float
        Unit vector from the body towards the head.
    pixel : float
        Z-buffer cell size; larger than the sample spacing.
    tolerance : float
        Depth within which a sample counts as the nearest surface.
    grazing_deg : float
        Surfaces seen at a larger angle from their normal return no range.

    Returns
    -------
    (N,) bool
    """
    d = np.asarray(direction, float)
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(up, d)
    right /= np.linalg.norm(right)
    u = points @ right
    v = points @ up
    depth = points @ d                     # larger is nearer the head
    iu = np.floor((u - u.min()) / pixel).astype(np.int64)
    iv = np.floor((v - v.min()) / pixel).astype(np.int64)
    nu, nv = iu.max() + 1, iv.max() + 1
    zbuf = np.full(nu * nv, -np.inf)
    np.maximum.at(zbuf, iu * nv + iv, depth)
    # A 3x3 max: a sparse near surface still shadows what lies behind it.
    zbuf = maximum_filter(zbuf.reshape(nu, nv), size=3, mode="nearest").ravel()
    front = depth >= zbuf[iu * nv + iv] - tolerance
    facing = normals @ d > np.cos(np.radians(grazing_deg))
    return front & facing


def random_pose(rng: np.random.Generator, max_tilt_deg: float = 5.0,
                max_shift: float = 1.0) -> np.ndarray:
    """A random rigid transform (4, 4): any turn about the vertical, a small tilt, a shift."""
    yaw = rng.uniform(-180, 180)
    tilt = rng.uniform(-max_tilt_deg, max_tilt_deg, size=2)
    R = Rotation.from_euler("yxz", [yaw, tilt[0], tilt[1]], degrees=True).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = rng.uniform(-max_shift, max_shift, size=3)
    return T


def simulate_scan(vertices: np.ndarray, faces: np.ndarray, landmarks: dict[str, int],
                  n_points: int = 250_000, noise: float = 0.002, marker_error: float = 0.003,
                  missing_markers: int = 3, seed: int = 0, heads: int = 4,
                  pose: np.ndarray | None = None, unit: str = "m") -> SimulatedScan:
    """Scan a body as a four-head whole-body scanner would.

    Parameters
    ----------
    vertices : (V, 3) float
        The body, metres, +Y up, floor y = 0.
    faces : (F, 3) int
    landmarks : dict of str to int
        Landmark name to vertex index (the template's).
    n_points : int
        Scan points to return (about; fewer if the visible surface is small).
    noise : float
        Standard deviation of the range noise along the line of sight, metres.
    marker_error : float
        Standard deviation of each marker coordinate's placement error, metres.
    missing_markers : int
        Markers dropped at random (an operator missed them).
    seed : int
    heads : int
        Scanner heads, evenly around the body, looking horizontally.
    pose : (4, 4) float, optional
        Rigid transform applied to everything (body frame to scan frame).
    unit : {"m", "cm", "mm"}
        Units of the written scan, markers and truth.

    Returns
    -------
    SimulatedScan
    """
    if unit not in UNITS:
        raise BodyShapeError(f"unknown unit {unit!r}; use one of {', '.join(UNITS)}")
    if n_points < MIN_POINTS:
        raise BodyShapeError(f"n_points must be at least {MIN_POINTS}, got {n_points}")
    rng = np.random.default_rng(seed)
    v = np.asarray(vertices, float)
    mesh = trimesh.Trimesh(v, faces, process=False, validate=False)
    # Oversample: about a third of the surface is hidden or grazing.
    n_cand = int(n_points * 2.2)
    pts, fidx = trimesh.sample.sample_surface(mesh, n_cand, seed=int(rng.integers(2**31)))
    nrm = mesh.face_normals[fidx]
    dirs = _camera_dirs(heads)
    seen = np.stack([visible_from(pts, nrm, d) for d in dirs], axis=1)
    # Each point's range comes from the head that sees it most squarely.
    score = np.where(seen, nrm @ dirs.T, -np.inf)
    best = score.argmax(axis=1)
    keep = np.flatnonzero(seen.any(axis=1))
    if len(keep) > n_points:
        keep = np.sort(rng.choice(keep, n_points, replace=False))
    pts, nrm, best = pts[keep], nrm[keep], best[keep]
    pts = pts + dirs[best] * rng.normal(0.0, noise, size=(len(pts), 1))

    names = sorted(landmarks)
    drop = set(rng.choice(names, size=min(missing_markers, len(names)), replace=False).tolist()) \
        if missing_markers > 0 else set()
    markers = {n: v[landmarks[n]] + rng.normal(0.0, marker_error, 3)
               for n in names if n not in drop}

    T = np.eye(4) if pose is None else np.asarray(pose, float)
    scale = 1.0 / UNITS[unit]

    def to_scan(x):
        return (x @ T[:3, :3].T + T[:3, 3]) * scale

    out_markers = {n: to_scan(p[None])[0] for n, p in markers.items()}
    stats = {"candidates": n_cand, "points": int(len(pts)),
             "visible_fraction": float(seen.any(axis=1).mean()),
             "markers": len(out_markers), "missing_markers": sorted(drop)}
    return SimulatedScan(to_scan(pts), nrm @ T[:3, :3].T, out_markers, to_scan(v), T, unit,
                         stats)


def simulate_scan_files(body: str | Path, output: str | Path, markers: str | Path | None = None,
                        truth: str | Path | None = None, **kwargs) -> SimulatedScan:
    """Read a body (template topology), scan it, write scan, markers and truth.

    ``markers`` defaults to ``<output stem>_markers.csv``, ``truth`` to
    ``<output stem>_truth.ply`` (the body in the scan's frame and units).
    """
    template = load_template()
    v = read_body(body, template)
    output = Path(output)
    if output.suffix.lower() != ".ply":
        raise BodyShapeError(f"{output}: the scan is written as a PLY point cloud (.ply)")
    markers = Path(markers) if markers else output.with_name(output.stem + "_markers.csv")
    truth = Path(truth) if truth else output.with_name(output.stem + "_truth.ply")
    truth_fmt = mesh_format(truth)
    # The three files belong together: all are staged (so an unwritable one
    # fails before the scan is made) and renamed into place at the end.
    with staged_files() as out:
        tmp_truth, tmp_markers, tmp_scan = out.add(truth), out.add(markers), out.add(output)
        scan = simulate_scan(v, template.faces, template.landmarks, **kwargs)
        write_mesh(tmp_truth, scan.truth, template.faces, fmt=truth_fmt, dtype=np.float64)
        write_markers(tmp_markers, scan.markers)
        write_point_cloud(tmp_scan, scan.points, scan.normals)
    log.info("scanned %s: %d points (%.0f%% of the surface visible), %d markers (missing %s)",
             body, scan.stats["points"], 100 * scan.stats["visible_fraction"],
             scan.stats["markers"], ", ".join(scan.stats["missing_markers"]) or "none")
    return scan
