"""Skin buried in other parts of posed extreme bodies, skinned and with its contacts pressed.

    python benchmarks/clearance.py [--postures seated span ...] [--depth 5]

For three extreme bodies of each sex (1st percentile stature and 95th
weight, 99th and 5th, 99th and 95th), posed by the rig's named poses
(T-pose, seated) and in each measuring posture asked for, prints how many
vertices of each part of the right limbs (upper arm, forearm, hand, thigh,
shin, foot: each vertex goes with its largest skin weight) lie more than ``--depth`` mm inside another part
(:func:`bodyshape_app.posture.clearance.buried`): by skinning alone, and
with the contacts pressed flat (:func:`bodyshape_app.rig.contact.press`;
seated, after the seat's corrective, :mod:`bodyshape_app.rig.seat`), with
the time that took.  The A-pose is the baseline.  The bodies
are mirror-symmetric: the left side counts about the same.
"""

from __future__ import annotations

import argparse
import time

from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.posture.clearance import buried
from bodyshape_app.posture.postures import POSTURES
from bodyshape_app.posture.posing import pose_in
from bodyshape_app.rig.contact import skin_parts
from bodyshape_app.rig.poses import pose_body
from bodyshape_app.rig.skeleton import load_rig

EXTREMES = ((1, 95), (99, 5), (99, 95))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--postures", nargs="+", default=list(POSTURES))
    ap.add_argument("--depth", type=float, default=5.0, help="mm")
    args = ap.parse_args()
    rig = load_rig("default")
    parts = skin_parts(rig).side("R")     # the right limbs' parts, as pressing divides them
    print("vertices of each right limb part more than %.0f mm inside another part "
          "(of %s): skinned -> pressed" % (args.depth, ", ".join(
              f"{k} {int(v.sum())}" for k, v in parts.items())))
    for sex in ("female", "male"):
        m = ShapeModel.load(sex)
        for qs, qw in EXTREMES:
            values = {"stature": m.attribute("stature").percentile(qs),
                      "weight": m.attribute("weight").percentile(qw)}
            v = synthesize(m, values, exact=True).vertices
            label = f"{sex} {values['stature']:.2f} m {values['weight']:.0f} kg"
            rows = [("A-pose", v, None)]
            for name in ("t-pose", "seated"):
                t = time.perf_counter()
                pb = pose_body(v, name)
                rows.append((f"rig {name}", pb.skinned, (pb.vertices, time.perf_counter() - t)))
            for name in args.postures:
                posing = pose_in(name, v)
                t = time.perf_counter()
                pressed = posing.pressed
                rows.append((f"posture {name}", posing.vertices,
                             (pressed, time.perf_counter() - t)))
            for name, skinned, after in rows:
                got = buried(skinned, m.faces, parts, depth=args.depth / 1000)
                if after is None:
                    cells = [f"{k} {n:3d}" for k, n in got.items()]
                    tail = ""
                else:
                    fixed = buried(after[0], m.faces, parts, depth=args.depth / 1000)
                    cells = [f"{k} {got[k]:3d}->{fixed[k]:d}" for k in got]
                    tail = f"  ({after[1] * 1000:.0f} ms posing and pressing)" \
                        if name.startswith("rig") else f"  ({after[1] * 1000:.0f} ms pressing)"
                print(f"  {label:26s} {name:24s} " + "  ".join(cells) + tail, flush=True)


if __name__ == "__main__":
    main()
