"""The articulated start: the shape model and a pose fitted together to a scan.

A person stands as they stood, not as the template does: arms lower or
higher, elbows bent, head turned.  A body of the shape model in the rest
pose cannot reach such a scan, so the start of a markerless fit is the
shape model's body *posed* by the rig (:mod:`.posed_model`): its weights
w, a turn of each of its fitted bones and the whole body's turn and shift,
fitted by Gauss-Newton to the scan; then :func:`unpose` takes the
registered body back to the rest pose, and :class:`FittedPose` is the pose
as a pose file (the rig's per-bone rotations ``W_b^T G_b W_b`` for the rest
frame W_b: :func:`pose_basis_of`) and as angles for the report.

Data: both directions, as a scan has holes (under the arms, between the
legs) and the body has parts the scan does not (nothing behind it):
every body vertex to its nearest scan point (point-to-plane on the scan's
normal, the far, border and back-facing ones dropped) and a sample of the
scan's points to their nearest body vertex (point-to-plane on the body's
normal), each weighed by a robust (Geman-McClure) weight whose scale
tightens each round.  Point-to-point terms are left out on purpose: next
to a hole the nearest point is on its edge, and pulling vertices there
slid the forearms 2-3 cm up the arm on simulated scans (1 mm without).
Weak priors keep the shape near the population and the joints near rest
(anatomically: :data:`~.posed_model.STIFFNESS`) where the scan says
nothing; the soles stay on the floor.  Per round one dense solve of about
100 unknowns on the analytic Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from bodyshape_app.fitting.correspond import ScanTarget, normals_agree
from bodyshape_app.fitting.posed_model import Articulated, step_rotations
from bodyshape_app.mesh.geometry import vertex_normals

#: Gauss-Newton rounds, the first of them with the pose held at rest: a
#: pose fitted to a body of the wrong shape leans and bends to make up for
#: it, and stays there.
ITERATIONS = 36
SHAPE_ONLY = 8
#: Matches farther than this (metres) are dropped: loose at first (a limb
#: may start 10 cm off), then tighter.
MAX_DIST_START, MAX_DIST_END = 0.15, 0.04
#: Geman-McClure scale of the residual, metres: from loose to tight.
ROBUST_START, ROBUST_END = 0.05, 0.004
#: Scan points matched to the body each round.
SCAN_SAMPLES = 8000
#: Prior weights, in squared metres of data residual per match (so they
#: weigh the same whatever the scan's density): each shape weight of one
#: population standard deviation costs SHAPE_REG per match; each bone's
#: turn of one radian about each of its axes POSE_REG per match times its
#: stiffness (:data:`~.posed_model.STIFFNESS`), the whole body's lean
#: LEAN_REG; the soles' mean height off the floor (metres) is weighed as
#: FLOOR_WEIGHT matches.
SHAPE_REG = 1e-7
POSE_REG = 1e-6
LEAN_REG = 1e-3
FLOOR_WEIGHT = 4000.0
#: Levenberg-Marquardt damping of each step (a share of each unknown's own
#: curvature: the shape weights' columns are far smaller than the turns').
DAMPING = 1e-3


@dataclass
class ArticulatedFit:
    """The shape model's body and pose fitted to a scan, in the work frame.

    Attributes
    ----------
    weights : (k,) float
        Shape weights: ``rest = mean + weights @ components``.
    rest : (V, 3) float
        The rest-pose body.
    rotations : (B, 3, 3) float
        Each bone's turn G_b in the rest body's frame (identity for bones
        not fitted); the root's is the whole body's turn.
    translation : (3,) float
        The whole body's shift (of the root's head).
    posed : (V, 3) float
        The body in the scan's pose (work frame).
    skin : (B, 3, 4) float
        Each bone's skin matrix (rest to posed).
    history : list of dict
        Per round: matches both ways, mean distances (mm).
    """

    weights: np.ndarray
    rest: np.ndarray
    rotations: np.ndarray
    translation: np.ndarray
    posed: np.ndarray
    skin: np.ndarray
    history: list


def fit_articulated(model: Articulated, scan: ScanTarget, w0: np.ndarray | None = None,
                    floor: float | None = None, iterations: int = ITERATIONS,
                    shape_only: int = SHAPE_ONLY, scan_samples: int = SCAN_SAMPLES,
                    seed: int = 0, progress=None) -> ArticulatedFit:
    """Fit shape weights, bone turns and the body's placement to a scan (work frame).

    Parameters
    ----------
    model : Articulated
    scan : ScanTarget
        The scan in the work frame (metres, the template's axes, roughly
        placed: within a few centimetres and a few degrees).
    w0 : (k,) float, optional
        Starting weights (the population's average body by default).
    floor : float, optional
        The floor's height: the rest body's soles are held on it.
    iterations, shape_only : int
        Rounds in all, and the first of them with the pose held at rest.
    scan_samples : int
        Scan points matched to the body each round.
    progress : callable(done, total), optional
        Called after each round (it may raise to stop the fit).

    Returns
    -------
    ArticulatedFit
    """
    m = model
    k, nF = m.k, len(m.fit)
    w = np.zeros(k) if w0 is None else np.asarray(w0, float).copy()
    G = np.tile(np.eye(3), (m.B, 1, 1))
    shift = np.zeros(3)
    rng = np.random.default_rng(seed)
    sample = rng.choice(len(scan.points), size=min(scan_samples, len(scan.points)),
                        replace=False)
    sp_pts, sp_nrm = scan.points[sample], scan.normals[sample]
    history = []
    for it in range(iterations):
        frac = it / max(1, iterations - 1)
        max_dist = MAX_DIST_START * (MAX_DIST_END / MAX_DIST_START) ** frac
        scale = ROBUST_START * (ROBUST_END / ROBUST_START) ** frac
        # The first rounds fit the shape and the body's placement alone (the
        # pose held at rest), as a standing person's scan is mostly their
        # shape; then the pose joins.
        with_pose = it >= shape_only
        rest = m.rest(w)
        y, carried, D, jp, _ = m.pose(rest, G, shift)
        yn = vertex_normals(y, m.faces, m.incidence)
        lin = m.linearize(carried, D, jp)
        n = lin.n
        # Body to scan (queries bounded: a far vertex is dropped anyway).
        dist, nn = scan.tree.query(y, k=1, distance_upper_bound=max_dist, workers=-1)
        ok = np.isfinite(dist)
        nn = np.where(ok, nn, 0)
        ok &= ~scan.border[nn]
        ok &= normals_agree(np.einsum("ij,ij->i", yn, scan.normals[nn]), scan.oriented)
        vi1 = np.flatnonzero(ok)
        q, qn = scan.points[nn[ok]], scan.normals[nn[ok]]
        r_pl = np.einsum("ic,ic->i", qn, y[ok] - q)
        rw = 1.0 / (1.0 + (r_pl / scale) ** 2)
        Ja = rw[:, None] * lin.rows(vi1, qn)
        ba = -rw * r_pl
        # Scan to body.
        dist2, vi = cKDTree(y).query(sp_pts, k=1, distance_upper_bound=max_dist, workers=-1)
        ok2 = np.isfinite(dist2)
        vi = np.where(ok2, vi, 0)
        ok2 &= normals_agree(np.einsum("ij,ij->i", yn[vi], sp_nrm), scan.oriented)
        v2, p2 = vi[ok2], sp_pts[ok2]
        r2 = np.einsum("ic,ic->i", yn[v2], y[v2] - p2)
        rw2 = 1.0 / (1.0 + (r2 / scale) ** 2)
        # The two directions weigh alike whatever their counts.
        s2 = np.sqrt(max(1, ok.sum()) / max(1, ok2.sum()))
        Jc = (s2 * rw2)[:, None] * lin.rows(v2, yn[v2])
        bc = -s2 * rw2 * r2
        rows, rhs = [Ja, Jc], [ba, bc]
        # Priors, scaled by the matches' count (so they weigh the same
        # whatever the scan's density): the shape near the population, each
        # turn (the root's too: the scan was stood upright) near rest.
        nd = float(max(1, ok.sum()))
        Rs = np.zeros((k, n))
        Rs[:, :k] = np.diag(np.sqrt(SHAPE_REG * nd) / m.stdev)
        rows.append(Rs)
        rhs.append(-np.sqrt(SHAPE_REG * nd) * w / m.stdev)
        theta = np.stack([Rotation.from_matrix(G[b]).as_rotvec() for b in m.fit])
        # Each turn's rotation vector (theta + Dp^T e to first order), on
        # the bone's own axes.
        Rp = np.zeros((3 * nF, n))
        proj = np.einsum("fij->fji", m.axes)                            # (nF, 3, 3): F^T
        for i, p in enumerate(m.fit_parent):
            Rp[3 * i:3 * i + 3, k + 3 * i:k + 3 * i + 3] = proj[i] @ (np.eye(3) if p < 0
                                                                       else D[p].T)
        lam = np.sqrt(POSE_REG * nd * m.stiffness.ravel())
        target = np.einsum("fij,fj->fi", proj, theta).ravel()
        # The scan was stood upright on its floor: the whole body's lean is
        # held firmly (the shape model's components can lean it too, and
        # the two would drift together), its heading loosely.
        Rp[:3] = 0.0
        Rp[:3, k:k + 3] = np.eye(3)
        target[:3] = theta[0]
        lam[:3] = np.sqrt(nd * np.array([LEAN_REG, POSE_REG, LEAN_REG]))
        rows.append(lam[:, None] * Rp)
        rhs.append(-lam * target)
        if floor is not None:
            Jf = lin.rows(m.soles, np.tile([0.0, 1.0, 0.0], (len(m.soles), 1))).mean(0,
                                                                                  keepdims=True)
            rows.append(np.sqrt(FLOOR_WEIGHT) * Jf)
            # The body's lowest point stands on the floor (the soles' mean is
            # the handle that moves it: held on the floor itself, the soles'
            # lowest vertices would sink into it).
            rhs.append(np.sqrt(FLOOR_WEIGHT) * np.array([floor - y[:, 1].min()]))
        A = np.vstack(rows)
        b = np.concatenate(rhs)
        active = np.ones(n, bool)
        if not with_pose:
            active[k + 3:k + 3 * nF] = False           # all turns but the root's
        A = A[:, active]
        H = A.T @ A
        H[np.diag_indices(len(H))] *= 1.0 + DAMPING          # Marquardt: per unknown's scale
        x = np.zeros(n)
        x[active] = np.linalg.solve(H, A.T @ b)
        w = w + x[:k]
        e = x[k:k + 3 * nF].reshape(nF, 3)
        G = step_rotations(G, D, m.fit, m.fit_parent, e)
        shift = shift + x[k + 3 * nF:]
        history.append({"iteration": it, "body_to_scan": int(ok.sum()),
                        "scan_to_body": int(ok2.sum()),
                        "mean_mm": round(1000 * float(np.mean(np.abs(r_pl))), 2),
                        "scan_mean_mm": round(1000 * float(np.mean(np.abs(r2))), 2)})
        if progress:
            progress(it + 1, iterations)
    rest = m.rest(w)
    posed = m.pose(rest, G, shift)[0]
    return ArticulatedFit(w, rest, G, shift, posed, m.skin_matrices(rest, G, shift), history)


def unpose(model: Articulated, posed: np.ndarray, rotations: np.ndarray,
           translation: np.ndarray, start_rest: np.ndarray, rounds: int = 8) -> np.ndarray:
    """The rest-pose body whose skin, posed by ``rotations``, is ``posed`` (V, 3).

    Each vertex's blended skin matrix is inverted (linear blend skinning is
    an invertible affine map per vertex); the skeleton is the unposed
    body's own, so the inversion is repeated a few rounds from
    ``start_rest`` (the articulated fit's rest body).

    Returns
    -------
    (V, 3) float
    """
    rest = np.asarray(start_rest, float)
    for _ in range(rounds):
        M = model.skin_matrices(rest, rotations, translation)
        blend = np.einsum("vk,vkij->vij", model.weights, M[model.joints])
        rest = np.linalg.solve(blend[:, :, :3], (posed - blend[:, :, 3])[..., None])[..., 0]
    return rest


def pose_basis_of(model: Articulated, rest: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """(B, 3, 3) each bone's rotation in its own rest frame (the rig's pose basis).

    ``W_b^T G_b W_b`` for the bone's rest frame W_b on this body: what a
    pose file holds, so :func:`bodyshape_app.rig.poses.pose_body` with it
    reproduces the fitted pose (the root's turn, the whole body's, left out).
    """
    W = model.rig.skeleton(rest).rest[:, :3, :3]
    G = rotations.copy()
    G[model.fit[0]] = np.eye(3)
    return np.einsum("bji,bjk,bkl->bil", W, G, W)


@dataclass
class FittedPose:
    """The pose a scan was fitted in.

    Attributes
    ----------
    rig : str
        The rig whose bones are turned.
    turns : dict of str to (3, 3) float
        Each fitted bone's turn in the body's rest frame (+X the body's
        left, +Y up, +Z front), carried by its parent.
    basis : dict of str to (3, 3) float
        The same turns in each bone's own rest frame: a pose file's
        rotations (:mod:`bodyshape_app.rig.poses`).
    body_turn : (3, 3) float
        The whole body's turn (lean) beyond the scan's placement.
    """

    rig: str
    turns: dict
    basis: dict
    body_turn: np.ndarray

    def pose(self):
        """The fitted pose as a :class:`~bodyshape_app.rig.poses.Pose` (poses any body)."""
        from bodyshape_app.rig.poses import Pose
        return Pose("fitted", self.rig, dict(self.basis))

    def pose_document(self, description: str = "") -> dict:
        """The fitted pose in the project's pose-file schema (quaternions [w, x, y, z])."""
        rot = {}
        for name, r in self.basis.items():
            x, y, z, w = Rotation.from_matrix(r).as_quat()
            rot[name] = {"quaternion": [round(float(c), 8) for c in (w, x, y, z)]}
        doc = {"rig": self.rig, "units": "degrees", "rotations": rot}
        if description:
            doc["description"] = description
        return doc

    def report(self) -> dict:
        """Degrees: each fitted bone's turn (its angle, and as a rotation vector in the
        body's frame: about X forward and back, Y turning, Z sideways) and the body's lean."""
        def angles(r):
            v = np.degrees(Rotation.from_matrix(r).as_rotvec())
            return {"angle_deg": round(float(np.linalg.norm(v)), 2),
                    "rotation_vector_deg": [round(float(c), 2) for c in v]}
        return {"rig": self.rig, "body_lean": angles(self.body_turn),
                "bones": {n: angles(r) for n, r in self.turns.items()}}


def fitted_pose(model: Articulated, rest: np.ndarray, fit: ArticulatedFit) -> FittedPose:
    """The :class:`FittedPose` of an articulated fit, its bases on the rest body ``rest``."""
    basis = pose_basis_of(model, rest, fit.rotations)
    names = [model.rig.bone_names[b] for b in model.fit[1:]]
    return FittedPose(model.rig.name,
                      {n: fit.rotations[b] for n, b in zip(names, model.fit[1:])},
                      {n: basis[b] for n, b in zip(names, model.fit[1:])},
                      fit.rotations[model.fit[0]])
