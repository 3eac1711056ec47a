"""The measuring skeleton: the knee, elbow and wrist centres where the bones turn.

The default rig's joint regressor (MakeHuman's, for animation) puts the
knee about 2 cm above the femoral epicondyles, the elbow some 5 cm and the
wrist some 6 cm down the limb from theirs (on the template: the knee joint
2.0 cm above the lateral femoral epicondyle, the elbow joint 3.5 cm distal
of the radiale, the wrist joint 7 cm distal of the radial styloid), and
takes each knee partly from the other knee's skin.  Posed about those
points a body sits with its knees high and reaches too far.  The measuring
postures turn the limbs about the centres biomechanics uses instead
(the ISB's recommendations, from skin landmarks):

- the knee: at the height of the lateral femoral epicondyle, a little
  forward of the middle of the knee's section (the centroid of the leg's
  skin in a thin slice there, moved :data:`KNEE_FORWARD` of the way from
  its back half's centroid to its front half's, 1.3 cm on the template): the bones'
  flexion axis has the patella and thin skin in front of it, and the
  hamstrings' tendons, the popliteal fat and the calf's heads behind.  The
  share is fitted to the twins' knee height sitting and popliteal height
  with the seat's corrective (``benchmarks/seat_fit.py``; the twins' mean
  misses from +29/+24 mm to +10/+8 mm for women, +24/+10 to +3/-5 for men);
- the elbow: the middle of the arm :data:`ELBOW_ABOVE_RADIALE` up the upper
  arm from the radiale, where the humeral epicondyles are;
- the wrist: midway between the radial and ulnar styloids.

Each is a fixed average of template vertices, so a joint is a linear
function of the body like the rig's (:func:`measuring_heads`); the other
joints are the rig's.  Only the measuring postures use these: the rig's
own poses and exports keep MakeHuman's joints.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from ..mesh.template import load_template
from ..rig.skeleton import load_rig

#: Half the thickness (metres, at rest) of the slice of skin a joint centre
#: is the centroid of.
SLICE = 0.008
#: The knee's flexion axis, forward of the middle of the knee's section: this
#: share of the way from its back half's centroid to its front half's.
KNEE_FORWARD = 0.18
#: The humeral epicondyles lie about this far (metres) up the upper arm from
#: the radiale (the top of the radial head).
ELBOW_ABOVE_RADIALE = 0.015


def _slice_row(v: np.ndarray, limb: np.ndarray, point: np.ndarray,
               axis: np.ndarray, forward: float = 0.0) -> np.ndarray:
    """Weights (V,) averaging the limb's skin in a thin slice across ``axis`` at ``point``;
    with ``forward``, that share of the way from the slice's back half's
    centroid to its front half's added (+Z the body's front)."""
    axis = axis / np.linalg.norm(axis)
    along = (v - point) @ axis
    near = limb & (np.abs(along) < SLICE)
    # The limb's own cross-section: the slice's skin nearest the axis line
    # (a slice of the thigh near the crotch would also cut the other thigh).
    off = np.linalg.norm((v - point) - np.outer(along, axis), axis=1)
    near &= off < 2.5 * np.median(off[near])
    row = np.zeros(len(v))
    row[near] = 1.0 / near.sum()
    if forward:
        front = near & (v[:, 2] > v[near, 2].mean())
        back = near & ~front
        row[front] += forward / front.sum()
        row[back] -= forward / back.sum()
    return row


def _rows(rig) -> dict[int, np.ndarray]:
    t = load_template()
    v, L = t.vertices, t.landmarks
    heads = rig.skeleton(v).heads
    lead = rig.dominant_bone()
    rows = {}
    for side, word in (("L", "left"), ("R", "right")):
        thigh, shin = (rig.bone(rig.humanoid[f"{s}.{side}"]) for s in ("thigh", "shin"))
        upper, fore, hand = (rig.bone(rig.humanoid[f"{s}.{side}"])
                             for s in ("upper_arm", "forearm", "hand"))
        leg = rig.subtree(rig.humanoid[f"thigh.{side}"])[lead]
        arm = rig.subtree(rig.humanoid[f"upper_arm.{side}"])[lead]
        # The knee: across the leg at the lateral femoral epicondyle.
        shin_axis = heads[rig.bone(rig.humanoid[f"foot.{side}"])] - heads[thigh]
        epicondyle = v[L[f"lateral_femoral_epicondyle_{word}"]]
        on_axis = heads[thigh] + ((epicondyle - heads[thigh]) @ shin_axis
                                  / (shin_axis @ shin_axis)) * shin_axis
        rows[shin] = _slice_row(v, leg, on_axis, shin_axis, KNEE_FORWARD)
        # The elbow: across the upper arm, a little above the radiale.
        arm_axis = heads[fore] - heads[upper]
        unit = arm_axis / np.linalg.norm(arm_axis)
        radiale = v[L[f"radiale_{word}"]]
        at = heads[upper] + ((radiale - heads[upper]) @ unit - ELBOW_ABOVE_RADIALE) * unit
        rows[fore] = _slice_row(v, arm, at, arm_axis)
        # The wrist: midway between the styloids.
        row = np.zeros(len(v))
        row[L[f"stylion_{word}"]] = row[L[f"ulnar_stylion_{word}"]] = 0.5
        rows[hand] = row
    return rows


@lru_cache(maxsize=None)
def measuring_heads(rig_name: str) -> sp.csr_matrix:
    """(B, V) sparse: each bone's head from the vertices, the knees, elbows and
    wrists at their anatomical centres, the rest as the rig's regressor has them."""
    rig = load_rig(rig_name)
    H = sp.lil_matrix(sp.csr_matrix(rig.regressor)[: rig.n_bones])
    for b, row in _rows(rig).items():
        H[b] = row
    return sp.csr_matrix(H)
