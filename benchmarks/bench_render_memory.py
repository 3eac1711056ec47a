"""Peak memory and time of ``bodyshape render``: tiled windows against one window.

    python benchmarks/bench_render_memory.py [--sizes 1024 2048 4096 8192] [--baseline-max 4096]

Each figure is the peak resident set size (``ru_maxrss``) and the wall time
of a fresh child process drawing the average man into a square PNG:

- ``tiled``: :func:`bodyshape_app.render.scene.render_png` as shipped, drawing an
  image wider than :data:`~bodyshape_app.render.scene.TILE_SIDE` in tiles
  (VTK's large-image rendering, then a centre crop);
- ``one window``: the same scene drawn into one off-screen window of the
  image's size (what ``render`` did before tiling), up to
  ``--baseline-max`` (an 8192-pixel window peaks near 5 GB).

The bytes a pixel costs (peak minus the 1024-pixel run, over the pixels
added) is what :data:`~bodyshape_app.render.memory.TILED_BYTES_PER_PIXEL` bounds.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import resource, sys
import pyvista as pv
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.render import scene as render
side, mode, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
m = ShapeModel.load("male")
v = m.mean.reshape(-1, 3)
if mode == "tiled":
    render.render_png(v, m.faces, out, size=(side, side))
else:
    p = pv.Plotter(off_screen=True, window_size=[side, side])
    scene = render.BodyScene(p, v, m.faces)
    scene.set_view("front")
    p.screenshot(out)
    p.close()
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def run(side: int, mode: str) -> tuple[float, float]:
    """(peak MiB, seconds) of one child drawing a ``side`` x ``side`` image."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", textwrap.dedent(CHILD), str(side), mode,
                              str(Path(tmp) / "r.png")], capture_output=True, text=True,
                             env=env, check=True)
        seconds = time.perf_counter() - t0
    return int(out.stdout.split()[-1]) / 1024, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048, 4096, 8192])
    ap.add_argument("--baseline-max", type=int, default=4096)
    args = ap.parse_args()
    print(f"# {platform.node()}, {os.cpu_count()} cores, python {platform.python_version()}")
    print(f"{'side':>6} {'tiled MiB':>10} {'s':>6} {'B/px':>6} {'one window MiB':>15} {'s':>6}")
    floor = None
    for side in args.sizes:
        mib, sec = run(side, "tiled")
        floor = mib if floor is None else floor
        per_px = (mib - floor) * 2**20 / max(side * side - args.sizes[0] ** 2, 1)
        base = run(side, "window") if side <= args.baseline_max else None
        base_txt = f"{base[0]:15.0f} {base[1]:6.1f}" if base else f"{'-':>15} {'-':>6}"
        print(f"{side:6d} {mib:10.0f} {sec:6.1f} {per_px:6.1f} {base_txt}")


if __name__ == "__main__":
    main()
