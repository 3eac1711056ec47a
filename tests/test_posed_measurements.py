"""Seated and reach measurements on the body posed as the survey poses people (issue 24, item 1).

Each posed measurement is checked on hand-made bodies whose value is known:
a limb lengthened by a known amount along its own segment moves what the
posture aims that segment at by that amount (a shin 2 cm longer raises the
knee 2 cm above the foot rest, and leaves the seat and sitting height where
they were), and each Jacobian against central finite differences.  The
postures turn the limbs about the measuring skeleton's knees, elbows and
wrists (:mod:`bodyshape_app.posture.joints`), each an average of skin
around its own joint, so a cut across a limb leaves the joints above it
alone; the rig's own regressor (with which the posing is also checked
against the rig's posing code) takes its knees from skin far along the
thigh and from the other knee.
"""

from __future__ import annotations

import numpy as np
import pytest

from bodyshape_app.mesh.template import load_template
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.posture.joints import measuring_heads
from bodyshape_app.posture.posing import pose_in
from bodyshape_app.posture.posed_measures import (POSED_MEASUREMENTS, POSED_NAMES,
                                                  PosedMeasurer, posed_measure)
from bodyshape_app.posture.postures import POSTURES, SEGMENT_END, posture
from bodyshape_app.rig.poses import pose_body
from bodyshape_app.rig.skeleton import load_rig

RIG = load_rig("default")
JOINTS = measuring_heads("default")
DELTA = 0.02
#: How closely a lengthened limb's posed measurements move by the lengthening:
#: the rig's regressor takes each joint from a ring of skin, and a cut
#: across the limb does not always leave the ring whole (each knee joint also
#: draws some 4 % of its position from the other knee's skin, so both thighs
#: lengthened move each knee a little along the other's direction).
LIMB = 3e-4


@pytest.fixture(scope="module")
def body():
    m = ShapeModel.load("female")
    return synthesize(m, {"stature": 1.65, "weight": 68.0}).vertices


def lengthen(v, segment: str, sides=("L", "R"), delta=DELTA):
    """``v`` with each side's ``segment`` (a humanoid name: shin, thigh, forearm,
    upper_arm) longer by ``delta``: the skin it leads beyond a cut across it
    moved along it, the cut where no joint above it moves (the rig's
    regressor takes a joint from a ring of skin around it)."""
    out = v.copy()
    heads = JOINTS @ v                          # the joints the postures turn about
    lead = RIG.dominant_bone()
    for side in sides:
        limb = RIG.subtree(RIG.humanoid[f"{segment}.{side}"])
        b = RIG.bone(RIG.humanoid[f"{segment}.{side}"])
        e = RIG.bone(RIG.humanoid[f"{SEGMENT_END[segment]}.{side}"])
        u = heads[e] - heads[b]
        for at in (0.5, 0.6, 0.7, 0.8, 0.9):
            beyond = limb[lead] & ((v - heads[b] - at * u) @ u > 0)
            trial = out.copy()
            trial[beyond] += delta * u / np.linalg.norm(u)
            moved = np.linalg.norm(JOINTS @ trial - JOINTS @ out, axis=1)
            above = np.zeros(len(moved), bool)
            a = b
            while a >= 0:                       # the segment's joint and those above it
                above[a], a = True, RIG.parents[a]
            if moved[above].max() < 1e-12:
                out = trial
                break
        else:
            raise AssertionError(f"no cut across the {segment} leaves the joints above it")
    return out


def changes(v, w) -> dict:
    a, b = posed_measure(v), posed_measure(w)
    return {n: b[n] - a[n] for n in POSED_NAMES}


def test_there_are_at_least_twelve_with_survey_columns_and_groups():
    assert len(POSED_MEASUREMENTS) >= 12
    assert {m.group for m in POSED_MEASUREMENTS} == {"seated", "reach"}
    assert len({m.ansur for m in POSED_MEASUREMENTS}) == len(POSED_MEASUREMENTS)
    assert all(m.posture in POSTURES and m.definition for m in POSED_MEASUREMENTS)


@pytest.fixture(scope="module")
def extremes():
    out = []
    for sex, q_stature, q_weight in (("female", 1, 5), ("female", 99, 95), ("male", 1, 95),
                                     ("male", 99, 5)):
        m = ShapeModel.load(sex)
        out.append(synthesize(m, {"stature": m.attribute("stature").percentile(q_stature),
                                  "weight": m.attribute("weight").percentile(q_weight)}).vertices)
    return out


@pytest.mark.parametrize("name, rig_pose", [("span", "t-pose"), ("seated", "seated")])
def test_the_posing_is_the_rigs_own_named_pose_on_any_body(name, rig_pose, extremes):
    # The rig's named poses aim the same segments alike on each body's own
    # skeleton (the rig's seated arms hang a little forward: legs compared);
    # about the rig's joints, the measuring postures are those poses.
    legs = RIG.subtree(RIG.humanoid["thigh.L"]) | RIG.subtree(RIG.humanoid["thigh.R"])
    keep = slice(None) if name == "span" else legs[RIG.dominant_bone()]
    for v in [load_template().vertices, *extremes]:
        ours = pose_in(name, v, joints="rig").vertices
        theirs = pose_body(v, rig_pose).skinned      # skinning alone, as the postures pose
        d = ours[keep] - theirs[keep]
        np.testing.assert_allclose(d - d.mean(0), 0, atol=1e-9)


def test_every_body_reaches_each_posture_exactly(extremes):
    for v in extremes:
        for name in POSTURES:
            posing, p = pose_in(name, v), posture(name)
            for b, (end, aim) in p.aims.items():
                seg = posing.heads[end] - posing.heads[b]
                turned = posing.Q[b] @ seg
                want = seg if aim is None else aim          # a foot keeps its rest direction
                cos = turned @ want / np.linalg.norm(turned) / np.linalg.norm(want)
                assert cos > 1 - 1e-12, (name, RIG.bone_names[b])


def test_a_longer_shin_raises_the_knee_above_the_foot_rest_and_nothing_else(body):
    d = changes(body, lengthen(body, "shin"))
    for n in ("knee_height_sitting", "popliteal_height"):
        assert d[n] == pytest.approx(DELTA, abs=1e-9), n
    for n in ("sitting_height", "thigh_clearance", "buttock_knee_length",
              "hip_breadth_sitting", "span", "overhead_fingertip_reach_sitting"):
        assert d[n] == pytest.approx(0, abs=1e-9), n


def test_a_longer_thigh_moves_the_knee_forward_of_the_buttocks(body):
    d = changes(body, lengthen(body, "thigh"))
    for n in ("buttock_knee_length", "buttock_popliteal_length"):
        assert d[n] == pytest.approx(DELTA, abs=1e-9), n
    for n in ("knee_height_sitting", "popliteal_height", "sitting_height", "thigh_clearance",
              "span"):
        assert d[n] == pytest.approx(0, abs=1e-9), n


def test_the_knees_turn_about_the_knees_not_the_rigs_joint(body):
    # The rig's knee joint sits above the epicondyles and draws on the other
    # knee's skin; the measuring knee is the middle of its own knee.
    from bodyshape_app.mesh.template import load_template

    t = load_template()
    knee = RIG.bone(RIG.humanoid["shin.R"])
    ours, rigs = (JOINTS @ t.vertices)[knee], RIG.skeleton(t.vertices).heads[knee]
    epicondyle = t.vertices[t.landmarks["lateral_femoral_epicondyle_right"]]
    assert abs(ours[1] - epicondyle[1]) < 0.01 < rigs[1] - epicondyle[1]
    row = JOINTS[knee].toarray().ravel()
    assert (t.vertices[row != 0, 0] < 0).all()            # the right knee's skin alone
    # Its flexion axis lies forward of the middle of the knee's section (the
    # patella in front, the popliteal fossa and the calf's heads behind):
    # 1.3 cm forward of the slice's centroid on the template.
    assert abs(row.sum() - 1.0) < 1e-12
    middle = t.vertices[row != 0].mean(0)
    assert 0.005 < ours[2] - middle[2] < 0.015
    assert abs(ours[1] - middle[1]) < 0.002


def test_longer_forearms_reach_further_in_every_reach_posture(body):
    d = changes(body, lengthen(body, "forearm"))
    assert d["span"] == pytest.approx(2 * DELTA, abs=1e-9)          # both arms
    assert d["thumbtip_reach"] == pytest.approx(DELTA, abs=1e-9)
    assert d["overhead_fingertip_reach_sitting"] == pytest.approx(DELTA, abs=1e-9)
    # Hanging a few degrees out from the hip: the wrist drops by the aim's upright share.
    aim = np.array([0.1, -1.0, 0.0])
    assert d["wrist_height"] == pytest.approx(-DELTA * abs(aim[1]) / np.linalg.norm(aim),
                                              abs=1e-9)
    for n in ("sitting_height", "elbow_rest_height", "knee_height_sitting"):
        assert d[n] == pytest.approx(0, abs=1e-9), n


def test_a_longer_upper_arm_lowers_the_elbow_toward_the_seat(body):
    d = changes(body, lengthen(body, "upper_arm", sides=("R",)))
    assert d["elbow_rest_height"] == pytest.approx(-DELTA, abs=LIMB)
    assert d["thumbtip_reach"] == pytest.approx(DELTA, abs=LIMB)      # the right arm
    assert d["span"] == pytest.approx(DELTA, abs=LIMB)
    for n in ("sitting_height", "knee_height_sitting", "buttock_knee_length"):
        assert d[n] == pytest.approx(0, abs=1e-9), n


def test_a_taller_head_raises_sitting_height_alone(body):
    w = body.copy()
    top = body[:, 1] > body[:, 1].max() - 0.12          # above the ears: head bones only
    w[top, 1] += DELTA
    d = changes(body, w)
    assert d["sitting_height"] == pytest.approx(DELTA, abs=1e-9)
    for n in set(POSED_NAMES) - {"sitting_height"}:
        assert d[n] == pytest.approx(0, abs=1e-9), n


def test_posed_measurements_do_not_move_with_the_body(body):
    a, b = posed_measure(body), posed_measure(body + [0.3, -0.1, 2.0])
    for n in POSED_NAMES:
        assert b[n] == pytest.approx(a[n], abs=1e-9), n


def test_the_values_are_those_of_a_seated_and_reaching_person(body):
    # A 1.65 m, 68 kg woman: each within the survey's range for women
    # (ANSUR II women's 1st-99th percentiles, widened by the misses this
    # first version has: see the note on joints in posed_measures).
    v = posed_measure(body)
    assert 0.80 < v["sitting_height"] < 0.95
    assert 0.45 < v["knee_height_sitting"] < 0.62
    assert 0.35 < v["popliteal_height"] < 0.50
    assert 1.50 < v["span"] < 2.00
    assert 0.70 < v["wrist_height"] < 0.90
    assert v["buttock_knee_length"] > v["buttock_popliteal_length"] > 0.35


def test_each_jacobian_is_the_finite_difference_of_its_measurement(body):
    pm = PosedMeasurer()
    rng = np.random.default_rng(4)
    # A body with a little noise: a synthesized one is mirror-symmetric, and
    # an extreme its two sides tie for has no derivative.
    body = body + rng.normal(scale=1e-4, size=body.shape)
    values, jac = pm.evaluate(body)
    direction = rng.normal(size=body.shape)
    eps = 1e-6
    up, _ = pm.evaluate(body + eps * direction, jacobian=False)
    down, _ = pm.evaluate(body - eps * direction, jacobian=False)
    fd = (up - down) / (2 * eps)
    analytic = np.einsum("mvi,vi->m", jac, direction)
    for n, a, f in zip(POSED_NAMES, analytic, fd):
        assert a == pytest.approx(f, rel=1e-5, abs=1e-7), n
    np.testing.assert_allclose(values, pm.evaluate(body, jacobian=False)[0])


def test_the_api_measures_a_file_or_a_body_posed(body, tmp_path):
    import bodyshape_app as bs
    from bodyshape_app.io.meshes import write_mesh

    path = tmp_path / "body.glb"
    write_mesh(path, body, load_template().faces)
    from_file, from_array = bs.measure_posed(path), bs.measure_posed(body)
    assert list(from_file) == list(POSED_NAMES)
    for n in POSED_NAMES:
        assert from_file[n] == pytest.approx(from_array[n], abs=1e-5), n
    with pytest.raises(bs.BodyShapeError, match="not a standing body in metres"):
        bs.measure_posed(body * 1000)
