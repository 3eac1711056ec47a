"""``bodyshape-build fit SCAN`` without markers: a scan at any heading, Z-up or Y-up, in
metres or millimetres, with a floor, becomes the person's body (issue 23, item 1).

The scans are simulated (a four-head scanner: holes, 2 mm range noise) of
bodies the fit was not tuned on; what is not a standing person is refused
in one line with nothing written.
"""

import json

import numpy as np
import pytest

from bodyshape_app.io.meshes import read_mesh
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.mesh.template import load_template
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.synthesis import synthesize
from hostile import assert_clean_exit, run_main
from model_builder.cli import main as build_main
from bodyshape_app.fitting.scan import write_point_cloud
from model_builder.fitting.simulate import simulate_scan


def _turn(axis: int, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def _scan(tmp_path, seed: int, z_up: bool, unit: str, floor=True, loose=False,
          off_model=False):
    """A simulated scan file of a body not tuned on, and its truth (body frame, metres).

    ``off_model``: a body the shape model cannot quite make (a random shape
    of about one standard deviation per component, plus 5 mm of smooth
    detail), as a real person's is; else a body of the model's regression.
    """
    rng = np.random.default_rng(seed)
    sex = ("female", "male")[seed % 2]
    model = ShapeModel.load(sex)
    if off_model:
        body = model.vertices(rng.normal(size=model.n_components) * model.stdev)
        body = body + 0.005 * sum(
            np.sin(body @ rng.normal(scale=8.0, size=3) + rng.uniform(0, 2 * np.pi))[:, None]
            * rng.normal(size=3) for _ in range(6)) / 6
        body[:, 1] -= body[:, 1].min()
    else:
        body = synthesize(model, {"stature": model.attribute("stature").percentile(
            int(rng.choice([5, 25, 50, 75, 95]))),
            "weight": model.attribute("weight").percentile(int(rng.choice([10, 50, 90])))}
        ).vertices
    rot = _turn(1, rng.uniform(0, 360))          # a heading about the body's up
    if z_up:
        rot = _turn(0, 90) @ rot                 # Blender's / photogrammetry's Z-up
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, rng.normal(size=3)
    tpl = load_template()
    sc = simulate_scan(body, tpl.faces, tpl.landmarks, n_points=250_000, pose=pose, unit=unit,
                       seed=seed)
    pts, nrm = sc.points, sc.normals
    per_m = 1000.0 if unit == "mm" else 1.0
    extra_p, extra_n = [], []
    if floor:                                    # the floor the person stood on, 2 x 2 m
        disc = np.column_stack([rng.uniform(-1, 1, 20_000), rng.normal(0, 0.001, 20_000),
                                rng.uniform(-1, 1, 20_000)])
        extra_p.append((disc @ rot.T + pose[:3, 3]) * per_m)
        extra_n.append(np.tile(rot[:, 1], (len(disc), 1)))
    if loose:                                    # a stray object beside the person
        blob = rng.normal(0, 0.03, (3000, 3)) + [0.9, 0.5, 0.0]
        extra_p.append((blob @ rot.T + pose[:3, 3]) * per_m)
        extra_n.append(rng.normal(size=(3000, 3)))
    if extra_p:
        pts, nrm = np.vstack([pts, *extra_p]), np.vstack([nrm, *extra_n])
    path = tmp_path / "scan.ply"
    write_point_cloud(path, pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
    return path, body, sc


@pytest.mark.slow
@pytest.mark.parametrize("seed, z_up, unit, off_model, mean_mm, p95_mm, kg", [
    (21, True, "mm", False, 6, 12, 1.0),  # a body of the model's regression: 2-4 mm here
    (22, False, "m", True, 7, 16, 1.5),   # one it cannot quite make: 4-5 mm, 11-13 mm, 1.3 kg
])
def test_a_scan_without_markers_becomes_the_persons_body(tmp_path, seed, z_up, unit, off_model,
                                                         mean_mm, p95_mm, kg):
    path, truth, _ = _scan(tmp_path, seed, z_up, unit, loose=seed == 21, off_model=off_model)
    out, report = tmp_path / "fit.ply", tmp_path / "fit.json"
    proc = run_main(build_main, "fit", str(path), "-o", str(out), "--report", str(report))
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(report.read_text())
    notes = " ".join(rep["notes"])
    assert "removed a floor" in notes and f"the file's {'z' if z_up else 'y'} axis up" in notes
    assert f"unit {unit}" in notes
    if seed == 21:
        assert "removed loose parts" in notes
    assert rep["markers"] is None and rep["n_markers"] == 0 and rep["converged"]
    # The report speaks per body region and per stage.
    regions = rep["regions"]
    assert set(regions) == {"head and neck", "left arm", "right arm", "left leg", "right leg",
                            "torso"}
    assert all(0 < r["coverage"] <= 1 and r["scan_to_surface"]["mean_mm"] < 5
               for r in regions.values())
    assert set(rep["timings_s"]) == {"align_and_start", "register", "report"}
    fitted, _ = read_mesh(out)
    # In the body's frame (feet on y = 0): placed alike left-right and
    # front-back, the vertices are the person's.
    shift = np.median(truth - fitted, axis=0)
    shift[1] = 0.0
    err = np.linalg.norm(fitted + shift - truth, axis=1)
    assert err.mean() < mean_mm / 1000 and np.percentile(err, 95) < p95_mm / 1000, \
        (err.mean(), np.percentile(err, 95))
    got, want = measure(fitted, names=["stature", "weight"]), measure(truth, names=["stature",
                                                                                  "weight"])
    assert abs(got["stature"] - want["stature"]) < 0.005
    assert abs(got["weight"] - want["weight"]) < kg


def _refused(tmp_path, points, why):
    path = tmp_path / "thing.ply"
    write_point_cloud(path, points)
    out = tmp_path / "fit.ply"
    proc = run_main(build_main, "fit", str(path), "-o", str(out))
    assert proc.returncode == 2
    assert_clean_exit(proc)
    assert why in proc.stderr, proc.stderr
    assert not out.exists()


def test_what_is_no_standing_person_is_refused_in_one_line(tmp_path):
    rng = np.random.default_rng(0)
    # Too few points; a flat sheet; a chair-sized box (0.9 m in mm: no unit
    # makes it a person); the top half of a body (a torso cut at the waist).
    _refused(tmp_path, rng.normal(size=(200, 3)), "needs at least 1000")
    sheet = np.column_stack([rng.uniform(0, 1.7, 50_000), rng.uniform(0, 0.6, 50_000),
                             rng.normal(0, 1e-4, 50_000)])
    _refused(tmp_path, sheet, "flat")
    box = rng.uniform([0, 0, 0], [450, 900, 500], (50_000, 3))
    _refused(tmp_path, box, "no standing person")
    tpl = load_template()
    torso = tpl.vertices[tpl.vertices[:, 1] > 0.9]
    _refused(tmp_path, np.repeat(torso, 5, axis=0) + rng.normal(0, 1e-3, (5 * len(torso), 3)),
             "no standing person")


def test_without_markers_the_bare_template_start_is_refused(tmp_path):
    path, _, _ = _scan(tmp_path, 3, False, "m", floor=False)
    proc = run_main(build_main, "fit", str(path), "--no-prior", "-o", str(tmp_path / "f.ply"))
    assert proc.returncode == 2
    assert_clean_exit(proc)
    assert "without --markers starts from the shape model" in proc.stderr


@pytest.mark.parametrize("z_up, unit, heading", [(True, "mm", 130.0), (False, "m", 250.0),
                                                 (True, "m", 10.0)])
def test_orient_finds_up_unit_floor_and_the_two_headings(z_up, unit, heading):
    # The orientation stage alone, on the template's points: one of the two
    # candidates is the true rotation, the unit and the floor are found.
    from bodyshape_app.fitting.orient import orient

    rng = np.random.default_rng(1)
    v = load_template().vertices
    pts = np.repeat(v, 4, axis=0) + rng.normal(0, 0.002, (4 * len(v), 3))
    floor = np.column_stack([rng.uniform(-1, 1, 8000), rng.normal(0, 0.001, 8000),
                             rng.uniform(-1, 1, 8000)])
    rot = _turn(1, heading)
    if z_up:
        rot = _turn(0, 90) @ rot
    per_m = 1000.0 if unit == "mm" else 1.0
    o = orient(np.vstack([pts, floor]) @ rot.T * per_m)
    assert o.unit == unit
    # The floor goes, and with it the soles within its 12 mm layer (the model
    # fills them in, as any unseen part).
    assert (~o.keep[len(pts):]).mean() > 0.95 and o.keep[:len(pts)].mean() > 0.95
    assert any(np.abs(c.rotation - rot).max() < 0.05 for c in o.candidates)
    work = o.candidates[0].to_work(pts @ rot.T * per_m)
    assert abs(np.ptp(work[:, 1]) - np.ptp(v[:, 1])) < 0.01     # upright, in metres
