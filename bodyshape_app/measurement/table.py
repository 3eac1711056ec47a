"""How each measurement is taken: the table of landmarks, planes, regions and paths.

Pure data: :mod:`bodyshape_app.measurement.measurer` computes what this table describes,
:mod:`bodyshape_app.measurement.sections` cuts the planes.  A *point* is a weighted mean
of landmarks (``at("acromion_left")``, ``between("knee_left", "crotch", 0.15)``),
so a plane or an end can sit between landmarks and still move with them.

Kinds of measurement:

- :data:`HEIGHTS`: a point's height above the floor (the lowest vertex);
- :data:`DISTANCES`: straight distances between points (summed along a
  chain, averaged over left and right), optionally along some axes only
  (:data:`DISTANCE_AXES`: foot length along the floor, a vertical distance);
- :data:`GIRTHS`: a tape girth, the perimeter of the convex hull of the
  body's section by a plane (one loop: the trunk's, or one limb's region);
- :data:`EXTENTS`: a breadth or depth, the extent of a girth's section
  along the body's x (left-right) or z (front-back) axis;
- :data:`PATHS`: a tape laid over the surface between two points in a
  plane: the convex hull of the section's points on one side of the line
  joining them (a stretched tape bridges hollows), less that line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A weighted mean of landmarks: ((name, weight), ...), weights summing to 1;
#: a weight may be per axis (x, y, z), each axis's weights summing to 1.
Point = tuple[tuple[str, float | tuple[float, float, float]], ...]


def at(*names: str) -> Point:
    """The mean of the named landmarks."""
    return tuple((n, 1.0 / len(names)) for n in names)


def between(a: str, b: str, f: float) -> Point:
    """The point a share ``f`` of the way from landmark ``a`` to ``b``."""
    return ((a, 1.0 - f), (b, f))


def level_with(a: str, b: str) -> Point:
    """Landmark ``a`` moved to the height of landmark ``b``: its x and z, b's y."""
    return ((a, (1.0, 0.0, 1.0)), (b, (0.0, 1.0, 0.0)))


def landmarks_of(point: Point) -> tuple[str, ...]:
    return tuple(n for n, _ in point)


UP = (0.0, 1.0, 0.0)
LEFT = (1.0, 0.0, 0.0)          # +X is the body's left
FORWARD = (0.0, 0.0, 1.0)
BACK = (0.0, 0.0, -1.0)
DOWN = (0.0, -1.0, 0.0)


@dataclass(frozen=True)
class Plane:
    """A cutting plane fixed to the body's landmarks.

    Attributes
    ----------
    anchor : Point
        The plane passes through this point (plus ``offset`` along the normal).
    normal : (3,) float
        The normal in the body's frame; with ``through``, the direction the
        normal is nearest to.
    through : (Point, Point) or None
        The plane contains the line between these two points, its normal the
        one nearest ``normal`` (e.g. a head girth tilted through brow and back
        of the head).
    axis : (Point, Point) or None
        The normal runs along the line between these points (a girth
        perpendicular to a limb).
    span : (Point, Point, Point) or None
        The plane through these three points (the arm's own plane, bent at
        the elbow).
    offset : float
        Shift along the normal from the anchor, metres.
    """

    anchor: Point
    normal: tuple[float, float, float] = UP
    through: tuple[Point, Point] | None = None
    axis: tuple[Point, Point] | None = None
    span: tuple[Point, Point, Point] | None = None
    offset: float = 0.0

    def points(self) -> tuple[Point, ...]:
        return (self.anchor,) + (self.through or ()) + (self.axis or ()) + (self.span or ())


@dataclass(frozen=True)
class Girth:
    """A tape girth: a plane and which of its section loops to take.

    ``loop`` is ``"midline"`` (the largest loop that crosses the anchor's
    x: the trunk, the neck, the head) or the name of a region of
    :data:`REGION_RULES` (the largest loop of that region's edges, so a heavy
    body's touching thighs still give one thigh).  With ``whole`` every
    point of the region's section counts: the neck's base, whose section
    the region cuts open where the shoulders begin, is the hull of its front
    and back arcs, as a tape laid over the neck points.
    """

    plane: Plane
    loop: str
    whole: bool = False


@dataclass(frozen=True)
class Extent:
    """A breadth or depth: a girth section's extent along a body axis."""

    girth: Girth
    axis: tuple[float, float, float]


@dataclass(frozen=True)
class SurfacePath:
    """A tape laid from one point to another over the surface, in a plane.

    The ends are projected onto the plane; the section points of ``region``
    (all, if None) on the ``side`` of the line joining them, and within
    ``clip``, make with the ends a convex hull whose boundary less the
    straight line is the tape's length.  ``clip`` keeps the points between
    the ends along that line (``"segment"``), between their heights
    (``"height"``: a tape down the back stops at the waist, not at the
    buttocks below), or every one (``"none"``: a tape through the crotch
    goes round a belly or buttocks that stand out past its ends).
    """

    plane: Plane
    ends: tuple[Point, Point]
    side: tuple[float, float, float]
    region: str | None = None
    clip: str = "segment"


# The neck girth plane is perpendicular to the neck, which leans forward:
# its normal is +Y tilted this far towards +Z.
NECK_TILT_DEG = 20.0
# The thigh girth is taken this far below the crotch: at the gluteal furrow,
# where ANSUR II takes it, just below the buttocks.
THIGH_BELOW_CROTCH = 0.01
# Midline sections are taken this far left of the midline: the template's
# midline vertices lie on x = 0, and a plane through them would make the
# section (and its gradient) jump as they move by a hair.
MIDSAGITTAL_OFFSET = 0.002

_t = np.radians(NECK_TILT_DEG)
_NECK_NORMAL = (0.0, float(np.cos(_t)), float(np.sin(_t)))
_SHOULDER_LEVEL = at("acromion_left", "acromion_right", "axilla_left", "axilla_right")
_MIDSHOULDER = at("neck_lateral_left", "acromion_left")
_FOREARM = (at("radiale_left"), at("stylion_left"))

GIRTHS: dict[str, Girth] = {
    # The essentials (unchanged definitions).
    "chest_circumference": Girth(Plane(at("bust_point_left", "bust_point_right")), "midline"),
    "waist_circumference": Girth(Plane(at("omphalion")), "midline"),
    "hip_circumference": Girth(Plane(at("buttock_point_left", "buttock_point_right")),
                               "midline"),
    "neck_circumference": Girth(Plane(at("neck_front"), _NECK_NORMAL), "midline"),
    "thigh_circumference": Girth(Plane(at("crotch"), UP, offset=-THIGH_BELOW_CROTCH),
                                 "left_leg"),
    # The ANSUR II standing set.
    "head_circumference": Girth(Plane(at("glabella", "opisthocranion"), UP,
                                      through=(at("glabella"), at("opisthocranion"))),
                                "midline"),
    "neck_circumference_base": Girth(Plane(at("cervicale", "suprasternale"), UP,
                                           through=(at("cervicale"), at("suprasternale"))),
                                     "neck", whole=True),
    "shoulder_circumference": Girth(Plane(_SHOULDER_LEVEL), "midline"),
    "biceps_circumference_flexed": Girth(
        Plane(at("acromion_left", "radiale_left"),
              axis=(at("acromion_left"), at("radiale_left"))), "left_arm"),
    "forearm_circumference_flexed": Girth(
        Plane(between("radiale_left", "stylion_left", 0.25), axis=_FOREARM), "left_arm"),
    "wrist_circumference": Girth(
        Plane(at("stylion_left", "ulnar_stylion_left"), axis=_FOREARM), "left_arm"),
    "lower_thigh_circumference": Girth(Plane(between("knee_left", "crotch", 0.15)),
                                       "left_leg"),
    "calf_circumference": Girth(Plane(between("knee_left", "lateral_malleolus_left", 0.3)),
                                "left_leg"),
    "ankle_circumference": Girth(Plane(between("lateral_malleolus_left", "knee_left", 0.15)),
                                 "left_leg"),
    "ball_of_foot_circumference": Girth(
        Plane(at("metatarsale_tibiale_left", "metatarsale_fibulare_left"), FORWARD,
              through=(at("metatarsale_tibiale_left"), at("metatarsale_fibulare_left"))),
        "left_foot"),
    "vertical_trunk_circumference": Girth(
        Plane(at("neck_lateral_left", "acromion_left", "crotch", "crotch"), LEFT,
              through=(_MIDSHOULDER, at("crotch"))), "trunk"),
}

EXTENTS: dict[str, Extent] = {
    "bideltoid_breadth": Extent(GIRTHS["shoulder_circumference"], LEFT),
    "chest_breadth": Extent(GIRTHS["chest_circumference"], LEFT),
    "chest_depth": Extent(GIRTHS["chest_circumference"], FORWARD),
    "waist_breadth": Extent(GIRTHS["waist_circumference"], LEFT),
    "waist_depth": Extent(GIRTHS["waist_circumference"], FORWARD),
    "hip_breadth_standing": Extent(GIRTHS["hip_circumference"], LEFT),
    "buttock_depth": Extent(GIRTHS["hip_circumference"], FORWARD),
}


def _midsagittal(a: str, b: str) -> Plane:
    return Plane(at(a, b), LEFT, offset=MIDSAGITTAL_OFFSET)


_SLEEVE_OUT = (float(np.sqrt(0.5)), float(np.sqrt(0.5)), 0.0)   # lateral and up


def _along_arm(a: str, b: str) -> SurfacePath:
    """The outside of the left arm from landmark ``a`` to ``b``: the plane
    through both nearest the frontal plane, on its lateral side."""
    return SurfacePath(Plane(at(a, b), FORWARD, through=(at(a), at(b))), (at(a), at(b)),
                       _SLEEVE_OUT, "left_arm")


# The back's midline at the navel's height: the waist back vertex follows
# the back, the navel's height follows the navel (which a body may carry
# higher or lower than the template's, e.g. MakeHuman's navel target).
_WAIST_BACK = level_with("waist_back", "omphalion")

# Each path is one or more pieces, summed.
PATHS: dict[str, SurfacePath | tuple[SurfacePath, ...]] = {
    "shoulder_length": SurfacePath(
        Plane(_MIDSHOULDER, FORWARD, through=(at("neck_lateral_left"), at("acromion_left"))),
        (at("neck_lateral_left"), at("acromion_left")), UP),
    # The arm bends at the elbow: the tape lies in one plane from the
    # acromion over the deltoid to the radiale, in another down the forearm.
    "sleeve_outseam": (_along_arm("acromion_left", "radiale_left"),
                       _along_arm("radiale_left", "stylion_left")),
    "waist_back_length": SurfacePath(
        _midsagittal("cervicale", "waist_back"), (at("cervicale"), _WAIST_BACK),
        BACK, "trunk", "height"),
    "crotch_length_omphalion": SurfacePath(
        _midsagittal("omphalion", "waist_back"), (at("omphalion"), _WAIST_BACK),
        DOWN, "trunk", "none"),
    "crotch_length_posterior_omphalion": SurfacePath(
        _midsagittal("crotch", "waist_back"), (at("crotch"), _WAIST_BACK),
        BACK, "trunk", "height"),
}


def _both(a: str, b: str) -> tuple:
    """One pair of landmarks on the left, its mirror twin on the right."""
    return (((a + "_left", b + "_left"),), ((a + "_right", b + "_right"),))


# Point-to-point measurements: sums of distances between point pairs,
# averaged over the listed alternatives (left and right).  A landmark name
# stands for the point at it.
DISTANCES: dict[str, tuple] = {
    "head_breadth": ((("euryon_left", "euryon_right"),),),
    "shoulder_breadth": ((("acromion_left", "acromion_right"),),),
    "hip_breadth": ((("iliocristale_left", "iliocristale_right"),),),
    "arm_length": (
        (("acromion_left", "radiale_left"), ("radiale_left", "stylion_left")),
        (("acromion_right", "radiale_right"), ("radiale_right", "stylion_right")),
    ),
    "head_length": ((("glabella", "opisthocranion"),),),
    "bizygomatic_breadth": ((("zygion_left", "zygion_right"),),),
    "tragion_top_of_head": ((("tragion_left", "top_of_head"),),
                            (("tragion_right", "top_of_head"),)),
    "shoulder_elbow_length": _both("acromion", "olecranon"),
    "forearm_hand_length": _both("olecranon", "dactylion"),
    "hand_length": (((at("stylion_left", "ulnar_stylion_left"), "dactylion_left"),),
                    ((at("stylion_right", "ulnar_stylion_right"), "dactylion_right"),)),
    "hand_breadth": _both("metacarpale_ii", "metacarpale_v"),
    "foot_length": _both("pternion", "acropodion"),
    "foot_breadth_horizontal": _both("metatarsale_tibiale", "metatarsale_fibulare"),
}

#: Distances taken along some axes only (0 x, 1 y, 2 z): along the floor, or vertical.
DISTANCE_AXES: dict[str, tuple[int, ...]] = {
    "foot_length": (0, 2), "foot_breadth_horizontal": (0, 2), "tragion_top_of_head": (1,)}

# Heights above the floor (the lowest vertex): of a landmark, or the mean
# of a left and right one.
HEIGHTS: dict[str, str | Point] = {
    "stature": "top_of_head",
    "leg_length": "crotch",
    "acromial_height": at("acromion_left", "acromion_right"),
    "axilla_height": at("axilla_left", "axilla_right"),
    "cervicale_height": "cervicale",
    "suprasternale_height": "suprasternale",
    "chest_height": at("bust_point_left", "bust_point_right"),
    "tenth_rib_height": at("tenth_rib_left", "tenth_rib_right"),
    "waist_height_omphalion": "omphalion",
    "iliocristale_height": at("iliocristale_left", "iliocristale_right"),
    "trochanterion_height": at("trochanterion_left", "trochanterion_right"),
    "buttock_height": at("buttock_point_left", "buttock_point_right"),
    "knee_height_midpatella": at("knee_left", "knee_right"),
    "lateral_femoral_epicondyle_height": at("lateral_femoral_epicondyle_left",
                                            "lateral_femoral_epicondyle_right"),
    "tibial_height": at("tibiale_left", "tibiale_right"),
    "lateral_malleolus_height": at("lateral_malleolus_left", "lateral_malleolus_right"),
}


def as_point(spec: str | Point) -> Point:
    """A landmark name or a point -> a point."""
    return at(spec) if isinstance(spec, str) else spec


def _region_left_leg(v: np.ndarray, lm: dict) -> np.ndarray:
    return (v[:, 0] > 0.01) & (v[:, 1] < lm["crotch"][1] + 0.05)


def _region_left_foot(v: np.ndarray, lm: dict) -> np.ndarray:
    return (v[:, 0] > 0.01) & (v[:, 1] < lm["lateral_malleolus_left"][1] + 0.02)


def _region_left_arm(v: np.ndarray, lm: dict) -> np.ndarray:
    # The arm hangs out from the trunk in the A pose: it lies beyond the
    # plane through the armpit that halves the angle between the trunk's
    # side (straight down) and the arm (armpit to wrist), and not above the
    # shoulder's top.
    ax = lm["axilla_left"]
    arm = lm["stylion_left"] - ax
    arm[2] = 0.0
    half = arm / max(float(np.linalg.norm(arm)), 1e-12) + np.array([0.0, -1.0, 0.0])
    out = np.array([-half[1], half[0], 0.0])     # half turned a quarter out (+X)
    return ((v - ax) @ out > 0) & (v[:, 1] < lm["acromion_left"][1] + 0.03)


def _region_trunk(v: np.ndarray, lm: dict) -> np.ndarray:
    # Medial of the armpits, above the crotch: no arm, no leg below the crotch.
    return (np.abs(v[:, 0]) < lm["axilla_left"][0] - 0.005) & (v[:, 1] > lm["crotch"][1] - 0.005)


def _region_neck(v: np.ndarray, lm: dict) -> np.ndarray:
    # Between the neck points: the neck's base, not the shoulders' tops.
    return np.abs(v[:, 0]) < lm["neck_lateral_left"][0] + 0.005


#: Region name -> rule picking its vertices on the topology's reference shape
#: (vertices (V, 3), landmark name -> (3,) position) -> (V,) bool.
REGION_RULES = {"left_leg": _region_left_leg, "left_foot": _region_left_foot,
                "left_arm": _region_left_arm, "trunk": _region_trunk, "neck": _region_neck}
REGION_LANDMARKS = {"left_leg": ("crotch",), "left_foot": ("lateral_malleolus_left",),
                    "left_arm": ("axilla_left", "stylion_left", "acromion_left"),
                    "trunk": ("axilla_left", "crotch"), "neck": ("neck_lateral_left",)}


def path_pieces(name: str) -> tuple[SurfacePath, ...]:
    """The pieces of surface path ``name``."""
    p = PATHS[name]
    return p if isinstance(p, tuple) else (p,)


def _distance_points(alternatives) -> list[Point]:
    return [as_point(p) for pairs in alternatives for pair in pairs for p in pair]


def landmarks_needed(name: str) -> set[str]:
    """Every landmark measurement ``name`` reads (its regions' included)."""
    points: list[Point] = []
    regions: list[str] = []
    if name in HEIGHTS:
        points = [as_point(HEIGHTS[name])]
    elif name in DISTANCES:
        points = _distance_points(DISTANCES[name])
    elif name in GIRTHS or name in EXTENTS:
        g = GIRTHS[name] if name in GIRTHS else EXTENTS[name].girth
        points, regions = list(g.plane.points()), [g.loop]
    elif name in PATHS:
        for p in path_pieces(name):
            points += list(p.plane.points()) + list(p.ends)
            regions.append(p.region)
    out = {n for pt in points for n in landmarks_of(pt)}
    for r in regions:
        out |= set(REGION_LANDMARKS.get(r, ()))
    return out
