"""The fit's first stage: check the markers, then a similarity from the template to them.

The similarity (Umeyama's least squares, no reflection) lets the scan be in
any position, orientation and scale; what is left of its scale after a
plausible body size is the scan's unit (metres, centimetres, millimetres).
``trimesh.registration.procrustes`` finds the same rotation but scales by
the ratio of the two spreads, not the least-squares scale, so the fit keeps
its own (the tests compare the two).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.core.units import LENGTH_UNITS

#: Fewer markers leave the similarity and the shape-model start ill-posed.
MIN_MARKERS = 6
#: Markers whose smallest spread is under this share of the largest lie on a
#: plane or a line: the similarity is undetermined without depth.
PLANAR_RATIO = 0.05
#: A marker this far (metres) from its aligned landmark is mislabelled, or
#: the body is not standing in the standard pose.
MAX_MARKER_RESIDUAL = 0.25
#: Units a scan may come in; a body is 0.5-2 times the template's size, so the
#: marker-implied scale lies within these bounds divided by metres per unit.
SCAN_UNITS = ("m", "cm", "mm")
BODY_SCALE = (0.5, 2.0)


@dataclass(frozen=True)
class Alignment:
    """Template -> scan similarity ``scan ~ scale R x + t`` and the scan's unit.

    Attributes
    ----------
    scale : float
        Marker-implied template -> scan scale, in scan units.
    rotation : (3, 3) float
    translation : (3,) float
        Scan units.
    unit : str
        ``"m"``, ``"cm"`` or ``"mm"``.
    factor : float
        Metres per scan unit.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    unit: str
    factor: float

    @property
    def body_scale(self) -> float:
        """The body's size relative to the template (the scale in metres)."""
        return self.scale * self.factor

    def to_work(self, x: np.ndarray) -> np.ndarray:
        """(n, 3) scan-frame points -> the work frame: metres, template axes and origin."""
        return (np.asarray(x, float) - self.translation) @ self.rotation * self.factor

    def to_scan(self, x: np.ndarray) -> np.ndarray:
        """(n, 3) work-frame points -> the scan's frame and units."""
        return (np.asarray(x, float) / self.factor) @ self.rotation.T + self.translation

    def directions_to_work(self, n: np.ndarray) -> np.ndarray:
        """(n, 3) scan-frame directions (normals) -> the work frame."""
        return np.asarray(n, float) @ self.rotation


def check_markers(markers: dict, landmarks: dict) -> tuple[list[str], np.ndarray]:
    """The markers' names, sorted, and positions, refusing markers no fit can use.

    Parameters
    ----------
    markers : dict of str to (3,) float
        Landmark name to marker position, scan frame.
    landmarks : dict of str to int
        The template's landmark names to vertex indices.

    Returns
    -------
    names : list of str
    positions : (n, 3) float

    Raises
    ------
    BodyShapeError
        No markers, unknown names, too few, or markers on a plane or a line.
    """
    if not markers:
        raise BodyShapeError("no markers: the fit starts from landmark markers (CSV name,x,y,z)")
    unknown = sorted(set(markers) - set(landmarks))
    if unknown:
        raise BodyShapeError(f"unknown marker name(s) {', '.join(unknown)}; the template's "
                             f"landmarks are {', '.join(sorted(landmarks))}")
    if len(markers) < MIN_MARKERS:
        raise BodyShapeError(f"{len(markers)} markers; the fit needs at least {MIN_MARKERS}, "
                             "spread over the body")
    names = sorted(markers)
    mk = np.array([markers[n] for n in names], float)
    # The markers themselves are tested (the template's landmarks are always
    # spread); the ratio of singular values is the same in every unit.
    sv = np.linalg.svd(mk - mk.mean(0), compute_uv=False)
    if sv[2] < PLANAR_RATIO * sv[0]:
        raise BodyShapeError(f"the {len(names)} markers lie (nearly) on a plane or a line; "
                             "give markers spread over the body (front and back, head to feet)")
    return names, mk


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama's least-squares similarity ``dst ~ c R src + t`` (no reflection).

    Parameters
    ----------
    src, dst : (n, 3) float

    Returns
    -------
    c : float
    R : (3, 3) float
    t : (3,) float
    """
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    d = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        d[2] = -1
    R = U @ np.diag(d) @ Vt
    var = (a ** 2).sum() / len(src)
    c = float((S * d).sum() / var)
    return c, R, md - c * R @ ms


def detect_unit(c: float) -> tuple[str, float]:
    """Scan unit and metres per unit from the marker-implied template -> scan scale ``c``."""
    for name in SCAN_UNITS:
        factor = LENGTH_UNITS[name]
        if BODY_SCALE[0] / factor <= c <= BODY_SCALE[1] / factor:
            return name, factor
    raise BodyShapeError(
        f"the markers imply the body is {c:.3g} times the template's size: not a scan in "
        "metres, centimetres or millimetres, or markers that do not belong to this scan")


def align(landmarks: np.ndarray, markers: np.ndarray, names: list[str]) -> Alignment:
    """The similarity from the template's landmarks to the markers, and the scan's unit.

    Parameters
    ----------
    landmarks : (n, 3) float
        The start body's landmark vertices (metres), in the markers' order.
    markers : (n, 3) float
        The markers, scan frame and units.
    names : list of str
        The markers' names, for the error message.

    Raises
    ------
    BodyShapeError
        An implausible scale, or a marker far from its aligned landmark.
    """
    c, R, t = similarity(landmarks, markers)
    unit, factor = detect_unit(c)
    al = Alignment(c, R, t, unit, factor)
    resid = np.linalg.norm(al.to_work(markers) - al.body_scale * landmarks, axis=1)
    if resid.max() > MAX_MARKER_RESIDUAL:
        raise BodyShapeError(
            f"marker {names[int(resid.argmax())]!r} is {resid.max():.2f} m from where the "
            "template's landmark lands after aligning all markers: mislabelled markers, "
            "or a body not in the standard standing pose")
    return al
