"""The survey's measuring postures, as turns of the default rig's bones, with their derivatives.

ANSUR II takes its seated and reach measurements on people posed by the
measurer: seated erect with thighs horizontal, knees at 90° and feet flat on
a rest; upper arms hanging and forearms horizontal for elbow rest height;
arms outstretched for span; one arm straight forward for thumbtip reach; an
arm raised overhead for overhead fingertip reach; arms hanging at the sides
for wrist height.  Each posture aims limb segments (a bone's head to the
next joint's head) of *the body's own skeleton* at directions in the body's
frame (+Y up, +Z front, +X the body's left), as the rig's named poses do
(:mod:`bodyshape_app.rig.poses`): every body reaches the posture exactly.

The turns depend on the body through its joints (the rig's regressor of
its vertices), so :func:`turns` also gives their derivative: each bone's
world turn ``Q_b`` changes by ``dQ_b = [w_b]x Q_b`` with ``w_b = Omega_b dh``
for a change ``dh`` of the joints.  A segment aimed from direction ``a`` to
``g`` turns by the smallest rotation, the quaternion ``(1 + a.g, a x g)``
normalized, whose angular rate is ``2 (p0 dp - dp0 p + p x dp) / |p|^2``; a
shoulder girdle (the clavicle) takes a share of its arm's raise about the
axis ``a x g``, whose rate is ``dphi n + sin(phi) dn + (1 - cos(phi)) n x dn``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..rig.skeleton import Rig, load_rig
from ..rig.skinning import axis_angle_matrix, rotation_between

#: The rig whose bones pose the measuring postures.
RIG = "default"
#: Each segment ends at the head of the next segment's bone.
SEGMENT_END = {"upper_arm": "forearm", "forearm": "hand", "hand": "fingers",
               "thigh": "shin", "shin": "foot", "foot": "toes"}

_SEATED = {"thigh": (0, 0, 1), "shin": (0, -1, 0), "foot": "rest"}
#: Left-side aims of each posture (the right side mirrored; ``"rest"``: the
#: segment keeps its rest direction in the world, a foot flat as standing),
#: and the share of an arm's raise its clavicle takes (the scapulohumeral
#: rhythm, about one part in three for an arm raised to the side or overhead).
POSTURE_AIMS: dict[str, tuple[dict, float]] = {
    # Seated erect, thighs level, shins vertical, feet flat; upper arms
    # hanging, forearms and hands forward and level (elbow rest height).
    "seated": ({**_SEATED, "upper_arm": (0, -1, 0), "forearm": (0, 0, 1),
                "hand": (0, 0, 1)}, 0.0),
    # Seated, arms straight up (overhead fingertip reach sitting).
    "seated_overhead": ({**_SEATED, "upper_arm": (0, 1, 0), "forearm": (0, 1, 0),
                         "hand": (0, 1, 0)}, 1 / 3),
    # Standing, arms straight out sideways and level (span).
    "span": ({"upper_arm": (1, 0, 0), "forearm": (1, 0, 0), "hand": (1, 0, 0)}, 1 / 3),
    # Standing, arms straight forward and level, shoulder blades back
    # against a wall (thumbtip reach).
    "reach_forward": ({"upper_arm": (0, 0, 1), "forearm": (0, 0, 1), "hand": (0, 0, 1)}, 0.0),
    # Standing, arms hanging at the sides (wrist height); a few degrees out,
    # as a relaxed arm hangs clear of the hip.
    "arms_down": ({"upper_arm": (0.1, -1, 0), "forearm": (0.1, -1, 0),
                   "hand": (0.1, -1, 0)}, 0.0),
}
POSTURES = tuple(POSTURE_AIMS)


@dataclass(frozen=True)
class Posture:
    """A measuring posture on the rig.

    Attributes
    ----------
    name : str
    rig : Rig
    aims : dict of int to (int, (3,) float or None)
        Aimed bone -> (the bone whose head its segment ends at, the unit aim,
        or None: keep the rest direction).
    girdles : dict of int to (int, int, (3,) float)
        Clavicle -> (its arm's bone, the bone the arm's segment ends at, the
        arm's aim).
    share : float
        The clavicle's share of its arm's raise.
    """

    name: str
    rig: Rig
    aims: dict
    girdles: dict
    share: float


@lru_cache(maxsize=None)
def posture(name: str) -> Posture:
    """The posture ``name`` (one of :data:`POSTURES`), cached."""
    if name not in POSTURE_AIMS:
        raise KeyError(f"no posture {name!r}; the postures are {', '.join(POSTURES)}")
    left, share = POSTURE_AIMS[name]
    rig = load_rig(RIG)
    aims, girdles = {}, {}
    for seg, target in left.items():
        for side, sign in (("L", 1.0), ("R", -1.0)):
            b, end = (rig.bone(rig.humanoid[f"{s}.{side}"]) for s in (seg, SEGMENT_END[seg]))
            aim = None if target == "rest" else np.array(target, float) * [sign, 1, 1]
            aims[b] = (end, None if aim is None else aim / np.linalg.norm(aim))
            if seg == "upper_arm" and share:
                girdles[rig.bone(rig.humanoid[f"shoulder.{side}"])] = (b, end, aims[b][1])
    return Posture(name, rig, aims, girdles, float(share))


def _cross(a: np.ndarray) -> np.ndarray:
    """[a]x, (3,) -> (3, 3): ``_cross(a) @ b == np.cross(a, b)``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _unit(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a`` normalized, and the derivative of that, (3, 3)."""
    n = np.linalg.norm(a)
    u = a / n
    return u, (np.eye(3) - np.outer(u, u)) / n


def _aim_rate(a: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smallest rotation taking unit ``a`` to unit ``g``, and its angular
    rate per change of ``a`` and of ``g``: (R, dR/da, dR/dg), each rate (3, 3)."""
    p0, p = 1.0 + a @ g, np.cross(a, g)
    scale = 2.0 / (p0 * p0 + p @ p)
    left = p0 * np.eye(3) + _cross(p)
    # dp = -[g]x da + [a]x dg ; dp0 = g.da + a.dg
    rate_a = scale * (left @ -_cross(g) - np.outer(p, g))
    rate_g = scale * (left @ _cross(a) - np.outer(p, a))
    return rotation_between(a, g), rate_a, rate_g


def _girdle_rate(a: np.ndarray, g: np.ndarray, share: float) -> tuple[np.ndarray, np.ndarray]:
    """``share`` of the turn from unit ``a`` to unit ``g`` (fixed), about ``a x g``,
    and its angular rate per change of ``a``, (3, 3)."""
    u = np.cross(a, g)
    s, c = np.linalg.norm(u), float(a @ g)
    if s < 1e-12:
        return np.eye(3), np.zeros((3, 3))
    n = u / s
    phi = share * np.arctan2(s, c)
    du = -_cross(g)                                   # du/da
    dtheta = c * (n @ du) - s * g                     # d(atan2(s, c))/da, as a row
    dn = (np.eye(3) - np.outer(n, n)) @ du / s
    rate = (share * np.outer(n, dtheta) + np.sin(phi) * dn
            + (1.0 - np.cos(phi)) * _cross(n) @ dn)
    return axis_angle_matrix(n, phi), rate


def turns(p: Posture, heads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each bone's world turn in the posture on a skeleton, and its derivative.

    Parameters
    ----------
    p : Posture
    heads : (B, 3) float
        The body's rest joints (the rig's bone heads).

    Returns
    -------
    Q : (B, 3, 3) float64
        The rotation bone ``b`` and the skin it leads turn by, about its
        posed head; parents' turns included.
    omega : (B, 3, B, 3) float64
        ``omega[b, :, j, :]``: the angular rate of ``Q_b`` (``dQ_b = [w]x Q_b``)
        per change of joint ``j``.
    """
    parents = p.rig.parents
    B = len(parents)
    Q = np.empty((B, 3, 3))
    omega = np.zeros((B, 3, B, 3))
    for b, par in enumerate(parents):
        q = np.eye(3) if par < 0 else Q[par]
        w = np.zeros((3, B, 3)) if par < 0 else omega[par]
        if b in p.girdles:
            arm, end, goal = p.girdles[b]
            seg = heads[end] - heads[arm]
            a, da_unit = _unit(q @ seg)
            # d(q seg) = w x (q seg) + q (dh_end - dh_arm)
            da = -np.einsum("ij,jkl->ikl", _cross(q @ seg), w)
            da[:, end] += q
            da[:, arm] -= q
            r, rate = _girdle_rate(a, goal, p.share)
            w = np.einsum("ij,jkl->ikl", rate @ da_unit, da) + np.einsum("ij,jkl->ikl", r, w)
            q = r @ q
        if b in p.aims:
            end, aim = p.aims[b]
            seg = heads[end] - heads[b]
            a, da_unit = _unit(q @ seg)
            da = -np.einsum("ij,jkl->ikl", _cross(q @ seg), w)
            da[:, end] += q
            da[:, b] -= q
            if aim is None:                      # keep the rest direction: g = seg
                g, dg_unit = _unit(seg)
                r, rate_a, rate_g = _aim_rate(a, g)
                dg = np.zeros((3, B, 3))
                dg[:, end] += np.eye(3)
                dg[:, b] -= np.eye(3)
                rho = (np.einsum("ij,jkl->ikl", rate_a @ da_unit, da)
                       + np.einsum("ij,jkl->ikl", rate_g @ dg_unit, dg))
            else:
                r, rate_a, _ = _aim_rate(a, aim)
                rho = np.einsum("ij,jkl->ikl", rate_a @ da_unit, da)
            w = rho + np.einsum("ij,jkl->ikl", r, w)
            q = r @ q
        Q[b], omega[b] = q, w
    return Q, omega
