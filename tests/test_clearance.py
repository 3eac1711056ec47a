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


#: The six extreme bodies: sex, stature and weight percentiles.
EXTREMES = [("female", 1, 95), ("female", 99, 5), ("female", 99, 95),
            ("male", 1, 95), ("male", 99, 5), ("male", 99, 95)]


@pytest.mark.slow
@pytest.mark.parametrize("sex, q_stature, q_weight", EXTREMES)
def test_every_pose_rests_the_limbs_of_an_extreme_body_against_its_flesh(sex, q_stature,
                                                                         q_weight):
    # Issue 24: posed by skinning alone a heavy body's arms pass into its
    # flanks and its thighs into each other; pressed, each limb part of the
    # right side (the bodies are symmetric) lies against the body.  What is
    # left, a few vertices 5 mm to 20 mm in, is a flexed knee's or elbow's
    # crease, where one part's skin folds into itself.  The poses where
    # limbs meet the body (benchmarks/clearance.py counts every posture).
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.model.synthesis import synthesize
    from bodyshape_app.posture.clearance import buried_vertices
    from bodyshape_app.posture.posing import pose_in
    from bodyshape_app.rig.contact import skin_parts
    from bodyshape_app.rig.poses import pose_body
    from bodyshape_app.rig.skeleton import load_rig

    m = ShapeModel.load(sex)
    v = synthesize(m, {"stature": m.attribute("stature").percentile(q_stature),
                       "weight": m.attribute("weight").percentile(q_weight)},
                   exact=True).vertices
    parts = skin_parts(load_rig("default")).side("R")
    poses = {"t-pose": pose_body(v, "t-pose"), "seated": pose_body(v, "seated")}
    shown = {f"rig {k}": (b.skinned, b.vertices) for k, b in poses.items()}
    for name in ("seated", "arms_down"):
        posing = pose_in(name, v)
        shown[f"posture {name}"] = (posing.vertices, posing.pressed)
    before = after = 0
    for pose, (skinned, pressed) in shown.items():
        for part, sel in parts.items():
            left = buried_vertices(pressed, m.faces, sel)
            assert len(left) <= 15, (pose, part, len(left))
            assert not len(buried_vertices(pressed, m.faces, left, depth=0.02)), (pose, part)
            after += len(left)
        if pose in ("rig seated", "posture seated"):
            before += sum(len(buried_vertices(skinned, m.faces, sel)) for sel in parts.values())
    if q_weight > 50:
        # The heavy bodies bury dozens of vertices seated by skinning alone.
        assert before > 40 and after < before / 4


def test_pressing_moves_only_the_skin_near_a_contact_and_no_deeper_than_its_limit():
    from bodyshape_app.mesh.template import load_template
    from bodyshape_app.rig.contact import DEEPEST, skin_parts
    from bodyshape_app.rig.poses import pose_body
    from bodyshape_app.rig.seat import SeatCorrective
    from bodyshape_app.rig.skeleton import load_rig

    t = load_template()
    rest = pose_body(t.vertices, "a-pose")
    assert rest.vertices is rest.skinned            # the rest pose is the body as made
    body = pose_body(t.vertices, "seated")
    # Pressing alone: from the body as it is before pressing (seated, the
    # seat's corrective first; it commutes with the drop onto the floor).
    moved = np.linalg.norm(body.vertices - SeatCorrective(body.skinned).vertices, axis=1)
    assert 0 < moved.max() <= DEEPEST + 1e-9
    p = skin_parts(load_rig("default"))
    for far in ("foot.R", "foot.L"):                # nowhere near other flesh when seated
        assert moved[p.labels == p.names.index(far)].max() == 0
    head = t.vertices[:, 1] > np.percentile(t.vertices[:, 1], 92)
    assert moved[head].max() == 0
