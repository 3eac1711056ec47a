"""Exact-measurement solve time beside the paper's linear update.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_solve.py [--model male] [--n 60]

Requests are drawn from the population (each of 1-12 of the model's measurements, every
value inside the 5th-95th percentiles).  Printed, in one run:

- linear: regression weights + synthesis (the paper's update);
- exact, cold: the solver started from the regression's answer;
- exact, dragging: a slider moving one measurement in 2 mm steps with the
  other essentials held, each solve warm-started from the previous body.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.solver import solve_exact
from bodyshape_app.population.statistics import load_population
from bodyshape_app.core.vocabulary import BY_NAME


def stats(ms):
    return f"median {np.median(ms):6.1f} ms, 95th {np.percentile(ms, 95):6.1f} ms"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="male")
    ap.add_argument("--n", type=int, default=60)
    args = ap.parse_args()
    model = ShapeModel.load(args.model)
    pop = load_population()
    sex = model.metadata["sex"]
    names = [a.name for a in model.attributes if a.measured]
    rng = np.random.default_rng(0)
    linear, exact, worst = [], [], 0.0
    model.measurer  # build lazily-made state outside the timings
    while len(exact) < args.n:
        x = pop.sample(sex, 1, rng)[0]
        sub = list(rng.choice(names, size=int(rng.integers(1, min(12, len(names)) + 1)),
                              replace=False))
        req = {k: float(x[pop.index(k)]) for k in sub}
        if not all(model.attribute(k).percentile(5) <= v <= model.attribute(k).percentile(95)
                   for k, v in req.items()):
            continue
        t = time.perf_counter()
        w = model.predict_weights(req)
        model.vertices(w)
        linear.append(1e3 * (time.perf_counter() - t))
        t = time.perf_counter()
        res = solve_exact(model, req, w)
        exact.append(1e3 * (time.perf_counter() - t))
        worst = max(worst, max(abs(res.achieved[k] - v) * (1 if k == "weight" else 1e3)
                               for k, v in req.items()))

    # Dragging hip breadth with the other essentials held (a model of all 58
    # measurements has more of them than components: they cannot all be held).
    start = model.predict_weights({})
    held = model.attributes_of(start)
    held = {k: held[k] for k in names if BY_NAME[k].group == "essentials"}
    drag, w = [], start
    for step in range(1, 31):
        req = dict(held, hip_breadth=held["hip_breadth"] + 0.002 * step)
        t = time.perf_counter()
        w = solve_exact(model, req, w).weights
        model.vertices(w)
        drag.append(1e3 * (time.perf_counter() - t))

    print(f"{platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}; "
          f"model {model.name}, {model.n_vertices} vertices, k = {model.n_components}")
    print(f"  linear update (regression + synthesis)  {stats(linear)}")
    print(f"  exact solve, from the regression        {stats(exact)}   (n = {len(exact)}; "
          f"worst miss {worst:.3f} mm or kg)")
    print(f"  exact solve, dragging (essentials held) {stats(drag)}")


if __name__ == "__main__":
    main()
