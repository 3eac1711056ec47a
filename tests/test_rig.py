"""Rigs and poses: skeletons inside any body, the named poses, pose files, and the
rigged GLB read back by an independent reader (pygltflib) and the Khronos validator."""

import json
import shutil
import subprocess

import numpy as np
import pygltflib
import pytest

from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.mesh.geometry import winding_number
from bodyshape_app.io.meshes import read_body, write_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.rig.poses import POSE_NAMES, parse_pose, pose_body, read_pose, seat_height
from bodyshape_app.mesh.subdivision import fine_operator
from bodyshape_app.rig.skeleton import RIG_NAMES, load_rig
from bodyshape_app.rig.skinning import quaternion_matrix, rigid
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.mesh.template import load_template


def body_bones(rig):
    """Bones that must lie inside the body: skinned ones, the face's below the head left out
    (they sit on the skin, in the mouth and the eye sockets, outside the closed surface)."""
    weighted = np.zeros(rig.n_bones, bool)
    weighted[np.unique(rig.skin_joints[rig.skin_weights > 0])] = True
    face = rig.subtree(rig.humanoid["head"])
    face[rig.bone(rig.humanoid["head"])] = False
    return weighted & ~face


@pytest.fixture(scope="module")
def extremes():
    """Four of the six extreme bodies (the slow test takes all six)."""
    return _extremes(("tall-thin", "short-heavy"))


def _extremes(kinds):
    out = {}
    for sex in ("male", "female"):
        m = ShapeModel.load(sex)
        st, wt = m.attribute("stature"), m.attribute("weight")
        table = {"tall-thin": (99, 5), "short-heavy": (1, 95), "tall-heavy": (99, 95),
                 "short-thin": (1, 5)}
        for kind in kinds:
            s, w = table[kind]
            out[f"{sex} {kind}"] = synthesize(
                m, {"stature": st.percentile(s), "weight": wt.percentile(w)}).vertices
    return out


def _check_inside(bodies):
    t = load_template()
    for name, v in bodies.items():
        heads = np.concatenate([load_rig(r).skeleton(v).heads[body_bones(load_rig(r))]
                                for r in RIG_NAMES])
        heads = np.unique(np.round(heads, 5), axis=0)
        w = winding_number(heads, v, t.faces)
        assert (w > 0.5).all(), f"{name}: {int((w <= 0.5).sum())} joints outside the body"


def test_every_joint_is_inside_extreme_bodies(extremes):
    _check_inside({k: extremes[k] for k in ("male tall-thin", "female short-heavy")})


@pytest.mark.slow
def test_every_joint_is_inside_six_extreme_bodies():
    _check_inside(_extremes(("tall-thin", "short-heavy", "tall-heavy", "short-thin")))


def test_bones_scale_with_the_body(extremes):
    tall, short = extremes["male tall-thin"], extremes["female short-heavy"]
    rig = load_rig("mixamo")
    ratio = rig.skeleton(tall).lengths / rig.skeleton(short).lengths
    stature = np.ptp(tall[:, 1]) / np.ptp(short[:, 1])
    limbs = [rig.bone(f"mixamorig:{b}") for b in
             ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm", "LeftUpLeg", "LeftLeg",
              "RightUpLeg", "RightLeg")]
    assert np.all(ratio[limbs] > 1.1)
    # The whole leg and arm scale like stature (MakeHuman splits thigh and
    # shin in its own proportions; their sum follows the body).
    L = rig.skeleton(tall).lengths, rig.skeleton(short).lengths
    for a, b in (("LeftUpLeg", "LeftLeg"), ("LeftArm", "LeftForeArm")):
        i, j = rig.bone(f"mixamorig:{a}"), rig.bone(f"mixamorig:{b}")
        assert (L[0][i] + L[0][j]) / (L[1][i] + L[1][j]) == pytest.approx(stature, rel=0.12)


def test_rest_pose_is_the_body_as_made():
    v = load_template().vertices
    p = pose_body(v, "a-pose", "default")
    assert p.vertices is p.rest_vertices
    np.testing.assert_allclose(p.skin_matrices, np.tile(np.eye(4), (p.rig.n_bones, 1, 1)),
                               atol=1e-9)


@pytest.mark.parametrize("rig", RIG_NAMES)
def test_t_pose_puts_the_wrists_level_with_the_shoulders(extremes, rig):
    t = load_template()
    for name, v in extremes.items():
        p = pose_body(v, "t-pose", rig)
        r = p.rig
        for side, lm in (("L", "stylion_left"), ("R", "stylion_right")):
            shoulder = p.joints[r.bone(r.humanoid[f"upper_arm.{side}"])]
            wrist = p.joints[r.bone(r.humanoid[f"hand.{side}"])]
            assert abs(wrist[1] - shoulder[1]) < 0.03, (name, side)
            # The skin follows: the wrist's bony landmark is at wrist height.
            assert abs(p.vertices[t.landmarks[lm], 1] - wrist[1]) < 0.03, (name, side)
            assert abs(wrist[0]) > abs(shoulder[0]) + 0.4     # arm straight out


def test_seated_body_sits_on_its_seat_with_feet_on_the_floor(extremes):
    for name, v in extremes.items():
        p = pose_body(v, "seated", "default")
        r, pv = p.rig, p.vertices
        dom = r.dominant_bone()
        seat = seat_height(p)
        for side in "LR":
            hip, knee, ankle = (p.joints[r.bone(r.humanoid[f"{s}.{side}"])]
                                for s in ("thigh", "shin", "foot"))
            thigh = knee - hip
            assert np.degrees(np.arcsin(abs(thigh[1]) / np.linalg.norm(thigh))) < 10
            shin = ankle - knee
            assert np.degrees(np.arccos(-shin[1] / np.linalg.norm(shin))) < 10
            # The thigh rests on the seat: its skin reaches down to it.
            thigh_skin = r.subtree(r.humanoid[f"thigh.{side}"])[dom] & \
                ~r.subtree(r.humanoid[f"shin.{side}"])[dom]
            assert pv[thigh_skin, 1].min() - seat < 0.03, name
            # Feet flat on the floor: heel and ball both down.
            foot = r.subtree(r.humanoid[f"foot.{side}"])[dom]
            fz = pv[foot, 2]
            mid = (fz.min() + fz.max()) / 2
            for part in (fz < mid, fz >= mid):
                assert pv[foot][part, 1].min() < 0.015, (name, side)
        # Nothing pokes through the seat: no vertex over the seat's area
        # (hip width, from the back to 12 cm short of the knees) below it.
        knees = np.array([p.joints[r.bone(r.humanoid[f"shin.{s}"])] for s in "LR"])
        over = (np.abs(pv[:, 0]) < np.abs(knees[:, 0]).max() + 0.08) & \
            (pv[:, 2] < knees[:, 2].min() - 0.12)
        assert pv[over, 1].min() > seat - 0.01, name
        assert pv[:, 1].min() == pytest.approx(0.0, abs=1e-9)
        # Hands forward, at about elbow height above the lap.
        for side in "LR":
            elbow, wrist = (p.joints[r.bone(r.humanoid[f"{s}.{side}"])] for s in ("forearm", "hand"))
            assert wrist[2] - elbow[2] > 0.15 and abs(wrist[1] - elbow[1]) < 0.03


def _node_world(g, idx, parent=np.eye(4), out=None):
    out = {} if out is None else out
    n = g.nodes[idx]
    m = rigid(quaternion_matrix(np.array([n.rotation[3], *n.rotation[:3]])) if n.rotation
              else np.eye(3), n.translation or [0, 0, 0])
    out[idx] = parent @ m
    for c in n.children or []:
        _node_world(g, c, out[idx], out)
    return out


def _accessor(g, i):
    acc = g.accessors[i]
    view = g.bufferViews[acc.bufferView]
    dtype = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}[acc.componentType]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    data = g.binary_blob()[view.byteOffset:view.byteOffset + view.byteLength]
    return np.frombuffer(data, dtype).reshape(acc.count, width)


def skinned_positions(path):
    """Posed positions of a GLB as a viewer computes them, from the file alone."""
    g = pygltflib.GLTF2().load(str(path))
    prim = g.meshes[0].primitives[0]
    skin = g.skins[g.nodes[0].skin]
    world = _node_world(g, skin.skeleton)
    ibm = _accessor(g, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    mats = np.array([world[j] for j in skin.joints]) @ ibm
    pos = _accessor(g, prim.attributes.POSITION).astype(np.float64)
    joints = _accessor(g, prim.attributes.JOINTS_0).astype(np.int64)
    weights = _accessor(g, prim.attributes.WEIGHTS_0).astype(np.float64)
    blended = np.einsum("vk,vkij->vij", weights, mats[joints])
    return np.einsum("vij,vj->vi", blended[:, :3, :3], pos) + blended[:, :3, 3], g


@pytest.mark.parametrize("resolution", ["base", pytest.param("fine", marks=pytest.mark.slow)])
def test_a_glb_we_write_poses_as_our_skinning_does(tmp_path, extremes, resolution):
    v = extremes["female short-heavy"]
    path = write_mesh(tmp_path / "b.glb", v, load_template().faces, rig="game_engine",
                      pose="seated", resolution=resolution)
    posed, g = skinned_positions(path)
    ours = pose_body(v, "seated", "game_engine")
    if resolution == "base":
        expect = ours.skinned           # skinning alone: what a viewer skins
    else:
        from bodyshape_app.io.export import fine_skin
        joints, weights = fine_skin(ours.rig)
        expect = ours.deform(fine_operator().apply(v), joints, weights)
    n = len(expect)
    np.testing.assert_allclose(posed[:n], expect, atol=2e-5)
    # The bind pose is the rest body, which is what comes back in.
    np.testing.assert_allclose(read_body(path), v, atol=1e-5)
    prim = g.meshes[0].primitives[0]
    weights = _accessor(g, prim.attributes.WEIGHTS_0)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    assert prim.attributes.TEXCOORD_0 is not None


# Mixamo's standard humanoid skeleton (what its animations drive), with the
# leaf "_End" bones and the finger tips (4) that carry no skin (issue 21, 17).
MIXAMO = {"Hips": None, "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1",
          "Neck": "Spine2", "Head": "Neck", "HeadTop_End": "Head"}
for _s in ("Left", "Right"):
    MIXAMO.update({f"{_s}Shoulder": "Spine2", f"{_s}Arm": f"{_s}Shoulder",
                   f"{_s}ForeArm": f"{_s}Arm", f"{_s}Hand": f"{_s}ForeArm",
                   f"{_s}UpLeg": "Hips", f"{_s}Leg": f"{_s}UpLeg", f"{_s}Foot": f"{_s}Leg",
                   f"{_s}ToeBase": f"{_s}Foot", f"{_s}Toe_End": f"{_s}ToeBase"})
    for _f in ("Thumb", "Index", "Middle", "Ring", "Pinky"):
        MIXAMO.update({f"{_s}Hand{_f}1": f"{_s}Hand", f"{_s}Hand{_f}2": f"{_s}Hand{_f}1",
                       f"{_s}Hand{_f}3": f"{_s}Hand{_f}2", f"{_s}Hand{_f}4": f"{_s}Hand{_f}3"})


def test_mixamo_glb_has_mixamos_bone_names_and_hierarchy(tmp_path):
    path = write_mesh(tmp_path / "m.glb", load_template().vertices, load_template().faces,
                      rig="mixamo", pose="t-pose")
    g = pygltflib.GLTF2().load(str(path))
    skin = g.skins[0]
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    found = {}
    for j in skin.joints:
        name = g.nodes[j].name
        p = parent.get(j)
        found[name] = None if p is None or p not in skin.joints else g.nodes[p].name
    expect = {f"mixamorig:{k}": (f"mixamorig:{v}" if v else None) for k, v in MIXAMO.items()}
    assert found == expect
    assert g.nodes[skin.skeleton].name == "mixamorig:Hips"


def _validator():
    node = shutil.which("node")
    if node is None:
        return None
    ok = subprocess.run([node, "-e", "require('gltf-validator')"], capture_output=True)
    return node if ok.returncode == 0 else None


@pytest.mark.slow
@pytest.mark.skipif(_validator() is None, reason="node with gltf-validator not installed")
def test_khronos_validator_finds_no_errors_or_warnings(tmp_path):
    from pathlib import Path

    t = load_template()
    files = [write_mesh(tmp_path / f"{r}.glb", t.vertices, t.faces, rig=r, pose="seated")
             for r in RIG_NAMES]
    files.append(write_mesh(tmp_path / "plain.glb", t.vertices, t.faces, resolution="fine"))
    script = Path(__file__).parent.parent / ".ci" / "validate_gltf.js"
    run = subprocess.run([_validator(), str(script), *map(str, files)], capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.count("errors 0, warnings 0") == len(files)


def test_obj_with_uvs_comes_back_onto_the_template(tmp_path, extremes):
    v = extremes["male tall-thin"]
    t = load_template()
    path = write_mesh(tmp_path / "b.obj", v, t.faces)
    lines = path.read_text().splitlines()
    n_v = sum(x.startswith("v ") for x in lines)
    n_vt = sum(x.startswith("vt ") for x in lines)
    faces = [x for x in lines if x.startswith("f ")]
    assert n_v == t.n_vertices and n_vt > n_v        # seams: more UVs than vertices
    assert len(faces) == len(t.faces) and faces[0].count("/") == 6
    np.testing.assert_allclose(read_body(path), v, atol=1e-6)
    uv = np.array([x.split()[1:] for x in lines if x.startswith("vt ")], float)
    assert uv.min() >= 0 and uv.max() <= 1


def test_fine_uvs_are_the_base_layout_subdivided():
    from bodyshape_app.mesh.uv import uv_layout

    base, fine = uv_layout("base"), uv_layout("fine")
    op = fine_operator()
    assert fine.faces_uv.shape == op.faces.shape
    # Each fine corner triangle lies in its base triangle's UV triangle,
    # halving it: corner 0 keeps its UV, the midpoints are the edges'.
    f, ff = base.faces_uv, fine.faces_uv
    np.testing.assert_allclose(fine.uv[ff[0::4, 0]], base.uv[f[:, 0]])
    np.testing.assert_allclose(fine.uv[ff[0::4, 1]], (base.uv[f[:, 0]] + base.uv[f[:, 1]]) / 2)
    # UV seams stay where the geometry's corners split.
    seams_geometry = len(np.unique(np.column_stack([op.faces.ravel(), ff.ravel()]), axis=0))
    assert seams_geometry > op.n_fine


def test_pose_files_load_and_bad_ones_are_one_line_errors(tmp_path):
    good = tmp_path / "wave.json"
    good.write_text(json.dumps({"rig": "game_engine", "units": "degrees",
                                "rotations": {"upperarm_r": [0, 0, 60],
                                              "lowerarm_r": {"quaternion": [1, 0, 0, 0]}}}))
    pose = read_pose(good)
    assert pose.rig == "game_engine" and set(pose.rotations) == {"upperarm_r", "lowerarm_r"}
    moved = pose_body(load_template().vertices, pose).vertices
    assert np.abs(moved - load_template().vertices).max() > 0.1
    # MPFB2's own pose files are read as they are (radians, skeleton_type).
    mpfb = tmp_path / "mpfb.json"
    mpfb.write_text(json.dumps({"skeleton_type": "default_no_toes",
                                "bone_rotations": {"upperarm01.L": [0.0, 0.0, 0.52]},
                                "bone_translations": {}, "has_ik_bones": False}))
    assert read_pose(mpfb).rig == "default"
    bad = {
        "not json": "{",
        "unknown rig": {"rig": "smpl", "units": "degrees", "rotations": {}},
        "unknown bone": {"rig": "mixamo", "units": "degrees", "rotations": {"Elbow": [0, 0, 0]}},
        "units": {"rig": "mixamo", "units": "grad", "rotations": {}},
        "rotation": {"rig": "mixamo", "units": "degrees",
                     "rotations": {"mixamorig:Head": [0, "x", 0]}},
        "key": {"rig": "mixamo", "units": "degrees", "rotations": {}, "rotatoins": {}},
    }
    for label, doc in bad.items():
        path = tmp_path / f"{label.replace(' ', '_')}.json"
        path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
        with pytest.raises(BodyShapeError) as info:
            read_pose(path)
        assert str(path) in str(info.value) and "\n" not in str(info.value), label
    with pytest.raises(BodyShapeError, match="use --rig game_engine"):
        pose_body(load_template().vertices, good, "mixamo")
    with pytest.raises(BodyShapeError, match="unknown pose"):
        parse_pose("sitting")
    assert set(POSE_NAMES) == {"a-pose", "t-pose", "seated"}


def test_cli_writes_a_rigged_posed_glb_and_refuses_bad_poses(tmp_path, capsys):
    out = tmp_path / "b.glb"
    assert main(["synth", "--model", "female", "--set", "stature=1.60", "--rig", "mixamo",
                 "--pose", "t-pose", "-o", str(out)]) == 0
    g = pygltflib.GLTF2().load(str(out))
    assert g.skins and g.nodes[g.skins[0].skeleton].name == "mixamorig:Hips"
    # Measurements are the rest pose's: the file's bind pose measures as printed.
    capsys.readouterr()
    assert main(["measure", "--json", str(out)]) == 0
    stature = json.loads(capsys.readouterr().out)["stature"]
    assert stature == pytest.approx(1.60, abs=0.02)
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    target = tmp_path / "never.glb"
    assert main(["synth", "--set", "stature=1.7", "--pose", str(bad), "-o", str(target)]) == 2
    err = capsys.readouterr().err
    assert "pose file" in err and len(err.strip().splitlines()) == 1 and not target.exists()
    with pytest.raises(SystemExit):     # argparse's choices
        main(["synth", "--set", "stature=1.7", "--rig", "kinect", "-o", str(target)])
    obj = tmp_path / "seated.obj"
    assert main(["synth", "--set", "stature=1.7", "--rig", "game_engine", "--pose", "seated",
                 "-o", str(obj)]) == 0
    assert "hold no skeleton" in capsys.readouterr().err
