"""Figures for rigs and poses: joints inside extreme bodies, T-pose and seated checks, ANSUR.

Run from the repository root::

    PYTHONPATH=. python benchmarks/rig_figures.py [--renders DIR] [--ansur DIR]

Prints, for six extreme bodies (tall/short, thin/heavy, male/female, from
the bundled models): the bone heads of every rig outside the body (winding
number < 0.5), bone lengths against stature, the T-pose's wrist and
shoulder heights and its largest fold beside the neck, the seated body's thigh angle, seat and floor contacts,
and its sitting height and sitting knee height beside ANSUR II's subjects of
the same stature and sex (``--ansur``: the folder of the ANSUR II CSVs; the
figures are skipped without it). ``--renders`` writes each pose on three
bodies, front and side.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from bodyshape_app import load_model, synthesize
from bodyshape_app.mesh.geometry import winding_number
from bodyshape_app.rig.poses import pose_body, seat_height
from bodyshape_app.rig.skeleton import RIG_NAMES, load_rig
from bodyshape_app.mesh.template import load_template


def extreme_bodies() -> dict[str, np.ndarray]:
    """Six bodies at the bundled models' 1st/99th percentiles of stature and weight."""
    out = {}
    for sex in ("male", "female"):
        m = load_model(sex)
        st, wt = m.attribute("stature"), m.attribute("weight")
        for label, s, w in (("tall-thin", 99, 5), ("short-heavy", 1, 95),
                            ("tall-heavy" if sex == "male" else "short-thin",
                             99 if sex == "male" else 1, 95 if sex == "male" else 5)):
            body = synthesize(m, stature=st.percentile(s), weight=wt.percentile(w))
            out[f"{sex} {label}"] = body.vertices
    return out


def segment_angle(posed, a: str, b: str) -> float:
    """Degrees above horizontal of the segment from bone ``a``'s head to bone ``b``'s."""
    rig = posed.rig
    d = posed.joints[rig.bone(rig.humanoid[b])] - posed.joints[rig.bone(rig.humanoid[a])]
    return float(np.degrees(np.arcsin(d[1] / np.linalg.norm(d))))


def thigh_axis_angle(posed, side: str) -> float:
    """Degrees above horizontal of the thigh's skin (principal axis of the vertices it leads)."""
    rig = posed.rig
    dom = rig.dominant_bone()
    mask = rig.subtree(rig.humanoid[f"thigh.{side}"])[dom] & \
        ~rig.subtree(rig.humanoid[f"shin.{side}"])[dom]
    pts = posed.vertices[mask] - posed.vertices[mask].mean(axis=0)
    axis = np.linalg.svd(pts, full_matrices=False)[2][0]
    return float(np.degrees(np.arcsin(abs(axis[1]))))


def knee_height_sitting(posed, side: str = "L") -> float:
    """Floor to the top of the thigh just above the knee (ANSUR's kneeheightsitting)."""
    rig = posed.rig
    knee = posed.joints[rig.bone(rig.humanoid[f"shin.{side}"])]
    v = posed.vertices
    leg = rig.subtree(rig.humanoid[f"thigh.{side}"])[rig.dominant_bone()]   # not the hands
    near = leg & (np.abs(v[:, 0] - knee[0]) < 0.08) & (np.abs(v[:, 2] - knee[2]) < 0.03)
    return float(v[near, 1].max())


def neck_fold_deg(rest: np.ndarray, posed) -> float:
    """Largest growth (degrees, posed minus rest) of the angle between neighbouring triangles
    beside the neck: edges above the shoulder joints, up to 15 cm, and 2 cm inside them
    (the measure of tests/test_newcomer_rig.py; the T-pose's fins reached 84-95)."""
    faces = load_template().faces
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    f = np.tile(np.arange(len(faces)), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, f = e[order], f[order]
    same = (e[1:] == e[:-1]).all(axis=1)
    pairs, edges = np.stack([f[:-1][same], f[1:][same]], axis=1), e[:-1][same]

    def dihedral(v):
        t = v[faces]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return np.degrees(np.arccos(np.clip((n[pairs[:, 0]] * n[pairs[:, 1]]).sum(1), -1, 1)))

    rig = posed.rig
    shoulder = posed.skeleton.heads[[rig.bone(rig.humanoid[f"upper_arm.{s}"]) for s in "LR"]]
    mid, y0 = rest[edges].mean(axis=1), shoulder[:, 1].mean()
    near = (mid[:, 1] > y0) & (mid[:, 1] < y0 + 0.15) & \
        (np.abs(mid[:, 0]) < np.abs(shoulder[:, 0]).max() - 0.02)
    return float((dihedral(posed.vertices) - dihedral(rest))[near].max())


def ansur_rows(folder: Path, sex: str) -> np.ndarray:
    """(n, 3) stature, sitting height, sitting knee height of ANSUR II subjects, metres."""
    path = next(p for p in sorted(folder.glob("*.csv")) if sex.lower() in p.name.lower()
                and ("female" in p.name.lower()) == (sex == "female"))
    with open(path, encoding="latin-1", newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = ("stature", "sittingheight", "kneeheightsitting")
    return np.array([[float(r[c]) / 1000 for c in cols] for r in rows])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--renders", type=Path)
    ap.add_argument("--ansur", type=Path)
    args = ap.parse_args()
    template = load_template()
    bodies = extreme_bodies()

    print("== bone heads outside the body (winding number < 0.5), per rig ==")
    print(f"{'body':<20} {'stature':>8} " + " ".join(f"{r:>12}" for r in RIG_NAMES))
    for name, v in bodies.items():
        cells = []
        for rig in RIG_NAMES:
            sk = load_rig(rig).skeleton(v)
            w = winding_number(sk.heads, v, template.faces)
            cells.append(f"{int((w < 0.5).sum())}/{len(w)}")
        print(f"{name:<20} {np.ptp(v[:, 1]):8.3f} " + " ".join(f"{c:>12}" for c in cells))

    print("\n== bone lengths against stature (mixamo) ==")
    rig = load_rig("mixamo")
    bones = ("mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftArm",
             "mixamorig:LeftForeArm", "mixamorig:Spine")
    print(f"{'body':<20} {'stature':>8} " + " ".join(f"{b.split(':')[1]:>12}" for b in bones))
    for name, v in bodies.items():
        L = rig.skeleton(v).lengths
        print(f"{name:<20} {np.ptp(v[:, 1]):8.3f} "
              + " ".join(f"{L[rig.bone(b)]:8.3f} ({L[rig.bone(b)] / np.ptp(v[:, 1]):.3f})"
                         for b in bones))

    print("\n== T-pose: wrist minus shoulder joint height (cm), L / R, per rig ==")
    for name, v in bodies.items():
        cells = []
        for r in RIG_NAMES:
            p = pose_body(v, "t-pose", r)
            rg = p.rig
            d = [100 * (p.joints[rg.bone(rg.humanoid[f"hand.{s}"])][1]
                        - p.joints[rg.bone(rg.humanoid[f"upper_arm.{s}"])][1]) for s in "LR"]
            cells.append(f"{d[0]:+.1f}/{d[1]:+.1f}")
        print(f"{name:<20} " + " ".join(f"{c:>12}" for c in cells))

    print("\n== T-pose: largest fold beside the neck (degrees), per rig ==")
    print(f"{'body':<20} " + " ".join(f"{r:>12}" for r in RIG_NAMES))
    for name, v in bodies.items():
        print(f"{name:<20} " + " ".join(f"{neck_fold_deg(v, pose_body(v, 't-pose', r)):12.0f}"
                                        for r in RIG_NAMES))

    print("\n== seated (default rig) ==")
    print(f"{'body':<20} {'thigh bone':>11} {'thigh skin':>11} {'seat m':>7} "
          f"{'below seat cm':>13} {'feet L/R cm':>12} {'sit ht':>7} {'knee ht':>7}")
    seated = {}
    for name, v in bodies.items():
        p = pose_body(v, "seated", "default")
        seated[name] = p
        rg = p.rig
        th = [segment_angle(p, f"thigh.{s}", f"shin.{s}") for s in "LR"]
        seat = seat_height(p)
        knee = np.array([p.joints[rg.bone(rg.humanoid[f"shin.{s}"])] for s in "LR"])
        x = np.abs(p.vertices[:, 0]) < np.abs(knee[:, 0]).max() + 0.08
        footprint = x & (p.vertices[:, 2] < knee[:, 2].min() - 0.12)
        below = max(0.0, seat - p.vertices[footprint, 1].min())
        dom = rg.dominant_bone()
        feet = [100 * p.vertices[rg.subtree(rg.humanoid[f"foot.{s}"])[dom], 1].min() for s in "LR"]
        # Sitting height: seat to the top of the head.
        sit = p.vertices[:, 1].max() - seat
        skin = [thigh_axis_angle(p, s) for s in "LR"]
        print(f"{name:<20} {th[0]:+5.1f}/{th[1]:+5.1f} {skin[0]:5.1f}/{skin[1]:5.1f} "
              f"{seat:7.3f} {100 * below:13.2f} {feet[0]:5.2f}/{feet[1]:5.2f} {sit:7.3f} "
              f"{knee_height_sitting(p):7.3f}")


    if args.ansur:
        print("\n== seated heights against ANSUR II subjects of the same stature (+-1.5 cm) ==")
        print(f"{'body':<20} {'stature':>8} {'sit ht':>7} {'ANSUR':>15} {'knee ht':>8} "
              f"{'ANSUR':>15}  n")
        for name, v in bodies.items():
            sex = name.split()[0]
            a = ansur_rows(args.ansur, sex)
            st = np.ptp(v[:, 1])
            near = np.abs(a[:, 0] - st) < 0.015
            p = seated[name]
            sit = p.vertices[:, 1].max() - seat_height(p)
            kh = knee_height_sitting(p)
            if near.sum() < 5:
                print(f"{name:<20} {st:8.3f} {sit:7.3f} {'(few subjects)':>15} {kh:8.3f}")
                continue
            s, k = a[near, 1], a[near, 2]
            print(f"{name:<20} {st:8.3f} {sit:7.3f} {s.mean():7.3f} +-{s.std():.3f} "
                  f"{kh:8.3f} {k.mean():7.3f} +-{k.std():.3f}  {near.sum()}")

    if args.renders:
        from bodyshape_app.render.scene import render_strip

        args.renders.mkdir(parents=True, exist_ok=True)
        three = {k: bodies[k] for k in ("male tall-thin", "female short-heavy", "male tall-heavy")}
        for pose in ("a-pose", "t-pose", "seated"):
            strip = [(f"{k}\n{pose}", pose_body(v, pose, "default").vertices)
                     for k, v in three.items()]
            for view in ("front", "side"):
                render_strip(strip, template.faces, args.renders / f"{pose}_{view}.png",
                             view=view, height=700)
        print(f"\nrenders in {args.renders}")


if __name__ == "__main__":
    main()
