"""Whether a body in template topology stands in the rest pose, found by fitting each limb's turn.

Every measurement is defined on the rest pose (the A-pose a scan is taken
in): a seated body's "stature" is its sitting height, its hip girth a slice
through the thighs. A mesh that arrives posed (an OBJ or PLY written with
``--pose``, a fitted scan of a person sitting) must be known as posed before
anything measures it. Here each limb's rotation from the rest pose is fitted
(the Kabsch rotation of the vertices the limb moves rigidly, against the
same vertices of a rest-pose reference body), relative to the pelvis's, so
that a body turned or lying as a whole is not taken for posed. Body shape
changes these rotations by a few degrees; a pose by tens.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .skeleton import load_rig

#: The rig whose bones are fitted: the coarsest (31 bones), one per limb segment.
POSE_RIG = "cmu_mb"
#: Segments fitted, each against the pelvis (the rig's bone names).
#: (Not the chest: a heavy body's breasts and belly turn its best fit by up
#: to 31 degrees.)
SEGMENTS = ("LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg", "LeftArm", "RightArm",
            "LeftForeArm", "RightForeArm", "Head")
#: A segment turned further than this from the rest pose makes a body posed
#: (degrees). Against the bundled template, the 1,000 training bodies of the
#: shipped models and their regression bodies at the 1st-99th percentiles
#: of stature and weight stay under 16 (the upper arms; the legs under 12);
#: the T-pose and the seated pose turn a limb by at least 61.
POSED_ANGLE = 30.0
#: The segments in words, for messages.
SEGMENT_WORDS = {"LeftUpLeg": "left thigh", "RightUpLeg": "right thigh", "LeftLeg": "left shin",
                 "RightLeg": "right shin", "LeftArm": "left upper arm",
                 "RightArm": "right upper arm", "LeftForeArm": "left forearm",
                 "RightForeArm": "right forearm", "Head": "head"}
#: Vertices a segment moves rigidly: its skin weight at least this.
CORE_WEIGHT = 0.9


@dataclass(frozen=True)
class PoseFit:
    """How far each segment of a body is turned from the rest pose.

    Attributes
    ----------
    angles : dict of str to float
        Segment (rig bone name) -> rotation from the rest pose, degrees,
        relative to the pelvis.
    """

    angles: dict

    @property
    def worst(self) -> tuple[str, float]:
        """The most turned segment and its angle (degrees)."""
        name = max(self.angles, key=self.angles.get)
        return name, self.angles[name]

    @property
    def posed(self) -> bool:
        """Whether any segment is turned beyond :data:`POSED_ANGLE`."""
        return self.worst[1] > POSED_ANGLE


@lru_cache(maxsize=1)
def _cores() -> dict[str, np.ndarray]:
    """Segment -> the vertices it moves rigidly (and the pelvis's)."""
    rig = load_rig(POSE_RIG)
    w = np.zeros((rig.skin_joints.shape[0], rig.n_bones))
    np.put_along_axis(w, rig.skin_joints, rig.skin_weights, axis=1)
    return {name: np.nonzero(w[:, rig.bone(name)] >= CORE_WEIGHT)[0]
            for name in ("Hips", *SEGMENTS)}


def _rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) taking the centred points ``a`` (n, 3) nearest to ``b`` (Kabsch)."""
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt))
    return (u @ np.diag([1.0, 1.0, d]) @ vt).T


def fit_pose(vertices: np.ndarray, reference: np.ndarray) -> PoseFit:
    """Each segment's turn between a rest-pose ``reference`` and ``vertices``.

    Parameters
    ----------
    vertices : (V, 3) float
        The body to judge, template topology.
    reference : (V, 3) float
        A body of the same topology in the rest pose (a model's mean).

    Returns
    -------
    PoseFit
    """
    v = np.asarray(vertices, np.float64)
    ref = np.asarray(reference, np.float64)
    cores = _cores()
    pelvis = cores["Hips"]
    if len(pelvis) < 3:                      # pragma: no cover - rig asset damaged
        pelvis = np.arange(len(v))
    root = _rotation(ref[pelvis], v[pelvis])
    angles = {}
    for name in SEGMENTS:
        idx = cores[name]
        if len(idx) < 3:                     # pragma: no cover - rig asset damaged
            continue
        rel = root.T @ _rotation(ref[idx], v[idx])
        cos = np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)
        angles[name] = float(np.degrees(np.arccos(cos)))
    return PoseFit(angles)
