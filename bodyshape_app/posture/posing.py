"""A rest body posed in a measuring posture, and the transpose of that map's derivative.

A bone ``b`` turned by ``Q_b`` about its head ``h_b`` after its parent ``p``
moves a point ``x`` to ``Q_b x + t_b`` with ``t_b = t_p + (Q_p - Q_b) h_b``,
so ``t_b = sum_a D_a h_a`` over ``b`` and its ancestors ``a``
(``D_a = Q_parent(a) - Q_a``).  Linear blend skinning by weights ``w_ik``
then puts rest vertex ``v_i`` at::

    p_i = A_i v_i + sum_a S_ia D_a h_a,    A_i = sum_k w_ik Q_k,
                                           S_ia = sum_k w_ik [a leads k]

The joints are the rig's regressor of the vertices (``h = H v``) and the
turns depend on them (:func:`~bodyshape_app.posture.postures.turns`, each
``dQ_k = [w_k]x Q_k``), so a change ``dv`` moves ``p_i`` by ``A_i dv_i +
sum_a S_ia D_a dh_a`` (the turns held) plus what the turns' change does.
:meth:`Posing.pullback` takes a gradient with respect to the posed vertices
back to the rest vertices through all of it (the exact Jacobian's
transpose), which is how every posed measurement gets its Jacobian.  The
posed body is not set on the floor: posed measurements are differences
and extents, which a shift does not change.
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import numpy as np
import scipy.sparse as sp

from ..rig.contact import press
from ..rig.seat import SEATED_POSTURES, SeatCorrective
from .joints import measuring_heads
from .postures import RIG, Posture, posture, turns

#: Which joints the postures turn the limbs about: ``"anatomical"`` (the
#: measuring skeleton, :mod:`bodyshape_app.posture.joints`) or ``"rig"``
#: (the default rig's regressor, as its animation poses do).
JOINTS = ("anatomical", "rig")


class _Skin:
    """What a posture's map needs of the rig, once: weights, bone leads, regressor."""

    def __init__(self, p: Posture, joints: str = "anatomical"):
        rig = p.rig
        B, V = rig.n_bones, rig.regressor.shape[1]
        self.joints = np.asarray(rig.skin_joints)
        self.weights = np.asarray(rig.skin_weights, float)
        self.parents = np.asarray(rig.parents)
        rows, cols = [], []
        for b in range(B):
            a = b
            while a >= 0:
                rows.append(b)
                cols.append(a)
                a = rig.parents[a]
        lead = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(B, B))
        K = self.joints.shape[1]
        #: per influence slot, (V, B) sparse: vertex -> its k-th bone, weighted
        self.slots = [sp.csr_matrix((self.weights[:, k], (np.arange(V), self.joints[:, k])),
                                    shape=(V, B)) for k in range(K)]
        W = sum(self.slots)
        #: (V, B) sparse: how much of bone a's head shift reaches each vertex
        self.S = (W @ lead).tocsr()
        self.St = self.S.T.tocsr()
        #: (B, V) sparse: the heads' regressor
        self.H = (measuring_heads(RIG) if joints == "anatomical"
                  else sp.csr_matrix(rig.regressor)[:B])
        self.Ht = self.H.T.tocsr()
        self.child = np.flatnonzero(self.parents >= 0)


@lru_cache(maxsize=None)
def _skin(name: str, joints: str) -> _Skin:
    if joints not in JOINTS:
        raise ValueError(f"joints must be one of {JOINTS}, not {joints!r}")
    return _Skin(posture(name), joints)


class Posing:
    """A body in one posture: its posed vertices, and gradients taken back to its rest vertices.

    Parameters
    ----------
    name : str
        The posture (:data:`~bodyshape_app.posture.postures.POSTURES`).
    vertices : (V, 3) float
        The body at rest (template topology, base resolution).
    joints : {"anatomical", "rig"}
        The joints the limbs turn about (:data:`JOINTS`).

    Attributes
    ----------
    vertices : (V, 3) float64
        The posed body.
    """

    def __init__(self, name: str, vertices: np.ndarray, joints: str = "anatomical"):
        self.posture = posture(name)
        sk = self.skin = _skin(name, joints)
        self.rest = np.asarray(vertices, np.float64)
        self.heads = sk.H @ self.rest
        self.Q, self.omega = turns(self.posture, self.heads)
        parent_turn = np.where((sk.parents >= 0)[:, None, None],
                               self.Q[np.maximum(sk.parents, 0)], np.eye(3))
        self.D = parent_turn - self.Q
        self.A = np.einsum("vk,vkij->vij", sk.weights, self.Q[sk.joints])
        shift = np.einsum("aij,aj->ai", self.D, self.heads)
        self.vertices = np.einsum("vij,vj->vi", self.A, self.rest) + sk.S @ shift

    @cached_property
    def pressed(self) -> np.ndarray:
        """(V, 3) the posed body as it is shown: seated, flattened on the seat
        (:class:`~bodyshape_app.rig.seat.SeatCorrective`), and its contacts
        pressed flat (:func:`bodyshape_app.rig.contact.press`)."""
        v = self.vertices
        if self.posture.name in SEATED_POSTURES:
            v = SeatCorrective(v).vertices
        return press(v, self.posture.rig)

    def pullback(self, grad: np.ndarray) -> np.ndarray:
        """A gradient with respect to the posed vertices, taken to the rest vertices.

        Parameters
        ----------
        grad : (M, V, 3) float
            ``d value / d posed vertex`` for M values.

        Returns
        -------
        (M, V, 3) float64
            ``d value / d rest vertex``: the turns held (``A_i`` and the
            heads' shifts) and the turns following the joints.
        """
        sk, Q, h = self.skin, self.Q, self.heads
        g = np.asarray(grad, np.float64)
        out = np.einsum("mvi,vij->mvj", g, self.A)
        # Each skinned vertex's turned position, per influence slot (V, 3).
        turned = [np.einsum("vij,vj->vi", Q[sk.joints[:, k]], self.rest)
                  for k in range(len(sk.slots))]
        par = sk.parents[sk.child]
        carried = np.einsum("aij,aj->ai", Q[par], h[sk.child])        # Q_parent(a) h_a
        own = np.einsum("kij,kj->ki", Q, h)                             # Q_k h_k
        for m in range(len(g)):
            T = sk.St @ g[m]                                            # (B, 3)
            at_heads = np.einsum("ai,aij->aj", T, self.D)
            # d value / d w_k: the skin turned by w_k, and the heads' shifts.
            Y = sum(slot.T @ np.cross(t, g[m]) for slot, t in zip(sk.slots, turned))
            Y = Y - np.cross(own, T)
            np.add.at(Y, par, np.cross(carried, T[sk.child]))
            at_heads = at_heads + np.einsum("ki,kijl->jl", Y, self.omega)
            out[m] += sk.Ht @ at_heads
        return out


def pose_in(name: str, vertices: np.ndarray, joints: str = "anatomical") -> Posing:
    """The rest body ``vertices`` posed in the posture ``name`` (about ``joints``)."""
    return Posing(name, vertices, joints)
