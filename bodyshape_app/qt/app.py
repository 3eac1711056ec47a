"""Start the desktop application."""

from __future__ import annotations

import ctypes
import os
import sys

from threadpoolctl import threadpool_limits

from ..core.errors import BodyShapeError
from ..model.shape_model import ShapeModel

#: System libraries Qt's window needs on Linux, as (soname, Debian package).
#: PySide6 loads them lazily: a missing one aborts the process later, with a
#: message that names the wrong library (STACK-NOTES), so they are looked
#: for first.
QT_LIBRARIES = (
    ("libEGL.so.1", "libegl1"),
    ("libGL.so.1", "libgl1"),
    ("libfontconfig.so.1", "libfontconfig1"),
    ("libglib-2.0.so.0", "libglib2.0-0"),
    ("libdbus-1.so.3", "libdbus-1-3"),
)
#: ... and those of its X11 (xcb) platform plugin.
XCB_LIBRARIES = (
    ("libxcb-cursor.so.0", "libxcb-cursor0"),
    ("libxcb-icccm.so.4", "libxcb-icccm4"),
    ("libxcb-image.so.0", "libxcb-image0"),
    ("libxcb-keysyms.so.1", "libxcb-keysyms1"),
    ("libxcb-render-util.so.0", "libxcb-render-util0"),
    ("libxcb-shape.so.0", "libxcb-shape0"),
    ("libxkbcommon-x11.so.0", "libxkbcommon-x11-0"),
)


def _loadable(soname: str) -> bool:
    """Whether the dynamic loader finds ``soname`` (as Qt's plugin will look)."""
    try:
        ctypes.CDLL(soname)
    except OSError:
        return False
    return True


def missing_libraries() -> list[tuple[str, str]]:
    """(soname, package) of each system library the window needs but lacks.

    Empty off Linux, where Qt's wheels carry what they need.
    """
    if not sys.platform.startswith("linux"):
        return []
    wanted = list(QT_LIBRARIES)
    platform = os.environ.get("QT_QPA_PLATFORM", "")
    if platform.startswith("xcb") or (not platform and not os.environ.get("WAYLAND_DISPLAY")):
        wanted += XCB_LIBRARIES
    return [(so, pkg) for so, pkg in wanted if not _loadable(so)]


def check_qt_libraries() -> None:
    """Raise a :class:`BodyShapeError` naming the missing libraries and the
    one ``apt-get install`` line that adds them."""
    missing = missing_libraries()
    if missing:
        raise BodyShapeError(
            "the window needs system libraries that are missing: "
            f"{', '.join(so for so, _ in missing)}; on Debian or Ubuntu install them with: "
            f"sudo apt-get install -y {' '.join(pkg for _, pkg in missing)}")


def run(model: str | None = None, individual: str | None = None) -> int:
    """Open the window on ``model`` (a path or bundled name) and run the event loop.

    Raises
    ------
    BodyShapeError
        Without a display, without Qt's system libraries, or for a bad model.
    """
    # Small matrix-vector products are slower with BLAS threads handing work
    # to a busy second core than on one core (measured: 8 ms vs 0.3 ms for a
    # 40 x 40k product): the app's hot path is single-threaded by design.
    # numpy is loaded by now, so its BLAS pool is limited at run time (an
    # environment variable would come too late).
    threadpool_limits(1, user_api="blas")
    check_qt_libraries()  # before PySide6 is imported: it would abort the process
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY") \
            and sys.platform.startswith("linux") and not os.environ.get("QT_QPA_PLATFORM"):
        raise BodyShapeError("no display to open the window on (run it on a desktop, or "
                             "under xvfb-run); the headless commands are listed by "
                             "'bodyshape --help'")
    # Deferred on purpose: importing PySide6 without its system libraries
    # aborts the process, so it waits for the checks above.
    from PySide6 import QtWidgets

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    app.setApplicationName("BodyShape")
    loaded = ShapeModel.load(model)
    from .main_window import MainWindow  # PySide6 and pyvistaqt: as above

    win = MainWindow(loaded)
    if individual:
        win.open_individual(individual, fit_scans=True)
    win.show()
    return int(app.exec())
