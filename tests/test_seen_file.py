"""A fitted individual carries what its scan saw (issue 23, item 3).

``bodyshape-build fit`` writes ``OUT.seen.json`` beside the mesh; ``bodyshape
measure`` and the window flag the measurements resting on surface the scan
did not see.  A stale, damaged or planted seen file is one warning and no
flags: never applied to another body, never a crash, the measurement still
printed.
"""

import json
import os

import numpy as np
import pytest

from bodyshape_app.app.state import AppState
from bodyshape_app.cli import main as bs_main
from bodyshape_app.io.meshes import write_mesh
from bodyshape_app.io.seen_file import SEEN_LIMIT, read_seen, seen_document, seen_path
from bodyshape_app.model.shape_model import ShapeModel
from hostile import run_main


@pytest.fixture(scope="module")
def model():
    return ShapeModel.load("all")


def _fitted(tmp_path, model, name="me.ply"):
    """A body file and its seen file: the crown and the soles unseen."""
    v = model.vertices(np.zeros(model.n_components))
    path = tmp_path / name
    write_mesh(path, v, model.faces)
    seen = np.ones(len(v), bool)
    seen[(v[:, 1] > v[:, 1].max() - 0.03) | (v[:, 1] < 0.02)] = False
    seen_path(path).write_text(json.dumps(seen_document(seen, path, scan="scan.ply")))
    return path, seen


def _flagged(stdout: str) -> set[str]:
    return {ln.split()[0] for ln in stdout.splitlines()
            if ln.startswith("  ") and "°" in ln}


def test_the_seen_file_round_trips_and_measure_flags_what_the_scan_missed(tmp_path, model):
    path, seen = _fitted(tmp_path, model)
    back, note = read_seen(path, model.template.n_vertices)
    assert note is None
    np.testing.assert_array_equal(back, seen)
    proc = run_main(bs_main, "measure", str(path))
    assert proc.returncode == 0 and not proc.stderr, proc.stderr
    flagged = _flagged(proc.stdout)
    assert {"stature", "foot_breadth_horizontal"} <= flagged
    assert not {"waist_circumference", "acromial_height"} & flagged
    assert f"({seen_path(path).name})" in proc.stdout
    # JSON stays the values alone; the flags go to stderr.
    proc = run_main(bs_main, "measure", "--json", str(path))
    assert proc.returncode == 0
    assert set(json.loads(proc.stdout)) >= {"stature", "weight"}
    assert "stature" in proc.stderr and "did not see" in proc.stderr


def test_a_body_without_a_seen_file_is_measured_as_ever(tmp_path, model):
    path = tmp_path / "plain.ply"
    write_mesh(path, model.vertices(np.zeros(model.n_components)), model.faces)
    assert read_seen(path, model.template.n_vertices) == (None, None)
    proc = run_main(bs_main, "measure", str(path))
    assert proc.returncode == 0 and not proc.stderr and not _flagged(proc.stdout)


def test_a_seen_file_of_a_mesh_since_changed_is_never_applied(tmp_path, model):
    path, _ = _fitted(tmp_path, model)
    # Another body written over the fitted one (an edit saved in place).
    write_mesh(path, model.vertices(np.full(model.n_components, 0.5)), model.faces)
    seen, note = read_seen(path, model.template.n_vertices)
    assert seen is None and "changed since the fit" in note
    proc = run_main(bs_main, "measure", str(path))
    assert proc.returncode == 0 and not _flagged(proc.stdout)
    assert proc.stderr.count("warning") == 1 and "changed since the fit" in proc.stderr


def _damage(doc: dict, how: str, path) -> None:
    sp = seen_path(path)
    if how == "not json":
        sp.write_text("{ not json")
    elif how == "a list":
        sp.write_text("[1, 2]")
    elif how == "other format":
        sp.write_text(json.dumps({**doc, "format": "something else"}))
    elif how == "other version":
        sp.write_text(json.dumps({**doc, "version": 99}))
    elif how == "other vertex count":
        sp.write_text(json.dumps({**doc, "n_vertices": 12}))
    elif how == "count not an int":
        sp.write_text(json.dumps({**doc, "n_vertices": 13380.0}))
    elif how == "bad base64":
        sp.write_text(json.dumps({**doc, "seen": "@@@" + doc["seen"][3:]}))
    elif how == "too few bits":
        sp.write_text(json.dumps({**doc, "seen": doc["seen"][:-8]}))
    elif how == "huge":
        sp.write_text(json.dumps({**doc, "pad": "x" * (SEEN_LIMIT + 1)}))
    elif how == "a folder":
        sp.mkdir()
    elif how == "a link to a device":
        os.symlink("/dev/zero", sp)
    elif how == "a dangling link":
        os.symlink(path.parent / "nowhere", sp)


@pytest.mark.parametrize("how", ["not json", "a list", "other format", "other version",
                                 "other vertex count", "count not an int", "bad base64",
                                 "too few bits", "huge", "a folder", "a link to a device",
                                 "a dangling link"])
def test_a_damaged_or_planted_seen_file_is_one_warning_and_no_flags(tmp_path, model, how):
    path, seen = _fitted(tmp_path, model)
    doc = json.loads(seen_path(path).read_text())
    seen_path(path).unlink()
    _damage(doc, how, path)
    got, note = read_seen(path, model.template.n_vertices)
    assert got is None and note and "\n" not in note
    proc = run_main(bs_main, "measure", str(path))
    assert proc.returncode == 0, proc.stderr
    assert not _flagged(proc.stdout) and "stature" in proc.stdout
    assert proc.stderr.count("\n") == 1 and "warning" in proc.stderr, proc.stderr


def test_the_window_state_carries_the_flags_and_undo_takes_them_back(tmp_path, model):
    path, _ = _fitted(tmp_path, model)
    st = AppState(model)
    heard = []
    st.events.unseen.connect(heard.append)
    assert st.load_individual(path) is None
    assert st.source == "me.ply" and "stature" in st.unseen
    assert heard and "stature" in heard[-1]
    assert "waist_circumference" not in st.unseen
    st.undo()
    assert st.source == "average" and not st.unseen
    st.redo()
    assert st.source == "me.ply" and "stature" in st.unseen
    st.reset()
    assert not st.unseen
    # A stale seen file: the body opens, unflagged, with the note to show.
    write_mesh(path, model.vertices(np.full(model.n_components, 0.3)), model.faces)
    note = st.load_individual(path)
    assert "changed since the fit" in note and not st.unseen
