"""Template -> scan registration (Allen, Curless & Popovic 2003).

Every template vertex i gets an affine transform A_i (3 x 4); the fitted
vertex is x_i = A_i [v_i, 1].  The energy, for fixed correspondences, is

    E = alpha * sum_i w_i |x_i - c_i|^2          data: the scan near x_i
      + beta  * sum_(i,j) |A_i - A_j|_F^2        smoothness over mesh edges
      + gamma * sum_m |x_(k_m) - m|^2            markers on their landmarks

It is quadratic in the A_i and separates per output coordinate: each of x,
y and z is one sparse linear system of 4V unknowns with the same matrix, so
one sparse LU (``scipy.sparse.linalg.splu``) per iteration solves all three.

Coarse to fine, as in the paper: first a similarity from the template's
landmarks to the markers (Umeyama), so the scan may be in any position,
orientation and scale (millimetres are detected); then markers and
smoothness alone; then the data term on while the smoothness and marker
weights fall, correspondences recomputed each iteration.  A data match is
rejected when the nearest scan point is too far, its normal disagrees with
the template's, or it lies on the border of a hole, so holes are filled by
the smooth template, not pulled into; so is a match whose scan point has
another vertex much nearer (a vertex hidden behind the body, as in the eye
sockets, would otherwise be pulled out onto the face).

The start is a body of the PCA shape model fitted to the markers and the
scan (``fit_prior``: a few alternating correspondence / least-squares
rounds on the model weights, with a weak prior on them), not just to the
markers: the free-form stages' data term is point-to-plane and the
smoothness is on the transforms, so neither stops the surface sliding
along a smooth limb; the model's own correspondence from a good start is
what keeps it in place.

The data target c_i is the projection of x_i onto the tangent plane of the
scan near its nearest point (the mean of a few nearest points, to average
the range noise): a point-to-plane pull that leaves tangential position to
the markers and the smoothness.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from bodyshape_app.errors import BodyShapeError
from bodyshape_app.geometry import unique_edges, vertex_normals
from bodyshape_app.template import Template, load_template

log = logging.getLogger(__name__)

MIN_MARKERS = 6
MIN_POINTS = 1000
# Shape-model start (fit_prior): correspondence / least-squares rounds, the
# weight of the |w / stdev|^2 prior (weak: the data term, not the prior,
# should decide the shape; 1.0 left the start ~15 mm from the truth on the
# tuning bodies, 0.001 ~5 mm), the point-to-point share of the data
# residual (point-to-plane alone lets the body slide along the surface) and
# the vertex stride of the data matches (1, every vertex: 3.02 -> 2.84 mm
# mean correspondence on the tuning bodies over every third).
PRIOR_ITERATIONS = 8
PRIOR_REG = 0.001
PRIOR_P2P = 0.1
PRIOR_STRIDE = 1
# Free-form stages.  TANGENT_TIE: weight of a per-vertex pull of the
# tangential part of x_i - start_i back to zero (off: on the tuning bodies
# 0.1 raised the mean correspondence error 3.7 -> 4.1 mm, because the
# free-form stages also correct the start's tangential error).  DATA_P2P:
# point-to-point share of the data target (0.1 made no measurable
# difference).  OCCLUDED_TOL: a data match is rejected when another vertex
# is nearer its scan point by more than this (metres).
TANGENT_TIE = 0.0
DATA_P2P = 0.0
OCCLUDED_TOL = 0.002
# Marker-implied scale -> unit factor (scan unit in metres).
UNIT_RANGES = (("m", 1.0, 0.5, 2.0), ("cm", 0.01, 50.0, 200.0), ("mm", 0.001, 500.0, 2000.0))


@dataclass(frozen=True)
class Stage:
    """One stage of the schedule: weights, rejection distance, iterations."""

    alpha: float
    beta: float
    gamma: float
    max_dist: float
    iterations: int


# Weights are per term as written above (sums over vertices, edges, markers).
DEFAULT_SCHEDULE = (
    Stage(0.0, 1.0, 10.0, np.inf, 1),        # markers + smoothness
    Stage(1.0, 3.0, 10.0, 0.03, 2),          # then the data term, stiff ...
    Stage(1.0, 1.0, 3.0, 0.02, 2),
    Stage(1.0, 0.3, 1.0, 0.015, 2),
    Stage(1.0, 0.1, 0.3, 0.01, 2),           # ... to supple, markers fading
)


@dataclass
class Scan:
    """Scan points (any units, any frame) with normals where the file had them.

    Attributes
    ----------
    points : (N, 3) float64
    normals : (N, 3) float64 or None
        Unit normals; None when the file has neither faces nor normals.
    notes : list of str
        Automatic handling applied on reading (for the report).
    """

    points: np.ndarray
    normals: np.ndarray | None
    notes: list = field(default_factory=list)


def read_scan(path: str | Path) -> Scan:
    """Read a scan: a PLY/OBJ/STL point cloud or triangle mesh.

    A mesh's triangles give area-weighted vertex normals; nothing else of its
    connectivity is used, so a non-manifold or multi-piece range mesh is
    accepted (stated in ``notes``).  A PLY point cloud's ``nx ny nz`` are
    used when present.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise BodyShapeError(f"{path}: no such scan file")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:
        raise BodyShapeError(f"{path}: not a readable scan ({exc})") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = list(loaded.geometry.values())
        if not geoms:
            raise BodyShapeError(f"{path}: the scan is empty")
        loaded = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
    pts = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    notes: list[str] = []
    normals = None
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))))
    if len(pts) == 0:
        raise BodyShapeError(f"{path}: the scan has no points")
    if len(faces):
        mesh = trimesh.Trimesh(pts, faces, process=False, validate=False)
        area = mesh.area_faces
        good = area > 0
        fn = np.zeros((len(faces), 3))
        fn[good] = np.cross(pts[faces[good, 1]] - pts[faces[good, 0]],
                            pts[faces[good, 2]] - pts[faces[good, 0]])
        vn = np.zeros_like(pts)
        for c in range(3):
            np.add.at(vn, faces[:, c], fn)
        ln = np.linalg.norm(vn, axis=1)
        used = ln > 0
        normals = np.where(used[:, None], vn / np.where(used, ln, 1)[:, None], 0.0)
        if (~used).any():
            notes.append(f"{int((~used).sum())} scan vertices in no triangle were dropped")
            pts, normals = pts[used], normals[used]
        e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, counts = np.unique(e, axis=0, return_counts=True)
        nonmanifold = int((counts > 2).sum())
        if nonmanifold:
            notes.append(f"the scan mesh has {nonmanifold} non-manifold edges: it is used as "
                         "points with normals, its connectivity ignored")
    else:
        raw = getattr(loaded, "metadata", {}).get("_ply_raw", {}).get("vertex", {}).get("data")
        if raw is not None and raw.dtype.names and {"nx", "ny", "nz"} <= set(raw.dtype.names):
            normals = np.stack([raw["nx"], raw["ny"], raw["nz"]], axis=1).astype(np.float64)
            ln = np.linalg.norm(normals, axis=1, keepdims=True)
            normals = normals / np.where(ln > 0, ln, 1)
    if not np.isfinite(pts).all():
        bad = ~np.isfinite(pts).all(axis=1)
        notes.append(f"{int(bad.sum())} scan points with NaN/inf coordinates were dropped")
        pts = pts[~bad]
        normals = None if normals is None else normals[~bad]
    if len(pts) < MIN_POINTS:
        raise BodyShapeError(f"{path}: the scan has {len(pts)} points; a whole-body scan "
                             f"needs at least {MIN_POINTS}")
    return Scan(pts, normals, notes)


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama's least-squares similarity ``dst ~ c R src + t`` (no reflection).

    Parameters
    ----------
    src, dst : (n, 3) float

    Returns
    -------
    c : float
    R : (3, 3) float
    t : (3,) float
    """
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    d = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        d[2] = -1
    R = U @ np.diag(d) @ Vt
    var = (a ** 2).sum() / len(src)
    c = float((S * d).sum() / var)
    return c, R, md - c * R @ ms


def thin_plate_warp(src: np.ndarray, dst: np.ndarray, points: np.ndarray,
                    smoothing: float = 1e-3) -> np.ndarray:
    """Warp ``points`` by the 3-D thin-plate spline (kernel r) taking src to dst.

    A smooth global deformation from the landmarks alone: it bends the
    template's limbs and proportions towards the markers before the
    per-vertex fit, so the affine fields start close.

    Parameters
    ----------
    src, dst : (n, 3) float
    points : (m, 3) float
    smoothing : float
        Regulariser on the kernel (metres): markers carry placement error.
    """
    n = len(src)
    K = np.linalg.norm(src[:, None] - src[None], axis=2)
    Pm = np.c_[np.ones(n), src]
    L = np.zeros((n + 4, n + 4))
    L[:n, :n] = K + smoothing * np.eye(n)
    L[:n, n:] = Pm
    L[n:, :n] = Pm.T
    rhs = np.zeros((n + 4, 3))
    rhs[:n] = dst
    coef = np.linalg.lstsq(L, rhs, rcond=None)[0]
    Kp = np.linalg.norm(points[:, None] - src[None], axis=2)
    return Kp @ coef[:n] + np.c_[np.ones(len(points)), points] @ coef[n:]


def fit_prior(mean: np.ndarray, components: np.ndarray, stdev: np.ndarray,
              lm_idx: np.ndarray, markers: np.ndarray, points: np.ndarray | None = None,
              normals: np.ndarray | None = None, tree: cKDTree | None = None,
              border: np.ndarray | None = None, iterations: int | None = None,
              reg: float | None = None, max_dist: float = 0.05, faces: np.ndarray | None = None,
              oriented: bool = True, p2p: float | None = None, stride: int | None = None
              ) -> np.ndarray:
    """Fit a PCA body model to markers (and the scan): the fit's starting shape.

    Minimises wm^2 |y_lm(w) + d - markers|^2
    + sum_accepted r_i [(n_i . (y_i - q_i))^2 + p2p |y_i - q_i|^2]
    + reg * |w / stdev|^2 over the weights w and a translation d, with
    y = y(w) + d; linear in (w, d), so each iteration is one small dense
    solve.  The matches q_i (nearest scan points, n_i their normals) are
    recomputed from the current body each iteration (alternating
    correspondence / least squares); a match is rejected when far, on a
    hole's border or with a normal that disagrees with the body's, and r_i is
    a robust (Geman-McClure) weight of the point-to-plane residual.

    Returns
    -------
    (V, 3) float
        The body y(w) + d.
    """
    iterations = PRIOR_ITERATIONS if iterations is None else iterations
    reg = PRIOR_REG if reg is None else reg
    p2p = PRIOR_P2P if p2p is None else p2p
    stride = PRIOR_STRIDE if stride is None else stride
    V = len(mean) // 3
    C = components.reshape(len(components), V, 3)
    mu = mean.reshape(V, 3)
    k = len(components)

    def block(idx):          # (3n, k+3) design of vertices idx
        Bw = C[:, idx, :].transpose(1, 2, 0).reshape(-1, k)
        Bd = np.tile(np.eye(3), (len(idx), 1))
        return np.hstack([Bw, Bd])

    A_m = block(lm_idx)
    b_m = (markers - mu[lm_idx]).ravel()
    wmark = 10.0
    R = np.diag(np.r_[np.sqrt(reg) / stdev, np.zeros(3)])
    sol = np.linalg.lstsq(np.vstack([wmark * A_m, R]),
                          np.r_[wmark * b_m, np.zeros(k + 3)], rcond=None)[0]
    y = mu + np.einsum("k,kvc->vc", sol[:k], C) + sol[k:]
    if points is None:
        return y
    sub = np.arange(0, V, stride)
    Bsub = block(sub).reshape(len(sub), 3, k + 3)
    scale = 0.01                                   # robust scale, metres
    for it in range(iterations):
        dist, nn = tree.query(y[sub], k=1, workers=-1)
        ok = (dist < max_dist) & ~border[nn]
        if faces is not None:
            yn = vertex_normals(y, faces)[sub]
            dot = np.einsum("ij,ij->i", yn, normals[nn])
            ok &= (dot > 0.5) if oriented else (np.abs(dot) > 0.5)
        q, n, Bi = points[nn[ok]], normals[nn[ok]], Bsub[ok]
        r_pl = np.einsum("nc,nc->n", n, y[sub[ok]] - q)
        rw = 1.0 / (1.0 + (r_pl / scale) ** 2)       # sqrt of the Geman-McClure weight
        A_d = rw[:, None] * np.einsum("nc,nck->nk", n, Bi)
        b_d = rw * np.einsum("nc,nc->n", n, q - mu[sub[ok]])
        rows = [wmark * A_m, A_d, R]
        rhs = [wmark * b_m, b_d, np.zeros(k + 3)]
        if p2p > 0:
            s = np.sqrt(p2p) * rw[:, None]
            rows.append((s[:, :, None] * Bi).reshape(-1, k + 3))
            rhs.append((s * (q - mu[sub[ok]])).ravel())
        sol = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        y = mu + np.einsum("k,kvc->vc", sol[:k], C) + sol[k:]
        scale = max(0.004, 0.7 * scale)
    return y


def load_prior(path: str | Path | None = None):
    """(mean, components, stdev) of a shape model file (the bundled combined model by default)."""
    from bodyshape_app.model import ShapeModel

    m = ShapeModel.load(path if path is not None else "all")
    return m.mean, m.components, m.stdev, str(m.path)


def estimate_normals(points: np.ndarray, tree: cKDTree, k: int = 12) -> np.ndarray:
    """Unoriented unit normals by PCA of the k nearest points, (N, 3)."""
    _, idx = tree.query(points, k=k, workers=-1)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


def border_points(points: np.ndarray, normals: np.ndarray, tree: cKDTree,
                  k: int = 32, ratio: float = 0.45) -> np.ndarray:
    """Scan points on the border of a hole, (N,) bool.

    A point inside the surface has neighbours all around it; on a border
    they lie to one side, and their centroid, in the tangent plane, is far
    from the point compared with their spread.
    """
    dist, idx = tree.query(points, k=k, workers=-1)
    off = points[idx[:, 1:]].mean(axis=1) - points
    off -= np.einsum("ni,ni->n", off, normals)[:, None] * normals
    return np.linalg.norm(off, axis=1) > ratio * dist[:, 1:].mean(axis=1)


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                               ) -> np.ndarray:
    """Closest points of triangles (a, b, c) to points p, all (n, 3) (Ericson's regions)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    denom = np.where(np.abs(denom) > 1e-30, denom, 1e-30)
    v = vb / denom
    w = vc / denom
    out = a + ab * v[:, None] + ac * w[:, None]          # inside the face
    with np.errstate(divide="ignore", invalid="ignore"):
        # Edges (checked before vertices, which override them).
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        out = np.where(m[:, None], a + ab * t[:, None], out)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        out = np.where(m[:, None], a + ac * t[:, None], out)
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out = np.where(m[:, None], b + (c - b) * t[:, None], out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    return out


def point_to_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                           k: int = 6) -> np.ndarray:
    """Distance from each point to a triangle mesh, (n,) float.

    The candidates are the triangles around the k nearest vertices: exact for
    a mesh of fairly even triangles (the template), without an R-tree.
    """
    pts = np.asarray(points, float)
    V = len(vertices)
    # Vertex -> incident faces, padded with -1.
    fv = faces.ravel()
    order = np.argsort(fv, kind="stable")
    counts = np.bincount(fv, minlength=V)
    width = int(counts.max())
    start = np.r_[0, np.cumsum(counts)[:-1]]
    vf = -np.ones((V, width), np.int64)
    col = np.arange(len(fv)) - np.repeat(start, counts)
    vf[fv[order], col] = order // 3
    _, nn = cKDTree(vertices).query(pts, k=k, workers=-1)
    best = np.full(len(pts), np.inf)
    for j in range(k):
        cand = vf[nn[:, j]]
        for w in range(width):
            f = cand[:, w]
            ok = f >= 0
            if not ok.any():
                continue
            tri = faces[f[ok]]
            q = closest_point_on_triangles(pts[ok], vertices[tri[:, 0]], vertices[tri[:, 1]],
                                           vertices[tri[:, 2]])
            best[ok] = np.minimum(best[ok], np.linalg.norm(pts[ok] - q, axis=1))
    return best


class AffineSystem:
    """The sparse normal equations of the affine-per-vertex energy.

    Unknowns per output coordinate: u[4i:4i+4] = that row of A_i.
    """

    def __init__(self, rest: np.ndarray, faces: np.ndarray):
        self.rest = np.asarray(rest, float)
        V = len(self.rest)
        self.V = V
        e = unique_edges(faces)[0]
        E = len(e)
        inc = sp.csr_matrix((np.r_[np.ones(E), -np.ones(E)],
                             (np.r_[np.arange(E), np.arange(E)], np.r_[e[:, 0], e[:, 1]])),
                            shape=(E, V))
        self.K = sp.kron((inc.T @ inc).tocsr(), sp.eye(4)).tocsc()
        self.vh = np.c_[self.rest, np.ones(V)]
        base = 4 * np.arange(V)
        r = base[:, None, None] + np.arange(4)[None, :, None]
        c = base[:, None, None] + np.arange(4)[None, None, :]
        self._rows = np.broadcast_to(r, (V, 4, 4)).ravel()
        self._cols = np.broadcast_to(c, (V, 4, 4)).ravel()

    def point_term(self, idx: np.ndarray, weights: np.ndarray, targets: np.ndarray):
        """Matrix and right-hand sides of ``sum w |x_idx - target|^2``."""
        V = self.V
        w = np.zeros(V)
        tgt = np.zeros((V, 3))
        np.add.at(w, idx, weights)
        np.add.at(tgt, idx, weights[:, None] * targets)
        blk = w[:, None, None] * np.einsum("ij,ik->ijk", self.vh, self.vh)
        M = sp.csc_matrix((blk.ravel(), (self._rows, self._cols)), shape=(4 * V, 4 * V))
        rhs = (tgt[:, None, :] * self.vh[:, :, None]).reshape(4 * V, 3)
        return M, rhs

    def solve(self, terms, beta: float, prior: np.ndarray, eps: float = 1e-7) -> np.ndarray:
        """Minimise the weighted terms + beta * smoothness (+ eps |A - prior|^2).

        Returns
        -------
        (V, 4, 3) float
            The transforms, ``x_i = vh_i @ A[i]``.
        """
        from scipy.sparse.linalg import splu

        V = self.V
        A = beta * self.K + eps * sp.eye(4 * V, format="csc")
        b = eps * prior.reshape(4 * V, 3)
        for M, rhs in terms:
            A = A + M
            b = b + rhs
        lu = splu(A.tocsc(), permc_spec="COLAMD")
        return lu.solve(b).reshape(V, 4, 3)

    def apply(self, T: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ijk->ik", self.vh, T)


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
    """

    vertices: np.ndarray
    scan_vertices: np.ndarray
    converged: bool
    report: dict


def _stats_mm(d: np.ndarray) -> dict:
    d = np.asarray(d, float) * 1000.0
    return {"mean_mm": round(float(d.mean()), 3), "p95_mm": round(float(np.percentile(d, 95)), 3),
            "max_mm": round(float(d.max()), 3)}


def detect_unit(c: float) -> tuple[str, float]:
    """Scan unit from the marker-implied template -> scan scale ``c``."""
    for name, factor, lo, hi in UNIT_RANGES:
        if lo <= c <= hi:
            return name, factor
    raise BodyShapeError(
        f"the markers imply the body is {c:.3g} times the template's size: not a scan in "
        "metres, centimetres or millimetres, or markers that do not belong to this scan")


def fit_scan(points: np.ndarray, markers: dict, normals: np.ndarray | None = None,
             template: Template | None = None, truth: np.ndarray | None = None,
             schedule=DEFAULT_SCHEDULE, notes: list | None = None,
             progress=None, check_points: int = 20_000, seed: int = 0,
             tangent_tol: float = 0.006, warp: bool = True, prior="default") -> FitResult:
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
    prior : tuple (mean, components, stdev[, path]), "default" or None
        A PCA shape model whose body, fitted to the markers and the scan, is
        the starting shape ("default": the bundled combined model); None
        starts from the bare template, thin-plate warped to the markers.
    progress : callable(done, total), optional
    check_points : int
        Scan points sampled for the scan-to-surface distance.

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
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < MIN_POINTS:
        raise BodyShapeError(f"the scan has {len(pts)} points; a whole-body scan needs at least "
                             f"{MIN_POINTS}")
    if not markers:
        raise BodyShapeError("no markers: the fit starts from landmark markers (CSV name,x,y,z)")
    unknown = sorted(set(markers) - set(template.landmarks))
    if unknown:
        raise BodyShapeError(f"unknown marker name(s) {', '.join(unknown)}; the template's "
                             f"landmarks are {', '.join(sorted(template.landmarks))}")
    if len(markers) < MIN_MARKERS:
        raise BodyShapeError(f"{len(markers)} markers; the fit needs at least {MIN_MARKERS}, "
                             "spread over the body")
    names = sorted(markers)
    mk = np.array([markers[n] for n in names], float)
    # The similarity to the markers, and every stage after it, is undetermined
    # for markers without depth; test them (not the template's landmarks,
    # which are always spread) before loading the prior or fitting anything.
    # The ratio of singular values is the same in every unit.
    sv = np.linalg.svd(mk - mk.mean(0), compute_uv=False)
    if sv[2] < 0.05 * sv[0]:
        raise BodyShapeError(f"the {len(names)} markers lie (nearly) on a plane or a line; "
                             "give markers spread over the body (front and back, head to feet)")
    prior_path = None
    if isinstance(prior, str) and prior == "default":
        prior = load_prior()
    if prior is not None:
        prior_path = prior[3] if len(prior) > 3 else "given"
    lm_idx = np.array([template.landmarks[n] for n in names])
    base = template.vertices if prior is None else prior[0].reshape(-1, 3)
    src = base[lm_idx]

    # Similarity template -> scan; the unit is what is left of its scale
    # after a plausible body size.
    c, R, t = similarity(src, mk)
    unit, factor = detect_unit(c)
    if unit != "m":
        notes.append(f"scan in {unit}: scaled by {factor:g} to metres")
    scale_body = c * factor          # the body's size relative to the template

    def to_work(x):        # scan frame -> metres, template axes and origin
        return (np.asarray(x, float) - t) @ R * factor

    def to_scan(x):
        return (np.asarray(x, float) / factor) @ R.T + t

    P = to_work(pts)
    N = None if normals is None else np.asarray(normals, float) @ R
    M = to_work(mk)
    resid = np.linalg.norm(M - scale_body * src, axis=1)
    if resid.max() > 0.25:
        raise BodyShapeError(
            f"marker {names[int(resid.argmax())]!r} is {resid.max():.2f} m from where the "
            "template's landmark lands after aligning all markers: mislabelled markers, "
            "or a body not in the standard standing pose")
    tree = cKDTree(P)
    oriented = N is not None
    if not oriented:
        N = estimate_normals(P, tree)
        notes.append("the scan has no normals: estimated from neighbours (unoriented)")
    border = border_points(P, N, tree)

    # Landmark-driven start: the thin-plate warp of the similarity-scaled
    # template through the markers; the affine fields start at identity on it.
    if prior is not None:
        # A body of the shape model fitted to the markers and the scan: most of
        # the way there, with the model's own correspondence.
        rest = fit_prior(prior[0], prior[1], prior[2], lm_idx, M, P,
                         N, tree, border, faces=template.faces, oriented=oriented)
    else:
        rest = scale_body * template.vertices
        if warp:
            rest = thin_plate_warp(scale_body * src, M, rest)
    system = AffineSystem(rest, template.faces)
    rest_n = vertex_normals(rest, template.faces)
    V = template.n_vertices
    T = np.zeros((V, 4, 3))
    T[:, :3, :] = np.eye(3)
    x = system.apply(T)
    faces = template.faces
    total = sum(s.iterations for s in schedule)
    done = 0
    history = []
    accepted = np.zeros(V, bool)
    step = np.inf
    for stage in schedule:
        for _ in range(stage.iterations):
            terms = [system.point_term(lm_idx, np.full(len(names), stage.gamma), M)]
            if stage.alpha > 0:
                xn = vertex_normals(x, faces)
                k = 5
                dist, nn = tree.query(x, k=k, workers=-1)
                q = P[nn[:, 0]]
                qn = N[nn[:, 0]]
                dot = np.einsum("ij,ij->i", xn, qn)
                ok = (dist[:, 0] < stage.max_dist) & ~border[nn[:, 0]]
                # Over a hole the nearest point is on its edge, off to the
                # side of x rather than below it.
                off = x - q
                tang = off - np.einsum("ij,ij->i", off, qn)[:, None] * qn
                ok &= np.linalg.norm(tang, axis=1) < max(tangent_tol, 0.25 * stage.max_dist)
                ok &= (dot > 0.5) if oriented else (np.abs(dot) > 0.5)
                if OCCLUDED_TOL is not None:
                    # A vertex hidden behind another part of the body (inside
                    # an eye socket, the mouth): some other vertex is much
                    # nearer its scan point, which belongs to that one.
                    dq, _ = cKDTree(x).query(q, k=1, workers=-1)
                    ok &= dist[:, 0] < dq + OCCLUDED_TOL
                # Only neighbours close to the nearest (same sheet) are averaged.
                near = dist <= dist[:, :1] + 0.004
                qbar = (P[nn] * near[..., None]).sum(1) / near.sum(1, keepdims=True)
                d = np.einsum("ij,ij->i", qbar - x, qn)
                target = x + d[:, None] * qn
                if DATA_P2P > 0:
                    target = (1 - DATA_P2P) * target + DATA_P2P * qbar
                accepted = ok
                idx = np.flatnonzero(ok)
                terms.append(system.point_term(idx, np.full(len(idx), stage.alpha),
                                               target[idx]))
                # What the data term sees: mean |distance| of accepted matches.
                history.append({"alpha": stage.alpha, "beta": stage.beta,
                                "gamma": stage.gamma, "accepted": int(ok.sum()),
                                "data_rms_mm": round(1000 * float(np.sqrt(np.mean(d[ok] ** 2)))
                                                     if ok.any() else float("nan"), 3)})
            if TANGENT_TIE > 0:
                off = x - rest
                tie = rest + np.einsum("ij,ij->i", off, rest_n)[:, None] * rest_n
                terms.append(system.point_term(np.arange(V), np.full(V, TANGENT_TIE), tie))
            T = system.solve(terms, stage.beta, prior=T)
            x_new = system.apply(T)
            # The 99th percentile: a few fingertips may flip between fingers.
            step = float(np.percentile(np.linalg.norm(x_new - x, axis=1), 99))
            x = x_new
            done += 1
            if history:
                history[-1]["max_step_mm"] = round(1000 * step, 3)
            if progress:
                progress(done, total)

    # Report.
    rng = np.random.default_rng(seed)
    sel = rng.choice(len(P), size=min(check_points, len(P)), replace=False)
    s2f = point_to_mesh_distance(P[sel], x, faces)
    lm_fit = np.linalg.norm(x[lm_idx] - M, axis=1)
    rep = {
        "unit": unit, "scale_to_metres": factor,
        "similarity": {"scale": round(float(scale_body), 5), "rotation": R.round(6).tolist(),
                       "translation_scan_units": t.round(6).tolist()},
        "start": ("shape model " + str(prior_path)) if prior is not None else
                 ("template, thin-plate warped to the markers" if warp else "template"),
        "n_points": int(len(P)), "n_markers": len(names),
        "missing_markers": sorted(set(template.landmarks) - set(names)),
        "border_points": int(border.sum()),
        "accepted_vertices": int(accepted.sum()),
        "accepted_fraction": round(float(accepted.mean()), 4),
        "scan_to_surface": _stats_mm(s2f),
        "marker_to_landmark": _stats_mm(lm_fit),
        "iterations": history,
        "notes": notes,
    }
    if truth is not None:
        tw = to_work(template.check_vertices(truth, "truth"))
        err = np.linalg.norm(x - tw, axis=1)
        rep["truth"] = {
            "correspondence": _stats_mm(err),
            "correspondence_unscanned": _stats_mm(err[~accepted]) if (~accepted).any() else None,
            "landmarks": _stats_mm(np.linalg.norm(x[list(template.landmarks.values())]
                                                  - tw[list(template.landmarks.values())],
                                                  axis=1)),
        }
        floor = point_to_mesh_distance(P[sel], tw, faces)
        rep["truth"]["scan_to_true_surface"] = _stats_mm(floor)
    reasons = []
    if step > 0.005:
        reasons.append(f"the last iteration still moved 1% of the vertices over {1000 * step:.1f} mm")
    if accepted.mean() < 0.4:
        reasons.append(f"only {100 * accepted.mean():.0f}% of the template matched the scan")
    if np.mean(s2f) > 0.01:
        reasons.append(f"mean scan-to-surface distance {1000 * np.mean(s2f):.1f} mm")
    if lm_fit.max() > 0.05:
        reasons.append(f"a landmark ended {1000 * lm_fit.max():.0f} mm from its marker")
    converged = not reasons
    rep["converged"] = converged
    rep["not_converged_because"] = reasons
    body = x.copy()
    body[:, 1] -= body[:, 1].min()
    rep["run_time_s"] = round(time.monotonic() - t0, 2)
    res = FitResult(body, to_scan(x), converged, rep)
    res.accepted = accepted
    return res


def fit_files(scan: str | Path, markers: str | Path, output: str | Path | None = None,
              report: str | Path | None = None, truth: str | Path | None = None,
              frame: str = "body", progress=None, template: Template | None = None,
              prior="default", schedule=DEFAULT_SCHEDULE) -> FitResult:
    """Fit a scan file with its marker CSV; write the fitted body (if converged) and report.

    A fit that does not converge is not written; the report (if asked for)
    is, and a BodyShapeError says why.
    """
    import json

    from bodyshape_app.atomic import staged_files
    from bodyshape_app.meshes import mesh_format, read_body, write_mesh
    from model_builder.scans import read_markers

    template = template or load_template()
    if frame not in ("body", "scan"):
        raise BodyShapeError(f"frame must be body or scan, not {frame!r}")
    out_fmt = mesh_format(output) if output is not None else None
    s = read_scan(scan)
    mk = read_markers(markers)
    tv = None
    if truth is not None:
        tv = read_body(truth, template)
    if isinstance(prior, (str, Path)) and str(prior) != "default":
        prior = load_prior(prior)
    # Stage both outputs before the fit (minutes): an unwritable -o or
    # --report fails now, and the mesh and its report land together.
    with staged_files() as staged:
        tmp_out = staged.add(output) if output is not None else None
        tmp_report = staged.add(report) if report is not None else None
        res = fit_scan(s.points, mk, s.normals, template=template, truth=tv, notes=s.notes,
                       progress=progress, prior=prior, schedule=schedule)
        res.report.update({"scan": str(scan), "markers": str(markers),
                           "truth_file": None if truth is None else str(truth),
                           "output": None, "frame": frame})
        if tmp_out is not None:
            if res.converged:
                write_mesh(tmp_out, res.vertices if frame == "body" else res.scan_vertices,
                           template.faces, fmt=out_fmt, dtype=np.float64)
                res.report["output"] = str(output)
            else:
                staged.drop(tmp_out)
        if tmp_report is not None:
            tmp_report.write_text(json.dumps(res.report, indent=1) + "\n", encoding="utf-8")
    if not res.converged:
        raise BodyShapeError(f"{scan}: the fit did not converge ({'; '.join(res.report['not_converged_because'])}); "
                             "nothing written" + (f", see {report}" if report else ""))
    return res
