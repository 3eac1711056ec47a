"""A scan in the person's own pose becomes their rest-pose body (issue 23, item 2).

The fitter poses the shape model by linear blend skinning; the test bodies
are posed by dual-quaternion skinning (``simulate_pose``), so the fit never
sees a pose it could undo exactly.  The fast tests check the pieces (the
analytic Jacobian against finite differences, unposing, the pose file the
fit writes); the slow one fits a posed, turned, Z-up, millimetre scan with
a floor through ``bodyshape-build fit`` with no markers.
"""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodyshape_app.io.meshes import read_body
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.mesh.template import load_template
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.rig.poses import pose_body, read_pose
from hostile import run_main
from model_builder.cli import main as build_main
from bodyshape_app.cli import main as bs_main
from bodyshape_app.fitting.articulated import ArticulatedFit, fitted_pose, unpose
from bodyshape_app.fitting.posed_model import Articulated, step_rotations
from bodyshape_app.fitting.prior import load_prior
from bodyshape_app.fitting.scan import write_point_cloud
from model_builder.fitting.simulate import simulate_scan
from model_builder.fitting.simulate_pose import pose_person, pose_turns, random_person_pose


@pytest.fixture(scope="module")
def model():
    p = load_prior()
    return Articulated(p.mean, p.components, p.stdev, load_template().faces)


def _random_state(model, seed=0, spread=0.15):
    rng = np.random.default_rng(seed)
    G = np.tile(np.eye(3), (model.B, 1, 1))
    for b in model.fit:
        G[b] = Rotation.from_rotvec(rng.normal(scale=spread, size=3)).as_matrix()
    w = rng.normal(size=model.k) * model.stdev * 0.5
    return w, G, rng.normal(scale=0.02, size=3)


def test_the_skin_jacobian_is_the_finite_difference_of_the_posed_body(model):
    w, G, shift = _random_state(model)
    rest = model.rest(w)
    y, carried, D, jp, _ = model.pose(rest, G, shift)
    lin = model.linearize(carried, D, jp)
    rng = np.random.default_rng(1)
    vertices = rng.choice(model.V, 500, replace=False)
    directions = rng.normal(size=(500, 3))
    rows = lin.rows(vertices, directions)
    k, nF = model.k, len(model.fit)
    for _ in range(3):
        x = rng.normal(size=lin.n) * 1e-6
        G2 = step_rotations(G, D, model.fit, model.fit_parent, x[k:k + 3 * nF].reshape(nF, 3))
        y2 = model.pose(model.rest(w + x[:k]), G2, shift + x[k + 3 * nF:])[0]
        moved = np.einsum("mi,mi->m", y2[vertices] - y[vertices], directions)
        np.testing.assert_allclose(rows @ x, moved, rtol=1e-4, atol=1e-11)


def test_unposing_gives_back_the_rest_body(model):
    w, G, shift = _random_state(model, seed=2)
    rest = model.rest(w)
    posed = model.pose(rest, G, shift)[0]
    back = unpose(model, posed, G, shift, model.rest(np.zeros(model.k)), rounds=25)
    assert np.abs(back - rest).max() < 1e-6


def test_the_fitted_pose_file_poses_a_body_as_the_fit_did(model, tmp_path):
    w, G, _ = _random_state(model, seed=3)
    G[model.fit[0]] = np.eye(3)             # the whole body's turn is no part of a pose file
    rest = model.rest(w)
    art = ArticulatedFit(w, rest, G, np.zeros(3), None, None, [])
    fp = fitted_pose(model, rest, art)
    path = tmp_path / "pose.json"
    path.write_text(json.dumps(fp.pose_document("test")))
    pose = read_pose(path)                  # the project's own pose-file reader
    # Skinning alone (before contacts are pressed), as the fit poses it.
    ours = pose_body(rest, pose, "default").skinned
    ours[:, 1] -= ours[:, 1].min()
    lbs = model.pose(rest, G, np.zeros(3))[0]
    lbs[:, 1] -= lbs[:, 1].min()
    assert np.abs(ours - lbs).max() < 1e-6
    # The report gives each bone's turn in degrees.
    rep = fp.report()
    b = model.fit[6]
    name = model.rig.bone_names[b]
    assert rep["bones"][name]["angle_deg"] == pytest.approx(
        np.degrees(Rotation.from_matrix(G[b]).magnitude()), abs=0.01)


def test_test_bodies_are_not_posed_by_the_fitters_skinning(model):
    """Dual-quaternion skinning keeps a bent joint's volume; linear blending does not."""
    rest = model.rest(np.zeros(model.k))
    pose = {"elbow_flexion.L": 30.0, "shoulder_abduction.L": 25.0}
    dq = pose_person(rest, pose)
    G = np.tile(np.eye(3), (model.B, 1, 1))
    j = model.heads @ rest
    forearms = {s: j[model.rig.bone(f"wrist.{s}")] - j[model.rig.bone(f"lowerarm01.{s}")] for s in "LR"}
    for name, r in pose_turns(pose, forearms).items():
        G[model.rig.bone(name)] = r
    lbs = model.pose(rest, G, np.zeros(3))[0]
    lbs[:, 1] -= lbs[:, 1].min()
    gap = np.linalg.norm(dq - lbs, axis=1)
    assert gap.max() > 0.002                         # they differ at the joints ...
    assert np.median(gap) < 1e-4                     # ... and agree on rigid parts
    np.testing.assert_allclose(pose_person(rest, {}), rest - [0, rest[:, 1].min(), 0],
                               atol=1e-9)


def _rigid_error(x: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(V,) distance of x (V, 3) from truth after the best rigid alignment (Kabsch)."""
    a, b = x - x.mean(0), truth - truth.mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    r = u @ np.diag([1, 1, np.sign(np.linalg.det(u @ vt))]) @ vt
    return np.linalg.norm(a @ r - b, axis=1)


def _turn(axis: int, degrees: float) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(degrees) * np.eye(3)[axis]).as_matrix()


@pytest.mark.slow
def test_a_posed_scan_without_markers_becomes_the_persons_rest_body(tmp_path):
    rng = np.random.default_rng(31)
    model = ShapeModel.load("male")
    truth = synthesize(model, {"stature": model.attribute("stature").percentile(75),
                               "weight": model.attribute("weight").percentile(50)}).vertices
    pose = random_person_pose(rng)
    pose.update({"shoulder_abduction.L": 22.0, "shoulder_abduction.R": -18.0,
                 "elbow_flexion.R": 28.0, "head_turn": 10.0})
    posed = pose_person(truth, pose)
    # Z-up, millimetres, at a heading, with the floor the person stood on.
    rot = _turn(0, 90) @ _turn(1, 137.0)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot, [0.3, -0.2, 0.5]
    tpl = load_template()
    sc = simulate_scan(posed, tpl.faces, tpl.landmarks, n_points=250_000, pose=T, unit="mm",
                       seed=31)
    floor = np.column_stack([rng.uniform(-1, 1, 20_000), rng.normal(0, 0.001, 20_000),
                             rng.uniform(-1, 1, 20_000)])
    pts = np.vstack([sc.points, (floor @ rot.T + T[:3, 3]) * 1000])
    nrm = np.vstack([sc.normals, np.tile(rot[:, 1], (len(floor), 1))])
    scan = tmp_path / "scan.ply"
    write_point_cloud(scan, pts, nrm)
    out, glb, pose_file, report = (tmp_path / n for n in ("fit.ply", "posed.glb", "pose.json",
                                                           "fit.json"))
    proc = run_main(build_main, "fit", str(scan), "-o", str(out), "--posed", str(glb),
                    "--pose-out", str(pose_file), "--report", str(report))
    assert proc.returncode == 0, proc.stderr
    fitted = read_body(out)
    # After a rigid alignment the unposed fit is the person's rest body.
    err = _rigid_error(fitted, truth)
    assert err.mean() < 0.005 and np.percentile(err, 95) < 0.012, \
        (err.mean(), np.percentile(err, 95))
    got, want = (measure(v, names=["stature", "weight"]) for v in (fitted, truth))
    assert abs(got["stature"] - want["stature"]) < 0.005
    assert abs(got["weight"] - want["weight"]) < 1.0
    # The pose it found: the elbow bent, the arms raised and lowered as they were.
    rep = json.loads(report.read_text())
    # The crown the scanner's horizontal heads did not see: stature is the
    # model's more than the scan's; the waist and hips were seen.
    assert "stature" in rep["unseen_measurements"]
    assert not {"waist_circumference", "hip_circumference"} & set(rep["unseen_measurements"])
    # The individual carries that: measure of the fitted file flags stature.
    assert (tmp_path / "fit.ply.seen.json").is_file()
    shown = run_main(bs_main, "measure", str(out))
    assert shown.returncode == 0, shown.stderr
    line = next(ln for ln in shown.stdout.splitlines() if ln.split()[:1] == ["stature"])
    assert "° the model's" in line
    waist = next(ln for ln in shown.stdout.splitlines() if ln.split()[:1] == ["waist_circumference"])
    assert "°" not in waist
    bones = rep["pose"]["bones"]
    assert bones["lowerarm01.R"]["angle_deg"] == pytest.approx(28.0, abs=6.0)
    assert bones["upperarm01.L"]["rotation_vector_deg"][2] > 10          # raised (+Z turn)
    assert bones["upperarm01.R"]["rotation_vector_deg"][2] > 8           # lowered (mirrored)
    # The pose file poses the fitted body as the scan stood; the GLB carries it.
    posed_again = pose_body(fitted, read_pose(pose_file), "default").vertices
    assert _rigid_error(posed_again, posed).mean() < 0.008
    np.testing.assert_allclose(read_body(glb), fitted, atol=1e-5)   # bound to the rest body


def test_measurements_on_unseen_surface_are_named():
    from bodyshape_app.measurement.unseen import unseen_measurements

    v = ShapeModel.load("all").vertices(np.zeros(40))
    seen = np.ones(len(v), bool)
    assert unseen_measurements(v, seen) == {}
    crown, soles = v[:, 1] > v[:, 1].max() - 0.03, v[:, 1] < 0.02
    seen[crown | soles] = False
    flagged = unseen_measurements(v, seen)
    assert flagged["stature"] == pytest.approx(1.0)           # crown and sole: all unseen
    assert "foot_breadth_horizontal" in flagged
    # A height is half its landmark and half the sole standing on the floor.
    assert "acromial_height" not in flagged and "waist_circumference" not in flagged


def test_fit_scan_refuses_what_is_no_scan_in_one_error():
    import bodyshape_app as bs

    with pytest.raises(bs.BodyShapeError, match="needs at least"):
        bs.fit_scan(np.zeros((10, 3)))
    with pytest.raises(bs.BodyShapeError, match="scan must be a path"):
        bs.fit_scan({"x": 1})
    with pytest.raises(bs.BodyShapeError, match="units"):
        bs.fit_scan(np.zeros((10, 3)), units="furlong")


@pytest.mark.slow
def test_the_api_fits_a_posed_scan_into_an_individual_to_edit(tmp_path):
    import bodyshape_app as bs

    model = bs.load_model("female")
    truth = synthesize(model, {"stature": 1.62, "weight": 64.0}).vertices
    posed = pose_person(truth, {"shoulder_abduction.L": -15.0, "shoulder_abduction.R": 20.0,
                                "elbow_flexion.L": 20.0, "head_turn": -8.0})
    tpl = load_template()
    sc = simulate_scan(posed, tpl.faces, tpl.landmarks, n_points=150_000, seed=32)
    scan = tmp_path / "scan.ply"
    write_point_cloud(scan, sc.points, sc.normals)
    me = bs.fit_scan(scan, model=model)
    assert isinstance(me, bs.Body) and me.report["converged"]
    assert abs(me.measurements["stature"] - 1.62) < 0.008
    assert me.pose.report()["bones"]["lowerarm01.L"]["angle_deg"] > 12
    assert me.posed_vertices.shape == truth.shape
    heavier = bs.edit(model, me, {"weight": 70.0}, hold=["stature"], exact=True)
    assert abs(heavier.measurements["weight"] - 70.0) < 0.1
    assert abs(heavier.measurements["stature"] - me.measurements["stature"]) < 0.002
