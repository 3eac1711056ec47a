"""Slider-to-frame time of the real window, base and fine mesh, under a display.

    xvfb-run -a -s "-screen 0 1400x1000x24" python benchmarks/bench_frame.py [--model male]

Drags the stature slider through 40 positions (holding weight) and prints the
median frame and its parts: finding the body (regression, or the exact solver
with its synthesis), measuring it for the readouts (deferred while
dragging: only what the solver measured), updating the VTK mesh
(synthesis at the shown resolution and normals), and the GL render, for
exact control on and off.  On this machine VTK renders in software (Mesa
llvmpipe): the render share is what a GPU removes.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the app sets it

import numpy as np  # noqa: E402
from PySide6 import QtWidgets  # noqa: E402


def run(win, app, resolution: str, exact: bool, steps: int = 40) -> dict:
    win.resolution_box.setCurrentText(resolution)
    win.exact_box.setChecked(exact)
    win.reset()
    win.panel.rows["weight"].hold.setChecked(True)
    for _ in range(5):
        app.processEvents()
    win.frame_times.clear()
    totals = []
    row = win.panel.rows["stature"]
    frames = []
    win.frame_rendered.connect(lambda: frames.append(1))
    row.slider.sliderPressed.emit()  # a drag: readouts deferred until the release
    for value in np.linspace(1.70, 1.85, steps):
        t = time.perf_counter()
        frames.clear()
        win.request_value("stature", float(value))
        while not frames:
            app.processEvents()
        totals.append(time.perf_counter() - t)
    row.slider.sliderReleased.emit()
    while win.panel.dragging or len(win.frame_times) <= steps:
        app.processEvents()  # the release's own frame, not timed
    win.frame_rendered.disconnect()
    parts = {k: 1e3 * float(np.median([f[k] for f in win.frame_times[:steps]]))
             for k in ("solve", "measure", "mesh", "render")}
    parts["frame"] = 1e3 * float(np.median(totals))
    parts["other"] = parts["frame"] - sum(parts[k] for k in ("solve", "measure", "mesh", "render"))
    return parts


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="male", help="bundled model name or model file")
    args = ap.parse_args()
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.qt.main_window import MainWindow

    win = MainWindow(ShapeModel.load(args.model))
    win.show()
    for _ in range(20):
        app.processEvents()
    size = win.plotter.interactor.size()
    print(f"{platform.machine()}, Python {platform.python_version()}; 3D view "
          f"{size.width()}x{size.height()} px; "
          f"renderer {win.plotter.ren_win.ReportCapabilities().splitlines()[1].strip()}")
    print(f"{'mesh':<6}{'exact':<7}{'frame':>9}{'solve':>9}{'measure':>9}{'mesh':>9}"
          f"{'render':>9}{'Qt+other':>10}   (median ms over 40 slider steps)")
    for resolution in ("base", "fine"):
        for exact in (False, True):
            r = run(win, app, resolution, exact)
            print(f"{resolution:<6}{'on' if exact else 'off':<7}{r['frame']:9.1f}{r['solve']:9.1f}"
                  f"{r['measure']:9.1f}{r['mesh']:9.1f}{r['render']:9.1f}{r['other']:10.1f}")
    win.close()


if __name__ == "__main__":
    main()
