"""The window's File menu: open an individual, a scan, a model or a session; export; save; screenshot.

:class:`FileActions` is mixed into :class:`~bodyshape_app.qt.main_window.MainWindow`:
each action is a dialog asking for a path and a method that does the work
on the window's state (what the tests drive), and a failure is one error
dialog, the window unchanged.
"""

from __future__ import annotations

from pathlib import Path

from PySide6 import QtWidgets

from ..core.atomic import atomic_path
from ..core.errors import BodyShapeError
from ..model.shape_model import ShapeModel
from ..app.session import read_session
from ..io.meshes import NotInTemplateTopology
from ..measurement.unseen import unseen_summary
from .pose_controls import ExportDialog
from .scan_fit import ScanActions

MESH_FILTER = "Meshes (*.ply *.obj *.glb *.stl);;All files (*)"


class FileActions(ScanActions):
    """The File menu's actions, for a window with ``state`` (an
    :class:`~bodyshape_app.app.state.AppState`), ``poses`` (the pose controls) and
    ``resolution``."""

    def show_error(self, title: str, message: str) -> None:
        """A dialog saying what went wrong; the window keeps working."""
        QtWidgets.QMessageBox.critical(self, title, message)

    def _ask_open(self, title, filt):
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, title, "", filt)
        return path or None

    def _ask_save(self, title, filt, default):
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, title, default, filt)
        return path or None

    def open_individual_dialog(self) -> None:
        path = self._ask_open("Open individual", MESH_FILTER)
        if path:
            self.open_individual(path)

    def open_individual(self, path: str | Path, fit_scans: bool = False) -> bool:
        """Open a body in template topology; with ``fit_scans`` (``bodyshape gui SCAN``)
        a raw scan is fitted first (:meth:`open_scan`, in a worker thread)."""
        try:
            note = self.state.load_individual(path)
        except BodyShapeError as exc:
            raw = isinstance(exc, NotInTemplateTopology)
            if raw and fit_scans:
                self.open_scan(path)
                return True
            st = self.state
            # Reassure only where there is an edit to keep: not over the
            # untouched average body the window starts with.
            edited = st.can_undo or st.requested or st.holds or st.source != "average"
            self.show_error("Cannot open the individual", str(exc) + (
                "\n\nA raw scan (any pose, no markers)? File > Open scan… fits it."
                if raw else "") + (
                "\n\nThe body you were editing is unchanged." if edited else ""))
            return False
        unseen = self.state.unseen
        self.statusBar().showMessage(
            f"Editing {Path(path).name}" + (f" ({note})" if note else "")
            + (f"; {unseen_summary(unseen)}" if unseen else ""), 20000 if unseen or note else 5000)
        return True

    def open_model_dialog(self) -> None:
        path = self._ask_open("Open model", "BodyShape models (*.npz);;All files (*)")
        if path:
            self.open_model(path)

    def open_model(self, path: str | Path) -> bool:
        try:
            model = ShapeModel.load(path)
        except BodyShapeError as exc:
            self.show_error("Cannot open the model", str(exc))
            return False
        self.state.set_model(model)  # the population box follows the model
        return True

    def export_dialog(self) -> None:
        choice = ExportDialog(self, self.poses.pose, self.poses.rig).choice()
        if choice:
            self.export(*choice)

    def export(self, path: str | Path, rig: str = "none") -> bool:
        """Write the body (the toolbar's resolution and pose; ``rig`` into a GLB)."""
        if rig != "none":
            self.poses.rig = rig        # the overlay shows the rig last exported
        try:
            self.state.export(path, resolution=self.resolution, rig=rig, pose=self.poses.pose)
        except BodyShapeError as exc:
            self.show_error("Cannot export", str(exc))
            return False
        self.statusBar().showMessage(f"Exported {path} ({self.resolution})", 5000)
        return True

    def save_session_dialog(self) -> None:
        path = self._ask_save("Save session", "BodyShape sessions (*.json)", "session.json")
        if path:
            self.save_session(path)

    def save_session(self, path: str | Path) -> bool:
        try:
            self.state.save_session(path)
        except (BodyShapeError, OSError) as exc:
            self.show_error("Cannot save the session", str(exc))
            return False
        return True

    def open_session_dialog(self) -> None:
        path = self._ask_open("Open session", "BodyShape sessions (*.json);;All files (*)")
        if path:
            self.open_session(path)

    def open_session(self, path: str | Path) -> bool:
        try:
            doc = read_session(path)
            model = ShapeModel.load(doc.get("model"))
            self.state.load_session(doc, model)
        except BodyShapeError as exc:
            self.show_error("Cannot open the session", str(exc))
            return False
        return True

    def screenshot_dialog(self) -> None:
        path = self._ask_save("Screenshot", "PNG images (*.png)", "bodyshape.png")
        if path:
            self.screenshot(path)

    def screenshot(self, path: str | Path) -> bool:
        try:
            with atomic_path(path, suffix=".png") as tmp:
                if not self.grab().save(str(tmp), "PNG"):
                    raise OSError("the image could not be encoded")
        except OSError as exc:
            self.show_error("Cannot save the screenshot", f"{path}: {exc}")
            return False
        return True
