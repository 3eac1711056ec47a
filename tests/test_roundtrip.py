"""Every mesh BodyShape writes comes back in: any format, any resolution."""

import json

import numpy as np
import pytest
import trimesh

from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.measurement.fine import fine_measurer
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.io.meshes import FORMATS, read_body, read_mesh, write_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.mesh.subdivision import RESOLUTIONS, fine_operator
from bodyshape_app.app.state import AppState
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.mesh.template import load_template


@pytest.fixture(scope="module")
def female():
    return ShapeModel.load("female")


@pytest.fixture(scope="module")
def body(female):
    """The README's body: what `synth --set stature=165 --units cm --exact` makes."""
    return synthesize(female, {"stature": 1.65}, exact=True).vertices


def test_fine_to_base_is_exact_in_float64():
    """Subdivision is linear and injective: the base is recovered to rounding."""
    t = load_template()
    op = fine_operator(t)
    rng = np.random.default_rng(3)
    base = t.vertices + rng.normal(scale=0.01, size=t.vertices.shape)
    back, residual = op.invert(op.apply(base))
    assert np.abs(back - base).max() < 1e-9
    assert residual < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("resolution", RESOLUTIONS)
@pytest.mark.parametrize("fmt", FORMATS)
def test_synth_export_measures_edits_and_opens_again(tmp_path, capsys, female, body, fmt,
                                                     resolution):
    path = tmp_path / f"body.{fmt}"
    assert main(["synth", "--model", "female", "--set", "stature=165", "--units", "cm",
                 "--exact", "--resolution", resolution, "-o", str(path)]) == 0
    # A fine body is exact on its fine mesh (issue 21): it is the body whose
    # subdivision measures the request, and measure reads that mesh.
    if resolution == "fine":
        body = synthesize(female, {"stature": 1.65}, exact=True, resolution="fine").vertices
    # Comes back as the base body, to the file's float32 rounding.
    back = read_body(path)
    assert back.shape == body.shape
    assert np.abs(back - body).max() < 1e-6

    capsys.readouterr()
    assert main(["measure", "--json", str(path)]) == 0
    measured = json.loads(capsys.readouterr().out)
    expected = measure(body) if resolution == "base" else fine_measurer()(body)
    for name in ("stature", "weight", "waist_circumference", "hip_breadth"):
        assert measured[name] == pytest.approx(expected[name], abs=1e-5)

    edited = tmp_path / "edited.ply"
    assert main(["edit", str(path), "--model", "female", "--set", "weight=70",
                 "-o", str(edited)]) == 0
    assert measure(read_body(edited))["weight"] == pytest.approx(70, abs=3)

    state = AppState(female)
    state.load_individual(path)
    np.testing.assert_allclose(state.vertices(), body, atol=1e-6)


def test_read_body_of_a_fine_stl_is_the_base(tmp_path, body, female):
    """The issue's case: an STL (unmerged corners) of the fine mesh."""
    path = write_mesh(tmp_path / "b.stl", body, female.faces, resolution="fine")
    v, f = read_mesh(path)
    assert len(v) == 3 * len(f) == 12 * len(female.faces)   # as stored: soup
    np.testing.assert_allclose(read_body(path), body, atol=1e-6)


def test_meshes_of_other_topologies_are_one_clear_error(tmp_path, capsys, female):
    box = tmp_path / "box.stl"
    trimesh.creation.box().export(box)
    with pytest.raises(BodyShapeError, match="13380"):
        read_body(box)
    # An STL with the template's face count whose corners do not agree is not a body.
    t = load_template()
    soup = np.random.default_rng(0).normal(size=(3 * len(t.faces), 3))
    faces = np.arange(len(soup)).reshape(-1, 3)
    junk = tmp_path / "junk.stl"
    trimesh.Trimesh(soup, faces, process=False).export(junk)
    assert main(["measure", str(junk)]) == 2
    err = capsys.readouterr().err
    assert "80268 vertices" in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_glb_buffer_views_carry_their_targets(tmp_path, body, female):
    """What the Khronos validator's BUFFER_VIEW_TARGET_MISSING hint asks for."""
    import struct

    path = write_mesh(tmp_path / "b.glb", body, female.faces)
    data = path.read_bytes()
    (length,) = struct.unpack_from("<I", data, 12)
    assert struct.unpack_from("<I", data, 8)[0] == len(data)
    doc = json.loads(data[20:20 + length])
    prim = doc["meshes"][0]["primitives"][0]
    views = doc["bufferViews"]
    target = {a: views[doc["accessors"][a]["bufferView"]].get("target")
              for a in [prim["indices"], *prim["attributes"].values()]}
    assert target.pop(prim["indices"]) == 34963        # ELEMENT_ARRAY_BUFFER
    assert set(target.values()) == {34962}              # ARRAY_BUFFER
    # Still a GLB trimesh reads, in our vertex order.
    np.testing.assert_allclose(read_body(path), body, atol=1e-6)
