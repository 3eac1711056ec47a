"""The MakeHuman import (on a small synthetic mpfb2 tree) and modifier blending."""

import gzip
import json
import zipfile

import numpy as np
import pytest

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.mesh.template import quads_to_triangles
from model_builder import makehuman as mh
from model_builder.makehuman import MakeHumanBody, import_makehuman, token_weight

N = mh.N_BODY_VERTICES
N_HELPERS = 20


def _target(rows):
    text = "# test target\n" + "".join(f"{i} {dx} {dy} {dz}\n" for i, dx, dy, dz in rows)
    return gzip.compress(text.encode())


def make_tree(root):
    """A minimal mpfb2 tree with the layout of the anny wheel's data."""
    d = root / "anny" / "data" / "mpfb2"
    (d / "3dobjs").mkdir(parents=True)
    (d / "mesh_metadata").mkdir()
    (d / "targets" / "macrodetails" / "height").mkdir(parents=True)
    (d / "targets" / "torso").mkdir(parents=True)
    (d / "targets" / "ears").mkdir(parents=True)
    rng = np.random.default_rng(0)
    verts = rng.uniform(-1, 1, size=(N + N_HELPERS, 3)) * [2, 8, 1] + [0, 0.5, 0]
    lines = ["# synthetic", *(f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in verts), "g body"]
    lines += [f"f {4*k+1} {4*k+2} {4*k+3} {4*k+4}" for k in range(N // 4)]
    lines += ["g helper-tights", f"f {N+1} {N+2} {N+3} {N+4}"]
    (d / "3dobjs" / "base.obj").write_text("\n".join(lines) + "\n")
    groups = {"joint-head": [[N + 4, N + 11]], "body": [[0, N - 1]]}
    (d / "mesh_metadata" / "basemesh_vertex_groups.json").write_text(json.dumps(groups))
    (d / "mesh_metadata" / "hm08.mirror").write_text("0 1 r\n1 0 l\n")
    (d / "LICENSE.md").write_text("CC0 1.0 Universal (test)\n")
    t = d / "targets"
    # Two identical macro targets (to be de-duplicated), one touching a
    # helper vertex (to be dropped from the target).
    same = [(0, 0.1, 0, 0), (5, 0, 0.2, 0)]
    (t / "macrodetails" / "universal-male-young-maxmuscle-averageweight.target.gz").write_bytes(
        _target(same + [(N + 3, 1, 1, 1)]))
    (t / "macrodetails" / "universal-female-young-maxmuscle-averageweight.target.gz").write_bytes(
        _target(same))
    (t / "macrodetails" / "universal-male-child-maxmuscle-averageweight.target.gz").write_bytes(
        _target(same))  # children are not imported
    (t / "macrodetails" / "universal-male-young-averagemuscle-averageweight.target.gz").write_bytes(
        gzip.compress(b""))  # the neutral target is empty
    full = [(i, 0, -0.3, 0) for i in range(0, 200)]
    (t / "macrodetails" / "height" / "male-young-maxmuscle-maxweight-minheight.target.gz"
     ).write_bytes(_target(full))
    (t / "macrodetails" / "height" / "male-old-maxmuscle-maxweight-minheight.target.gz"
     ).write_bytes(_target([(3, 0, 0.001, 0)]))  # broken: barely moves
    (t / "torso" / "torso-scale-horiz-decr.target.gz").write_bytes(_target([(7, -0.05, 0, 0)]))
    (t / "torso" / "torso-scale-horiz-incr.target.gz").write_bytes(_target([(7, 0.05, 0, 0)]))
    (t / "ears" / "ears-lobe-decr.target.gz").write_bytes(_target([(9, 1, 0, 0)]))
    return root, verts


@pytest.fixture()
def tree(tmp_path):
    return make_tree(tmp_path / "src")


def test_import_from_folder(tree, tmp_path):
    root, verts = tree
    out = tmp_path / "out"
    rep = import_makehuman(root, out)
    assert sorted(p.name for p in out.iterdir()) == ["LICENSE.md", "PROVENANCE.md", "hm08_body.npz"]
    assert "CC0" in (out / "LICENSE.md").read_text()
    prov = (out / "PROVENANCE.md").read_text()
    assert "import-makehuman" in prov and rep.source_sha256 in prov
    with np.load(out / "hm08_body.npz", allow_pickle=False) as z:
        v = z["vertices"]
        names = list(z["target_names"])
        assert v.shape == (N, 3)
        # Decimetres to metres, floor at y = 0.
        body = verts[:N]
        # (the file holds 4 decimals of a decimetre)
        np.testing.assert_allclose(v, (body - [0, body[:, 1].min(), 0]) * 0.1, atol=1e-5)
        assert z["quads"].shape == (N // 4, 4)
        assert z["data_delta"].dtype == np.int16
        assert int(z["data_index"].max()) < N  # helper vertex dropped
        assert "joint_names" in z and list(z["joint_names"]) == ["head"]
    assert "universal-male-child-maxmuscle-averageweight" not in names
    assert "universal-male-young-averagemuscle-averageweight" not in names  # empty
    assert "ears-lobe-decr" not in names  # not a body-shape folder
    assert rep.n_duplicates >= 1  # the male and female copies share one array
    assert rep.broken == ["male-old-maxmuscle-maxweight-minheight"]


def test_import_from_wheel_matches_folder(tree, tmp_path):
    root, _ = tree
    wheel = tmp_path / "anny-0.6.2-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as zf:
        for p in root.rglob("*"):
            if p.is_file():
                zf.write(p, p.relative_to(root).as_posix())
    import_makehuman(wheel, tmp_path / "a")
    import_makehuman(root, tmp_path / "b")
    za, zb = np.load(tmp_path / "a" / "hm08_body.npz"), np.load(tmp_path / "b" / "hm08_body.npz")
    for key in ("vertices", "quads", "data_index", "data_delta", "target_names"):
        np.testing.assert_array_equal(za[key], zb[key])


def test_blending_of_imported_targets(tree, tmp_path):
    root, verts = tree
    import_makehuman(root, tmp_path / "out")
    body = MakeHumanBody(tmp_path / "out" / "hm08_body.npz")
    base = body.vertices(floor=False)
    # Local modifier: +0.5 takes half the incr target.
    v = body.vertices(local={"torso-scale-horiz-decr|incr": 0.5}, floor=False)
    np.testing.assert_allclose(v[7] - base[7], [0.5 * 0.005, 0, 0], atol=1e-6)
    v = body.vertices(local={"torso-scale-horiz-decr|incr": -1.0}, floor=False)
    np.testing.assert_allclose(v[7] - base[7], [-0.005, 0, 0], atol=1e-6)
    # Macro: male (gender 1) at maxmuscle moves vertex 0 by the full target.
    v = body.vertices({"gender": 1.0, "muscle": 1.0}, floor=False)
    assert v[0, 0] - base[0, 0] == pytest.approx(0.01, abs=1e-6)
    # The broken old-age target was replaced: an old short heavy body is as
    # short as a young one.
    young = body.vertices({"gender": 1, "muscle": 1, "weight": 1, "height": 0, "age": 0.5},
                          floor=False)
    old = body.vertices({"gender": 1, "muscle": 1, "weight": 1, "height": 0, "age": 1.0},
                        floor=False)
    np.testing.assert_allclose(old[:200, 1], young[:200, 1], atol=1e-6)
    with pytest.raises(BodyShapeError, match="unknown local modifier"):
        body.vertices(local={"no-such-thing": 1})


@pytest.mark.parametrize("make_bad", ["empty_dir", "no_obj_zip", "not_zip", "missing"])
def test_bad_source_is_one_clear_error_and_writes_nothing(tmp_path, make_bad):
    if make_bad == "empty_dir":
        src = tmp_path / "empty"
        src.mkdir()
    elif make_bad == "no_obj_zip":
        src = tmp_path / "x.whl"
        with zipfile.ZipFile(src, "w") as zf:
            zf.writestr("anny/__init__.py", "")
    elif make_bad == "not_zip":
        src = tmp_path / "x.whl"
        src.write_text("hello")
    else:
        src = tmp_path / "nope.whl"
    out = tmp_path / "out"
    out.mkdir()
    (out / "hm08_body.npz").write_bytes(b"previous")
    with pytest.raises(BodyShapeError) as err:
        import_makehuman(src, out)
    assert str(src) in str(err.value)
    assert (out / "hm08_body.npz").read_bytes() == b"previous"
    assert sorted(p.name for p in out.iterdir()) == ["hm08_body.npz"]


def test_token_weights_follow_makehuman():
    # Each variable's token weights are a partition of unity, linear between
    # breakpoints: weight 0.75 is half averageweight, half maxweight.
    for x in np.linspace(0, 1, 11):
        vals = dict(mh.MACRO_DEFAULTS, weight=x, gender=x, muscle=x)
        w = [token_weight(t, vals)[0] for t in ("minweight", "averageweight", "maxweight")]
        assert sum(w) == pytest.approx(1.0)
        assert token_weight("male", vals)[0] == pytest.approx(x)
        assert token_weight("female", vals)[0] == pytest.approx(1 - x)
    vals = dict(mh.MACRO_DEFAULTS, weight=0.75)
    assert token_weight("averageweight", vals)[0] == pytest.approx(0.5)
    assert token_weight("maxweight", vals)[0] == pytest.approx(0.5)
    assert token_weight("minweight", vals)[0] == 0.0
    # A target's weight is the product of its tokens' weights.
    vals = dict(mh.MACRO_DEFAULTS, gender=0.8, weight=0.75, muscle=0.5)
    assert mh.macro_weight(("male", "young", "averagemuscle", "maxweight"), vals) == \
        pytest.approx(0.8 * 1.0 * 1.0 * 0.5)
    # Races are normalised to sum to one.
    vals = dict(mh.MACRO_DEFAULTS, african=2.0, asian=1.0, caucasian=1.0)
    assert token_weight("african", vals)[0] == pytest.approx(0.5)


# --- The shipped asset ------------------------------------------------------

@pytest.fixture(scope="module")
def shipped():
    return MakeHumanBody()


def test_shipped_body_is_a_closed_standing_body(shipped):
    import trimesh

    assert shipped.n_vertices == 13380
    v = shipped.vertices()
    mesh = trimesh.Trimesh(v, quads_to_triangles(shipped.quads), process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert abs(v[:, 1].min()) < 1e-12  # feet on the floor
    assert 1.5 < v[:, 1].max() < 1.8  # +Y up, an adult's height
    # +Z is the front: the nose is in front of the heels.
    top = v[:, 1] > v[:, 1].max() - 0.25
    assert v[top, 2].max() > v[v[:, 1] < 0.03, 2].min() + 0.15
    # Symmetric: MakeHuman's mirror table maps the body onto itself.
    np.testing.assert_allclose(v[shipped.mirror] * [-1, 1, 1], v, atol=1e-9)


def test_shipped_macro_jacobian_matches_finite_differences(shipped):
    macro = {"gender": 0.3, "weight": 0.7, "muscle": 0.6, "height": 0.4, "proportions": 0.6}
    local = {"torso-scale-horiz-decr|incr": 0.3, "measure-waist-circ-decr|incr": -0.4}
    names = ["weight", "muscle", "height", "proportions"]
    mods = list(local)
    jac = shipped.jacobian(macro, local, names, mods)
    h = 1e-4
    for k, name in enumerate(names):
        up = shipped.vertices(dict(macro, **{name: macro[name] + h}), local, floor=False)
        dn = shipped.vertices(dict(macro, **{name: macro[name] - h}), local, floor=False)
        np.testing.assert_allclose(jac[:, k], ((up - dn) / (2 * h)).ravel(), atol=2e-3)
    for k, mod in enumerate(mods):
        up = shipped.vertices(macro, dict(local, **{mod: local[mod] + h}), floor=False)
        dn = shipped.vertices(macro, dict(local, **{mod: local[mod] - h}), floor=False)
        np.testing.assert_allclose(jac[:, len(names) + k], ((up - dn) / (2 * h)).ravel(),
                                   atol=2e-3)


def test_shipped_height_targets_span_more_than_people(shipped):
    short = shipped.vertices({"gender": 1.0, "height": 0.0})[:, 1].max()
    tall = shipped.vertices({"gender": 1.0, "height": 1.0})[:, 1].max()
    assert short < 1.45 and tall > 2.3  # ANSUR II men: 1.55-1.98 m


def test_shipped_assets_are_small():
    from bodyshape_app.core.assets_path import assets_dir

    root = assets_dir()
    makehuman = sum(p.stat().st_size for p in (root / "makehuman").rglob("*") if p.is_file())
    assert makehuman < 15e6
    for model in (root / "models").glob("*.npz"):
        assert model.stat().st_size < 10e6, model.name  # a few MB each
