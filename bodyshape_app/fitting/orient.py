"""A scan without markers: which way is up, which way it faces, its unit, its floor and loose parts.

The marker fit (:mod:`.align`) gets all of this from the markers.  Without
them, a scan of a person standing about as the template does (an A-pose,
give or take) is oriented from its points alone:

- **up** is the file's axis (x, y or z) along which the points reach
  furthest once a floor is taken off (a standing person is taller than
  wide, arms down or out at 45 degrees); a floor is a thin layer at one end
  of that axis, wider than any slice of a body, and is removed (with the
  soles inside its 12 mm layer: the model fills them in, as any unseen part);
- **the unit** is the one (m, cm, mm) that makes that height a person's,
  1.0-2.3 m (``unit`` overrides);
- **loose parts** (a stray object, a second blob) are the point clusters
  far from the largest, removed;
- **the feet end** is the one the body's points thin out towards (legs are
  half the height and hold a fifth of the surface);
- **the heading** is left-right along the widest horizontal spread (the
  arms and shoulders), front or back to be told by fitting: each
  :class:`~.align.Alignment` candidate returned is tried by the fit, which
  keeps the one the shape model fits best.

What is not a standing person (an empty or flat file, a chair, a torso cut
at the waist) is refused in one line before anything is fitted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.core.units import LENGTH_UNITS
from bodyshape_app.fitting.align import SCAN_UNITS, Alignment

#: A standing person's height, metres: what decides the scan's unit.
PERSON_HEIGHT = (1.0, 2.3)
#: A floor layer is this thick (metres; range noise included) ...
FLOOR_LAYER = 0.012
#: ... and wider than this share of the height in both horizontal
#: directions (feet together span a fifth of it, apart a third).
FLOOR_SPREAD = 0.45
#: Points kept for the loose-part search, and their linking radius (metres).
PART_SAMPLE = 30_000
PART_LINK = 0.04
#: A part with fewer points than this share of the largest is loose.
LOOSE_SHARE = 0.05
#: Under this share of the height, a scan's thinnest spread is a flat file.
FLAT_SHARE = 0.04
#: A body narrower than this share of its height in every horizontal
#: direction is a pole, wider than this (both directions) no standing person.
MIN_WIDTH, MAX_DEPTH = 0.10, 0.75


@dataclass
class Orientation:
    """What :func:`orient` found.

    Attributes
    ----------
    candidates : list of Alignment
        Scan -> work frame (metres, template axes: +Y up, +Z front, +X the
        body's left, feet on y = 0), one per heading to try.
    keep : (N,) bool
        The points that are the body (floor and loose parts removed).
    unit : str
    notes : list of str
        What was decided and removed, for the report.
    """

    candidates: list
    keep: np.ndarray
    unit: str
    notes: list = field(default_factory=list)


def _frame(up: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Rotation whose columns are the work axes (x: left, y: up, z: front) in scan coordinates."""
    up = up / np.linalg.norm(up)
    left = left - (left @ up) * up
    left = left / np.linalg.norm(left)
    front = np.cross(left, up)          # +X left, +Y up -> +Z front (right-handed)
    return np.column_stack([left, up, front])


def _floor(h: np.ndarray, horiz: np.ndarray, height: float) -> np.ndarray:
    """Points of a floor under the body at the low end of heights ``h`` (N,), or none."""
    low = h.min()
    layer = h < low + FLOOR_LAYER * height / 1.75
    if layer.sum() < 50:
        return np.zeros(len(h), bool)
    spread = np.ptp(horiz[layer], axis=0)
    if np.all(spread > FLOOR_SPREAD * height):
        return layer
    return np.zeros(len(h), bool)


def _loose(points: np.ndarray, factor: float, seed: int = 0) -> np.ndarray:
    """Points of parts loose from the largest (a subsample's radius graph, then nearest)."""
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(points), size=min(PART_SAMPLE, len(points)), replace=False)
    sample = points[idx] * factor
    tree = cKDTree(sample)
    pairs = tree.query_pairs(PART_LINK, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(sample), len(sample)))
    _, labels = connected_components(graph, directed=False)
    counts = np.bincount(labels)
    loose_label = counts < LOOSE_SHARE * counts.max()
    _, nearest = tree.query(points * factor, k=1, workers=-1)
    return loose_label[labels[nearest]]


def orient(points: np.ndarray, unit: str | None = None) -> Orientation:
    """Up, unit, floor, loose parts and the heading candidates of a scan without markers.

    Parameters
    ----------
    points : (N, 3) float
        The scan, any of the file's axes up, any heading, m, cm or mm.
    unit : {"m", "cm", "mm"}, optional
        The scan's unit when known (else from the body's height).

    Returns
    -------
    Orientation

    Raises
    ------
    BodyShapeError
        No person standing in the scan: empty, flat, no plausible height in
        any unit, or proportions no standing person has.
    """
    p = np.asarray(points, float)
    if len(p) < 1000:
        raise BodyShapeError(f"the scan has {len(p)} points: too few to be a body")
    if unit is not None and unit not in SCAN_UNITS:
        raise BodyShapeError(f"unknown scan unit {unit!r}; use one of {', '.join(SCAN_UNITS)}")
    spread = np.ptp(p, axis=0)
    if spread.min() < FLAT_SHARE * spread.max():
        raise BodyShapeError("the scan is flat (one of its spreads is under 4 % of the others): "
                             "not a scanned body")
    notes: list[str] = []
    # Up: the axis with a floor under the body (the floor also says which end
    # the feet are), else the axis the points reach furthest along.
    floors = []
    for axis in range(3):
        h, horiz = p[:, axis], np.delete(p, axis, axis=1)
        for sign in (1.0, -1.0):
            floor = _floor(sign * h, horiz, np.ptp(h))
            if floor.any():
                floors.append((int(floor.sum()), axis, sign, floor))
    if floors:
        _, axis, sign, floor = max(floors, key=lambda f: f[0])
    else:
        axis, sign, floor = int(np.argmax(spread)), 0.0, np.zeros(len(p), bool)
    height = float(np.ptp(p[~floor, axis]))
    if unit is None:
        fits = [u for u in SCAN_UNITS
                if PERSON_HEIGHT[0] <= height * LENGTH_UNITS[u] <= PERSON_HEIGHT[1]]
        if not fits:
            raise BodyShapeError(
                f"the scan is {height:.4g} units tall: no standing person in metres, "
                "centimetres or millimetres (a part of a body, or not a body); --units "
                "tells its unit")
        unit = fits[0]
    factor = LENGTH_UNITS[unit]
    if not PERSON_HEIGHT[0] <= height * factor <= PERSON_HEIGHT[1]:
        raise BodyShapeError(f"the scan is {height * factor:.2f} m tall in {unit}: not a "
                             "standing person (a part of a body, or not a body)")
    keep = ~floor
    if floor.any():
        notes.append(f"removed a floor: {int(floor.sum())} points")
    loose = np.zeros(len(p), bool)
    loose[keep] = _loose(p[keep], factor)
    if loose.any():
        keep &= ~loose
        notes.append(f"removed loose parts: {int(loose.sum())} points")
    body = p[keep]
    e_up = np.zeros(3)
    e_up[axis] = 1.0
    if sign:
        e_up = sign * e_up           # away from the floor
    h = body @ e_up
    # Without a floor, the feet end: a body's surface thins out towards its feet.
    if not sign and np.median(h) < 0.5 * (h.min() + h.max()):
        e_up = -e_up
        h = -h
    height = float(np.ptp(h)) * factor
    horiz = body - np.outer(body @ e_up, e_up)
    centred = horiz - horiz.mean(0)
    _, _, vt = np.linalg.svd(centred[:: max(1, len(centred) // 50_000)], full_matrices=False)
    left = vt[0]
    widths = np.array([np.ptp(centred @ vt[0]), np.ptp(centred @ vt[1])]) * factor
    if widths.min() < MIN_WIDTH * height or widths.min() > MAX_DEPTH * height:
        raise BodyShapeError(
            f"the scan's shape ({height:.2f} m tall, {widths[0]:.2f} by {widths[1]:.2f} m "
            "across) is no standing person's")
    notes.append(f"oriented without markers: the file's {'xyz'[axis]} axis up, "
                 f"unit {unit}, {height:.3f} m tall")
    # y = 0 is the floor the person stood on where there is one (its points'
    # median height: removing it took the lowest centimetre of the feet
    # too, and holding the soles at the lowest point left pushed the body
    # up into itself by that much), else the lowest point of the body.
    ground = float(np.median(p[floor] @ e_up)) if floor.any() else None
    candidates = []
    for flip in (1.0, -1.0):         # facing +front or -front: the fit tells
        R = _frame(e_up, flip * left)
        base = body @ R
        # Feet on the floor (y = 0), centred left-right and front-back.
        t_work = np.array([np.median(base[:, 0]),
                           base[:, 1].min() if ground is None else ground,
                           np.median(base[:, 2])])
        candidates.append(Alignment(1.0, R, R @ t_work, unit, factor))
    return Orientation(candidates, keep, unit, notes)
