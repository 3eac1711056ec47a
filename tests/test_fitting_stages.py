"""The fit's stages on small arrays: align, correspond, shape-model start, register, report."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from trimesh.registration import procrustes
from trimesh.triangles import closest_point

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.fitting.align import Alignment, align, check_markers, detect_unit, similarity
from bodyshape_app.fitting.correspond import (ScanTarget, border_points, estimate_normals,
                                              match_scan, point_to_mesh_distance)
from bodyshape_app.fitting.prior import fit_prior, thin_plate_warp
from bodyshape_app.fitting.register import AffineSystem, Stage, register
from bodyshape_app.fitting.report import fit_report_text, not_converged_because, stats_mm
from bodyshape_app.fitting.scan import read_markers, write_markers


def _rotation(seed):
    return Rotation.random(random_state=seed).as_matrix()


# -- align ------------------------------------------------------------------

def test_similarity_recovers_scale_rotation_and_shift_like_trimesh():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(30, 3))
    R = _rotation(2)
    dst = 10.0 * src @ R.T + [0.5, -2.0, 3.0]
    c, R2, t = similarity(src, dst)
    assert np.isclose(c, 10.0) and np.allclose(R2, R) and np.allclose(t, [0.5, -2.0, 3.0])
    matrix, _, _ = procrustes(src, dst, reflection=False)
    assert np.allclose(c * R2, matrix[:3, :3]) and np.allclose(t, matrix[:3, 3])


def test_similarity_has_trimesh_rotation_but_least_squares_scale_on_noisy_points():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(40, 3))
    dst = 2.0 * src @ _rotation(4).T + rng.normal(scale=0.3, size=src.shape)
    c, R, t = similarity(src, dst)
    matrix, _, _ = procrustes(src, dst, reflection=False)
    s = np.cbrt(np.linalg.det(matrix[:3, :3]))
    assert np.allclose(R, matrix[:3, :3] / s, atol=1e-12)
    # trimesh scales by the ratio of spreads (noise inflates it); Umeyama's
    # scale is the least-squares one: no other scale fits better.
    assert s > c

    def cost(scale):
        return ((dst - scale * src @ R.T - (dst.mean(0) - scale * R @ src.mean(0))) ** 2).sum()

    assert cost(c) < cost(s) and cost(c) < cost(1.01 * c) and cost(c) < cost(0.99 * c)


def test_similarity_never_reflects():
    rng = np.random.default_rng(5)
    src = rng.normal(size=(20, 3))
    mirrored = src * [-1, 1, 1]
    _, R, _ = similarity(src, mirrored)
    assert np.isclose(np.linalg.det(R), 1.0)
    matrix, _, _ = procrustes(src, mirrored, reflection=False)
    assert np.allclose(R, matrix[:3, :3] / np.cbrt(np.linalg.det(matrix[:3, :3])))


@pytest.mark.parametrize("scale, unit", [(1.1, "m"), (95.0, "cm"), (1700.0, "mm")])
def test_detect_unit(scale, unit):
    assert detect_unit(scale)[0] == unit


def test_detect_unit_refuses_an_implausible_scale():
    with pytest.raises(BodyShapeError, match="times the template's size"):
        detect_unit(10.0)


def test_align_maps_markers_to_the_work_frame_and_back():
    rng = np.random.default_rng(6)
    lm = rng.normal(size=(10, 3))
    R = _rotation(7)
    mk = (1.05 * lm @ R.T + [1.0, 0.0, 2.0]) * 1000          # millimetres
    al = align(lm, mk, [f"m{i}" for i in range(10)])
    assert al.unit == "mm" and np.isclose(al.body_scale, 1.05)
    assert np.allclose(al.to_work(mk), 1.05 * lm)
    assert np.allclose(al.to_scan(al.to_work(mk)), mk)
    assert np.allclose(al.directions_to_work(R[:, 0][None]), [[1, 0, 0]])


def test_align_refuses_a_marker_far_from_its_landmark():
    rng = np.random.default_rng(8)
    lm = rng.normal(size=(10, 3))
    mk = lm.copy()
    mk[3] += [0, 0, 2.0]
    with pytest.raises(BodyShapeError, match="marker 'm3'"):
        align(lm, mk, [f"m{i}" for i in range(10)])


def test_check_markers():
    landmarks = {f"m{i}": i for i in range(8)}
    rng = np.random.default_rng(9)
    good = {n: rng.normal(size=3) for n in landmarks}
    names, mk = check_markers(good, landmarks)
    assert names == sorted(good) and mk.shape == (8, 3)
    for markers, message in [({}, "no markers"),
                             ({**good, "x": np.zeros(3)}, "unknown marker name"),
                             (dict(list(good.items())[:5]), "at least 6"),
                             ({n: p * [1, 1, 0] for n, p in good.items()}, "plane")]:
        with pytest.raises(BodyShapeError, match=message):
            check_markers(markers, landmarks)


def test_alignment_is_a_plain_value():
    al = Alignment(2.0, np.eye(3), np.zeros(3), "m", 1.0)
    assert al.body_scale == 2.0


# -- correspond -------------------------------------------------------------

def test_point_to_mesh_distance_equals_trimesh_closest_point_over_all_triangles():
    mesh = trimesh.creation.icosphere(2)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    rng = np.random.default_rng(10)
    pts = rng.normal(size=(200, 3)) * 0.3 + rng.choice([-1, 1], size=(200, 1)) * 0.9
    tri = v[f]
    brute = np.array([np.linalg.norm(closest_point(tri, np.repeat(p[None], len(f), 0)) - p,
                                     axis=1).min() for p in pts])
    assert np.allclose(point_to_mesh_distance(pts, v, f), brute, atol=1e-12)


def _plane(n=40, spacing=0.01, hole=0.0):
    g = (np.arange(n) - n / 2) * spacing
    xx, yy = np.meshgrid(g, g)
    pts = np.c_[xx.ravel(), yy.ravel(), np.zeros(n * n)]
    return pts[np.linalg.norm(pts[:, :2], axis=1) >= hole]


def test_estimated_normals_are_the_plane_normal():
    pts = _plane()
    n = estimate_normals(pts, cKDTree(pts))
    assert np.allclose(np.abs(n[:, 2]), 1.0)


def test_border_points_ring_a_hole():
    pts = _plane(hole=0.08)
    border = border_points(pts, np.tile([0, 0, 1.0], (len(pts), 1)), cKDTree(pts))
    r = np.linalg.norm(pts[:, :2], axis=1)
    square = np.abs(pts[:, :2]).max(1) < 0.15          # away from the plane's own edge
    assert border[(r < 0.09) & square].mean() > 0.6     # the hole's rim
    assert not border[(r > 0.1) & square].any()


def test_match_scan_projects_onto_the_plane_and_rejects_far_and_over_holes():
    pts = _plane(hole=0.08)
    scan = ScanTarget.build(pts, np.tile([0, 0, 1.0], (len(pts), 1)))
    x = np.array([[0.12, 0.05, 0.004],       # above the surface: matched
                  [0.12, -0.1, 0.05],        # too far
                  [0.0, 0.0, 0.004],         # over the hole
                  [-0.1, 0.12, 0.002]])
    xn = np.tile([0, 0, 1.0], (4, 1))
    m = match_scan(x, xn, scan, max_dist=0.02, tangent_tol=0.006)
    assert m.accepted.tolist() == [True, False, False, True]
    ok = m.accepted
    assert np.allclose(m.targets[ok, 2], 0.0) and np.allclose(m.targets[ok, :2], x[ok, :2])
    assert np.allclose(m.distance[ok], -x[ok, 2])
    # Facing away from the scan's outward normals: rejected.
    assert not match_scan(x, -xn, scan, 0.02, 0.006).accepted.any()


# -- shape-model start ------------------------------------------------------

def _toy_model(seed=11, V=60, k=4):
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=3 * V)
    comps = np.linalg.qr(rng.normal(size=(3 * V, k)))[0].T
    return mean, comps, np.ones(k)


def test_fit_prior_recovers_a_model_body_from_its_markers():
    mean, comps, stdev = _toy_model()
    w = np.array([0.5, -0.3, 0.2, 0.1])
    body = (mean + w @ comps).reshape(-1, 3) + [0.1, 0.2, 0.3]
    lm = np.arange(0, 60, 3)
    y = fit_prior(mean, comps, stdev, lm, body[lm], reg=1e-9)
    assert np.allclose(y, body, atol=1e-5)


def test_fit_prior_on_a_scan_moves_toward_it():
    sphere = trimesh.creation.icosphere(2)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    V = len(v)
    # Two modes: grow the sphere, stretch it upwards.
    comps = np.stack([v.ravel(), (v * [0, 1, 0]).ravel()])
    comps /= np.linalg.norm(comps, axis=1, keepdims=True)
    stdev = np.ones(2)
    truth = v * [1.2, 1.5, 1.2]
    scan = ScanTarget.build(truth, trimesh.Trimesh(truth, f, process=False).vertex_normals)
    lm = np.array([0, 5, 11])
    markers_only = fit_prior(v.ravel(), comps, stdev, lm, truth[lm])
    fitted = fit_prior(v.ravel(), comps, stdev, lm, truth[lm], scan, faces=f, max_dist=0.5)
    assert (np.linalg.norm(fitted - truth, axis=1).mean()
            < 0.5 * np.linalg.norm(markers_only - truth, axis=1).mean())
    assert fitted.shape == (V, 3)


def test_thin_plate_warp_takes_src_to_dst_and_keeps_affine_maps():
    rng = np.random.default_rng(12)
    src = rng.normal(size=(12, 3))
    dst = src + rng.normal(scale=0.05, size=src.shape)
    assert np.allclose(thin_plate_warp(src, dst, src, smoothing=0.0), dst, atol=1e-8)
    A = np.array([[1.1, 0.1, 0], [0, 0.9, 0], [0.05, 0, 1.0]])
    pts = rng.normal(size=(50, 3))
    assert np.allclose(thin_plate_warp(src, src @ A.T + 1, pts), pts @ A.T + 1, atol=1e-8)


# -- register ---------------------------------------------------------------

def test_affine_system_reproduces_a_global_affine_from_markers():
    sphere = trimesh.creation.icosphere(1)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    A = np.array([[1.2, 0.1, 0], [0, 0.8, 0.2], [0, 0, 1.1]])
    target = v @ A.T + [0.1, 0, 0]
    system = AffineSystem(v, f)
    T0 = np.zeros((len(v), 4, 3))
    T0[:, :3, :] = np.eye(3)
    idx = np.arange(0, len(v), 5)
    T = system.solve([system.point_term(idx, np.full(len(idx), 10.0), target[idx])], 1.0, T0)
    # A single affine has no smoothness cost: every vertex follows the markers.
    assert np.allclose(system.apply(T), target, atol=1e-4)


def test_register_moves_a_toy_mesh_onto_the_scan():
    # A head-sized sphere onto a stretched, rippled one (the matching's
    # tolerances are in metres, for bodies).
    sphere = trimesh.creation.icosphere(3)
    v, f = 0.2 * np.asarray(sphere.vertices), np.asarray(sphere.faces)
    truth = v * [1.0, 1.1, 1.0] + 0.004 * np.sin(20 * v[:, [1]])
    truth_mesh = trimesh.Trimesh(truth, f, process=False)
    pts, fi = trimesh.sample.sample_surface(truth_mesh, 20_000, seed=0)
    scan = ScanTarget.build(pts, truth_mesh.face_normals[fi])
    lm = np.arange(0, len(v), 50)
    schedule = (Stage(0.0, 1.0, 10.0, np.inf, 1), Stage(1.0, 1.0, 1.0, 0.03, 3),
                Stage(1.0, 0.1, 0.3, 0.01, 3))
    calls = []
    reg = register(v, f, lm, truth[lm], scan, schedule,
                   progress=lambda d, t: calls.append((d, t)))
    before = point_to_mesh_distance(pts[::10], v, f).mean()
    after = point_to_mesh_distance(pts[::10], reg.vertices, f).mean()
    assert after < 0.1 * before and after < 0.001
    assert np.linalg.norm(reg.vertices - truth, axis=1).mean() < 0.005
    assert reg.accepted.mean() > 0.9 and len(reg.history) == 6
    assert calls[-1] == (7, 7) and reg.last_step < 0.001


# -- report -----------------------------------------------------------------

def test_stats_mm():
    assert stats_mm(np.array([0.001, 0.002, 0.003])) == {"mean_mm": 2.0, "p95_mm": 2.9,
                                                         "max_mm": 3.0}


def test_not_converged_because_names_each_failed_check():
    ok = not_converged_because(0.001, np.ones(10, bool), np.full(5, 0.002), np.full(3, 0.01))
    assert ok == []
    bad = not_converged_because(0.02, np.r_[np.ones(3), np.zeros(7)].astype(bool),
                                np.full(5, 0.02), np.full(3, 0.1))
    assert len(bad) == 4 and "30%" in bad[1]


def test_fit_report_text_is_json():
    rep = {"converged": True, "scan_to_surface": {"mean_mm": 1.0}}
    text = fit_report_text(rep)
    assert text.endswith("}\n") and json.loads(text) == rep


def test_markers_round_trip(tmp_path):
    mk = {"a": np.array([1.0, 2.0, 3.0]), "b": np.array([-0.5, 0.25, 1e-3])}
    back = read_markers(write_markers(tmp_path / "m.csv", mk))
    assert list(back) == ["a", "b"] and all(np.allclose(back[n], mk[n]) for n in mk)
