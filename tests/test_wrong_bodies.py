"""Meshes in template topology that are not a standing body in metres are refused.

A body in millimetres, upside down or with one stray vertex used to measure
as nonsense (a 1,650 m stature, a negative weight) or crash the renderer's
ruler; every reader of outside bodies now says what is wrong, in one line.
"""

import os

import numpy as np
import pytest

from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import read_body, write_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.app.state import AppState


@pytest.fixture(scope="module")
def female():
    return ShapeModel.load("female")


@pytest.fixture(scope="module")
def body(female):
    return female.vertices(np.zeros(female.n_components))


def _write(tmp_path, name, vertices, faces):
    path = tmp_path / name
    write_mesh(path, vertices, faces)
    return path


@pytest.mark.parametrize("name, change, message", [
    ("mm.ply", lambda v: v * 1000, "in millimetres"),
    ("cm.obj", lambda v: v * 100, "in centimetres"),
    ("upside.ply", lambda v: v * [1, -1, 1], "upright"),
    ("stray.ply", lambda v: np.where(np.arange(len(v))[:, None] == 100, 1e6, v), "spans 1e"),
])
def test_measure_edit_render_and_the_app_refuse_it(female, body, tmp_path, capsys,
                                                   name, change, message):
    path = _write(tmp_path, name, change(body), female.faces)
    with pytest.raises(BodyShapeError, match=message):
        read_body(path)
    for argv in (["measure", str(path)],
                 ["edit", str(path), "--model", "female", "--set", "weight=70",
                  "-o", str(tmp_path / "e.ply")],
                 ["render", "--mesh", str(path), "-o", str(tmp_path / "r.png")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message.split()[0] in err and "Traceback" not in err
    assert not (tmp_path / "e.ply").exists() and not (tmp_path / "r.png").exists()
    state = AppState(female)
    before = state.weights.copy()
    with pytest.raises(BodyShapeError, match=message):
        state.load_individual(path)
    np.testing.assert_array_equal(state.weights, before)


def test_a_translated_body_still_reads(female, body, tmp_path):
    path = _write(tmp_path, "moved.ply", body + [0.3, 0.0, -2.0], female.faces)
    np.testing.assert_allclose(read_body(path), body + [0.3, 0.0, -2.0], atol=1e-6)


def test_folders_and_devices_are_named_for_what_they_are(tmp_path, capsys):
    (tmp_path / "x.ply").mkdir()
    assert main(["measure", str(tmp_path / "x.ply")]) == 2
    assert "is a folder" in capsys.readouterr().err
    if os.path.exists("/dev/null"):
        assert main(["measure", "/dev/null"]) == 2
        assert "not a regular file" in capsys.readouterr().err
    fifo = tmp_path / "pipe.ply"
    os.mkfifo(fifo)
    assert main(["measure", str(fifo)]) == 2
    assert "not a regular file" in capsys.readouterr().err


def test_a_format_that_contradicts_the_name_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "x.ply"
    assert main(["synth", "--set", "stature=1.7", "-o", str(out), "--format", "stl"]) == 2
    captured = capsys.readouterr()
    assert "the name says ply but the format asked is stl" in captured.err
    assert captured.out == "" and not out.exists()


def test_an_attribute_given_twice_is_refused(tmp_path, capsys):
    out = tmp_path / "x.ply"
    assert main(["synth", "--set", "stature=1.7", "--set", "stature=1.8", "-o", str(out)]) == 2
    assert "--set stature is given twice" in capsys.readouterr().err and not out.exists()


def test_a_model_file_must_be_named_npz_before_any_work(tmp_path, capsys):
    from model_builder.cli import main as build_main

    out = tmp_path / "x.fbx"
    # The corpus folder does not even exist: the name is refused first.
    assert build_main(["model", str(tmp_path / "no_corpus"), "-o", str(out)]) == 2
    assert "a model file's name ends in .npz" in capsys.readouterr().err
    assert not out.exists()
