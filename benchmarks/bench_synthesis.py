"""Synthesis (weights -> vertices) against the bare numpy matrix-vector product.

    python benchmarks/bench_synthesis.py [--model male] [--repeats 200]

Prints, in one run on this machine, the median time of

- ``ShapeModel.vertices(w)`` at the template's resolution, beside the plain
  float32 ``mean + w @ components`` of the same size (k x 3V);
- ``ShapeModel.vertices(w, "fine")``, beside a plain float32 matvec of the
  fine size (k x 3(V + E)) with a precomputed fine basis.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from bodyshape_app.model.shape_model import ShapeModel


def median_ms(fn, repeats: int) -> float:
    fn()  # warm caches, build lazy operators
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="male")
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()

    model = ShapeModel.load(args.model)
    rng = np.random.default_rng(0)
    w = (rng.standard_normal(model.n_components) * model.stdev).astype(np.float32)
    mean = model.mean.astype(np.float32)
    comps = model.components.astype(np.float32)
    fine_basis = model.fine.apply_to_basis(model.components).astype(np.float32)
    fine_mean = model.fine.apply(model.mean.reshape(-1, 3)).ravel().astype(np.float32)

    rows = [
        ("base: ShapeModel.vertices(w)", median_ms(lambda: model.vertices(w), args.repeats)),
        (f"base: numpy mean + w @ C ({comps.shape[0]}x{comps.shape[1]})",
         median_ms(lambda: mean + w @ comps, args.repeats)),
        ("fine: ShapeModel.vertices(w, 'fine')",
         median_ms(lambda: model.vertices(w, "fine"), args.repeats)),
        (f"fine: numpy mean + w @ C_fine ({fine_basis.shape[0]}x{fine_basis.shape[1]})",
         median_ms(lambda: fine_mean + w @ fine_basis, args.repeats)),
    ]
    print(f"{platform.processor() or platform.machine()}, {platform.python_version()}, "
          f"numpy {np.__version__}; model {model.name}: {model.n_vertices} vertices, "
          f"k = {model.n_components}; median of {args.repeats}")
    for label, ms in rows:
        print(f"  {label:<48} {ms:8.3f} ms")
    print(f"  ratio base {rows[0][1] / rows[1][1]:.2f}x, fine {rows[2][1] / rows[3][1]:.2f}x "
          "(ShapeModel / bare numpy)")


if __name__ == "__main__":
    main()
