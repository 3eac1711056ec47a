"""Every measurement against a hand-made body whose value is known, and its Jacobian.

The hand-made bodies are closed N-gon prisms (a cylinder of facets) placed
and turned so that the measurement's plane cuts them square, plus free
vertices that carry the landmarks: a girth is then the N-gon's perimeter, a
breadth its width, a tape path a known part of its outline, a height or a
distance what the landmarks were placed at.
"""

import zlib

import numpy as np
import pytest

from bodyshape_app.measurement.measurer import (DISTANCE_AXES, DISTANCES, EXTENTS, GIRTHS, HEIGHTS, PATHS,
                                   REQUIRED_LANDMARKS, Measurer)
from bodyshape_app.measurement.table import as_point, landmarks_of
from bodyshape_app.mesh.template import Template
from bodyshape_app.core.vocabulary import BODY_DENSITY, MEASUREMENT_NAMES

N = 32          # facets of the prism (a multiple of 8: vertices at every 45 degrees)
R = 0.05        # its circumradius
LENGTH = 0.6    # its length


def prism(centre, axis, rings: int = 25):
    """A closed N-gon prism along ``axis`` through ``centre``: (vertices, faces).

    Rings of N vertices (the first at the in-plane +X direction, or +Z for an
    axis along X), and one centre vertex per cap.
    """
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    ref = np.array([0.0, 0.0, 1.0]) if abs(a[0]) > 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = ref - a * (ref @ a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    ang = 2 * np.pi * np.arange(N) / N
    # Rings between whole-number offsets, so no ring lies on a plane at the centre.
    ts = (np.arange(rings) - (rings - 1) / 2 + 0.5) * (LENGTH / rings)
    ring = R * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    v = [centre + t * a + ring for t in ts]
    v = np.vstack(v + [centre + (ts[0] - 0.01) * a, centre + (ts[-1] + 0.01) * a])
    f = []
    for k in range(rings - 1):
        for j in range(N):
            p, q = k * N + j, k * N + (j + 1) % N
            f += [[p, q, q + N], [p, q + N, p + N]]
    lo, hi = rings * N, rings * N + 1
    for j in range(N):
        f += [[lo, (j + 1) % N, j], [hi, (rings - 1) * N + j, (rings - 1) * N + (j + 1) % N]]
    return v, np.array(f)


def ngon_perimeter() -> float:
    return 2 * N * R * np.sin(np.pi / N)


class Scene:
    """A prism and landmarks on free vertices (every required one placed)."""

    def __init__(self, centre=(0.0, 1.0, 0.0), axis=(0.0, 1.0, 0.0)):
        self.centre = np.asarray(centre, float)
        self.body, self.faces = prism(self.centre, axis)
        # Landmarks nobody placed sit far out of every region's way.
        self.pos = {n: np.array([9.0, 9.0, 9.0]) for n in REQUIRED_LANDMARKS}
        self.pos.update(crotch=np.array([0.0, 9.0, 0.0]), axilla_left=np.array([9.0, 9.0, 0]),
                        neck_lateral_left=np.array([9.0, 9.0, 0]),
                        lateral_malleolus_left=np.array([0.0, 9.0, 0.0]),
                        acromion_left=np.array([0.0, 9.0, 0.0]))
        self.placed: set[str] = set()

    def place(self, point, where) -> None:
        """Put every landmark of ``point`` at ``where`` (once)."""
        for n in landmarks_of(as_point(point)):
            if n not in self.placed:
                self.pos[n] = np.asarray(where, float)
                self.placed.add(n)

    def measure(self, name: str, jacobian: bool = False):
        names = sorted(self.pos)
        v = np.vstack([self.body] + [self.pos[n][None] for n in names])
        lm = {n: len(self.body) + i for i, n in enumerate(names)}
        m = Measurer(Template(v, self.faces, lm))
        values, jac = m.evaluate(v, jacobian=jacobian, names=[name])
        return float(values[0]), v, m


def _girth_scene(girth, centre=(0.3, 1.0, 0.05)) -> Scene:
    """A prism square to ``girth``'s plane, the plane through its middle."""
    plane = girth.plane
    c = np.asarray(centre, float)
    if girth.loop in ("midline", "trunk", "neck"):
        c[0] = 0.0          # the trunk's loops cross the midline
    if plane.axis is not None:
        axis = np.array([1.0, -1.0, 0.3]) / np.linalg.norm([1.0, -1.0, 0.3])
        s = Scene(c, axis)
        s.place(plane.axis[0], c - 0.1 * axis)
        s.place(plane.axis[1], c + 0.1 * axis)
        # The arm's region: beyond its armpit, far inboard and level with the wrist.
        s.place("stylion_left", c)
        s.pos["axilla_left"] = s.pos["stylion_left"] - [5.0, 0.0, 0.0]
    elif plane.through is not None:
        axis = np.asarray(plane.normal, float)
        side = np.cross(axis, [0.3, 0.5, 0.8])
        side /= np.linalg.norm(side)
        if girth.loop == "trunk":
            side = np.array([0.0, 1.0, 0.0])    # the crotch at the bottom
        s = Scene(c, axis)
        s.place(plane.through[0], c + 0.06 * side)
        s.place(plane.through[1], c - 0.06 * side)
    else:
        axis = np.asarray(plane.normal, float)
        s = Scene(c, axis)
        s.place(plane.anchor, c - plane.offset * axis)
    s.place(plane.anchor, c)
    return s


def _expected_height(name):
    point = as_point(HEIGHTS[name])
    s = Scene(centre=(0.0, 0.31, 0.0))        # the prism stands on y = 0.01
    ys = np.linspace(0.5, 1.5, len(point))
    for (n, _), y in zip(point, ys):
        s.place(((n, 1.0),), (0.1, y, 0.2))
    floor = s.body[:, 1].min()
    return s, sum(w * y for (_, w), y in zip(point, ys)) - floor


# Steps of length 0.5 m along the measured axes (all, the floor's, the vertical).
_STEP = {None: np.array([0.3, 0.4, 0.0]), (0, 2): np.array([0.3, 0.25, 0.4]),
         (1,): np.array([0.1, 0.5, 0.2])}


def _expected_distance(name):
    s = Scene()
    step = _STEP[DISTANCE_AXES.get(name)]
    total = []
    for side, pairs in enumerate(DISTANCES[name]):
        start = np.array([2.0 * side, 0.0, 0.0])
        for a, b in pairs:
            pa, pb = as_point(a), as_point(b)
            if not all(n in s.placed for n in landmarks_of(pa)):
                # A point that is a mean of landmarks: spread them around it.
                for k, n in enumerate(landmarks_of(pa)):
                    s.place(((n, 1.0),), start + (k - (len(pa) - 1) / 2) * np.array([0, 0, 0.02]))
            start = sum(w * s.pos[n] for n, w in pa)
            s.place(pb, start + step)
            start = start + step
        total.append(0.5 * len(pairs))
    return s, float(np.mean(total))


def _expected_path(name):
    """Scenes whose tape runs a known part of the prism's outline."""
    half = N * R * np.sin(np.pi / N)     # half the N-gon's perimeter
    if name == "shoulder_length":        # over the top of a front-back prism
        c = np.array([0.1, 1.4, 0.0])
        s = Scene(c, (0.0, 0.0, 1.0))
        s.place("neck_lateral_left", c - [R, 0, 0])
        s.place("acromion_left", c + [R, 0, 0])
        return s, half
    if name == "sleeve_outseam":         # 135 -> 45 -> -45 degrees, outside
        c = np.array([0.4, 1.2, 0.0])
        s = Scene(c, (0.0, 0.0, 1.0))
        for n, deg in (("acromion_left", 135), ("radiale_left", 45), ("stylion_left", -45)):
            t = np.radians(deg)
            s.place(n, c + R * np.array([np.cos(t), np.sin(t), 0.0]))
        s.pos["axilla_left"] = s.pos["stylion_left"] - [5.0, 0.0, 0.0]
        return s, half
    # Midline paths on an upright prism 2 mm left of the landmarks' plane.
    c = np.array([0.002, 1.0, 0.0])
    s = Scene(c, (0.0, 1.0, 0.0))
    bottom = s.body[:, 1].min()     # the bottom cap's centre, 1 cm below its rim
    rim = bottom + 0.01
    cone = np.hypot(R, 0.01)        # from the rim to the cap's centre
    s.pos["crotch"] = np.array([0.0, bottom - 0.5, 0.0])    # the trunk: all of the prism
    h = 1.1
    # The back's end is at the navel's height, wherever the back waist
    # vertex is: here 5 cm above the navel.
    s.place("omphalion", (0.0, h, R))
    s.place("waist_back", (0.0, h + 0.05, -R))
    if name == "waist_back_length":      # straight down the back
        s.place("cervicale", (0.0, 1.25, -R))
        return s, 1.25 - h
    if name == "crotch_length_omphalion":    # down the front, under, up the back
        return s, 2 * (h - rim) + 2 * cone
    assert name == "crotch_length_posterior_omphalion"
    s.place("crotch", (0.0, bottom, 0.0))   # the cap's centre
    return s, cone + (h - rim)


def known(name):
    """(scene, expected value) for measurement ``name``."""
    if name in HEIGHTS:
        return _expected_height(name)
    if name in DISTANCES:
        return _expected_distance(name)
    if name in GIRTHS:
        return _girth_scene(GIRTHS[name]), ngon_perimeter()
    if name in EXTENTS:
        # A vertex at 0 and 90 degrees: width and depth are the diameter.
        return _girth_scene(EXTENTS[name].girth), 2 * R
    if name in PATHS:
        return _expected_path(name)
    assert name == "weight"
    s = Scene()
    # The rings span 24/25 of LENGTH; each cap is a cone 1 cm high.
    area = 0.5 * N * R ** 2 * np.sin(2 * np.pi / N)
    return s, BODY_DENSITY * area * (LENGTH * 24 / 25 + 2 * 0.01 / 3)


@pytest.mark.parametrize("name", MEASUREMENT_NAMES)
def test_value_on_a_hand_made_body(name):
    scene, expected = known(name)
    value, _, _ = scene.measure(name)
    assert value == pytest.approx(expected, abs=2e-4 if name in EXTENTS else 1e-6), name


def test_every_measurement_has_a_hand_made_body():
    # The tables and the vocabulary agree: each name is computed one way.
    kinds = [HEIGHTS, DISTANCES, GIRTHS, EXTENTS, PATHS]
    for name in MEASUREMENT_NAMES:
        assert sum(name in k for k in kinds) + (name == "weight") == 1, name
    assert set().union(*kinds) | {"weight"} == set(MEASUREMENT_NAMES)


@pytest.fixture(scope="module")
def real_body():
    from model_builder.makehuman import MakeHumanBody

    return MakeHumanBody().vertices({"gender": 0.3, "weight": 0.7, "muscle": 0.6})


@pytest.fixture(scope="module")
def real_measurer():
    return Measurer()


@pytest.mark.parametrize("name", MEASUREMENT_NAMES)
def test_jacobian_matches_finite_differences(name, real_body, real_measurer):
    v = real_body
    values, jac = real_measurer.evaluate(v, names=[name])
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # the same in every process
    # Perturb everything but the lowest vertices (the floor is a minimum,
    # not differentiable where the minimiser switches).  A small step: the
    # breadths' softened extremes curve on a 0.1 mm scale.
    d = rng.normal(size=v.shape) * 1e-7
    d[np.argsort(v[:, 1])[:50]] = 0.0
    plus, _ = real_measurer.evaluate(v + d, jacobian=False, names=[name])
    minus, _ = real_measurer.evaluate(v - d, jacobian=False, names=[name])
    fd = (plus - minus)[0] / 2
    an = float(np.einsum("ij,ij->", jac[0], d))
    # 2e-3: a depth's softened extreme (buttock_depth) differs from its
    # central difference by up to 1.2e-3 in some directions (12 seeds tried).
    assert an == pytest.approx(fd, rel=2e-3, abs=1e-11), name
