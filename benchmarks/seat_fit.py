"""The measuring knee's axis and the seated corrective's rates refitted to a corpus of twins.

    python benchmarks/seat_fit.py CORPUS_DIR [--n 1000]

``CORPUS_DIR`` is a corpus of measurement twins (``bodyshape-build corpus``;
the bundled models' is ``bodyshape-build default-models``'s) whose
``attributes.csv`` carries each twin's person's seated values
(``requested_<name>``).  For each trial position of the knee's flexion axis
(:data:`bodyshape_app.posture.joints.KNEE_FORWARD`, a bounded scalar search)
every twin is posed seated, and the three rates of
:mod:`bodyshape_app.rig.seat` are the least-squares fit (scipy
``least_squares``) of thigh clearance, hip breadth sitting, buttock-knee and
buttock-popliteal length, knee height sitting and popliteal height to their
people's, over all the twins (both sexes: the measurer does not know a
body's sex); the axis with the least sum of squares wins.  Printed: each
trial, the fit beside the shipped values, and per sex and measurement the
mean signed and mean absolute miss (mm): skinned about the knee's middle,
with the shipped values, and with the refitted ones.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

from bodyshape_app.posture import joints, posing
from bodyshape_app.posture.posed_measures import BY_NAME, extreme
from bodyshape_app.posture.posing import pose_in
from bodyshape_app.rig.seat import RATES, Rates, SeatCorrective
from model_builder.corpus import load_corpus

FITTED = ("thigh_clearance", "hip_breadth_sitting", "buttock_knee_length",
          "buttock_popliteal_length", "knee_height_sitting", "popliteal_height")


def values(posed: np.ndarray, rates: Rates | None) -> np.ndarray:
    """The :data:`FITTED` measurements (m) of one skinned seated body, corrected by ``rates``."""
    p = posed if rates is None else SeatCorrective(posed, rates).vertices
    return np.array([sum(t.coefficient * extreme(t, p)[0] for t in BY_NAME[name].terms)
                     for name in FITTED])


def pose_all(vertices, knee_forward: float) -> list[np.ndarray]:
    """Each body (V, 3) skinned seated, its knees turning ``knee_forward`` of the way
    forward (:data:`bodyshape_app.posture.joints.KNEE_FORWARD`, set for the fit)."""
    joints.KNEE_FORWARD = knee_forward
    joints.measuring_heads.cache_clear()
    posing._skin.cache_clear()
    return [pose_in("seated", v).vertices for v in vertices]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("corpus")
    ap.add_argument("--n", type=int, default=None, help="only N twins, evenly spread")
    args = ap.parse_args()
    shipped_knee = joints.KNEE_FORWARD
    t0 = time.monotonic()
    corpus = load_corpus(args.corpus)
    total = len(corpus.ids)
    pick = np.arange(total) if args.n is None else np.unique(
        np.linspace(0, total - 1, min(args.n, total)).round().astype(int))
    truth = np.stack([corpus.table[f"requested_{m}"][pick].astype(float) for m in FITTED], 1)
    keep = np.all(np.isfinite(truth), 1)
    pick, truth, sex = pick[keep], truth[keep], corpus.sex[pick[keep]]
    bodies = corpus.vertices[pick]

    def misses(posed, rates: Rates | None) -> np.ndarray:
        return np.stack([values(p, rates) for p in posed]) - truth

    def fit_rates(posed) -> tuple[Rates, float]:
        fit = least_squares(lambda r: misses(posed, Rates(*r)).ravel(), x0=[0.2, 0.05, 0.2],
                            bounds=([0, 0, 0], [0.6, 0.3, 1.0]), diff_step=1e-3)
        return Rates(*map(float, fit.x)), float(2 * fit.cost)

    tried = {}

    def cost(k: float) -> float:
        posed = pose_all(bodies, k)
        rates, c = fit_rates(posed)
        tried[k] = (rates, c, posed)
        print(f"  knee forward {k:.3f}: rates {rates.flatten:.3f}, {rates.spread:.3f}, "
              f"{rates.back:.3f}; sum of squares {c * 1e6:.0f} mm^2", flush=True)
        return c

    best = minimize_scalar(cost, bounds=(0.0, 0.6), method="bounded",
                           options={"xatol": 0.01}).x
    knee, (rates, _, posed) = min(tried.items(), key=lambda kv: kv[1][1])
    t1 = time.monotonic()
    print(f"{len(bodies)} twins, fitted in {t1 - t0:.0f} s (best knee forward {best:.3f})")
    print(f"refitted: knee forward {knee:.3f}; rates flatten {rates.flatten:.4f}, "
          f"spread {rates.spread:.4f}, back {rates.back:.4f}")
    print(f"shipped:  knee forward {shipped_knee:.3f}; rates flatten {RATES.flatten:.4f}, "
          f"spread {RATES.spread:.4f}, back {RATES.back:.4f}")
    before = pose_all(bodies, 0.0)
    shipped = pose_all(bodies, shipped_knee)
    table = {"skinned, knee mid": misses(before, None),
             "shipped": misses(shipped, RATES),
             "refitted": misses(posed, rates)}
    for s in ("female", "male"):
        m = sex == s
        print(f"\n{s} ({m.sum()} twins): mean signed / mean absolute miss, mm")
        print(f"  {'':28s} " + " ".join(f"{k:>17s}" for k in table))
        for j, name in enumerate(FITTED):
            cells = [f"{1000 * d[m, j].mean():+6.1f} / {1000 * np.abs(d[m, j]).mean():4.1f}"
                     for d in table.values()]
            print(f"  {name:28s} " + " ".join(f"{c:>17s}" for c in cells))


if __name__ == "__main__":
    main()
