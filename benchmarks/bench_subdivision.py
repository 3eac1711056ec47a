"""Time fine-resolution meshes: trimesh's Loop subdivision vs the precomputed operator.

Run: ``python benchmarks/bench_subdivision.py [--repeats N]``. Prints medians
(and the fastest run) of

(a) ``trimesh.remesh.subdivide_loop`` on the template, what a per-frame call
    would cost without a precomputed operator;
(b) ``S @ vertices`` with the operator built once;
(c) building ``S`` (``loop_subdivision``, uncached);
plus, for the slider path, fine synthesis from a k-component basis either as
one dense product with a basis mapped to the fine mesh ahead of time, or as a
base-resolution product followed by ``S @``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import scipy
import trimesh

from bodyshape_app.mesh.subdivision import fine_operator, loop_subdivision
from bodyshape_app.mesh.template import load_template


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (f"{cpu}; {os.cpu_count()} logical CPUs; {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}, trimesh {trimesh.__version__}")


def timeit(fn, repeats: int) -> tuple[float, float]:
    fn()  # warm caches and lazy imports
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--components", type=int, default=40,
                        help="basis size k for the synthesis timings (the paper keeps ~40)")
    args = parser.parse_args(argv)

    t = load_template()
    v, f = t.vertices, t.faces
    op = fine_operator(t)
    S = op.matrix
    k = args.components
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(k, 3 * len(v)))
    fine_basis = op.apply_to_basis(basis)
    w = rng.normal(size=k)

    print(machine())
    print(f"template: {len(v)} vertices, {len(f)} faces -> fine: {op.n_fine} vertices, "
          f"{len(op.faces)} faces; S {S.shape[0]}x{S.shape[1]}, {S.nnz} non-zeros")
    print(f"median (min) of {args.repeats} runs:")
    rows = [
        ("(a) trimesh.remesh.subdivide_loop", lambda: trimesh.remesh.subdivide_loop(v, f)),
        ("(b) S @ vertices (precomputed S)", lambda: S @ v),
        ("(c) build S once (loop_subdivision)", lambda: loop_subdivision(f, len(v))),
        (f"    apply_to_basis, k={k}", lambda: op.apply_to_basis(basis)),
        (f"    fine synthesis: w @ fine basis, k={k}", lambda: w @ fine_basis),
        (f"    fine synthesis: S @ (w @ basis), k={k}",
         lambda: S @ (w @ basis).reshape(-1, 3)),
    ]
    for name, fn in rows:
        med, best = timeit(fn, args.repeats)
        print(f"  {name:<44s} {med * 1e3:9.3f} ms  ({best * 1e3:.3f})")


if __name__ == "__main__":
    main()
