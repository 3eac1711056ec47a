"""Peak memory of ``synth --batch``: streaming, against keeping every body.

    python benchmarks/bench_batch_memory.py [--rows 1000 10000] [--baseline-rows 1000]
                                            [--model male]

Each figure is the peak resident set size (``ru_maxrss``) of a fresh child
process, so imports and the model are counted once in every row:

- ``import + model``: the child loads the model and synthesizes one body,
  writing nothing (the floor every batch starts from);
- ``streaming N``: :func:`bodyshape_app.model.batch.synthesize_batch` over an
  N-row CSV read by :func:`read_requests` (bodies written one by one, only
  ``achieved.csv`` rows kept, on disk);
- ``keep-all N``: the approach before streaming: the requests read into a
  list and every :class:`Body` kept in a list until the end (the bodies are
  not written; it measures only what was held).

Streaming should stay flat in N; keep-all grows by about one body per row.
``--root`` runs the children on another checkout (e.g. the code before
streaming, whose ``synthesize_batch`` kept every body) for a before/after.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent("""
    import resource, sys, time
    from pathlib import Path
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.model.batch import read_requests, synthesize_batch
    from bodyshape_app.model.synthesis import synthesize

    mode, model_name, csv_path, out = sys.argv[1:5]
    model = ShapeModel.load(model_name)
    t = time.perf_counter()
    if mode == "floor":
        synthesize(model, {"stature": 1.75})
    elif mode == "stream":
        synthesize_batch(model, read_requests(csv_path, model), out)
    else:
        requests = list(read_requests(csv_path, model))
        bodies = [synthesize(model, values) for _, values in requests]
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(peak_kib, time.perf_counter() - t)
""")


def write_requests(path: Path, rows: int) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("id,stature,weight\n")
        for i in range(rows):
            fh.write(f"b{i:06d},{1.60 + 0.3 * (i % 97) / 96:.4f},{60 + 40 * (i % 89) / 88:.2f}\n")


def run(mode: str, model: str, csv_path: Path, out: Path, root: Path = ROOT
        ) -> tuple[float, float]:
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # cwd: `python -c` puts the current folder first on sys.path, ahead of PYTHONPATH.
    res = subprocess.run([sys.executable, "-c", CHILD, mode, model, str(csv_path), str(out)],
                         env=env, capture_output=True, text=True, check=True,
                         cwd=csv_path.parent)
    kib, seconds = res.stdout.split()
    return int(kib) / 1024, float(seconds)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, nargs="+", default=[1000, 10000])
    p.add_argument("--baseline-rows", type=int, nargs="*", default=[1000])
    p.add_argument("--model", default="male")
    p.add_argument("--root", type=Path, default=ROOT,
                   help="checkout whose bodyshape_app the children import (default: this one)")
    args = p.parse_args()
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"code from {args.root}")
    print(f"{'run':<22} {'peak RSS':>10} {'time':>9}")
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        mib, s = run("floor", args.model, tmp / "none.csv", tmp / "none", args.root)
        print(f"{'import + model':<22} {mib:8.0f} MiB {s:7.1f} s")
        for n in sorted(set(args.rows) | set(args.baseline_rows)):
            csv_path = tmp / f"req{n}.csv"
            write_requests(csv_path, n)
            if n in args.rows:
                mib, s = run("stream", args.model, csv_path, tmp / f"out{n}", args.root)
                print(f"{f'streaming {n}':<22} {mib:8.0f} MiB {s:7.1f} s", flush=True)
                n_files = len(list((tmp / f"out{n}").iterdir()))
                assert n_files >= n + 1, n_files  # bodies, achieved.csv (+ manifest)
                shutil.rmtree(tmp / f"out{n}")
            if n in args.baseline_rows:
                mib, s = run("keep", args.model, csv_path, tmp / "unused", args.root)
                print(f"{f'keep-all {n}':<22} {mib:8.0f} MiB {s:7.1f} s", flush=True)


if __name__ == "__main__":
    main()
