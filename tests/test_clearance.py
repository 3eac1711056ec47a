"""Skin buried in other parts of a posed body (issue 24: every pose clears the body's own flesh)."""

import numpy as np
import pytest
import trimesh

from bodyshape_app.mesh.geometry import winding_number
from bodyshape_app.posture.clearance import buried


def _sphere(centre, radius):
    s = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    return s.vertices + centre, s.faces


def test_the_winding_number_is_one_inside_zero_outside_two_where_parts_overlap():
    (va, fa), (vb, fb) = _sphere([0, 0, 0], 1.0), _sphere([0.5, 0, 0], 1.0)
    v = np.vstack([va, vb])
    f = np.vstack([fa, fb + len(va)])
    w = winding_number(np.array([[-0.8, 0, 0], [0.25, 0, 0], [3.0, 0, 0], [1.3, 0, 0]]), v, f)
    np.testing.assert_allclose(w, [1, 2, 0, 1], atol=1e-6)


def test_skin_deeper_than_the_depth_inside_another_part_is_counted():
    # Sphere A (radius 8 cm, a limb's) overlaps sphere B (the same) centred
    # 12 cm away: A's vertices within B by more than 5 mm are those whose
    # point 5 mm in along their normal is inside B.
    r = 0.08
    (va, fa), (vb, fb) = _sphere([0, 0, 0], r), _sphere([0.12, 0, 0], r)
    v = np.vstack([va, vb])
    f = np.vstack([fa, fb + len(va)])
    a = np.zeros(len(v), bool)
    a[: len(va)] = True
    # The probe is 5 mm in along A's normal, (r - depth) from A's centre.
    probe = va * ((r - 0.005) / np.linalg.norm(va, axis=1))[:, None]
    expected = int((np.linalg.norm(probe - [0.12, 0, 0], axis=1) < r).sum())
    assert expected > 0
    # The icosphere's flat facets sit inside the true sphere: allow the
    # vertices within a facet's sag of the boundary.
    assert buried(v, f, {"a": a})["a"] == pytest.approx(expected, abs=0.1 * expected)
    apart = np.vstack([va, vb + [0.1, 0, 0]])
    assert buried(apart, f, {"a": a})["a"] == 0


def test_skin_touching_or_overlapping_less_than_the_depth_is_not_buried():
    # Flesh pressed flat against flesh touches; it is not inside.
    r = 0.08
    for overlap in (0.0, 0.003):
        (va, fa), (vb, fb) = _sphere([0, 0, 0], r), _sphere([2 * r - overlap, 0, 0], r)
        v = np.vstack([va, vb])
        f = np.vstack([fa, fb + len(va)])
        a = np.zeros(len(v), bool)
        a[: len(va)] = True
        assert buried(v, f, {"a": a})["a"] == 0
