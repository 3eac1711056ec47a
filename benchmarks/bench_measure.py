"""Measuring time: a model's own attributes (the app's readouts) beside the whole vocabulary.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_measure.py [--model male] [--n 20]

Printed, median over ``n`` bodies drawn from the model: ``attributes_of``
(what the app and synthesis measure after every edit: the model's twelve
essentials), the twelve with their Jacobian (one exact-solver step), and
every measurement of the vocabulary without and with its Jacobian (what
``bodyshape measure`` and a corpus of the full set cost), and beside them
the seated and reach measurements (the body posed in five postures,
:mod:`bodyshape_app.posture`), without and with their Jacobian, and one
posture's posing alone.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.core.vocabulary import ESSENTIAL_NAMES
from bodyshape_app.posture.posed_measures import POSED_NAMES, PosedMeasurer
from bodyshape_app.posture.posing import pose_in


def timed(fn, bodies) -> float:
    out = []
    for w, v in bodies:
        t = time.perf_counter()
        fn(w, v)
        out.append(1e3 * (time.perf_counter() - t))
    return float(np.median(out))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="male")
    ap.add_argument("--n", type=int, default=20)
    args = ap.parse_args()
    model = ShapeModel.load(args.model)
    rng = np.random.default_rng(0)
    ws = [rng.normal(size=model.n_components) * model.stdev for _ in range(args.n)]
    bodies = [(w, model.vertices(w)) for w in ws]
    m = model.measurer
    posed = PosedMeasurer()
    posed(bodies[0][1])               # warm the rig and the regions
    model.attributes_of(*bodies[0])   # warm caches outside the timings
    essentials = [n for n in ESSENTIAL_NAMES if n in model.attribute_names]
    rows = [
        (f"attributes_of ({len(essentials)} measured)", model.attributes_of),
        (f"{len(essentials)} with Jacobian", lambda w, v: m.evaluate(v, names=essentials)),
        (f"all {len(m.names)}", lambda w, v: m(v)),
        (f"all {len(m.names)} with Jacobian", lambda w, v: m.evaluate(v)),
        (f"{len(POSED_NAMES)} posed", lambda w, v: posed(v)),
        (f"{len(POSED_NAMES)} posed with Jacobian", lambda w, v: posed.evaluate(v)),
        ("seated posing alone", lambda w, v: pose_in("seated", v)),
        ("popliteal_height with Jacobian",
         lambda w, v: posed.evaluate(v, names=["popliteal_height"])),
    ]
    print(f"{platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}; "
          f"model {model.name}, {model.n_vertices} vertices")
    for label, fn in rows:
        print(f"  {label:<32} median {timed(fn, bodies):7.1f} ms")


if __name__ == "__main__":
    main()
