"""What one body export carries at its resolution: rest and posed positions, UVs, skin.

:func:`prepare` gathers it for :func:`bodyshape_app.io.meshes.write_mesh`; the
fine resolution subdivides the skin weights with the same Loop operator as
the positions (then keeps the four largest) and the UVs linearly, and the
pose is applied to the fine mesh by the same skinning a viewer applies to
the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
import trimesh

from ..core.errors import BodyShapeError
from .gltf import GltfSkin, glb_bytes
from ..rig.poses import Pose, PosedBody, parse_pose, pose_body, posing_rig
from ..mesh.subdivision import fine_operator
from ..rig.skeleton import Rig, rig_or_none
from ..rig.skinning import rigid_inverse
from ..mesh.template import load_template
from ..mesh.uv import UVLayout, split_seams, uv_layout


@dataclass
class ExportMesh:
    """A body ready to write.

    Attributes
    ----------
    rest : (n, 3) float64
        Rest-pose positions at the resolution (the bind pose of a skin).
    vertices : (n, 3) float64
        The positions shown: posed, or ``rest`` for the rest pose.
    faces : (F, 3) int64
    uv : UVLayout or None
        None for meshes not in the template's topology.
    posed : PosedBody or None
        The skeleton and pose, when a rig or a pose was asked.
    skin_joints, skin_weights : (n, 4) ndarray or None
        The rig's influences at this resolution.
    include_skin : bool
        Whether a skeleton goes into the file (a rig was asked).
    resolution : str
        ``"base"`` or ``"fine"``.
    """

    rest: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    uv: UVLayout | None = None
    posed: PosedBody | None = None
    skin_joints: np.ndarray | None = None
    skin_weights: np.ndarray | None = None
    include_skin: bool = False
    resolution: str = "base"

    def normals(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) unit normals of ``vertices`` (``self.vertices`` by default).

        trimesh's corner-angle weighted mean of the face normals, as the
        files have always carried (an area weighting lets one long thin
        face tilt a vertex's normal).
        """
        v = self.vertices if vertices is None else vertices
        return np.asarray(trimesh.Trimesh(v, self.faces, process=False).vertex_normals)


def top_influences(weights: sp.spmatrix, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` largest entries of each row of a (n, B) weight matrix, renormalised.

    Returns
    -------
    joints : (n, k) int64
        Unused slots are 0 with weight 0.
    weights : (n, k) float64
        Rows sum to one.
    """
    w = sp.csr_matrix(weights)
    n = w.shape[0]
    counts = np.diff(w.indptr)
    rows = np.repeat(np.arange(n), counts)
    # Sort each row's entries by weight, largest first.
    order = np.lexsort((-w.data, rows))
    rank = np.arange(len(order)) - np.repeat(w.indptr[:-1], counts)
    keep = rank < k
    joints = np.zeros((n, k), np.int64)
    vals = np.zeros((n, k))
    joints[rows[order][keep], rank[keep]] = w.indices[order][keep]
    vals[rows[order][keep], rank[keep]] = w.data[order][keep]
    total = vals.sum(axis=1, keepdims=True)
    if (total <= 0).any():
        raise BodyShapeError("a vertex has no skin weight")
    return joints, vals / total


def _dense_weights(rig: Rig) -> sp.csr_matrix:
    n = len(rig.skin_joints)
    return sp.csr_matrix((rig.skin_weights.ravel(),
                          (np.repeat(np.arange(n), rig.skin_joints.shape[1]),
                           rig.skin_joints.ravel())), shape=(n, rig.n_bones))


@lru_cache(maxsize=8)
def fine_skin(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """A rig's influences on the fine mesh: Loop subdivision of its weights, four kept."""
    return top_influences(fine_operator().matrix @ _dense_weights(rig))


def export_options(rig: str | None, pose: str | Pose | None,
                   fmt: str) -> tuple[Pose, str | None]:
    """Check a rig and pose asked for a file format before any work is done.

    Returns
    -------
    pose : Pose
        Parsed (a pose file read and checked).
    note : str or None
        What the user should know: a rig asked for a format that cannot hold one.

    Raises
    ------
    BodyShapeError
        Unknown rig or pose, a bad pose file, or a pose file for another rig.
    """
    pose = parse_pose(pose)
    posing_rig(rig, pose)
    if rig_or_none(rig) is not None and fmt != "glb":
        return pose, (f"{fmt.upper()} files hold no skeleton: --rig {rig} only poses the "
                      "body; write a .glb for the rig")
    return pose, None


def _is_template(vertices: np.ndarray, faces: np.ndarray) -> bool:
    t = load_template()
    return (len(vertices) == t.n_vertices and faces.shape == t.faces.shape
            and np.array_equal(faces, t.faces))


def prepare(vertices: np.ndarray, faces: np.ndarray, resolution: str = "base",
            rig: str | None = None, pose: str | Pose | None = None,
            pressed: bool = True, skinned: bool | None = None) -> ExportMesh:
    """Gather what the writer needs for one body.

    Parameters
    ----------
    vertices : (V, 3) float
        The body in its rest pose (the template's topology for UVs, rigs and
        poses; any other mesh is written as it is).
    faces : (F, 3) int
    resolution : {"base", "fine"}
    rig : str, optional
        A rig name puts that skeleton and its skin into a GLB (and poses
        with it); None or ``"none"``: no skeleton.
    pose : str or Pose, optional
        A pose name or file; the rest pose by default.
    pressed : bool
        A posed body's contacts pressed flat (:func:`~bodyshape_app.rig.poses.pose_body`);
        False: as skinned, quicker (the window while a slider is dragged).
    skinned : bool, optional
        Whether the rig's skin goes with the mesh (a GLB's), so its positions
        are skinning's alone; by default when a rig is given.  The window
        poses by its rig but draws the pressed body: False.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    pose = parse_pose(pose)
    has_rig = rig_or_none(rig) is not None
    if skinned is None:
        skinned = has_rig
    template = _is_template(v, f)
    if not template:
        if skinned or not pose.is_rest:
            raise BodyShapeError("only bodies in the template's topology can be rigged or posed")
        return ExportMesh(v, v, f)
    wanted = skinned or has_rig or not pose.is_rest
    posed = pose_body(v, pose, rig, pressed) if wanted else None
    if resolution == "base":
        # A rigged file's positions are what its skin makes of its rest
        # body (a viewer skins it again); without a rig, the contacts pressed.
        rest, out_faces = v, f
        shown = v if posed is None else (posed.skinned if skinned else posed.vertices)
        joints = posed.rig.skin_joints if posed else None
        weights = posed.rig.skin_weights if posed else None
    else:
        op = fine_operator()
        rest, out_faces = op.apply(v), np.asarray(op.faces, np.int64)
        joints = weights = None
        shown = rest
        if posed is not None:
            joints, weights = fine_skin(posed.rig)
            if skinned:
                # The skeleton stays where the base mesh put it (on the floor);
                # the fine mesh is not moved after skinning, so the file's skin
                # and its positions agree.
                shown = posed.deform(rest, joints, weights)
            else:
                # No skin in the file: the posed base body subdivided, which
                # has no four-influence truncation (the fine skin's creases
                # beside the neck in the T-pose) and is as smooth as at rest.
                shown = op.apply(posed.vertices)
    return ExportMesh(rest, shown, out_faces, uv_layout(resolution), posed, joints, weights,
                      skinned, resolution)


@lru_cache(maxsize=2)
def _template_seams(resolution: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The template's UV seams split at a resolution (the same for every body)."""
    if resolution == "base":
        n, faces = load_template().n_vertices, load_template().faces
    else:
        op = fine_operator()
        n, faces = op.n_fine, op.faces
    return split_seams(n, faces, uv_layout(resolution).faces_uv)


def gltf_skin(mesh: ExportMesh, vertex_of: np.ndarray) -> GltfSkin:
    """The file's skin: bone nodes in the pose shown, bound to the rest pose."""
    posed = mesh.posed
    world = posed.world
    parents = posed.rig.parents
    local = world.copy()
    has = parents >= 0
    local[has] = rigid_inverse(world[parents[has]]) @ world[has]
    return GltfSkin(list(posed.rig.bone_names), parents, local,
                    rigid_inverse(posed.skeleton.rest), mesh.skin_joints[vertex_of],
                    mesh.skin_weights[vertex_of])


def glb_of(mesh: ExportMesh, dtype=np.float32) -> bytes:
    """The GLB bytes of a prepared body (rest positions bound to a posed skin, or positions)."""
    positions = mesh.rest if mesh.include_skin else mesh.vertices
    normals = mesh.normals(positions)
    if mesh.uv is None:
        return glb_bytes(positions.astype(dtype), normals, mesh.faces)
    vertex_of, uv_of, faces = _template_seams(mesh.resolution)
    # glTF's v runs down the image, OBJ's up.
    tex = mesh.uv.uv[uv_of] * [1.0, -1.0] + [0.0, 1.0]
    skin = gltf_skin(mesh, vertex_of) if mesh.include_skin else None
    return glb_bytes(positions[vertex_of].astype(dtype), normals[vertex_of], faces, tex, skin)


def obj_text(mesh: ExportMesh, dtype=np.float32) -> str:
    """An OBJ of the shown positions: ``v`` lines the template's vertices in order, then ``vt``."""
    digits = "%.9g" if np.dtype(dtype).itemsize <= 4 else "%.17g"
    v = mesh.vertices.astype(dtype)
    n = mesh.normals().astype(np.float32)
    lines = ["# BodyShape body: v lines are the template's vertices, in order"]
    lines += [f"v {digits} {digits} {digits}" % tuple(p) for p in v.tolist()]
    f = mesh.faces + 1
    if mesh.uv is not None:
        lines += ["vt %.7g %.7g" % tuple(t) for t in mesh.uv.uv.tolist()]
        lines += ["vn %.6g %.6g %.6g" % tuple(x) for x in n.tolist()]
        t = mesh.uv.faces_uv + 1
        lines += [f"f {a}/{ta}/{a} {b}/{tb}/{b} {c}/{tc}/{c}"
                  for (a, b, c), (ta, tb, tc) in zip(f.tolist(), t.tolist())]
    else:
        lines += ["vn %.6g %.6g %.6g" % tuple(x) for x in n.tolist()]
        lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in f.tolist()]
    return "\n".join(lines) + "\n"
