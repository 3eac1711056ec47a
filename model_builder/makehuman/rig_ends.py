"""Mixamo's end bones: zero-weight leaf bones at the head top, finger tips and toe tips.

Mixamo's skeleton has 65 joints; MPFB2's ``mixamo`` rig has the 52 that
carry skin and lacks the 13 leaves that end the chains (``HeadTop_End``,
each finger's ``...4`` and each foot's ``Toe_End``). Animations and
retargeting tools expect them, so the import adds them: each sits at its
parent's tail, where MakeHuman puts the head top, the finger tips and the
toe tips, and points on the parent's way.
"""

from __future__ import annotations

import numpy as np

from model_builder.makehuman.regressor import Regressor

#: How far an end bone reaches past its parent's tail, as a share of the
#: parent's length (it carries no skin; only its direction and head matter).
END_REACH = 0.5


def end_bones(rig: str, bones: list[str]) -> list[tuple[str, str]]:
    """The leaf bones Mixamo's skeleton has and MPFB2's ``mixamo`` rig lacks, (end, parent).

    Mixamo's 65 joints end in ``HeadTop_End``, the finger tips (``...Thumb4``
    to ``...Pinky4``) and ``LeftToe_End``/``RightToe_End``; they carry no skin
    and sit at the tail of their parent (the head top, finger tips and toe
    tips MakeHuman places). Only ends whose parent the rig has are returned.
    """
    if rig != "mixamo":
        return []
    pairs = [("mixamorig:HeadTop_End", "mixamorig:Head")]
    for side in ("Left", "Right"):
        pairs += [(f"mixamorig:{side}Hand{f}4", f"mixamorig:{side}Hand{f}3")
                  for f in ("Thumb", "Index", "Middle", "Ring", "Pinky")]
        pairs.append((f"mixamorig:{side}Toe_End", f"mixamorig:{side}ToeBase"))
    return [(e, p) for e, p in pairs if p in bones and e not in bones]


def beyond(head: Regressor, tail: Regressor, reach: float = END_REACH) -> Regressor:
    """The point ``reach`` of a bone's length past its tail, as one regressor (weights sum to one)."""
    verts = np.union1d(head.vertices, tail.vertices)
    w = np.zeros(len(verts))
    np.add.at(w, np.searchsorted(verts, tail.vertices), (1.0 + reach) * tail.weights)
    np.add.at(w, np.searchsorted(verts, head.vertices), -reach * head.weights)
    return Regressor(verts, w, "affine", max(head.error_mm, tail.error_mm))
