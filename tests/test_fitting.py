"""Scan simulation and template fitting: what a user with raw scans relies on."""

from __future__ import annotations

import numpy as np
import pytest

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import read_mesh, write_mesh
from bodyshape_app.mesh.template import load_template
from model_builder.cli import main as build_main
from bodyshape_app.fitting import (DEFAULT_SCHEDULE, Stage, fit_files, fit_scan, read_scan,
                                   similarity)
from bodyshape_app.fitting.scan import read_markers, write_markers, write_point_cloud
from model_builder.fitting.simulate import random_pose, simulate_scan, simulate_scan_files

# A short schedule for the tests that check behaviour rather than accuracy.
QUICK = (Stage(0.0, 1.0, 10.0, np.inf, 1), Stage(1.0, 1.0, 3.0, 0.03, 2))


@pytest.fixture(scope="module")
def body(male_corpus):
    v, _ = read_mesh(male_corpus / "M0000.ply")
    return v


@pytest.fixture(scope="module")
def scanned(body, tmp_path_factory):
    d = tmp_path_factory.mktemp("scan")
    scan = simulate_scan_files_from(body, d / "s.ply", seed=2)
    return d, scan


def simulate_scan_files_from(body, out, **kw):
    t = load_template()
    src = out.with_name("body.ply")
    write_mesh(src, body, t.faces, dtype=np.float64)
    return simulate_scan_files(src, out, n_points=60_000, **kw)


# A full fit (~9 s on 2 cores): the tests that need it are marked slow.
@pytest.fixture(scope="module")
def fitted(scanned):
    d, _ = scanned
    return fit_files(d / "s.ply", d / "s_markers.csv", d / "fit.ply", report=d / "fit.json",
                     truth=d / "s_truth.ply")


def test_simulated_scan_has_its_own_points_holes_noise_and_markers(body, scanned):
    d, scan = scanned
    t = load_template()
    pts = read_scan(d / "s.ply").points
    assert 50_000 <= len(pts) <= 60_000
    # Not the template's vertices: no scan point coincides with a body vertex.
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(body).query(pts[:5000])
    assert np.median(dist) > 1e-4
    # Holes: the soles and the top of the head are unseen.
    sole = body[:, 1] < 0.01
    dist, _ = cKDTree(pts).query(body[sole])
    assert np.mean(dist > 0.01) > 0.5
    assert 0.5 < scan.stats["visible_fraction"] < 0.9
    mk = read_markers(d / "s_markers.csv")
    assert 0 < len(t.landmarks) - len(mk) <= 5
    err = [np.linalg.norm(mk[n] - body[t.landmarks[n]]) for n in mk]
    assert 0.0005 < np.mean(err) < 0.012


@pytest.mark.slow
def test_fit_is_close_to_the_truth_and_to_the_scan(fitted, scanned):
    d, _ = scanned
    rep = fitted.report
    assert fitted.converged
    assert (d / "fit.ply").is_file() and (d / "fit.json").is_file()
    assert rep["scan_to_surface"]["mean_mm"] < 2.5
    # The aims (the shape-model start fitted to the scan, 2.9 / 7.9 mm
    # here when written).
    assert rep["truth"]["correspondence"]["mean_mm"] < 5
    assert rep["truth"]["correspondence"]["p95_mm"] < 12
    assert rep["truth"]["landmarks"]["mean_mm"] < 12
    v, f = read_mesh(d / "fit.ply")
    assert v.shape == (13380, 3) and abs(v[:, 1].min()) < 1e-9


@pytest.mark.slow
def test_vertices_hidden_behind_the_face_are_not_pulled_onto_it(fitted, scanned, body):
    from scipy.spatial import cKDTree

    _, scan = scanned
    head = body[:, 1] > 0.9 * body[:, 1].max()
    dist, _ = cKDTree(scan.points).query(body)
    hidden = head & (dist > 0.008)        # eye sockets and the like
    assert hidden.sum() > 100
    assert fitted.accepted[hidden].mean() < 0.05
    err = np.linalg.norm(fitted.scan_vertices - body, axis=1)
    assert err[hidden].mean() < 0.006


@pytest.mark.slow
def test_holes_are_filled_by_the_template_not_collapsed(fitted, scanned, body):
    t = load_template()
    holes = ~fitted.accepted
    assert holes.sum() > 1000            # the scan has real holes
    err = np.linalg.norm(fitted.scan_vertices - body, axis=1)
    assert err[holes].mean() < 0.015
    # Not pulled into a point or a seam: the hole's triangles keep their area.
    def area(x):
        a, b, c = (x[t.faces[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    in_hole = holes[t.faces].all(axis=1)
    ratio = area(fitted.scan_vertices)[in_hole].sum() / area(body)[in_hole].sum()
    assert 0.85 < ratio < 1.15


@pytest.mark.slow
def test_similarity_start_handles_a_turned_shifted_millimetre_scan(body):
    t = load_template()
    T = random_pose(np.random.default_rng(4))
    scan = simulate_scan(body, t.faces, t.landmarks, n_points=30_000, seed=3, pose=T, unit="mm")
    res = fit_scan(scan.points, scan.markers, scan.normals, truth=scan.truth, schedule=QUICK)
    assert res.report["unit"] == "mm"
    assert any("mm" in n for n in res.report["notes"])
    assert res.report["truth"]["correspondence"]["mean_mm"] < 20
    # The body frame undoes the turn: upright, floor at 0, metres.
    assert abs(res.vertices[:, 1].max() - body[:, 1].max()) < 0.03
    assert np.allclose(res.scan_vertices.mean(0), scan.truth.mean(0), atol=30)  # mm


def test_similarity_recovers_a_known_transform():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    R = random_pose(rng)[:3, :3]
    dst = 1000 * src @ R.T + [1, 2, 3]
    c, R2, t = similarity(src, dst)
    assert np.isclose(c, 1000) and np.allclose(R2, R) and np.allclose(t, [1, 2, 3])


def _run_fit(d, markers, extra=()):
    out = d / "out.ply"
    rc = build_main(["fit", str(d / "s.ply"), "--markers", str(markers), "-o", str(out),
                     "--no-truth", *extra])
    return rc, out


@pytest.mark.parametrize("case, message", [
    ("none", "no markers"),
    ("few", "the fit needs at least"),
    ("unknown", "unknown marker name(s) left_ear_lobe"),
    ("planar", "markers lie (nearly) on a plane"),
])
def test_bad_markers_exit_2_and_write_nothing(scanned, tmp_path, case, message, capsys,
                                              monkeypatch):
    import bodyshape_app.fitting.fit as fit
    import bodyshape_app.fitting.prior as prior
    import bodyshape_app.fitting.register as register

    def no_fitting(*a, **k):
        raise AssertionError("bad markers must be refused before any fitting work")

    # Refused up front, not after a fit that then fails to converge.
    monkeypatch.setattr(fit, "load_prior", no_fitting)
    monkeypatch.setattr(prior, "fit_prior", no_fitting)
    monkeypatch.setattr(register, "AffineSystem", no_fitting)
    d, _ = scanned
    mk = read_markers(d / "s_markers.csv")
    if case == "none":
        mk = {}
    elif case == "few":
        mk = dict(list(mk.items())[:4])
    elif case == "unknown":
        mk["left_ear_lobe"] = np.zeros(3)
    elif case == "planar":
        mk = {n: p * [1, 1, 0] for n, p in mk.items()}
    path = tmp_path / "m.csv"
    write_markers(path, mk)
    rc, out = _run_fit(d, path)
    assert rc == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err
    assert message in err


def test_empty_scan_and_missing_files_are_clear_errors(tmp_path, scanned, capsys):
    d, _ = scanned
    write_point_cloud(tmp_path / "empty.ply", np.zeros((0, 3)))
    rc = build_main(["fit", str(tmp_path / "empty.ply"), "--markers",
                     str(d / "s_markers.csv"), "-o", str(tmp_path / "o.ply")])
    assert rc == 2 and not (tmp_path / "o.ply").exists()
    assert "empty" in capsys.readouterr().err
    with pytest.raises(BodyShapeError, match="marker file not found"):
        read_markers(tmp_path / "nope.csv")


def test_non_manifold_mesh_scan_is_used_as_points(tmp_path):
    import trimesh

    m = trimesh.creation.icosphere(4)
    a, b = m.edges_unique[0]
    f = np.vstack([m.faces, [[a, b, len(m.vertices)]]])    # a fin on an edge
    v = np.vstack([m.vertices, [[0, 0, 2.0]]])
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "nm.ply")
    s = read_scan(tmp_path / "nm.ply")
    assert s.normals is not None and len(s.points) == len(v)
    assert any("non-manifold" in n for n in s.notes)


def test_implausible_scale_is_refused(body):
    t = load_template()
    scan = simulate_scan(body, t.faces, t.landmarks, n_points=5000, seed=1)
    mk = {n: p * 37.0 for n, p in scan.markers.items()}
    with pytest.raises(BodyShapeError, match="times the template"):
        fit_scan(scan.points * 37.0, mk, scan.normals, schedule=QUICK)


@pytest.mark.slow
def test_a_fit_that_does_not_converge_is_flagged_and_not_written(scanned, tmp_path):
    d, _ = scanned
    one = (Stage(0.0, 1.0, 10.0, np.inf, 1), Stage(1.0, 0.01, 0.1, 0.05, 1))
    out = tmp_path / "fit.ply"
    with pytest.raises(BodyShapeError, match="did not converge"):
        fit_files(d / "s.ply", d / "s_markers.csv", out, report=tmp_path / "r.json",
                  schedule=one)
    assert not out.exists() and (tmp_path / "r.json").is_file()
    assert DEFAULT_SCHEDULE[0].alpha == 0.0     # markers and smoothness come first


def test_from_scans_resumes_skips_failures_and_writes_a_corpus(scanned, tmp_path):
    import shutil

    from model_builder.corpus import read_attributes
    from model_builder.from_scans import fit_folder

    d, _ = scanned
    scans = tmp_path / "scans"
    scans.mkdir()
    shutil.copy(d / "s.ply", scans / "A.ply")
    shutil.copy(d / "s_markers.csv", scans / "A_markers.csv")
    shutil.copy(d / "s.ply", scans / "B.ply")
    # (without a markers file B would be fitted without markers; one with too
    # few markers fails)
    (scans / "B_markers.csv").write_text("name,x,y,z\n")
    work = scans / "fits"
    work.mkdir()
    # Fitted before (the scanned body stands in for its fit): resumed.
    shutil.copy(d / "body.ply", work / "A.ply")
    (work / "A.json").write_text("{}\n")
    (scans / "subjects.csv").write_text("id,sex,age\nA,male,30\nB,male,31\n")
    res = fit_folder(scans)
    assert res.resumed == ["A"] and res.fitted == ["A"] and "B" in res.failed
    table = read_attributes(res.corpus)
    assert list(table["id"]) == ["A"] and table["sex"][0] == "male"
    assert 1.5 < table["stature"][0] < 2.1
    (scans / "subjects.csv").unlink()
    with pytest.raises(BodyShapeError, match=r"no sex .* \(A, B\)"):
        fit_folder(scans)
