"""Slider-to-frame time of the real window, base and fine mesh, under a display.

    xvfb-run -a -s "-screen 0 1400x1000x24" python benchmarks/bench_frame.py [--model male]

Drags the stature slider through 40 positions (holding weight), then, where
the model carries the seated measurements, the popliteal height slider
(holding stature) in the same run, with the body shown in each ``--pose``
(the A-pose by default; ``--pose a-pose seated`` times the seated body too,
posed and its contacts pressed every frame), and prints the median frame and its parts: finding the body (regression, or the exact solver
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


#: The sliders dragged: name, what is held, the values passed through.
DRAGS = {"stature": ("weight", (1.70, 1.85)),
         "popliteal_height": ("stature", (0.39, 0.45))}


def run(win, app, resolution: str, exact: bool, steps: int = 40,
        slider: str = "stature") -> dict:
    held, (lo, hi) = DRAGS[slider]
    win.resolution_box.setCurrentText(resolution)
    win.exact_box.setChecked(exact)
    win.reset()
    win.panel.rows[held].hold.setChecked(True)
    for _ in range(5):
        app.processEvents()
    win.frame_times.clear()
    totals = []
    row = win.panel.rows[slider]
    frames = []
    win.frame_rendered.connect(lambda: frames.append(1))
    row.slider.sliderPressed.emit()  # a drag: readouts deferred until the release
    for value in np.linspace(lo, hi, steps):
        t = time.perf_counter()
        frames.clear()
        win.request_value(slider, float(value))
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
    ap.add_argument("--pose", nargs="+", default=["a-pose"],
                    help="the poses shown while dragging, each timed (seated: posed and "
                         "its contacts pressed every frame)")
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
    print(f"{'pose':<8}{'slider':<18}{'mesh':<6}{'exact':<7}{'frame':>9}{'solve':>9}{'measure':>9}"
          f"{'mesh':>9}{'render':>9}{'Qt+other':>10}   (median ms over 40 slider steps)")
    sliders = [s for s in DRAGS if s in win.panel.rows]
    for pose in args.pose:
        win.poses.pose_box.setCurrentText(pose)
        for resolution in ("base", "fine"):
            for exact in (False, True):
                for slider in sliders:
                    r = run(win, app, resolution, exact, slider=slider)
                    print(f"{pose:<8}{slider:<18}{resolution:<6}{'on' if exact else 'off':<7}"
                          f"{r['frame']:9.1f}{r['solve']:9.1f}{r['measure']:9.1f}"
                          f"{r['mesh']:9.1f}{r['render']:9.1f}{r['other']:10.1f}")
    win.close()


if __name__ == "__main__":
    main()
