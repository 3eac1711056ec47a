"""Simulated people in their own pose: bodies turned at their joints by dual-quaternion skinning.

The fitter's articulated start poses bodies by linear blend skinning; a
test body posed the same way could be unposed exactly, which real people
never are.  Here test bodies are posed by *dual-quaternion* skinning
(Kavan et al. 2007) of the same rig: each vertex moves by the blend of its
bones' rigid motions as unit dual quaternions, which keeps a bent elbow's
or a raised shoulder's volume where linear blending loses it, so the posed
skin differs from any linear-blend pose by millimetres to centimetres at
the joints, as a person's differs from a rig's.

A pose is given as anatomical turns in the body's frame (+X the body's
left, +Y up, +Z front): :data:`POSE_RANGES` are those a standing scan
shows (issue 23), :func:`random_person_pose` draws one.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from bodyshape_app.fitting.posed_model import carried_bones
from bodyshape_app.rig.skeleton import Rig, load_rig

#: Degrees: (low, high) of each turn a scanned person may stand with,
#: relative to the template's A-pose.  Positive abduction raises a limb
#: sideways, positive flexion brings it forward.
POSE_RANGES = {
    "shoulder_abduction": (-20.0, 25.0),
    "shoulder_flexion": (-10.0, 15.0),
    "elbow_flexion": (0.0, 30.0),
    "hip_abduction": (-1.0, 5.0),
    "head_turn": (-12.0, 12.0),
}


def random_person_pose(rng: np.random.Generator, ranges: dict | None = None) -> dict:
    """One random pose: each turn of :data:`POSE_RANGES` drawn uniformly, per side.

    Returns
    -------
    dict of str to float
        ``shoulder_abduction.L`` ..., ``head_turn``: degrees.
    """
    ranges = ranges or POSE_RANGES
    out = {}
    for name, (lo, hi) in ranges.items():
        sides = ("",) if name == "head_turn" else (".L", ".R")
        for s in sides:
            out[name + s] = float(rng.uniform(lo, hi))
    return out


def pose_turns(pose: dict, forearms: dict | None = None) -> dict:
    """Bone name (default rig) to its turn (3, 3) in the body's rest frame.

    ``forearms`` maps ``L`` and ``R`` to each forearm's rest direction (3,):
    an elbow bends about its hinge, across the forearm in the body's frontal
    plane (about the body's left-right axis only for an arm hanging straight
    down); without it, about the left-right axis.
    """
    turns = {}
    for side, sign in (("L", 1.0), ("R", -1.0)):
        def get(name):
            return np.radians(pose.get(f"{name}.{side}", 0.0))
        # Abduction of the left arm turns it about the front axis (+Z) by
        # +angle (its hand rises towards +X, +Y); the right mirrors.
        arm = Rotation.from_rotvec([-get("shoulder_flexion"), 0, 0]) * \
            Rotation.from_rotvec([0, 0, sign * get("shoulder_abduction")])
        turns[f"upperarm01.{side}"] = arm.as_matrix()
        hinge = np.array([-1.0, 0.0, 0.0])
        if forearms is not None:
            hinge = np.cross(forearms[side], [0.0, 0.0, 1.0])
            hinge /= np.linalg.norm(hinge)
        # A positive turn about d x front brings the hand forward.
        turns[f"lowerarm01.{side}"] = Rotation.from_rotvec(
            get("elbow_flexion") * hinge).as_matrix()
        turns[f"upperleg01.{side}"] = Rotation.from_rotvec(
            [0, 0, sign * get("hip_abduction")]).as_matrix()
    turns["head"] = Rotation.from_rotvec([0, np.radians(pose.get("head_turn", 0.0)), 0]).as_matrix()
    return turns


def _dual_quaternions(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit dual quaternions (real (B, 4), dual (B, 4); w, x, y, z) of rigid motions."""
    xyzw = Rotation.from_matrix(R).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    tq = np.concatenate([np.zeros((len(t), 1)), t], axis=1)
    return q, 0.5 * _qmul(tq, q)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternions (..., 4), (w, x, y, z)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], -1)


def dual_quaternion_skin(rest: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                         rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Dual-quaternion skinning of rest vertices (V, 3) by bone motions (B, 3, 3), (B, 3)."""
    q, d = _dual_quaternions(rotations, translations)
    qj, dj = q[joints], d[joints]                                   # (V, 4, 4)
    # Antipodal quaternions are the same turn: align each to the first.
    sign = np.sign(np.einsum("vki,vi->vk", qj, qj[:, 0]))
    sign[sign == 0] = 1.0
    w = weights * sign
    bq = np.einsum("vk,vki->vi", w, qj)
    bd = np.einsum("vk,vki->vi", w, dj)
    norm = np.linalg.norm(bq, axis=1, keepdims=True)
    bq, bd = bq / norm, bd / norm
    conj = bq * [1, -1, -1, -1]
    vq = np.concatenate([np.zeros((len(rest), 1)), rest], axis=1)
    turned = _qmul(_qmul(bq, vq), conj)[:, 1:]
    # Translation: 2 d q*.
    shift = 2 * _qmul(bd, conj)[:, 1:]
    return turned + shift


def pose_person(rest: np.ndarray, pose: dict, rig: Rig | None = None) -> np.ndarray:
    """A rest body (V, 3) in an anatomical pose, by dual-quaternion skinning, feet on the floor.

    Each turned bone (:func:`pose_turns`) turns about its own head and
    carries the bones below it.
    """
    rig = rig or load_rig("default")
    rest = np.asarray(rest, float)
    j = rig.regressor[:rig.n_bones] @ rest
    forearms = {s: j[rig.bone(f"wrist.{s}")] - j[rig.bone(f"lowerarm01.{s}")] for s in "LR"}
    turns = pose_turns(pose, forearms)
    G = np.stack([turns.get(name, np.eye(3)) for name in rig.bone_names])
    D, jp = carried_bones(rig.parents, j, G, np.zeros(3))
    t = jp - np.einsum("bij,bj->bi", D, j)
    posed = dual_quaternion_skin(rest, rig.skin_joints, rig.skin_weights, D, t)
    posed[:, 1] -= posed[:, 1].min()
    return posed
