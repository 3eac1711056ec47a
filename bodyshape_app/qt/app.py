"""Start the desktop application."""

from __future__ import annotations

import os
import sys


def run(model: str | None = None, individual: str | None = None) -> int:
    """Open the window on ``model`` (a path or bundled name) and run the event loop."""
    # Small matrix-vector products are slower with BLAS threads handing work
    # to a busy second core than on one core (measured: 8 ms vs 0.3 ms for a
    # 40 x 40k product): the app's hot path is single-threaded by design.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from PySide6 import QtWidgets

    from ..errors import BodyShapeError
    from ..model import ShapeModel

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY") \
            and sys.platform.startswith("linux") and "QT_QPA_PLATFORM" not in os.environ:
        print("bodyshape: error: no display to open the window on (run it on a desktop, or "
              "under xvfb-run); the headless commands are listed by 'bodyshape --help'",
              file=sys.stderr)
        return 2
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    app.setApplicationName("BodyShape")
    try:
        loaded = ShapeModel.load(model)
    except BodyShapeError as exc:
        print(f"bodyshape: error: {exc}", file=sys.stderr)
        return 2
    from .main_window import MainWindow

    win = MainWindow(loaded)
    if individual:
        win.open_individual(individual)
    win.show()
    return int(app.exec())
