"""Write docs/window.png, the README's picture of the window (run under xvfb-run).

    xvfb-run -a -s "-screen 0 1300x1000x24" python docs/window_png.py

The male model, stature set to 188 cm with the weight held, the torso's rows
open (approximate ones marked ~) and the Explore panel's weight-stature scatter.
"""

import sys
import time
from pathlib import Path

from PySide6 import QtWidgets

from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.qt.main_window import MainWindow


def _settle(app, n=40):
    for _ in range(n):
        app.processEvents()
        time.sleep(0.02)


def main(out=Path(__file__).with_name("window.png")) -> None:
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv)
    win = MainWindow(ShapeModel.load("male"))
    win.resize(1300, 1000)
    win.show()
    _settle(app)
    win.state.set_hold("weight", True)
    win.state.set_value("stature", 1.88)
    win.panel.sections["torso"].header.click()
    win.show_explore(True)
    _settle(app)
    win.panel.ensureWidgetVisible(win.panel.rows["chest_breadth"], 0, 120)
    _settle(app)
    # The 3D view is OpenGL: grab the screen, not the widget.
    app.primaryScreen().grabWindow(0, 0, 0, 1300, 1000).save(str(out))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
