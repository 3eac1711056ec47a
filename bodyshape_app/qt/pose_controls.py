"""The window's pose chooser, skeleton overlay and the export dialog's rig choice."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

from ..io.export import prepare
from ..rig.poses import POSE_NAMES
from ..rig.skeleton import RIG_CHOICES

#: The overlay's bone colour.
BONE_COLOUR = "#1f5fbf"


class PoseControls(QtCore.QObject):
    """A pose chooser and a skeleton toggle on a toolbar, and the body they show.

    The body is always made and measured in its rest pose; these only
    change what the view shows (and what an export writes).

    Parameters
    ----------
    toolbar : QtWidgets.QToolBar
    scene : bodyshape_app.render.scene.BodyScene
        Where the skeleton is drawn.

    Signals
    -------
    changed()
        The pose or the overlay changed: the view must be redrawn.
    """

    changed = QtCore.Signal()

    def __init__(self, toolbar: QtWidgets.QToolBar, scene, parent=None):
        super().__init__(parent)
        self.scene = scene
        self.rig = "default"            # the overlay's (and posing's) rig
        self._actor = None
        toolbar.addWidget(QtWidgets.QLabel(" Pose: "))
        self.pose_box = QtWidgets.QComboBox()
        self.pose_box.setObjectName("pose")
        self.pose_box.addItems(list(POSE_NAMES))
        self.pose_box.setToolTip("Show (and export) the body in a pose; it is made and "
                                 "measured in its rest pose, the A-pose")
        self.pose_box.currentTextChanged.connect(lambda _t: self.changed.emit())
        toolbar.addWidget(self.pose_box)
        self.skeleton_box = QtWidgets.QCheckBox("skeleton")
        self.skeleton_box.setObjectName("skeleton")
        self.skeleton_box.setToolTip("Draw the body's own skeleton (the rig chosen on export, "
                                     "else MakeHuman's default rig) over it")
        self.skeleton_box.toggled.connect(lambda _on: self.changed.emit())
        toolbar.addWidget(self.skeleton_box)

    @property
    def pose(self) -> str:
        return self.pose_box.currentText()

    def shown(self, vertices: np.ndarray, faces: np.ndarray, resolution: str,
              quick: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """The mesh to draw for the rest-pose body ``vertices`` (base resolution).

        Returns ``(vertices, None)`` when the caller's own mesh at
        ``resolution`` is it (rest pose, no skeleton), else the posed mesh
        and its faces; the skeleton overlay is updated either way.  ``quick``
        (a slider being dragged) shows a posed body as skinned, its contacts
        not pressed flat: pressing takes a few tenths of a second, and the
        release draws it pressed.
        """
        if self.pose == "a-pose" and not self.skeleton_box.isChecked():
            self._draw_bones(None)
            return vertices, None
        # Posed by the overlay's rig, drawn pressed (not as a rigged file's
        # positions, which are skinning's alone).
        mesh = prepare(vertices, faces, resolution, self.rig, self.pose, pressed=not quick,
                       skinned=False)
        self._draw_bones(mesh.posed if self.skeleton_box.isChecked() else None)
        return mesh.vertices, mesh.faces

    def _draw_bones(self, posed) -> None:
        import pyvista as pv   # deferred like the scene's own (drawing only)

        plotter = self.scene.plotter
        # The bones are inside the body: the skin turns see-through over them.
        self.scene.actor.prop.opacity = 1.0 if posed is None else 0.35
        if posed is None:
            if self._actor is not None:
                plotter.remove_actor(self._actor)
                self._actor = None
            return
        parents = posed.rig.parents
        child = np.flatnonzero(parents >= 0)
        lines = np.column_stack([np.full(len(child), 2), parents[child], child]).ravel()
        bones = pv.PolyData(posed.joints.astype(np.float32), lines=lines)
        if self._actor is None:
            self._actor = plotter.add_mesh(bones, color=BONE_COLOUR, line_width=3,
                                           point_size=6, render_points_as_spheres=True,
                                           name="skeleton", reset_camera=False)
        else:
            self._actor.mapper.SetInputData(bones)

    @property
    def skeleton_actor(self):
        """The overlay's actor while it is shown, else None."""
        return self._actor


class ExportDialog(QtWidgets.QDialog):
    """Where to export, and with which rig (GLB holds the skeleton; other formats the pose)."""

    FILTER = "GLB (*.glb);;PLY (*.ply);;OBJ (*.obj);;STL (*.stl)"

    def __init__(self, parent, pose: str, rig: str = "none"):
        super().__init__(parent)
        self.setWindowTitle("Export mesh")
        form = QtWidgets.QFormLayout(self)
        row = QtWidgets.QHBoxLayout()
        self.path = QtWidgets.QLineEdit("body.glb")
        browse = QtWidgets.QPushButton("Browse…")
        browse.clicked.connect(self._browse)
        row.addWidget(self.path, 1)
        row.addWidget(browse)
        form.addRow("File:", row)
        self.rig_box = QtWidgets.QComboBox()
        self.rig_box.setObjectName("export_rig")
        self.rig_box.addItems(list(RIG_CHOICES))
        self.rig_box.setCurrentText(rig)
        self.rig_box.setToolTip("A skeleton and skin weights in a .glb (mixamo: Mixamo's bone "
                                "names); other formats take only the pose")
        form.addRow("Rig:", self.rig_box)
        form.addRow("Pose:", QtWidgets.QLabel(f"{pose} (the toolbar's)"))
        buttons = QtWidgets.QDialogButtonBox(
            QtWidgets.QDialogButtonBox.Ok | QtWidgets.QDialogButtonBox.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        form.addRow(buttons)

    def _browse(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Export mesh", self.path.text(),
                                                        self.FILTER)
        if path:
            self.path.setText(path)

    def choice(self) -> tuple[str, str] | None:
        """Run the dialog: ``(path, rig)``, or None if cancelled."""
        if self.exec() != QtWidgets.QDialog.Accepted or not self.path.text().strip():
            return None
        return self.path.text().strip(), self.rig_box.currentText()
