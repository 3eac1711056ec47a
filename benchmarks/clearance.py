"""Skin buried in other parts of posed extreme bodies: the rig's seated pose beside the survey's postures.

    python benchmarks/clearance.py [--postures seated span] [--depth 5]

For three extreme bodies of each sex (1st percentile stature and 95th
weight, 99th and 5th, 99th and 95th), posed seated by the rig's named pose
and in each measuring posture asked for, prints how many vertices of the
right upper arm, forearm and hand, and thigh lie more than ``--depth`` mm
inside another part (:func:`bodyshape_app.posture.clearance.buried`), the
A-pose beside them.  The bodies are mirror-symmetric: the left side counts
the same.  About 13 s a body and posture on 2 cores.
"""

from __future__ import annotations

import argparse

from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.posture.clearance import buried
from bodyshape_app.posture.posing import pose_in
from bodyshape_app.rig.poses import pose_body
from bodyshape_app.rig.skeleton import load_rig

EXTREMES = ((1, 95), (99, 5), (99, 95))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--postures", nargs="+", default=["seated"])
    ap.add_argument("--depth", type=float, default=5.0, help="mm")
    args = ap.parse_args()
    rig = load_rig("default")
    lead = rig.dominant_bone()

    def led(seg, minus=None):
        s = rig.subtree(rig.humanoid[seg])
        return (s & ~rig.subtree(rig.humanoid[minus]) if minus else s)[lead]

    parts = {"upper arm": led("upper_arm.R", "forearm.R"), "forearm+hand": led("forearm.R"),
             "thigh": led("thigh.R", "shin.R")}
    print("vertices of each right part more than %.0f mm inside another part (of %s)"
          % (args.depth, ", ".join(f"{k} {int(v.sum())}" for k, v in parts.items())))
    for sex in ("female", "male"):
        m = ShapeModel.load(sex)
        for qs, qw in EXTREMES:
            values = {"stature": m.attribute("stature").percentile(qs),
                      "weight": m.attribute("weight").percentile(qw)}
            v = synthesize(m, values, exact=True).vertices
            label = f"{sex} {values['stature']:.2f} m {values['weight']:.0f} kg"
            rows = [("A-pose", v), ("rig's seated pose", pose_body(v, "seated").vertices)]
            rows += [(f"posture {p}", pose_in(p, v).vertices) for p in args.postures]
            for name, posed in rows:
                got = buried(posed, m.faces, parts, depth=args.depth / 1000)
                print(f"  {label:26s} {name:24s} " + "  ".join(f"{k} {n:4d}"
                                                               for k, n in got.items()))


if __name__ == "__main__":
    main()
