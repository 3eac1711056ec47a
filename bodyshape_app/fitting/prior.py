"""The fit's starting shape: a shape-model body fitted to the markers and the scan.

The free-form stages' data term is point-to-plane and their smoothness is
on the transforms, so neither stops the surface sliding along a smooth
limb; a body of the PCA shape model fitted to the markers and the scan
(:func:`fit_prior`) starts most of the way there, with the model's own
correspondence.  Without a model the start is the template, thin-plate
warped through the markers (:func:`thin_plate_warp`).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from bodyshape_app.mesh.geometry import vertex_face_incidence, vertex_normals
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.fitting.correspond import ScanTarget, normals_agree

#: Correspondence / least-squares rounds of the shape-model fit.
PRIOR_ITERATIONS = 8
#: Weight of the |w / stdev|^2 prior: weak, so the data, not the prior,
#: decides the shape.
PRIOR_REG = 0.001
#: Point-to-point share of the data residual: point-to-plane alone lets the
#: body slide along the surface.
PRIOR_P2P = 0.1
#: Weight of the markers against the data matches.
PRIOR_MARKER_WEIGHT = 10.0
#: The mean body's lowest vertices, held on the floor without markers.
SOLE_VERTICES = 40
#: Geman-McClure scale of the point-to-plane residual (metres): it starts
#: loose and tightens each round to its floor.
ROBUST_SCALE = 0.01
ROBUST_SCALE_MIN = 0.004


class ShapePrior(NamedTuple):
    """A PCA shape model as the fit's start: ``body = mean + w @ components``.

    Attributes
    ----------
    mean : (3V,) float
    components : (k, 3V) float
    stdev : (k,) float
        Standard deviation of each weight over the model's population.
    path : str
        Where it came from (for the report).
    """

    mean: np.ndarray
    components: np.ndarray
    stdev: np.ndarray
    path: str = "given"


def load_prior(path: str | Path | None = None) -> ShapePrior:
    """The shape model of a model file (the bundled combined model by default)."""
    m = ShapeModel.load(path if path is not None else "all")
    return ShapePrior(m.mean, m.components, m.stdev, str(m.path))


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

    Returns
    -------
    (m, 3) float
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
              lm_idx: np.ndarray, markers: np.ndarray, scan: ScanTarget | None = None,
              faces: np.ndarray | None = None, iterations: int = PRIOR_ITERATIONS,
              reg: float = PRIOR_REG, p2p: float = PRIOR_P2P, max_dist: float = 0.05,
              robust_scale: float = ROBUST_SCALE, floor: float | None = None) -> np.ndarray:
    """Fit a PCA body model to markers (and the scan): the fit's starting shape.

    Minimises wm^2 |y_lm(w) + d - markers|^2
    + sum_accepted r_i [(n_i . (y_i - q_i))^2 + p2p |y_i - q_i|^2]
    + reg * |w / stdev|^2 over the weights w and a translation d, with
    y = y(w) + d; linear in (w, d), so each iteration is one small dense
    solve.  The matches q_i (nearest scan points, n_i their normals) are
    recomputed from the current body each iteration (alternating
    correspondence / least squares); a match is rejected when far, on a
    hole's border or (given ``faces``) with a normal that disagrees with the
    body's, and r_i is a robust (Geman-McClure) weight of the point-to-plane
    residual.

    Parameters
    ----------
    mean : (3V,) float
    components : (k, 3V) float
    stdev : (k,) float
    lm_idx : (n,) int
        The markers' landmark vertices.
    markers : (n, 3) float
        Work frame (metres, the template's axes).
    scan : ScanTarget, optional
        Without it, the body fitted to the markers alone.
    faces : (F, 3) int, optional
        The body's triangles, for the normal test.
    max_dist, robust_scale : float
        Matches farther than ``max_dist`` (metres) are rejected; the robust
        weight's scale starts at ``robust_scale`` and shrinks each iteration
        (a start without markers is centimetres off: both larger).
    floor : float, optional
        Height (work frame) of the floor the body stands on: the soles (the
        mean body's lowest vertices) are held there.  Without markers
        nothing else fixes the body's height above the floor: the scan's
        walls are vertical, and point-to-plane matches slide along them.

    Returns
    -------
    (V, 3) float
        The body y(w) + d.
    """
    V = len(mean) // 3
    C = components.reshape(len(components), V, 3)
    mu = mean.reshape(V, 3)
    k = len(components)

    def block(idx):          # (3n, k+3) design of vertices idx
        Bw = C[:, idx, :].transpose(1, 2, 0).reshape(-1, k)
        Bd = np.tile(np.eye(3), (len(idx), 1))
        return np.hstack([Bw, Bd])

    wmark = PRIOR_MARKER_WEIGHT
    A_m = block(lm_idx)
    b_m = (markers - mu[lm_idx]).ravel()
    if floor is not None:
        # One row: the soles' mean height is the floor's.
        soles = np.argsort(mu[:, 1])[:SOLE_VERTICES]
        A_f = block(soles).reshape(len(soles), 3, k + 3)[:, 1, :].mean(0, keepdims=True)
        A_m = np.vstack([A_m, A_f * np.sqrt(len(soles))])
        b_m = np.r_[b_m, (floor - mu[soles, 1].mean()) * np.sqrt(len(soles))]
    R = np.diag(np.r_[np.sqrt(reg) / stdev, np.zeros(3)])
    sol = np.linalg.lstsq(np.vstack([wmark * A_m, R]),
                          np.r_[wmark * b_m, np.zeros(k + 3)], rcond=None)[0]
    y = mu + np.einsum("k,kvc->vc", sol[:k], C) + sol[k:]
    if scan is None:
        return y
    B = block(np.arange(V)).reshape(V, 3, k + 3)
    incidence = None if faces is None else vertex_face_incidence(faces, V)
    scale = robust_scale
    for _ in range(iterations):
        dist, nn = scan.tree.query(y, k=1, workers=-1)
        ok = (dist < max_dist) & ~scan.border[nn]
        if faces is not None:
            yn = vertex_normals(y, faces, incidence)
            ok &= normals_agree(np.einsum("ij,ij->i", yn, scan.normals[nn]), scan.oriented)
        q, n, Bi = scan.points[nn[ok]], scan.normals[nn[ok]], B[ok]
        r_pl = np.einsum("nc,nc->n", n, y[ok] - q)
        rw = 1.0 / (1.0 + (r_pl / scale) ** 2)       # sqrt of the Geman-McClure weight
        A_d = rw[:, None] * np.einsum("nc,nck->nk", n, Bi)
        b_d = rw * np.einsum("nc,nc->n", n, q - mu[ok])
        rows = [wmark * A_m, A_d, R]
        rhs = [wmark * b_m, b_d, np.zeros(k + 3)]
        if p2p > 0:
            s = np.sqrt(p2p) * rw[:, None]
            rows.append((s[:, :, None] * Bi).reshape(-1, k + 3))
            rhs.append((s * (q - mu[ok])).ravel())
        sol = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        y = mu + np.einsum("k,kvc->vc", sol[:k], C) + sol[k:]
        scale = max(ROBUST_SCALE_MIN, 0.7 * scale)
    return y


def start_shape(template_vertices: np.ndarray, faces: np.ndarray, lm_idx: np.ndarray,
                markers: np.ndarray, body_scale: float, prior: ShapePrior | None,
                scan: ScanTarget, warp: bool = True) -> np.ndarray:
    """The body the free-form stages start from, in the work frame.

    Parameters
    ----------
    template_vertices : (V, 3) float
    faces : (F, 3) int
    lm_idx : (n,) int
    markers : (n, 3) float
        Work frame.
    body_scale : float
        The body's size relative to the template (from the alignment).
    prior : ShapePrior or None
        The shape model fitted to the markers and the scan; None: the
        scaled template, thin-plate warped to the markers if ``warp``.
    scan : ScanTarget

    Returns
    -------
    (V, 3) float
    """
    if prior is not None:
        return fit_prior(prior.mean, prior.components, prior.stdev, lm_idx, markers, scan,
                         faces=faces)
    rest = body_scale * template_vertices
    if warp:
        rest = thin_plate_warp(body_scale * template_vertices[lm_idx], markers, rest)
    return rest


def start_label(prior: ShapePrior | None, warp: bool) -> str:
    """What the fit started from, for the report."""
    if prior is not None:
        return "shape model " + str(prior.path)
    return "template, thin-plate warped to the markers" if warp else "template"
