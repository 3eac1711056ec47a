"""Fine resolution: Loop subdivision as a precomputed operator, and fine exports."""

import json
import struct

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.spatial import cKDTree

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import read_mesh, write_mesh
from bodyshape_app.mesh.subdivision import (RESOLUTIONS, at_resolution, fine_operator,
                                      loop_beta, loop_subdivision)
from bodyshape_app.mesh.template import load_template


@pytest.fixture(scope="module")
def template():
    return load_template()


@pytest.fixture(scope="module")
def op(template):
    return fine_operator(template)


def match_by_coordinates(ours, theirs):
    """Index into ``theirs`` of each row of ``ours``; asserts a one-to-one match."""
    dist, idx = cKDTree(theirs).query(ours)
    assert dist.max() < 1e-9
    assert len(np.unique(idx)) == len(ours)
    return idx


def same_triangles(faces_a, faces_b):
    """Oriented triangles as sets: rotate each so its smallest index leads."""
    def canon(f):
        f = np.asarray(f)
        r = np.argmin(f, axis=1)
        rolled = np.stack([f[np.arange(len(f)), (r + k) % 3] for k in range(3)], axis=1)
        return rolled[np.lexsort(rolled.T[::-1])]
    return np.array_equal(canon(faces_a), canon(faces_b))


def check_against_trimesh(vertices, faces):
    S, fine_faces = loop_subdivision(faces, len(vertices))
    ours = S @ vertices
    theirs_v, theirs_f = trimesh.remesh.subdivide_loop(vertices, faces)
    assert ours.shape == theirs_v.shape
    # Match by coordinates (independent of either side's vertex numbering),
    # then compare the triangles through that correspondence.
    idx = match_by_coordinates(ours, theirs_v)
    np.testing.assert_allclose(ours, theirs_v[idx], atol=1e-12)
    inverse = np.empty_like(idx)
    inverse[idx] = np.arange(len(idx))
    assert same_triangles(fine_faces, inverse[theirs_f])
    return S, fine_faces


def test_operator_matches_trimesh_loop_on_the_template(template, op):
    S, fine_faces = check_against_trimesh(template.vertices, template.faces)
    # By construction too: same numbering and faces as trimesh's.
    theirs_v, theirs_f = trimesh.remesh.subdivide_loop(template.vertices, template.faces)
    np.testing.assert_allclose(op.apply(template.vertices), theirs_v, atol=1e-12)
    np.testing.assert_array_equal(op.faces, theirs_f)
    assert (op.matrix != S).nnz == 0


@pytest.mark.parametrize("subdivisions", [0, 2])
def test_operator_matches_trimesh_loop_on_an_icosphere(subdivisions):
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    check_against_trimesh(np.asarray(sphere.vertices), np.asarray(sphere.faces))


def test_rows_are_affine_combinations(op):
    # Rows summing to 1 make subdivision commute with translation: a body
    # moved on the floor subdivides to the same fine body moved.
    assert isinstance(op.matrix, sp.csr_matrix)
    np.testing.assert_allclose(np.asarray(op.matrix.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert (op.matrix.data > 0).all()


def test_fine_template_is_a_closed_consistently_oriented_surface(template, op):
    base = trimesh.Trimesh(template.vertices, template.faces, process=False)
    n_edges = len(base.edges_unique)
    assert op.matrix.shape == (13380 + n_edges, 13380)
    assert op.n_fine == 13380 + n_edges == 53514
    assert op.faces.shape == (4 * 26756, 3) and op.faces.dtype == np.int64
    fine = trimesh.Trimesh(op.apply(template.vertices), op.faces, process=False)
    assert fine.is_watertight and fine.is_winding_consistent
    assert fine.euler_number == base.euler_number == 2
    # Outward like the template: positive volume, close to the base body's.
    assert fine.volume == pytest.approx(base.volume, rel=0.02)


def test_fine_vertex_order_is_the_documented_one(template, op):
    base = trimesh.Trimesh(template.vertices, template.faces, process=False)
    edges = np.asarray(base.edges_unique)
    assert (edges[:, 0] < edges[:, 1]).all()
    np.testing.assert_array_equal(np.lexsort((edges[:, 0], edges[:, 1])),
                                  np.arange(len(edges)))
    # Fine vertex 13380 + j weighs edge j's endpoints 3/8 each (closed mesh),
    # its two opposite corners 1/8; even vertex i weighs base vertex i most.
    odd = op.matrix[13380:].tocoo()
    ends = odd.data == 0.375
    assert ends.sum() == 2 * len(edges)
    pairs = np.sort(odd.col[ends].reshape(-1, 2), axis=1)
    np.testing.assert_array_equal(odd.row[ends][::2], np.arange(len(edges)))
    np.testing.assert_array_equal(pairs, edges)
    even = op.matrix[:13380]
    np.testing.assert_array_equal(np.asarray(even.argmax(axis=1)).ravel(), np.arange(13380))
    # Each face's first child keeps the face's first corner.
    np.testing.assert_array_equal(op.faces[0::4, 0], template.faces[:, 0])


def test_boundary_rules_on_an_open_fan():
    # A hexagon fanned around its centre: boundary edges get midpoints,
    # boundary vertices 3/4 v + 1/8 of their two boundary neighbours.
    angles = np.arange(6) * np.pi / 3
    v = np.vstack([[0.0, 0.0, 0.0], np.column_stack([np.cos(angles), np.sin(angles),
                                                     np.zeros(6)])])
    faces = np.array([[0, 1 + i, 1 + (i + 1) % 6] for i in range(6)])
    S, fine_faces = check_against_trimesh(v, faces)
    dense = S.toarray()
    np.testing.assert_allclose(dense.sum(axis=1), 1.0)
    np.testing.assert_allclose(dense[1, [6, 1, 2]], [0.125, 0.75, 0.125])
    assert dense[1, 0] == 0
    fine = trimesh.Trimesh(S @ v, fine_faces, process=False)
    assert fine.is_winding_consistent and len(fine.faces) == 24


def test_non_manifold_edges_are_refused():
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(ValueError, match="more than two faces"):
        loop_subdivision(faces, 5)
    with pytest.raises(BodyShapeError, match="cannot subdivide"):
        at_resolution(np.random.default_rng(0).normal(size=(5, 3)), faces, "fine")


def test_warren_weights():
    np.testing.assert_allclose(loop_beta([3, 6], "warren"), [3 / 16, 1 / 16])
    # Loop's and Warren's agree at the regular valence 6.
    np.testing.assert_allclose(loop_beta([6]), [1 / 16])
    sphere = trimesh.creation.icosphere(subdivisions=1)
    S, _ = loop_subdivision(sphere.faces, len(sphere.vertices), beta="warren")
    np.testing.assert_allclose(np.asarray(S.sum(axis=1)).ravel(), 1.0)


def test_basis_maps_like_each_field(template, op):
    rng = np.random.default_rng(7)
    k, V = 5, template.n_vertices
    basis = rng.normal(size=(k, 3 * V))
    fine = op.apply_to_basis(basis)
    assert fine.shape == (k, 3 * op.n_fine)
    for row, fine_row in zip(basis, fine):
        np.testing.assert_allclose(fine_row.reshape(-1, 3), op.apply(row.reshape(V, 3)),
                                   atol=1e-12)
    # So a fine body is one dense product of weights with the fine basis.
    w = rng.normal(size=k)
    np.testing.assert_allclose((w @ fine).reshape(-1, 3),
                               op.apply((w @ basis).reshape(V, 3)), atol=1e-10)
    with pytest.raises(BodyShapeError, match="basis"):
        op.apply_to_basis(basis[:, :-3])


def test_operator_is_cached_per_faces(template, op):
    assert fine_operator(template) is op
    assert fine_operator() is op
    v, f = at_resolution(template.vertices, template.faces.copy(), "fine")
    assert f is op.faces and not f.flags.writeable
    np.testing.assert_allclose(v, op.apply(template.vertices))


def test_at_resolution(template):
    assert RESOLUTIONS == ("base", "fine")
    v, f = at_resolution(template.vertices, template.faces, "base")
    assert v.shape == (13380, 3) and f.shape == (26756, 3)
    with pytest.raises(BodyShapeError, match="unknown resolution"):
        at_resolution(template.vertices, template.faces, "ultra")


def glb_primitive_attributes(path):
    data = path.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + length])
    return doc["meshes"][0]["primitives"][0]["attributes"]


def glb_accessor(path, attribute: str) -> np.ndarray:
    """A float attribute of a GLB's first primitive, as stored."""
    import pygltflib

    g = pygltflib.GLTF2().load(str(path))
    acc = g.accessors[getattr(g.meshes[0].primitives[0].attributes, attribute)]
    view = g.bufferViews[acc.bufferView]
    data = g.binary_blob()[view.byteOffset:view.byteOffset + view.byteLength]
    return np.frombuffer(data, np.float32).reshape(acc.count, -1).astype(np.float64)


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["ply", "obj", "glb"])
@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_written_meshes_carry_normals_and_keep_their_order(tmp_path, template, op, fmt,
                                                           resolution):
    path = write_mesh(tmp_path / f"body.{fmt}", template.vertices, template.faces,
                      resolution=resolution)
    expect_v, expect_f = at_resolution(template.vertices, template.faces, resolution)
    back, faces = read_mesh(path)
    n = op.n_fine if resolution == "fine" else 13380
    if fmt == "glb":
        # glTF has one UV per vertex: each UV seam's far side is a copy of a
        # template vertex, stored after all of them.
        assert len(back) > n
        first = {tuple(p): i for i, p in reversed(list(enumerate(back.tolist())))}
        faces = np.array([first[tuple(p)] for p in back.tolist()])[faces]
        back = back[:n]
    assert len(back) == n
    np.testing.assert_allclose(back, expect_v, atol=1e-6)
    np.testing.assert_array_equal(faces, expect_f)
    if fmt == "ply":
        header = path.read_bytes().split(b"end_header")[0]
        assert b"property float nx" in header and b"property float nz" in header
    elif fmt == "obj":
        text = path.read_text()
        assert text.count("\nvn ") == len(back)
    else:
        assert "NORMAL" in glb_primitive_attributes(path)
    # The stored normals are unit and point out of the body (the template is
    # outward-wound): they agree with the normals of the mesh as written.
    if fmt == "glb":
        # As stored (trimesh recomputes a GLB's normals on each side of a UV seam).
        normals = glb_accessor(path, "NORMAL")[: len(expect_v)]
    else:
        # (An OBJ's UVs must not split its vertices.)
        extra = {"maintain_order": True} if fmt == "obj" else {}
        loaded = trimesh.load(path, process=False, force="mesh", **extra)
        normals = np.asarray(loaded.vertex_normals)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    recomputed = trimesh.Trimesh(expect_v, expect_f, process=False).vertex_normals
    assert np.einsum("ij,ij->i", normals, recomputed).min() > 0.999


def test_unknown_resolution_is_refused_before_writing(tmp_path, template):
    path = tmp_path / "body.ply"
    with pytest.raises(BodyShapeError, match="unknown resolution"):
        write_mesh(path, template.vertices, template.faces, resolution="4k")
    assert not path.exists() and list(tmp_path.iterdir()) == []
