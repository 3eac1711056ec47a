"""Seated and reach measurements, taken on the body posed as the survey's measurers pose people.

Each measurement is a sum of extremes of the posed body: the highest,
lowest, frontmost, rearmost or outermost point of a fixed set of the
template's vertices (:func:`regions`) in one posture
(:mod:`bodyshape_app.posture.postures`).  The seat is the lowest point of
the hips and thighs seated, the floor (a foot rest at popliteal height) the
lowest point of the feet, the wall behind the shoulder blades their
rearmost point.  An extreme's gradient is its vertex's (as a height from
the floor's lowest vertex is in :mod:`bodyshape_app.measurement.measurer`),
taken back to the rest body through the posing
(:meth:`~bodyshape_app.posture.posing.Posing.pullback`): each measurement
is a function of the rest shape with its exact Jacobian.

The regions are the skin each bone of the default rig leads (its largest
skin weight), cut where the survey's definitions say (the knee within
:data:`KNEE_RADIUS` of the knee joint; the calf's back within
:data:`CREASE_BAND` below it; the buttocks below the iliac crest; the upper
back between the armpit's and the acromion's heights; the abdomen between
the iliac crest's and the tenth rib's), on the template at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..core.vocabulary import BY_NAME as VOCABULARY
from ..core.vocabulary import GROUP_TITLES, POSED_NAMES
from ..mesh.template import load_template
from ..rig.seat import RATES, SEATED_POSTURES, Rates, SeatCorrective, seat_region
from ..rig.skeleton import load_rig
from .posing import pose_in
from .postures import RIG

#: The knee: skin within this distance (metres, at rest) of the knee joint.
KNEE_RADIUS = 0.07
#: The popliteal region: thigh skin within this distance of the knee joint.
POPLITEAL_RADIUS = 0.10
#: The back of the knee: calf skin this far (metres) below the knee joint.
CREASE_BAND = 0.05

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Extreme:
    """``coefficient`` times the highest (``"max"``) or lowest (``"min"``)
    coordinate along ``axis`` of the posed ``region``."""

    coefficient: float
    region: str
    axis: str
    which: str


@dataclass(frozen=True)
class PosedMeasurement:
    """How a seated or reach measurement is taken (what it is: the vocabulary's
    :data:`~bodyshape_app.core.vocabulary.POSED_MEASUREMENTS`).

    Attributes
    ----------
    name, ansur, definition : str
        Our name, the ANSUR II column (millimetres) and one line for a tooltip.
    group : str
        ``"seated"`` or ``"reach"``.
    kind : str
        ``"length"`` or ``"breadth"`` (the vocabulary's tolerance kinds).
    posture : str
        One of :data:`~bodyshape_app.posture.postures.POSTURES`.
    terms : tuple of Extreme
        The value is their sum.
    """

    name: str
    ansur: str
    group: str
    kind: str
    posture: str
    definition: str
    terms: tuple

    unit = "m"


def _m(name, posture, *terms) -> PosedMeasurement:
    info = VOCABULARY[name]
    return PosedMeasurement(name, info.ansur[0], info.group, info.kind, posture,
                            info.definition, tuple(Extreme(*t) for t in terms))


SEAT = (-1.0, "seat", "y", "min")
FLOOR = (-1.0, "feet", "y", "min")

#: The posed measurements, in the vocabulary's order: each one's posture and
#: the extremes it sums.
POSED_MEASUREMENTS: tuple[PosedMeasurement, ...] = (
    _m("sitting_height", "seated", (1.0, "head", "y", "max"), SEAT),
    _m("elbow_rest_height", "seated", (1.0, "olecranon_R", "y", "min"), SEAT),
    _m("thigh_clearance", "seated", (1.0, "thigh_R", "y", "max"), SEAT),
    _m("knee_height_sitting", "seated", (1.0, "knee_R", "y", "max"), FLOOR),
    _m("popliteal_height", "seated", (1.0, "popliteal_R", "y", "min"), FLOOR),
    _m("buttock_knee_length", "seated", (1.0, "knee_R", "z", "max"),
       (-1.0, "seat", "z", "min")),
    _m("buttock_popliteal_length", "seated", (1.0, "crease_R", "z", "min"),
       (-1.0, "seat", "z", "min")),
    _m("hip_breadth_sitting", "seated", (1.0, "seat", "x", "max"), (-1.0, "seat", "x", "min")),
    _m("abdominal_extension_depth_sitting", "seated", (1.0, "abdomen", "z", "max"),
       (-1.0, "abdomen", "z", "min")),
    _m("overhead_fingertip_reach_sitting", "seated_overhead", (1.0, "hand_R", "y", "max"),
       SEAT),
    _m("span", "span", (1.0, "hand_L", "x", "max"), (-1.0, "hand_R", "x", "min")),
    _m("thumbtip_reach", "reach_forward", (1.0, "thumb_R", "z", "max"),
       (-1.0, "upper_back", "z", "min")),
    _m("wrist_height", "arms_down", (1.0, "stylion_R", "y", "max"), FLOOR),
)
BY_NAME = {m.name: m for m in POSED_MEASUREMENTS}
if tuple(BY_NAME) != POSED_NAMES:     # each of the vocabulary's, taken once, in its order
    raise ImportError("posed_measures: its table and the vocabulary's POSED_NAMES differ")
#: Row groups, in order, with their titles.
POSED_GROUPS = {g: GROUP_TITLES[g] for g in ("seated", "reach")}


@lru_cache(maxsize=None)
def regions() -> dict[str, np.ndarray]:
    """The vertex sets the posed measurements take their extremes of, on the template at rest.

    Returns
    -------
    dict of str to (n,) int
    """
    t = load_template()
    rig = load_rig(RIG)
    v = t.vertices
    lead = rig.dominant_bone()
    heads = rig.skeleton(v).heads

    def led_by(*segments: str) -> np.ndarray:
        bones = np.zeros(rig.n_bones, bool)
        for s in segments:
            bones |= rig.subtree(rig.humanoid[s])
        return bones[lead]

    def joint(segment: str) -> np.ndarray:
        return heads[rig.bone(rig.humanoid[segment])]

    def height(landmark: str) -> float:
        return float(v[t.landmarks[landmark], 1])

    arms_legs = led_by("upper_arm.L", "upper_arm.R", "thigh.L", "thigh.R")
    trunk = ~arms_legs & ~led_by("head")
    iliac = max(height("iliocristale_left"), height("iliocristale_right"))
    knee = joint("shin.R")
    near_knee = np.linalg.norm(v - knee, axis=1)
    thigh = led_by("thigh.R") & ~led_by("shin.R")
    out = {
        "head": led_by("head"),
        "feet": led_by("foot.L", "foot.R"),
        # The hips, buttocks and thighs: what sits on the seat (below the iliac crest).
        "seat": np.isin(np.arange(len(v)), seat_region(RIG)),
        "knee_R": near_knee < KNEE_RADIUS,
        "popliteal_R": thigh & (near_knee < POPLITEAL_RADIUS),
        "thigh_R": thigh & (near_knee >= KNEE_RADIUS),
        "crease_R": led_by("shin.R") & (v[:, 1] > knee[1] - CREASE_BAND) & (v[:, 1] <= knee[1]),
        # The point of the elbow an armrest bears (skinned skin inside a
        # bent elbow folds below it: the landmark, not the region's lowest).
        "olecranon_R": np.arange(len(v)) == t.landmarks["olecranon_right"],
        "hand_L": led_by("hand.L"),
        "hand_R": led_by("hand.R"),
        "thumb_R": rig.subtree("finger1-1.R")[lead],
        "upper_back": trunk & (v[:, 1] > height("axilla_right"))
                      & (v[:, 1] < height("acromion_right")),
        "abdomen": trunk & (v[:, 1] > iliac) & (v[:, 1] < height("tenth_rib_right")),
        "stylion_R": np.arange(len(v)) == t.landmarks["stylion_right"],
    }
    return {k: np.flatnonzero(m) for k, m in out.items()}


def extreme(t: Extreme, posed: np.ndarray, reg: dict[str, np.ndarray] | None = None
            ) -> tuple[float, int, int]:
    """The extreme ``t`` of a posed body (V, 3): its coordinate, its vertex and
    the axis (``reg``: :func:`regions`, by default)."""
    idx, ax = (reg or regions())[t.region], _AXES[t.axis]
    c = posed[idx, ax]
    k = int(np.argmax(c) if t.which == "max" else np.argmin(c))
    return float(c[k]), int(idx[k]), ax


class PosedMeasurer:
    """The posed measurements of bodies in template topology, with their Jacobians.

    Parameters
    ----------
    joints : {"anatomical", "rig"}
        The joints the postures turn the limbs about
        (:data:`~bodyshape_app.posture.posing.JOINTS`).
    seat : Rates or None
        The seated corrective's rates (:mod:`bodyshape_app.rig.seat`;
        default its fitted :data:`~bodyshape_app.rig.seat.RATES`), or
        None: seated bodies as skinned.
    """

    names = POSED_NAMES

    def __init__(self, joints: str = "anatomical", seat: Rates | None = RATES):
        self.joints = joints
        self.seat = seat

    def evaluate(self, vertices: np.ndarray, jacobian: bool = True,
                 names=None) -> tuple[np.ndarray, np.ndarray | None]:
        """Values (M,) and, with ``jacobian``, ``d value / d rest vertex`` (M, V, 3).

        Parameters
        ----------
        vertices : (V, 3) float
            A body at rest (base resolution).
        names : sequence of str, optional
            Only these, in this order (default :data:`POSED_NAMES`).
        """
        v = load_template().check_vertices(vertices, "body")
        wanted = [BY_NAME[n] for n in (names or POSED_NAMES)]
        reg = regions()
        values = np.zeros(len(wanted))
        by_posture: dict[str, list[int]] = {}
        for i, m in enumerate(wanted):
            by_posture.setdefault(m.posture, []).append(i)
        jac = np.zeros((len(wanted), len(v), 3)) if jacobian else None
        for name, rows in by_posture.items():
            posing = pose_in(name, v, self.joints)
            posed = posing.vertices
            corrective = None
            if self.seat is not None and name in SEATED_POSTURES:
                corrective = SeatCorrective(posed, self.seat)
                posed = corrective.vertices
            grad = np.zeros((len(rows), len(v), 3)) if jacobian else None
            for r, i in enumerate(rows):
                for t in wanted[i].terms:
                    value, vertex, ax = extreme(t, posed, reg)
                    values[i] += t.coefficient * value
                    if jacobian:
                        grad[r, vertex, ax] += t.coefficient
            if jacobian:
                if corrective is not None:
                    grad = corrective.pull(grad)
                jac[rows] = posing.pullback(grad)
        return values, jac

    def __call__(self, vertices: np.ndarray, names=None) -> dict[str, float]:
        """name -> value (metres)."""
        names = list(names or POSED_NAMES)
        values, _ = self.evaluate(vertices, jacobian=False, names=names)
        return dict(zip(names, map(float, values)))


def posed_measure(vertices: np.ndarray, names=None, joints: str = "anatomical"
                  ) -> dict[str, float]:
    """The posed measurements of a rest body, name -> metres (see :class:`PosedMeasurer`)."""
    return PosedMeasurer(joints)(vertices, names)
