"""Seated and reach measurements of held-out people: the rig's joints beside the measuring skeleton's.

    python benchmarks/posed_joints.py --ansur-female ANSUR_II_FEMALE_train.csv [--n 150]
    python benchmarks/posed_joints.py --ansur-male ANSUR_II_MALE_train.csv

For the held-out fifth (at most ``--n`` people, evenly spread), each body
is synthesized from the seven inputs by the bundled model of that sex and
measured posed twice in one run: the limbs turned about the default rig's
joints (MakeHuman's) and about the measuring skeleton's knees, elbows and
wrists (:mod:`bodyshape_app.posture.joints`).  Printed per measurement:
bias in mm and the mean error's ratio to the linear limit, then the
anatomical joints' bias per stature tercile.
"""

from __future__ import annotations

import argparse

from bodyshape_app.model.shape_model import ShapeModel
from model_builder.evaluate.posed import posed_dict, posed_fidelity


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ansur-male")
    ap.add_argument("--ansur-female")
    ap.add_argument("--n", type=int, default=150)
    args = ap.parse_args()
    for sex, path in (("male", args.ansur_male), ("female", args.ansur_female)):
        if not path:
            continue
        model = ShapeModel.load(sex)
        res = {j: posed_dict(posed_fidelity(model, {sex: path}, max_people=args.n, joints=j))
               for j in ("rig", "anatomical")}
        print(f"{sex}, {res['rig']['n_people']} held-out people, from the seven inputs: "
              "bias mm (ratio to the linear limit), rig's joints -> measuring joints")
        for name, r in res["rig"]["cases"]["b"]["measurements"].items():
            a = res["anatomical"]["cases"]["b"]["measurements"][name]
            terc = ", ".join("%+.0f" % t["bias_mm"] for t in a["terciles"])
            print(f"  {name:36s} {r['bias_mm']:+7.1f} ({r['ratio']:.2f})  ->  "
                  f"{a['bias_mm']:+7.1f} ({a['ratio']:.2f})   by tercile {terc}")


if __name__ == "__main__":
    main()
