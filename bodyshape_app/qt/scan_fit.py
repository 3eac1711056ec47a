"""File > Open scan…: a raw scan fitted in a worker thread, with progress and Cancel.

The fit (:func:`bodyshape_app.fitting.files.fit_scan_file`: any pose, no
markers, 10-20 s) runs in a :class:`ScanFitThread`; the window stays
responsive, a progress dialog shows the fit's rounds and its Cancel stops
the fit at the next round.  Only a converged fit becomes the individual
(:meth:`~bodyshape_app.app.state.AppState.load_individual_vertices`); a
refusal is one error dialog and the body being edited is unchanged.
"""

from __future__ import annotations

import threading
from pathlib import Path

from PySide6 import QtCore, QtWidgets

from ..core.errors import BodyShapeError
from ..measurement.unseen import unseen_summary
from ..fitting.files import fit_scan_file

SCAN_FILTER = "Scans (*.ply *.obj *.stl *.glb);;All files (*)"


class _Cancelled(Exception):
    """Raised from the fit's progress callback when the user pressed Cancel."""


class ScanFitThread(QtCore.QThread):
    """Fit one scan off the GUI thread.

    Signals
    -------
    progressed(done, total)
        After each round of the fit.
    fitted(FitResult)
        The fit converged.
    failed(message)
        The scan was refused or the fit did not converge (``""``: cancelled).
    """

    progressed = QtCore.Signal(int, int)
    fitted = QtCore.Signal(object)
    failed = QtCore.Signal(str)

    def __init__(self, path: str | Path, parent=None):
        super().__init__(parent)
        self.path = Path(path)
        self._cancel = threading.Event()

    def cancel(self) -> None:
        """Stop at the fit's next round (the thread then emits ``failed("")``)."""
        self._cancel.set()

    def _progress(self, done: int, total: int) -> None:
        if self._cancel.is_set():
            raise _Cancelled
        self.progressed.emit(done, total)

    def run(self) -> None:
        try:
            res = fit_scan_file(self.path, progress=self._progress)
        except _Cancelled:
            self.failed.emit("")
        except BodyShapeError as exc:
            self.failed.emit(str(exc))
        except MemoryError:
            self.failed.emit(f"{self.path}: out of memory fitting the scan")
        else:
            if self._cancel.is_set():
                self.failed.emit("")
            else:
                self.fitted.emit(res)


class ScanActions:
    """Open scan… for a window with ``state``, ``show_error`` and a status bar (a mixin)."""

    scan_job: ScanFitThread | None = None

    def open_scan_dialog(self) -> None:
        path = self._ask_open("Open scan", SCAN_FILTER)
        if path:
            self.open_scan(path)

    def open_scan(self, path: str | Path) -> ScanFitThread:
        """Fit ``path`` in a worker thread and open the fit as the individual (returns the job)."""
        path = Path(path)
        dialog = QtWidgets.QProgressDialog(f"Fitting {path.name}: orienting, then the "
                                           "shape and pose, then the surface…", "Cancel",
                                           0, 0, self)
        dialog.setWindowTitle("Open scan")
        dialog.setWindowModality(QtCore.Qt.WindowModality.WindowModal)
        dialog.setMinimumDuration(0)
        job = ScanFitThread(path, self)
        # Bound methods of the window (and the dialog's slots): queued into
        # the GUI thread, where the state and the widgets live.
        job.progressed.connect(self._scan_progressed)
        dialog.canceled.connect(job.cancel)
        job.fitted.connect(self._scan_fitted)
        job.failed.connect(self._scan_failed)
        job.finished.connect(dialog.reset)
        self.scan_job, self.scan_dialog = job, dialog
        job.start()
        dialog.show()
        return job

    def _scan_progressed(self, done: int, total: int) -> None:
        self.scan_dialog.setMaximum(total)
        self.scan_dialog.setValue(done)

    def _scan_fitted(self, res) -> None:
        path = self.scan_job.path
        unseen = res.report.get("unseen_measurements", {})
        self.state.load_individual_vertices(res.vertices, f"{path.name} (fitted)", unseen)
        s2f = res.report["scan_to_surface"]["mean_mm"]
        self.statusBar().showMessage(
            f"Editing {path.name}, fitted in {res.report['run_time_s']:.0f} s: "
            f"{s2f:.1f} mm from the scan on average"
            + (f"; {unseen_summary(unseen)}" if unseen else ""), 20000)

    def _scan_failed(self, message: str) -> None:
        if not message:
            self.statusBar().showMessage("Fitting cancelled; the body is unchanged", 5000)
            return
        self.show_error("Cannot fit the scan",
                        message + "\n\nThe body you were editing is unchanged.")
