"""The articulated start: the shape model and a pose fitted together to a scan.

A person stands as they stood, not as the template does: arms lower or
higher, elbows bent, head turned.  A body of the shape model in the rest
pose cannot reach such a scan, so the start of a markerless fit is the
shape model's body *posed* by the rig (:mod:`bodyshape_app.rig`): its
weights w, a rotation of each of :data:`FIT_BONES` and the whole body's
rotation and translation, fitted by Gauss-Newton to the scan.

The body is ``rest(w) = mean + w @ components``; its skeleton comes from
its own vertices (the rig's joint regressor) and its skin follows the
bones by linear blend skinning.  Each fitted bone b turns by a rotation
G_b given in the rest body's frame, carried by its parent: the bone's
posed rotation is ``D_b = D_parent @ G_b`` and its head is carried
rigidly from its parent's (``jp_b = jp_p + D_p (j_b - j_p)``), so the skin
matrix of every bone is ``[D_b | jp_b - D_b j_b]``, which needs no bone
roll; the rig's own per-bone rotations (its pose-file basis) are
``W_b^T G_b W_b`` for the rest frame W_b (:func:`pose_basis_of`).

Data: both directions, as a scan has holes (under the arms, between the
legs) and the body has parts the scan does not (nothing behind it):
every body vertex to its nearest scan point (point-to-plane on the scan's
normal, the far, border and back-facing ones dropped) and a sample of the
scan's points to their nearest body vertex (point-to-plane on the body's
normal), each weighed by a robust (Geman-McClure) weight whose scale
tightens each round.  Point-to-point terms are left out on purpose: next
to a hole the nearest point is on its edge, and pulling vertices there
slid the forearms 2-3 cm up the arm on simulated scans (1 mm without).  Weak priors keep the shape near the
population and the joints near rest where the scan says nothing; the
soles stay on the floor.

Per round one dense solve of about 100 unknowns; the Jacobian of the skin
is analytic: a world-frame turn e_b of bone b moves a vertex by
``e_b x u_vb`` with ``u_vb`` the vertex's position carried by the bones
below b, less their weight times b's head.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from bodyshape_app.mesh.geometry import vertex_face_incidence, vertex_normals
from bodyshape_app.rig.skeleton import Rig, load_rig
from model_builder.fitting.correspond import ScanTarget, normals_agree
from model_builder.fitting.prior import SOLE_VERTICES

#: The bones whose rotations are fitted (the default rig's names): spine,
#: neck and head, each side's shoulder girdle, shoulder, elbow, wrist, hip,
#: knee and ankle.  The root carries the whole body's turn and shift.  The
#: twist bones between them (upperarm02, lowerarm02, upperleg02, ...) and
#: the fingers and toes follow their parents.
FIT_BONES = ("root", "spine04", "spine02", "neck01", "head",
             *(f"{b}.{s}" for s in "LR" for b in ("clavicle", "upperarm01", "lowerarm01",
                                                  "wrist", "upperleg01", "lowerleg01", "foot")))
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
#: Prior weights, in squared metres of data residual per match: a shape
#: weight of one population standard deviation costs as much as
#: SHAPE_REG (m^2) on every match, shared by the k weights; a bone's turn
#: of one radian costs POSE_REG on every match, shared by the bones; the
#: soles' height (metres) off the floor is weighed as FLOOR_WEIGHT matches.
SHAPE_REG = 1e-7
POSE_REG = 1e-6
LEAN_REG = 1e-3
#: How firmly each bone is held at rest (times POSE_REG), about its hinge
#: axis (across the bone, in the body's frontal plane: a knee's or elbow's
#: flexion), its own length (twist) and the third axis (a knee bending
#: sideways).  A knee or elbow hinges and barely does anything else (a
#: forearm twists some); a shoulder is a ball joint, held alike about every
#: axis; a hip's twist is seen only from the thigh's cross-section; a scan
#: sees a hand and a foot from few points while a wrist's or ankle's turn
#: moves many vertices (a quarter of the template's are the hands'), and a
#: foot stands flat; the spine bends little in a standing scan, and a bend
#: there trades off against the shape's height.
STIFFNESS = {"lowerleg01": (1.0, 100.0, 1000.0), "lowerarm01": (1.0, 10.0, 1000.0),
             "upperleg01": (1.0, 10.0, 1.0),
             "clavicle": (3.0, 10.0, 3.0), "spine04": (10.0, 10.0, 10.0),
             "spine02": (10.0, 10.0, 10.0), "neck01": (3.0, 3.0, 3.0),
             "wrist": (30.0, 30.0, 30.0), "foot": (100.0, 100.0, 100.0)}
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


class Articulated:
    """A shape model on a rig: rest bodies, their skeletons and skins, and their Jacobians.

    Parameters
    ----------
    mean : (3V,) float
    components : (k, 3V) float
    stdev : (k,) float
    faces : (F, 3) int
    rig : Rig, optional
        The default rig by default (:data:`FIT_BONES` are its names).
    """

    def __init__(self, mean, components, stdev, faces, rig: Rig | None = None):
        self.rig = rig or load_rig("default")
        r = self.rig
        V = len(mean) // 3
        self.V, self.k = V, len(components)
        self.mu = np.asarray(mean, float).reshape(V, 3)
        self.C = np.asarray(components, float).reshape(self.k, V, 3)
        self.stdev = np.asarray(stdev, float)
        self.faces = faces
        self.incidence = vertex_face_incidence(faces, V)
        B = r.n_bones
        self.B = B
        self.heads = r.regressor[:B]
        # d(head)/dw: (B, 3, k).
        self.dheads = (self.heads @ self.C.transpose(1, 0, 2).reshape(V, -1)) \
            .reshape(B, self.k, 3).transpose(0, 2, 1)
        self.fit = np.array([r.bone(n) for n in FIT_BONES])
        self.joints, self.weights = r.skin_joints, r.skin_weights
        # Skin weights as a (V, B) matrix, and each fitted bone's share of
        # every vertex (its subtree's weights), (V, nF).
        self.S = sp.csr_matrix((self.weights.ravel(), self.joints.ravel(),
                                np.arange(0, 4 * V + 1, 4)), shape=(V, B))
        self.below = np.stack([r.subtree(r.bone_names[b]) for b in self.fit], axis=1)  # (B, nF)
        inside = self.below[self.joints].astype(float)                # (V, 4, nF)
        self.inside_t = np.ascontiguousarray(inside.transpose(0, 2, 1))
        self.share = np.einsum("vk,vkf->vf", self.weights, inside)
        self.C_t = np.ascontiguousarray(self.C.transpose(1, 2, 0))      # (V, 3, k)
        self.soles = np.argsort(self.mu[:, 1])[:SOLE_VERTICES]
        # The parent's index of each fitted bone (-1 for the root).
        self.fit_parent = r.parents[self.fit]
        self.stiffness = np.array([STIFFNESS.get(n.split(".")[0], (1.0, 1.0, 1.0))
                                   for n in FIT_BONES])
        # Each fitted bone's hinge, length and third axis on the mean body.
        sk = self.rig.skeleton(self.mu)
        along = sk.tails[self.fit] - sk.heads[self.fit]
        along /= np.linalg.norm(along, axis=1, keepdims=True)
        hinge = np.cross(along, [0.0, 0.0, 1.0])
        small = np.linalg.norm(hinge, axis=1) < 0.3          # a bone pointing forward
        hinge[small] = [1.0, 0.0, 0.0]
        hinge -= np.einsum("bi,bi->b", hinge, along)[:, None] * along
        hinge /= np.linalg.norm(hinge, axis=1, keepdims=True)
        self.axes = np.stack([hinge, along, np.cross(hinge, along)], axis=2)  # (nF, 3, 3)

    def rest(self, w: np.ndarray) -> np.ndarray:
        """(V, 3) the rest body of weights w (k,)."""
        return self.mu + np.einsum("k,kvc->vc", w, self.C)

    def kinematics(self, rest: np.ndarray, G: np.ndarray, shift: np.ndarray):
        """Posed bone rotations D (B, 3, 3), heads jp (B, 3) and rest heads j (B, 3).

        ``G`` (B, 3, 3) are the bones' turns in the rest frame, ``shift``
        (3,) the root head's move.
        """
        j = self.heads @ rest
        D = np.empty((self.B, 3, 3))
        jp = np.empty((self.B, 3))
        for b, p in enumerate(self.rig.parents):
            if p < 0:
                D[b], jp[b] = G[b], j[b] + shift
            else:
                D[b] = D[p] @ G[b]
                jp[b] = jp[p] + D[p] @ (j[b] - j[p])
        return D, jp, j

    def skin_matrices(self, rest, G, shift) -> np.ndarray:
        """(B, 3, 4) each bone's skin matrix ``[D_b | jp_b - D_b j_b]``."""
        D, jp, j = self.kinematics(rest, G, shift)
        return np.concatenate([D, (jp - np.einsum("bij,bj->bi", D, j))[:, :, None]], axis=2)

    def pose(self, rest, G, shift):
        """(posed (V, 3), carried (V, 4, 3), D, jp, j): the body skinned to pose G.

        ``carried[v, i]`` is vertex v carried by its i-th influence's bone.
        """
        D, jp, j = self.kinematics(rest, G, shift)
        t = jp - np.einsum("bij,bj->bi", D, j)
        carried = (D[self.joints] @ rest[:, None, :, None])[..., 0] + t[self.joints]
        posed = np.einsum("vk,vki->vi", self.weights, carried)
        return posed, carried, D, jp, j

    def linearize(self, carried, D, jp) -> Linearization:
        """The posed body's first-order response to the parameters at this pose.

        Parameters are ordered [w (k), e_b (3 per fitted bone), shift (3)],
        ``e_b`` a world-frame turn of fitted bone b (and all below it) about
        its posed head.
        """
        # u_vb = sum over the influences below b of weight * carried - share * head_b:
        # a turn e_b moves vertex v by e_b x u_vb.
        u = self.inside_t @ (self.weights[:, :, None] * carried) \
            - self.share[:, :, None] * jp[self.fit][None]
        # Shape: each bone turns its share of the rest change (D_b C_v), and
        # its head's move is carried down the tree (dt_b = djp_b - D_b dj_b).
        djp = np.empty((self.B, 3, self.k))
        for b, p in enumerate(self.rig.parents):
            djp[b] = self.dheads[b] if p < 0 else djp[p] + D[p] @ (self.dheads[b] - self.dheads[p])
        dt = djp - np.einsum("bij,bjk->bik", D, self.dheads)
        A = np.einsum("vk,vkij->vij", self.weights, D[self.joints])        # (V, 3, 3)
        Sdt = (self.S @ dt.reshape(self.B, -1)).reshape(self.V, 3, self.k)
        return Linearization(self, u, A, Sdt)


@dataclass
class Linearization:
    """d(posed vertex)/d(parameters) at one pose, projected on directions on demand.

    Attributes
    ----------
    model : Articulated
    u : (V, nF, 3) float
        A turn e_b of fitted bone b moves vertex v by ``e_b x u[v, b]``.
    A : (V, 3, 3) float
        Each vertex's blended skin rotation (applied to a rest change).
    Sdt : (V, 3, k) float
        Each vertex's move through its bones' heads, per shape weight.
    """

    model: Articulated
    u: np.ndarray
    A: np.ndarray
    Sdt: np.ndarray

    @property
    def n(self) -> int:
        """Number of parameters."""
        return self.model.k + 3 * len(self.model.fit) + 3

    def rows(self, vertices: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(m, n) d(direction . posed vertex)/d(parameters) for vertices (m,) and directions (m, 3)."""
        v, d = vertices, directions
        shape = ((np.einsum("mji,mj->mi", self.A[v], d))[:, None, :] @ self.model.C_t[v])[:, 0] \
            + (d[:, None, :] @ self.Sdt[v])[:, 0]
        pose = np.cross(self.u[v], d[:, None, :]).reshape(len(v), -1)
        return np.concatenate([shape, pose, d], axis=1)


def _step_rotations(G, D, fit, fit_parent, e):
    """Apply world-frame turns e (nF, 3) of the fitted bones to their rest-frame turns G."""
    G = G.copy()
    for i, (b, p) in enumerate(zip(fit, fit_parent)):
        Dp = np.eye(3) if p < 0 else D[p]
        # A turn about the world axis e of the posed bone is a turn about
        # Dp^T e in the frame its parent carries.
        G[b] = Rotation.from_rotvec(Dp.T @ e[i]).as_matrix() @ G[b]
    return G


def fit_articulated(model: Articulated, scan: ScanTarget, w0: np.ndarray | None = None,
                    floor: float | None = None, iterations: int = ITERATIONS,
                    shape_only: int = SHAPE_ONLY, scan_samples: int = SCAN_SAMPLES,
                    seed: int = 0) -> ArticulatedFit:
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
            rhs.append(np.sqrt(FLOOR_WEIGHT) * np.array([floor - y[m.soles, 1].mean()]))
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
        G = _step_rotations(G, D, m.fit, m.fit_parent, e)
        shift = shift + x[k + 3 * nF:]
        history.append({"iteration": it, "body_to_scan": int(ok.sum()),
                        "scan_to_body": int(ok2.sum()),
                        "mean_mm": round(1000 * float(np.mean(np.abs(r_pl))), 2),
                        "scan_mean_mm": round(1000 * float(np.mean(np.abs(r2))), 2)})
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
