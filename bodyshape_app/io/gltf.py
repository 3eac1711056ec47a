"""Write one body as a glTF 2.0 binary (GLB): mesh, normals, UVs and, optionally, a skin.

The file is built with ``pygltflib`` and meant to pass the Khronos glTF
validator with no errors and no warnings: every attribute view carries its
target, positions their bounds, normals and rotations are unit length,
weights sum to one, and the skinned mesh's node is a root without a
transform.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pygltflib as gl

from ..rig.skinning import matrix_quaternion


@dataclass
class GltfSkin:
    """A skeleton and the skin bound to it.

    Attributes
    ----------
    bone_names : list of str
        Parents before children.
    parents : (B,) int
        -1 for the root (one root).
    local : (B, 4, 4) float
        Each bone node's transform relative to its parent (the pose shown).
    inverse_bind : (B, 4, 4) float
        Inverse of each bone's rest world matrix (what the mesh is bound to).
    joints : (n, 4) int
        Bone index of each vertex's four influences.
    weights : (n, 4) float
        Their weights, rows summing to one.
    """

    bone_names: list
    parents: np.ndarray
    local: np.ndarray
    inverse_bind: np.ndarray
    joints: np.ndarray
    weights: np.ndarray


class _Buffer:
    """One binary buffer, filled view by view, 4-byte aligned."""

    def __init__(self, doc: gl.GLTF2):
        self.doc = doc
        self.parts: list[bytes] = []
        self.size = 0

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None,
            bounds: bool = False, normalized: bool = False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        view = gl.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target)
        self.doc.bufferViews.append(view)
        self.parts.append(data + b"\0" * (-len(data) % 4))
        self.size += len(data) + (-len(data) % 4)
        acc = gl.Accessor(bufferView=len(self.doc.bufferViews) - 1, componentType=component,
                          count=int(len(array)), type=kind, normalized=normalized or None)
        if bounds:
            acc.min = [float(x) for x in array.min(axis=0)]
            acc.max = [float(x) for x in array.max(axis=0)]
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.parts)


def _unit_float32(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return (v / np.where(n > 0, n, 1.0)).astype(np.float32)


def _weights_float32(w: np.ndarray) -> np.ndarray:
    """Weights as float32 whose sum is one to float32 rounding (the largest absorbs it)."""
    w = np.asarray(w, np.float64)
    w = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
    big = np.argmax(w, axis=1)
    rows = np.arange(len(w))
    rest = w.sum(axis=1, dtype=np.float32) - w[rows, big]
    w[rows, big] = np.float32(1.0) - rest
    return w


def glb_bytes(positions: np.ndarray, normals: np.ndarray, faces: np.ndarray,
              texcoords: np.ndarray | None = None, skin: GltfSkin | None = None,
              name: str = "body") -> bytes:
    """The GLB file of one triangle mesh.

    Parameters
    ----------
    positions : (n, 3) float
        Vertex positions (the bind pose when ``skin`` is given), metres.
    normals : (n, 3) float
    faces : (F, 3) int
    texcoords : (n, 2) float, optional
        glTF convention (v = 0 at the top of the image).
    skin : GltfSkin, optional

    Returns
    -------
    bytes
    """
    doc = gl.GLTF2(asset=gl.Asset(version="2.0", generator="BodyShape"))
    buf = _Buffer(doc)
    attrs = gl.Attributes(
        POSITION=buf.add(np.asarray(positions, np.float32), gl.VEC3, gl.FLOAT,
                         gl.ARRAY_BUFFER, bounds=True),
        NORMAL=buf.add(_unit_float32(normals), gl.VEC3, gl.FLOAT, gl.ARRAY_BUFFER))
    if texcoords is not None:
        attrs.TEXCOORD_0 = buf.add(np.asarray(texcoords, np.float32), gl.VEC2, gl.FLOAT,
                                   gl.ARRAY_BUFFER)
    nodes = [gl.Node(name=name, mesh=0)]
    if skin is not None:
        big = len(skin.bone_names) > 255
        attrs.JOINTS_0 = buf.add(np.asarray(skin.joints, np.uint16 if big else np.uint8),
                                 gl.VEC4, gl.UNSIGNED_SHORT if big else gl.UNSIGNED_BYTE,
                                 gl.ARRAY_BUFFER)
        attrs.WEIGHTS_0 = buf.add(_weights_float32(skin.weights), gl.VEC4, gl.FLOAT,
                                  gl.ARRAY_BUFFER)
    indices = buf.add(np.asarray(faces, np.uint32).reshape(-1), gl.SCALAR, gl.UNSIGNED_INT,
                      gl.ELEMENT_ARRAY_BUFFER)
    # A default material: viewers then shade the body alike (a primitive
    # without one is drawn in each viewer's own default).
    doc.materials.append(gl.Material(
        name="skin", pbrMetallicRoughness=gl.PbrMetallicRoughness(
            baseColorFactor=[0.80, 0.62, 0.50, 1.0], metallicFactor=0.0, roughnessFactor=0.7)))
    doc.meshes.append(gl.Mesh(name=name, primitives=[
        gl.Primitive(attributes=attrs, indices=indices, material=0, mode=gl.TRIANGLES)]))
    roots = [0]
    if skin is not None:
        first = len(nodes)
        local = np.asarray(skin.local, np.float64)
        quats = matrix_quaternion(local[:, :3, :3])
        for b, bone in enumerate(skin.bone_names):
            nodes.append(gl.Node(
                name=str(bone), translation=[float(x) for x in local[b, :3, 3]],
                rotation=[float(x) for x in quats[b]],
                children=[first + int(c) for c in np.flatnonzero(skin.parents == b)] or None))
        root = int(np.flatnonzero(np.asarray(skin.parents) < 0)[0])
        roots.append(first + root)
        # glTF matrices are column-major.
        ibm = np.asarray(skin.inverse_bind, np.float32).transpose(0, 2, 1).reshape(-1, 16)
        ibm_acc = buf.add(ibm, gl.MAT4, gl.FLOAT, None)
        doc.skins.append(gl.Skin(name="skeleton", inverseBindMatrices=ibm_acc,
                                 skeleton=first + root,
                                 joints=list(range(first, first + len(skin.bone_names)))))
        nodes[0].skin = 0
    doc.nodes = nodes
    doc.scenes = [gl.Scene(name=name, nodes=roots)]
    doc.scene = 0
    blob = buf.blob()
    doc.buffers = [gl.Buffer(byteLength=len(blob))]
    doc.set_binary_blob(blob)
    return b"".join(doc.save_to_bytes())
