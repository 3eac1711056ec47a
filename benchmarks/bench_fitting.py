"""Template fitting (with markers and without) vs trimesh's non-rigid ICP (Amberg), same scans.

    python benchmarks/bench_fitting.py BODY.ply [BODY.ply ...] [--points 250000]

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
    ap.add_argument("bodies", nargs="+")
    ap.add_argument("--points", type=int, default=250_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-nricp", action="store_true")
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
