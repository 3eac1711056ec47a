"""Per-subject cost and fidelity of the corpus solver, and the default-models time it implies.

    python benchmarks/bench_corpus.py [--n 10] [--cores 2] [--per-sex 500]

Solves the first ``--n`` twins of the shipped sample (alternating men and
women) in this process, one BLAS thread, with each solver:

- ``robust GN``: the generator's solver (:func:`solver._robust_gauss_newton`:
  Gauss-Newton steps each solving the linearised soft_l1 problem whole);
- ``scipy trf``: scipy's trust-region least squares on the same residuals,
  loss and Jacobians (the method the generator used before).

and prints, side by side, the CPU seconds and evaluations per body, the
number of measurements whose median |achieved - requested| misses its target
(2 mm lengths and breadths, 5 mm girths, 0.5 kg), and the pooled median per
kind.  CPU time (``time.process_time``), not wall time: other processes
sharing the cores do not inflate it.  The last line extrapolates
``bodyshape-build default-models`` (``--per-sex`` men and as many women on
``--cores`` worker processes, plus the measured model build) from the
robust solver's CPU seconds per body.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402  (after the BLAS setting)

from bodyshape_app.measurement.measurer import Measurer  # noqa: E402
from bodyshape_app.core.vocabulary import BY_NAME, MEASUREMENT_NAMES  # noqa: E402
from model_builder.corpus import solver as S  # noqa: E402
from model_builder.corpus.report import TARGETS  # noqa: E402
from model_builder.corpus.twins import default_twins_path, read_twins  # noqa: E402
from model_builder.makehuman import MakeHumanBody  # noqa: E402

# Building the three models from 500 + 500 bodies (reading the corpus, PCA,
# writing): measured separately, ~40 s on this machine's 2 cores.
MODEL_BUILD_S = 40.0


def run(method: str, n: int, solver, twins) -> dict:
    S.METHOD = method
    errors, cpu, evals = [], [], []
    for k in range(n):
        sex = "male" if k % 2 == 0 else "female"
        row = twins.of_sex(sex)[k // 2]
        t = time.process_time()
        s = S.make_subject(k // 2, sex, twins.values[row], twins.age[row],
                           S.subject_seed(0, sex, k // 2), solver)
        cpu.append(time.process_time() - t)
        evals.append(s.n_evaluations)
        errors.append([abs(s.achieved[m] - twins.values[row, j])
                       for j, m in enumerate(MEASUREMENT_NAMES)])
    e = np.array(errors)
    med = np.median(e, axis=0)
    kinds = {}
    for kind in ("length", "breadth", "girth", "mass"):
        js = [j for j, m in enumerate(MEASUREMENT_NAMES) if BY_NAME[m].kind == kind]
        kinds[kind] = (float(np.median(e[:, js])), int(np.sum(med[js] >= TARGETS[kind])),
                       len(js))
    return {"cpu": float(np.mean(cpu)), "evals": float(np.mean(evals)), "kinds": kinds}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=10, help="bodies per solver (default 10)")
    p.add_argument("--cores", type=int, default=2)
    p.add_argument("--per-sex", type=int, default=500)
    args = p.parse_args()
    solver = S.BodySolver(MakeHumanBody(), Measurer())
    twins = read_twins(default_twins_path())
    rows = {m: run(m, args.n, solver, twins) for m in ("gn", "trf")}
    names = {"gn": "robust GN", "trf": "scipy trf"}
    print(f"{args.n} twins, {len(MEASUREMENT_NAMES)} measurements each, 1 BLAS thread")
    print(f"{'':28s}" + "".join(f"{names[m]:>22s}" for m in rows))
    print(f"{'CPU s per body':28s}" + "".join(f"{r['cpu']:22.2f}" for r in rows.values()))
    print(f"{'evaluations per body':28s}" + "".join(f"{r['evals']:22.1f}" for r in rows.values()))
    for kind, unit, k in (("length", "mm", 1e3), ("breadth", "mm", 1e3), ("girth", "mm", 1e3),
                          ("mass", "kg", 1.0)):
        cells = []
        for r in rows.values():
            pooled, over, total = r["kinds"][kind]
            cells.append(f"{pooled * k:.2f} {unit}, {over}/{total} miss")
        print(f"{kind + ': pooled median':28s}" + "".join(f"{c:>22s}" for c in cells))
    per_body = rows["gn"]["cpu"]
    total = 2 * args.per_sex * per_body / args.cores + MODEL_BUILD_S
    print(f"default-models, {args.per_sex} + {args.per_sex} on {args.cores} cores: "
          f"~{total / 60:.0f} min ({per_body:.2f} s per body per core, model build "
          f"~{MODEL_BUILD_S:.0f} s), if nothing else runs on those cores")


if __name__ == "__main__":
    main()
