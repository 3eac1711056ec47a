"""What a new user trips over (issue 21), items 12 and 17: the T-pose's folded skin beside the
neck, and Mixamo's end bones.

12: MakeHuman gives the vertices at the base of the neck up to nine bones; the
four largest alone drop a different bone at neighbouring vertices, and the
T-pose folded the skin there into fins. The import now fits the four
influences to the full weights; the fold is measured as the growth of the
angle between neighbouring triangles (posed minus rest) beside the neck.

17: the ``mixamo`` rig carries Mixamo's 65 joints, the 13 end bones included.
"""

import os
import re
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bodyshape_app.cli.commands import main
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.rig.poses import pose_body
from bodyshape_app.rig.skeleton import RIG_NAMES, load_rig
from bodyshape_app.rig.skinning import fit_influences, sampled_skinning, skin
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.mesh.template import load_template
from model_builder.makehuman.rig_ends import end_bones

REPO = Path(__file__).resolve().parents[1]

#: Largest growth (degrees) of the angle between two neighbouring triangles
#: beside the neck in the T-pose. With the four largest weights kept, the
#: default rig reached 84-94 degrees on every extreme body (the fins) and
#: cmu_mb 51-67; with the fitted four, 38-49 (default), 46-55 (mixamo, whose
#: own weights crease a little), 16-38 (game_engine, cmu_mb).
FOLD_BOUND_DEG = 60.0


@pytest.fixture(scope="module")
def extreme_bodies():
    """The shortest, tallest, lightest and heaviest plausible man and woman (1st and 99th
    percentiles, the other attributes from the trend), met exactly, and the issue's body."""
    out = {}
    for sex in ("male", "female"):
        m = ShapeModel.load(sex)
        st, wt = m.attribute("stature"), m.attribute("weight")
        for label, req in (("shortest", {"stature": st.percentile(1)}),
                           ("tallest", {"stature": st.percentile(99)}),
                           ("lightest", {"weight": wt.percentile(1)}),
                           ("heaviest", {"weight": wt.percentile(99)})):
            out[f"{sex} {label}"] = synthesize(m, req, exact=True).vertices
    out["female 1.50 m 95 kg"] = synthesize(ShapeModel.load("female"),
                                            {"stature": 1.50, "weight": 95.0},
                                            exact=True).vertices
    return out


def _edge_pairs(faces):
    """(E, 2) the two triangles on each interior edge, and (E, 2) the edge's vertices."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    f = np.tile(np.arange(len(faces)), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks, fs = key[order], f[order]
    same = (ks[1:] == ks[:-1]).all(axis=1)
    return np.stack([fs[:-1][same], fs[1:][same]], axis=1), ks[:-1][same]


def _dihedral_deg(v, faces, pairs):
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip((n[pairs[:, 0]] * n[pairs[:, 1]]).sum(1), -1, 1)))


def neck_fold_deg(rest, posed):
    """Largest growth of a dihedral angle beside the neck: edges above the shoulder joints,
    up to 15 cm, and 2 cm inside them (the trapezius and the base of the neck)."""
    t = load_template()
    pairs, edges = _edge_pairs(t.faces)
    rig = posed.rig
    arms = [rig.bone(rig.humanoid[f"upper_arm.{s}"]) for s in "LR"]
    shoulder = posed.skeleton.heads[arms]
    mid = rest[edges].mean(axis=1)
    y0 = shoulder[:, 1].mean()
    near = (mid[:, 1] > y0) & (mid[:, 1] < y0 + 0.15) & \
        (np.abs(mid[:, 0]) < np.abs(shoulder[:, 0]).max() - 0.02)
    grow = _dihedral_deg(posed.vertices, t.faces, pairs) - _dihedral_deg(rest, t.faces, pairs)
    return float(grow[near].max())


@pytest.mark.parametrize("rig", RIG_NAMES)
def test_t_pose_does_not_fold_the_skin_beside_the_neck(extreme_bodies, rig):
    # With no rig asked, a pose is made with the default rig (poses.posing_rig).
    folds = {name: neck_fold_deg(v, pose_body(v, "t-pose", rig))
             for name, v in extreme_bodies.items()}
    assert max(folds.values()) < FOLD_BOUND_DEG, {k: round(f) for k, f in folds.items()}


def test_the_four_largest_weights_alone_would_fold_it(extreme_bodies):
    """The measure sees the fins: put back, at the three vertices on the left of the base
    of the neck the fin grew from, the four largest of MakeHuman's weights (what the
    import kept before), and the fold comes back."""
    import dataclasses

    rig = load_rig("default")
    v = extreme_bodies["female 1.50 m 95 kg"]
    assert neck_fold_deg(v, pose_body(v, "t-pose", rig)) < FOLD_BOUND_DEG
    truncated = {8089: {"shoulder01.L": 0.31, "upperarm01.L": 0.31, "clavicle.L": 0.23,
                        "neck01": 0.14},
                 8204: {"shoulder01.L": 0.29, "clavicle.L": 0.28, "neck01": 0.24,
                        "spine01": 0.20},
                 8189: {"neck01": 0.39, "clavicle.L": 0.26, "spine01": 0.25,
                        "shoulder01.L": 0.10}}
    j, w = rig.skin_joints.copy(), rig.skin_weights.copy()
    for k, bones in truncated.items():
        j[k] = [rig.bone(b) for b in bones]
        w[k] = np.array(list(bones.values())) / sum(bones.values())
    broken = dataclasses.replace(rig, skin_joints=j, skin_weights=w)
    assert neck_fold_deg(v, pose_body(v, "t-pose", broken)) > FOLD_BOUND_DEG


def test_fitted_influences_move_a_vertex_as_its_full_weights_do():
    """A vertex with six bones: the fitted four follow the full blend closer than the four
    largest over poses the fit never saw, and a vertex with four or fewer keeps its own."""
    rig = load_rig("default")
    v = load_template().vertices
    rest = rig.skeleton(v).rest
    names = ("neck01", "spine01", "clavicle.L", "shoulder01.L", "upperarm01.L", "neck02")
    dense = np.zeros((2, rig.n_bones))
    dense[0, [rig.bone(n) for n in names]] = [0.30, 0.22, 0.21, 0.12, 0.10, 0.05]
    dense[1, [rig.bone(n) for n in names[:3]]] = [0.5, 0.3, 0.2]
    at = v[[8204, 8204]]
    joints, weights = fit_influences(dense, at, rig.parents, rest)
    assert joints.shape == (2, 4)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    assert (weights >= 0).all() and np.all(np.diff(weights, axis=1) <= 1e-7)   # largest first
    np.testing.assert_allclose(weights[1, :3], [0.5, 0.3, 0.2], atol=1e-6)
    assert list(joints[1, :3]) == [rig.bone(n) for n in names[:3]]
    top = np.argsort(-dense[0])[:4]
    trunc = dense[0, top] / dense[0, top].sum()
    unseen = sampled_skinning(rig.parents, rest, n_poses=64, seed=7)
    full = np.einsum("b,pbij->pij", dense[0], unseen)[:, :3] @ np.append(at[0], 1)
    def err(j, w):
        m = np.einsum("b,pbij->pij", w, unseen[:, j])[:, :3] @ np.append(at[0], 1)
        return np.linalg.norm(m - full, axis=1).mean()
    fitted, largest = err(joints[0], weights[0].astype(float)), err(top, trunc)
    assert fitted < 0.7 * largest, (fitted, largest)


@pytest.mark.parametrize("rig", RIG_NAMES)
def test_rest_pose_bodies_are_unchanged_by_the_weights(extreme_bodies, rig):
    """Weights only move a posed body: at rest every rig skins each body to itself."""
    r = load_rig(rig)
    np.testing.assert_allclose(r.skin_weights.sum(axis=1), 1.0, atol=1e-9)
    assert (r.skin_weights >= 0).all()
    v = extreme_bodies["female 1.50 m 95 kg"]
    p = pose_body(v, "a-pose", rig)
    assert p.vertices is p.rest_vertices
    np.testing.assert_allclose(skin(v, r.skin_joints, r.skin_weights, p.skin_matrices), v,
                               atol=1e-9)


# Mixamo's skeleton: 65 joints, name -> parent.
MIXAMO_65 = {"Hips": None, "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1",
             "Neck": "Spine2", "Head": "Neck", "HeadTop_End": "Head"}
for _s in ("Left", "Right"):
    MIXAMO_65.update({f"{_s}Shoulder": "Spine2", f"{_s}Arm": f"{_s}Shoulder",
                      f"{_s}ForeArm": f"{_s}Arm", f"{_s}Hand": f"{_s}ForeArm",
                      f"{_s}UpLeg": "Hips", f"{_s}Leg": f"{_s}UpLeg", f"{_s}Foot": f"{_s}Leg",
                      f"{_s}ToeBase": f"{_s}Foot", f"{_s}Toe_End": f"{_s}ToeBase"})
    for _f in ("Thumb", "Index", "Middle", "Ring", "Pinky"):
        MIXAMO_65.update({f"{_s}Hand{_f}1": f"{_s}Hand"})
        MIXAMO_65.update({f"{_s}Hand{_f}{i}": f"{_s}Hand{_f}{i - 1}" for i in (2, 3, 4)})


def test_mixamo_glb_has_mixamos_65_joints_with_end_bones_at_the_tips(tmp_path, capsys):
    from test_rig import _accessor, _node_world

    assert len(MIXAMO_65) == 65
    out = tmp_path / "m.glb"
    assert main(["synth", "--model", "female", "--set", "stature=1.60", "--rig", "mixamo",
                 "-o", str(out)]) == 0
    capsys.readouterr()
    g = pygltflib.GLTF2().load(str(out))
    sk = g.skins[0]
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    found = {g.nodes[j].name: (g.nodes[parent[j]].name if parent.get(j) in sk.joints else None)
             for j in sk.joints}
    assert found == {f"mixamorig:{k}": (f"mixamorig:{p}" if p else None)
                     for k, p in MIXAMO_65.items()}
    # The end bones carry no skin.
    prim = g.meshes[0].primitives[0]
    joints = _accessor(g, prim.attributes.JOINTS_0)
    weights = _accessor(g, prim.attributes.WEIGHTS_0)
    index = {g.nodes[j].name: i for i, j in enumerate(sk.joints)}
    ends = [index[f"mixamorig:{k}"] for k in MIXAMO_65 if k.endswith(("_End", "4"))]
    assert len(ends) == 13
    assert not np.isin(joints[weights > 0], ends).any()
    # They sit at the head top, the finger tips and the toe tips (rest pose: the
    # GLB's nodes, as a viewer places them).
    world = _node_world(g, sk.skeleton, np.eye(4), {})
    at = {g.nodes[j].name[len("mixamorig:"):]: world[j][:3, 3] for j in sk.joints}
    pos = _accessor(g, prim.attributes.POSITION).astype(float)[:load_template().n_vertices]
    assert abs(at["HeadTop_End"][1] - pos[:, 1].max()) < 0.01
    assert abs(at["HeadTop_End"][0]) < 0.01
    for side in ("Left", "Right"):
        for f in ("Thumb", "Index", "Middle", "Ring", "Pinky"):
            tip, last = at[f"{side}Hand{f}4"], at[f"{side}Hand{f}3"]
            assert np.linalg.norm(pos - tip, axis=1).min() < 0.005, (side, f)   # on the skin
            assert np.linalg.norm(tip - last) > 0.01                           # past the last joint
            # ... at the tip: no skin of that finger reaches 5 mm further along it.
            u = (tip - last) / np.linalg.norm(tip - last)
            rel = pos - tip
            finger = np.linalg.norm(rel - np.outer(rel @ u, u), axis=1) < 0.008
            assert (rel[finger] @ u).max() < 0.005, (side, f)
        toe = at[f"{side}Toe_End"]
        assert np.linalg.norm(pos - toe, axis=1).min() < 0.005
        assert toe[2] > at[f"{side}ToeBase"][2] + 0.03 and toe[1] < 0.03       # forward, low


def test_only_mixamo_gets_end_bones_and_only_where_the_parent_is():
    assert end_bones("game_engine", ["head"]) == []
    assert end_bones("mixamo", ["root", "arm", "hand"]) == []      # the synthetic test rig
    assert end_bones("mixamo", ["mixamorig:Head"]) == [("mixamorig:HeadTop_End", "mixamorig:Head")]
    rig = load_rig("mixamo")
    assert rig.n_bones == 65
    added = end_bones("mixamo", list(rig.bone_names[:52]))
    assert [e for e, _ in added] == list(rig.bone_names[52:])


def test_readme_says_what_each_rig_is():
    text = (REPO / "README.md").read_text()
    m = re.search(r"rigs \((\d+), (\d+), (\d+) and (\d+) bones", text)
    assert m, "the README's rig line"
    assert [int(x) for x in m.groups()] == [load_rig(r).n_bones for r in RIG_NAMES]
    assert "65 joints" in text and "HeadTop_End" in text


@pytest.fixture(scope="module")
def cmu_skeleton():
    """A small rig and its skeleton on the template."""
    rig = load_rig("cmu_mb")
    rest = rig.skeleton(load_template().vertices).rest
    return rig, rest


@settings(max_examples=int(os.environ.get("BODYSHAPE_FUZZ_EXAMPLES", 25)), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_fitted_influences_are_always_four_valid_weights(cmu_skeleton, data):
    """Whatever the full weights (1 to 9 bones a vertex), the fit gives at most four of
    those bones, non-negative, largest first, summing to one; four or fewer stay as given."""
    rig, rest = cmu_skeleton
    v = load_template().vertices
    n = data.draw(st.integers(1, 6), label="vertices")
    rows = data.draw(st.lists(st.integers(0, len(v) - 1), min_size=n, max_size=n),
                     label="vertex ids")
    dense = np.zeros((n, rig.n_bones))
    for i in range(n):
        bones = data.draw(st.lists(st.integers(0, rig.n_bones - 1), min_size=1, max_size=9,
                                   unique=True), label="bones")
        w = data.draw(st.lists(st.floats(0.01, 1.0), min_size=len(bones),
                               max_size=len(bones)), label="weights")
        dense[i, bones] = w
    dense /= dense.sum(axis=1, keepdims=True)
    joints, weights = fit_influences(dense, v[rows], rig.parents, rest)
    assert joints.shape == weights.shape == (n, 4)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    assert (weights >= 0).all() and np.all(np.diff(weights, axis=1) <= 1e-7)
    for i in range(n):
        used = joints[i][weights[i] > 0]
        assert set(used) <= set(np.flatnonzero(dense[i]))
        if (dense[i] > 0).sum() <= 4:
            np.testing.assert_allclose(np.sort(weights[i][weights[i] > 0]),
                                       np.sort(dense[i][dense[i] > 0]), atol=1e-6)


@pytest.mark.parametrize("rig", RIG_NAMES)
def test_t_pose_raises_the_clavicles_a_third_of_the_arm_and_seated_leaves_them(rig):
    v = load_template().vertices
    for pose, share in (("t-pose", 1 / 3), ("seated", 0.0)):
        p = pose_body(v, pose, rig)
        r = p.rig
        for side in "LR":
            girdle = r.bone(r.humanoid[f"shoulder.{side}"])
            arm = r.bone(r.humanoid[f"upper_arm.{side}"])
            turned = np.degrees(np.arccos(np.clip((np.trace(p.basis[girdle]) - 1) / 2, -1, 1)))
            if share == 0:
                assert turned < 1e-6, (pose, side)
                continue
            # The arm's whole turn in the world, from rest to level.
            end = r.bone(r.humanoid[f"forearm.{side}"])
            seg0 = p.skeleton.heads[end] - p.skeleton.heads[arm]
            seg1 = p.joints[end] - p.joints[arm]
            whole = np.degrees(np.arccos(seg0 @ seg1 / np.linalg.norm(seg0) / np.linalg.norm(seg1)))
            assert turned == pytest.approx(share * whole, abs=1.0), (side, turned, whole)
            assert abs(seg1[1]) / np.linalg.norm(seg1) < 0.02            # the arm still level


def test_a_fine_t_pose_without_a_skin_in_the_file_does_not_fold(extreme_bodies):
    """An OBJ, PLY or STL (or an unrigged GLB) at fine resolution holds the posed base
    body subdivided: no four-influence fine skin to crease beside the neck (81-83
    degrees with it on the issue's body, 18 without)."""
    from bodyshape_app.io.export import prepare
    from bodyshape_app.mesh.subdivision import fine_operator

    op = fine_operator()
    faces = np.asarray(op.faces)
    pairs, edges = _edge_pairs(faces)
    t = load_template()
    for name, v in extreme_bodies.items():
        e = prepare(v, t.faces, "fine", None, "t-pose")
        posed = pose_body(v, "t-pose")
        np.testing.assert_allclose(e.vertices, op.apply(posed.vertices), atol=1e-12)
        rig = posed.rig
        shoulder = posed.skeleton.heads[[rig.bone(rig.humanoid[f"upper_arm.{s}"])
                                         for s in "LR"]]
        mid = e.rest[edges].mean(axis=1)
        y0 = shoulder[:, 1].mean()
        near = (mid[:, 1] > y0) & (mid[:, 1] < y0 + 0.15) & \
            (np.abs(mid[:, 0]) < np.abs(shoulder[:, 0]).max() - 0.02)
        grow = _dihedral_deg(e.vertices, faces, pairs) - _dihedral_deg(e.rest, faces, pairs)
        assert float(grow[near].max()) < FOLD_BOUND_DEG, name
