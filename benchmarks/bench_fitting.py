"""Template fitting (with markers and without) vs trimesh's non-rigid ICP (Amberg), same scans.

    python benchmarks/bench_fitting.py BODY.ply [BODY.ply ...] [--points 250000]
    python benchmarks/bench_fitting.py --posed SEED [SEED ...] [--points 250000]

``--posed``: bodies nobody tuned on (a random shape of the sex's model,
about one standard deviation per component, plus 4-6 mm of smooth detail)
posed by dual-quaternion skinning within the issue's ranges (shoulders
-20..+25 degrees from the A-pose and -10..+15 forward, elbows 0-30, hips
-1..+5, head +-12), turned to a random heading, Z-up and in millimetres for
every third seed, with a floor; fitted without markers.  Printed per seed:
time, the unposed fit's distance from the true rest-pose body after a
rigid alignment (mean, 95th), stature and weight misses; and
``nricp_amberg`` from the same articulated start in the scan's pose,
unposed by the same pose, beside it.

Each body is scanned with the simulator (holes, 2 mm noise, markers), then
fitted by ``model_builder.fitting.fit_scan`` with its markers, by the same
without them (the scan oriented from its points), and by
``trimesh.registration.nricp_amberg`` (default steps, the markers as its
landmarks, metres, starting from the same marker similarity so its
``distance_threshold`` of 0.1 is in sensible units).  Printed per fitter:
wall time, per-vertex correspondence error (mean, 95th) against the true
body, and scan-to-surface mean.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    import trimesh
    from trimesh.registration import nricp_amberg

    from bodyshape_app.io.meshes import read_mesh
    from bodyshape_app.mesh.template import load_template
    from bodyshape_app.fitting import fit_scan, point_to_mesh_distance, similarity
    from model_builder.fitting.simulate import simulate_scan

    ap = argparse.ArgumentParser()
    ap.add_argument("bodies", nargs="+", help="body meshes, or with --posed seeds")
    ap.add_argument("--posed", action="store_true", help="the bodies are seeds of posed people")
    ap.add_argument("--points", type=int, default=250_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-nricp", action="store_true")
    args = ap.parse_args()
    if args.posed:
        return posed([int(b) for b in args.bodies], args.points, args.skip_nricp)
    t = load_template()
    rows = []
    for k, path in enumerate(args.bodies):
        body, _ = read_mesh(path)
        scan = simulate_scan(body, t.faces, t.landmarks, n_points=args.points,
                             seed=args.seed + k)
        rng = np.random.default_rng(0)
        sel = rng.choice(len(scan.points), 20_000, replace=False)

        def errors(x):
            e = np.linalg.norm(x - scan.truth, axis=1) * 1000
            s2f = point_to_mesh_distance(scan.points[sel], x, t.faces) * 1000
            return e.mean(), np.percentile(e, 95), s2f.mean()

        t0 = time.perf_counter()
        res = fit_scan(scan.points, scan.markers, scan.normals)
        rows.append((path, "fit_scan (ours), markers", time.perf_counter() - t0,
                     *errors(res.scan_vertices)))
        print(*rows[-1], flush=True)
        # The same scan without its markers: oriented from its points.
        t0 = time.perf_counter()
        res = fit_scan(scan.points, None, scan.normals)
        rows.append((path, "fit_scan (ours), no markers", time.perf_counter() - t0,
                     *errors(res.scan_vertices)))
        print(*rows[-1], flush=True)
        if args.skip_nricp:
            continue
        names = sorted(scan.markers)
        idx = np.array([t.landmarks[n] for n in names])
        mk = np.array([scan.markers[n] for n in names])
        c, R, tr = similarity(t.vertices[idx], mk)
        start = trimesh.Trimesh(c * t.vertices @ R.T + tr, t.faces, process=False)
        t0 = time.perf_counter()
        # A face-less Trimesh: nricp matches to its vertices (a PointCloud
        # target fails inside trimesh 4.x/5.x's _from_mesh).
        target = trimesh.Trimesh(scan.points, np.zeros((0, 3), int), process=False)
        x = nricp_amberg(start, target, source_landmarks=idx, target_positions=mk)
        rows.append((path, "trimesh nricp_amberg", time.perf_counter() - t0, *errors(x)))
        print(*rows[-1], flush=True)
    print("\n| body | fitter | time s | corr mean mm | corr 95th mm | scan-to-surface mm |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.1f} | {r[3]:.2f} | {r[4]:.2f} | {r[5]:.2f} |")



def _rigid_error_mm(x: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(V,) distance of x (V, 3) from truth after the best rigid alignment, mm."""
    a, b = x - x.mean(0), truth - truth.mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    r = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    return np.linalg.norm(a @ r - b, axis=1) * 1000


def posed(seeds: list[int], n_points: int, skip_nricp: bool) -> None:
    """Posed people without markers: ours beside nricp_amberg from the same start."""
    import trimesh
    from scipy.spatial.transform import Rotation
    from trimesh.registration import nricp_amberg

    from bodyshape_app.fitting import fit_scan
    from bodyshape_app.fitting.articulated import unpose
    from bodyshape_app.fitting.fit import START_MODELS, _markerless_start
    from bodyshape_app.fitting.prior import load_prior
    from bodyshape_app.measurement.measurer import measure
    from bodyshape_app.mesh.template import load_template
    from bodyshape_app.model.shape_model import ShapeModel
    from model_builder.fitting.simulate import simulate_scan
    from model_builder.fitting.simulate_pose import pose_person, random_person_pose

    t = load_template()
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        model = ShapeModel.load(("female", "male")[seed % 2])
        body = model.vertices(rng.normal(size=model.n_components) * model.stdev)
        body = body + 0.005 * sum(
            np.sin(body @ rng.normal(scale=8.0, size=3) + rng.uniform(0, 2 * np.pi))[:, None]
            * rng.normal(size=3) for _ in range(6)) / 6
        body[:, 1] -= body[:, 1].min()
        person = pose_person(body, random_person_pose(rng))
        rot = Rotation.from_euler("y", rng.uniform(0, 360), degrees=True).as_matrix()
        z_up, per_m = seed % 3 == 0, (1000.0 if seed % 3 == 0 else 1.0)
        if z_up:
            rot = Rotation.from_euler("x", 90, degrees=True).as_matrix() @ rot
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rot, rng.normal(size=3)
        sc = simulate_scan(person, t.faces, t.landmarks, n_points=n_points, pose=T, seed=seed,
                           unit="mm" if z_up else "m")
        floor = np.column_stack([rng.uniform(-1, 1, 20_000), rng.normal(0, 0.001, 20_000),
                                 rng.uniform(-1, 1, 20_000)])
        pts = np.vstack([sc.points, (floor @ rot.T + T[:3, 3]) * per_m])
        nrm = np.vstack([sc.normals, np.tile(rot[:, 1], (len(floor), 1))])
        t0 = time.perf_counter()
        res = fit_scan(pts, None, nrm)
        dt = time.perf_counter() - t0
        e = _rigid_error_mm(res.vertices, body)
        got, want = (measure(v, names=["stature", "weight"]) for v in (res.vertices, body))
        row = (seed, "fit_scan (ours), no markers", dt, e.mean(), np.percentile(e, 95),
               1000 * (got["stature"] - want["stature"]), got["weight"] - want["weight"])
        rows.append(row)
        print(*row, flush=True)
        if skip_nricp:
            continue
        # The same articulated start, registered by nricp_amberg in the scan's
        # pose instead of ours, and unposed by the same pose.
        al, keep, art, scan, m, _ = _markerless_start(
            pts, nrm, [load_prior(n) for n in START_MODELS], t, None, [])
        t0 = time.perf_counter()
        target = trimesh.Trimesh(scan.points, np.zeros((0, 3), int), process=False)
        x = nricp_amberg(trimesh.Trimesh(art.posed, t.faces, process=False), target)
        dt = time.perf_counter() - t0
        rest = unpose(m, x, art.rotations, art.translation, art.rest)
        rest[:, 1] -= rest[:, 1].min()
        e = _rigid_error_mm(rest, body)
        got = measure(rest, names=["stature", "weight"])
        row = (seed, "nricp_amberg, same start", dt, e.mean(), np.percentile(e, 95),
               1000 * (got["stature"] - want["stature"]), got["weight"] - want["weight"])
        rows.append(row)
        print(*row, flush=True)
    print("\n| seed | fitter | time s | rest-pose mean mm | 95th mm | stature mm | weight kg |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.1f} | {r[3]:.2f} | {r[4]:.2f} | {r[5]:+.1f} | "
              f"{r[6]:+.2f} |")


if __name__ == "__main__":
    main()
