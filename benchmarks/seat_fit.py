"""The seated corrective's rates refitted to a corpus of twins, with the misses before and after.

    python benchmarks/seat_fit.py CORPUS_DIR [--n 1000]

``CORPUS_DIR`` is a corpus of measurement twins (``bodyshape-build corpus``;
the bundled models' is ``bodyshape-build default-models``'s) whose
``attributes.csv`` carries each twin's person's seated values
(``requested_<name>``).  Every twin is posed seated once; the three rates
of :mod:`bodyshape_app.posture.seat` are then the least-squares fit (scipy
``least_squares``) of thigh clearance, hip breadth sitting, buttock-knee
and buttock-popliteal length to their people's, over all the twins (both
sexes: the measurer does not know a body's sex).  Printed: the rates, and
per sex and measurement the mean signed and the mean absolute miss (mm) as
skinned, with the shipped rates, and with the refitted ones.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares

from bodyshape_app.posture.posed_measures import BY_NAME, regions
from bodyshape_app.posture.posing import pose_in
from bodyshape_app.posture.seat import RATES, Rates, SeatCorrective
from model_builder.corpus import load_corpus

FITTED = ("thigh_clearance", "hip_breadth_sitting", "buttock_knee_length",
          "buttock_popliteal_length")
#: Printed beside them: the seated measurements the corrective should leave be.
SHOWN = ("sitting_height", "knee_height_sitting", "popliteal_height")
AXES = {"x": 0, "y": 1, "z": 2}


def values(posed: np.ndarray, rates: Rates | None, names=FITTED) -> np.ndarray:
    """The ``names`` measurements (m) of one skinned seated body, corrected by ``rates``."""
    p = posed if rates is None else SeatCorrective(posed, rates).vertices
    reg = regions()
    out = []
    for name in names:
        total = 0.0
        for t in BY_NAME[name].terms:
            c = p[reg[t.region], AXES[t.axis]]
            total += t.coefficient * (c.max() if t.which == "max" else c.min())
        out.append(total)
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("corpus")
    ap.add_argument("--n", type=int, default=None, help="only N twins, evenly spread")
    args = ap.parse_args()
    t0 = time.monotonic()
    corpus = load_corpus(args.corpus)
    total = len(corpus.ids)
    pick = np.arange(total) if args.n is None else np.unique(
        np.linspace(0, total - 1, min(args.n, total)).round().astype(int))
    names = FITTED + SHOWN
    truth = np.stack([corpus.table[f"requested_{m}"][pick].astype(float) for m in names], 1)
    keep = np.all(np.isfinite(truth), 1)
    pick = pick[keep]
    posed = [pose_in("seated", corpus.vertices[i]).vertices for i in pick]
    truth, sex = truth[keep], corpus.sex[pick]
    t1 = time.monotonic()

    def misses(rates: Rates | None, names=FITTED) -> np.ndarray:
        cols = [names.index(n) for n in names]
        return np.stack([values(p, rates, names) for p in posed]) - truth[:, [
            (FITTED + SHOWN).index(n) for n in names]][:, cols]

    fit = least_squares(lambda r: misses(Rates(*r)).ravel(), x0=[0.2, 0.05, 0.2],
                        bounds=([0, 0, 0], [0.6, 0.3, 1.0]), diff_step=1e-3)
    refit = Rates(*map(float, fit.x))
    t2 = time.monotonic()
    print(f"{len(posed)} twins posed seated in {t1 - t0:.0f} s, fitted in {t2 - t1:.0f} s")
    print(f"refitted rates: flatten {refit.flatten:.4f}, spread {refit.spread:.4f}, "
          f"back {refit.back:.4f}  (shipped: {RATES.flatten:.4f}, {RATES.spread:.4f}, "
          f"{RATES.back:.4f})")
    table = {label: misses(r, names) for label, r in (("skinned", None), ("shipped", RATES),
                                                ("refitted", refit))}
    for s in ("female", "male"):
        m = sex == s
        print(f"\n{s} ({m.sum()} twins): mean signed / mean absolute miss, mm")
        print(f"  {'':28s} {'skinned':>15s} {'shipped rates':>15s} {'refitted':>15s}")
        for j, name in enumerate(names):
            cells = [f"{1000 * d[m, j].mean():+6.1f} / {1000 * np.abs(d[m, j]).mean():4.1f}"
                     for d in table.values()]
            print(f"  {name:28s} " + " ".join(f"{c:>15s}" for c in cells))


if __name__ == "__main__":
    main()
