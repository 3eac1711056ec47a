"""Two fidelity reports side by side: per case and measurement, ratio to the linear limit and bias.

    python benchmarks/fidelity_side_by_side.py BEFORE/report.json AFTER/report.json

The reports are ``bodyshape-build evaluate ... --ansur-male/--ansur-female``
outputs (section 6); each prints as ``ratio / bias (mm, kg)``, the measurements
given marked, the corpus's share of the bias beside it, and whether the
targets of (a) and (b) are met.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _load(path: str) -> dict:
    rep = json.loads(Path(path).read_text(encoding="utf-8"))
    if not rep.get("fidelity"):
        raise SystemExit(f"{path}: no fidelity section (run evaluate with --ansur-*)")
    return rep


def _cell(r: dict) -> str:
    ratio = "  given" if r["ratio"] is None else f"{r['ratio']:7.3f}"
    return f"{ratio} {r['bias']:+7.2f} ({r['bias_corpus']:+6.2f} corpus)"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("before")
    ap.add_argument("after")
    args = ap.parse_args()
    reports = [_load(args.before), _load(args.after)]
    for label, rep in zip(("before", "after"), reports):
        f = rep["fidelity"]
        print(f"{label}: {rep['model']['path']} ({rep['model']['sex']}, "
              f"{rep['model']['n_subjects']} subjects), {f['n_test']} held-out people, "
              f"{'exact solver' if f['exact'] else 'regression'}")
    for ca, cb in zip(reports[0]["fidelity"]["cases"], reports[1]["fidelity"]["cases"]):
        print(f"\n({ca['key']}) given {ca['label']}")
        print(f"{'measurement':<24} {'linear MAE':>10}   {'before: ratio  bias':>34}   "
              f"{'after: ratio  bias':>34}")
        for ra, rb in zip(ca["measurements"], cb["measurements"]):
            print(f"{ra['name']:<24} {rb['linear_mae']:10.2f}   {_cell(ra):>34}   "
                  f"{_cell(rb):>34}")
        if ca["targets"] is not None:
            print(f"targets met: before {ca['targets']['met']}, after {cb['targets']['met']}")


if __name__ == "__main__":
    main()
