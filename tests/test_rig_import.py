"""The rig import (on a small synthetic mpfb2 tree): bones, skin weights, regressors, UVs."""

import json

import numpy as np
import pytest

from bodyshape_app.core.errors import BodyShapeError
from model_builder.makehuman import import_makehuman
from model_builder.makehuman.rig_import import import_rigs, read_rig, skin_weights
from test_makehuman import N, _target, make_tree


def make_rig_tree(root):
    """The makehuman test tree, with UVs, a three-bone rig, its weights and a T-pose."""
    root, verts = make_tree(root)
    d = root / "anny" / "data" / "mpfb2"
    # The joint cube (helpers N+4..N+11) sits by body vertices 0..7 and the
    # height target moves it as it moves them.
    verts[N + 4:N + 12] = verts[0:8] + 0.001
    obj = ["# synthetic", *(f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts)]
    obj += [f"vt {u:.3f} {v:.3f}" for u, v in np.random.default_rng(1).uniform(size=(N + 7, 2))]
    obj += ["g body"]
    obj += [f"f {4*k+1}/{4*k+1} {4*k+2}/{4*k+2} {4*k+3}/{4*k+3} {4*k+4}/{4*k+4}"
            for k in range(N // 4)]
    obj += ["g helper-tights", f"f {N+1} {N+2} {N+3} {N+4}"]
    (d / "3dobjs" / "base.obj").write_text("\n".join(obj) + "\n")
    t = d / "targets" / "macrodetails" / "height"
    rows = [(i, 0, -0.3, 0) for i in range(200)] + [(N + 4 + k, 0, -0.3, 0) for k in range(8)]
    (t / "male-young-maxmuscle-maxweight-minheight.target.gz").write_bytes(_target(rows))
    end = {"strategy": "MEAN", "vertex_indices": [10, 11]}
    rig = {"bones": {
        "hand": {"parent": "arm", "roll": 0.0, "head": end,
                 "tail": {"strategy": "VERTEX", "vertex_index": 12}},
        "root": {"parent": "", "roll": 0.1, "head": {"strategy": "CUBE", "cube_name": "joint-head"},
                 "tail": {"strategy": "VERTEX", "vertex_index": 3}},
        "arm": {"parent": "root", "roll": 0.0, "head": {"strategy": "VERTEX", "vertex_index": 3},
                "tail": end},
    }}
    (d / "rigs" / "standard").mkdir(parents=True)
    (d / "rigs" / "standard" / "rig.mixamo.json").write_text(json.dumps(rig))
    weights = {"weights": {"root": [[i, 1.0] for i in range(N)] + [[N + 1, 1.0]],
                           "arm": [[0, 1.0], [1, 3.0]], "hand": [[1, 1.0]]}}
    (d / "rigs" / "standard" / "weights.mixamo.json").write_text(json.dumps(weights))
    return root


def test_rig_import_keeps_bones_weights_and_fits_regressors(tmp_path):
    root = make_rig_tree(tmp_path / "src")
    import_makehuman(root, tmp_path / "mh")
    rep = import_rigs(root, tmp_path / "mh" / "hm08_body.npz", tmp_path / "rigs",
                      n_train=40, n_test=10)
    assert rep.rigs == {"mixamo": 3}
    assert sorted(p.name for p in (tmp_path / "rigs").iterdir()) == [
        "LICENSE.md", "PROVENANCE.md", "mixamo.npz", "poses", "uv.npz"]
    with np.load(tmp_path / "rigs" / "mixamo.npz") as z:
        assert list(z["bone_names"]) == ["root", "arm", "hand"]       # parents first
        assert list(z["parents"]) == [-1, 0, 1]
        offsets, cols, w = z["regressor_offsets"], z["regressor_vertices"], z["regressor_weights"]
        sums = np.add.reduceat(w, offsets[:-1])
        np.testing.assert_allclose(sums, 1.0, atol=1e-9)
        assert cols.max() < N                    # body vertices only
        ends = {tuple(sorted(cols[a:b])): w[a:b] for a, b in zip(offsets[:-1], offsets[1:])}
        assert ends[(10, 11)] == pytest.approx([0.5, 0.5])     # MakeHuman's own rule kept
        joints, weights = z["skin_joints"], z["skin_weights"]
        assert joints.shape == (N, 4)
        # Vertex 1: arm 3, hand 1, root 1 -> 0.6, 0.2, 0.2, largest first.
        np.testing.assert_allclose(weights[1, :3], [0.6, 0.2, 0.2], atol=1e-6)
        assert joints[1, 0] == 1
        np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    # The cube moves exactly as its neighbours: the regressor finds it.
    assert rep.errors_mm["mixamo"][1] < 0.5
    with np.load(tmp_path / "rigs" / "uv.npz") as z:
        assert z["quads_uv"].shape == (N // 4, 4) and z["uv"].dtype == np.float32


def test_rig_errors_are_one_line(tmp_path):
    cubes = {"joint-head": np.arange(4)}
    with pytest.raises(BodyShapeError, match="one root"):
        read_rig("x", {"a": {"parent": "", "head": {}, "tail": {}},
                       "b": {"parent": "", "head": {}, "tail": {}}}, cubes)
    with pytest.raises(BodyShapeError, match="unknown joint cube"):
        read_rig("x", {"a": {"parent": "", "head": {"strategy": "CUBE", "cube_name": "joint-x"},
                             "tail": {"strategy": "VERTEX", "vertex_index": 1}}}, cubes)
    with pytest.raises(BodyShapeError, match="no skin weight"):
        skin_weights({"weights": {"a": [[0, 1.0]]}}, ["a"], n_vertices=3)
