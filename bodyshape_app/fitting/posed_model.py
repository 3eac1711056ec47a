"""The shape model on a rig: posed bodies by linear blend skinning, and their Jacobian.

The body is ``rest(w) = mean + w @ components``; its skeleton comes from
its own vertices (the rig's joint regressor) and its skin follows the
bones by linear blend skinning.  Each fitted bone b (:data:`FIT_BONES`)
turns by a rotation G_b given in the rest body's frame, carried by its
parent: the bone's posed rotation is ``D_b = D_parent @ G_b`` and its head
is carried rigidly from its parent's (``jp_b = jp_p + D_p (j_b - j_p)``), so
the skin matrix of every bone is ``[D_b | jp_b - D_b j_b]``, which needs no
bone roll.  A world-frame turn e_b of bone b moves a vertex by
``e_b x u_vb``, ``u_vb`` the vertex's position carried by the bones below
b less their weight times b's head: the Jacobian is analytic
(:meth:`Articulated.linearize`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from bodyshape_app.fitting.prior import SOLE_VERTICES
from bodyshape_app.mesh.geometry import vertex_face_incidence
from bodyshape_app.rig.skeleton import Rig, load_rig

#: The bones whose rotations are fitted (the default rig's names): spine,
#: neck and head, each side's shoulder girdle, shoulder, elbow, wrist, hip,
#: knee and ankle.  The root carries the whole body's turn and shift.  The
#: twist bones between them (upperarm02, lowerarm02, upperleg02, ...) and
#: the fingers and toes follow their parents.
FIT_BONES = ("root", "spine04", "spine02", "neck01", "head",
             *(f"{b}.{s}" for s in "LR" for b in ("clavicle", "upperarm01", "lowerarm01",
                                                  "wrist", "upperleg01", "lowerleg01", "foot")))
#: How firmly each bone is held at rest (times the fit's POSE_REG), about its hinge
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
             "clavicle": (3.0, 10.0, 3.0), "spine04": (100.0, 100.0, 100.0),
             "spine02": (100.0, 100.0, 100.0), "neck01": (30.0, 30.0, 30.0),
             "wrist": (30.0, 30.0, 30.0), "foot": (100.0, 100.0, 100.0)}


def carried_bones(parents: np.ndarray, heads: np.ndarray, turns: np.ndarray,
                  shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each bone turned by its turn and carried by its parent: posed rotations and heads.

    Parameters
    ----------
    parents : (B,) int
        Parents first, -1 for the root.
    heads : (B, 3) float
        Rest bone heads.
    turns : (B, 3, 3) float
        Each bone's turn G_b in the rest body's frame.
    shift : (3,) float
        The root head's move.

    Returns
    -------
    D : (B, 3, 3) float
        ``D_b = D_parent @ G_b``.
    jp : (B, 3) float
        Posed heads, ``jp_b = jp_p + D_p (j_b - j_p)``.
    """
    D = np.empty((len(parents), 3, 3))
    jp = np.empty((len(parents), 3))
    for b, p in enumerate(parents):
        if p < 0:
            D[b], jp[b] = turns[b], heads[b] + shift
        else:
            D[b] = D[p] @ turns[b]
            jp[b] = jp[p] + D[p] @ (heads[b] - heads[p])
    return D, jp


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
        return (*carried_bones(self.rig.parents, j, G, shift), j)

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


def step_rotations(G, D, fit, fit_parent, e):
    """Apply world-frame turns e (nF, 3) of the fitted bones to their rest-frame turns G."""
    G = G.copy()
    for i, (b, p) in enumerate(zip(fit, fit_parent)):
        Dp = np.eye(3) if p < 0 else D[p]
        # A turn about the world axis e of the posed bone is a turn about
        # Dp^T e in the frame its parent carries.
        G[b] = Rotation.from_rotvec(Dp.T @ e[i]).as_matrix() @ G[b]
    return G
