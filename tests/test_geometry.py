"""The shared topology and normals agree with trimesh's own."""

import numpy as np
import trimesh

from bodyshape_app.mesh.geometry import unique_edges, vertex_face_incidence, vertex_normals
from bodyshape_app.mesh.template import load_template


def _body():
    t = load_template()
    return t, t.vertices, t.faces


def test_unique_edges_are_trimeshs_and_index_every_face():
    _, v, f = _body()
    edges, face_edges = unique_edges(f)
    mesh = trimesh.Trimesh(v, f, process=False)
    theirs = np.sort(np.asarray(mesh.edges_unique), axis=1)
    assert len(edges) == len(theirs)
    assert np.array_equal(edges, theirs[np.lexsort((theirs[:, 1], theirs[:, 0]))])
    assert (edges[:, 0] < edges[:, 1]).all()
    for k, (i, j) in enumerate([(0, 1), (1, 2), (2, 0)]):
        assert np.array_equal(edges[face_edges[:, k]], np.sort(f[:, [i, j]], axis=1))


def test_vertex_normals_are_trimeshs_area_weighted_normals():
    _, v, f = _body()
    rng = np.random.default_rng(0)
    v = v + rng.normal(0, 0.002, v.shape)  # away from any symmetric special case
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    theirs = trimesh.geometry.mean_vertex_normals(len(v), f, cross)
    ours = vertex_normals(v, f)
    assert np.allclose(ours, theirs, atol=1e-9)
    assert np.allclose(np.linalg.norm(ours, axis=1), 1.0)
    # The float32 path the renderer takes, with a precomputed incidence
    # (float32 coordinates of small noisy triangles: ~2e-4 at worst).
    inc = vertex_face_incidence(f, len(v))
    assert np.allclose(vertex_normals(v, f, inc, dtype=np.float32), theirs, atol=1e-3)


def test_a_vertex_on_no_face_gets_a_zero_normal():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]], float)
    n = vertex_normals(v, np.array([[0, 1, 2]]))
    assert np.allclose(n[:3], [0, 0, 1]) and np.allclose(n[3], 0)


def test_the_template_caches_its_topology():
    t, v, f = _body()
    assert t.edges is t.edges and t.incidence is t.incidence
    assert np.array_equal(t.edges, unique_edges(f)[0])
    assert np.allclose(t.vertex_normals(v), vertex_normals(v, f))
