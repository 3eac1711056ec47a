"""Survey scans' landmark files (CAESAR-style ``.lnd``) as markers (issue 23, item 1).

No CAESAR file may be shipped or tested on (its licence forbids it): the
files here are written in the format's layout from a simulated scan's
markers, with the survey's names for the landmarks, some the template has
no counterpart for, and one the measurers did not find.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.fitting.caesar_lnd import CAESAR_TO_TEMPLATE, normalize, read_lnd
from bodyshape_app.fitting.scan import read_markers
from bodyshape_app.io.meshes import write_mesh
from bodyshape_app.mesh.template import load_template
from hostile import assert_clean_exit, run_main
from model_builder.cli import main as build_main
from model_builder.fitting.simulate import simulate_scan_files

#: Survey landmarks the template has no counterpart for.
OTHERS = {"Sellion": (10.0, 1600.0, 90.0), "Rt. Gonion": (-60.0, 1500.0, 40.0),
          "Lt. ASIS": (110.0, 950.0, 100.0), "Rt. Femoral Medial Epicn": (-40.0, 480.0, 0.0)}
OURS_TO_CAESAR = {v: k for k, v in CAESAR_TO_TEMPLATE.items()}


def write_lnd(path, markers: dict, drop=(), others=OTHERS, header=True, spell=lambda n: n):
    """An .lnd file of ``markers`` (template names -> xyz) by the survey's names."""
    lines = ["Ver = 1.0", "Subject = 00001", "Units = mm", "AUX ="] if header else []
    for i, (ours, xyz) in enumerate(sorted(markers.items()), 1):
        name = spell(OURS_TO_CAESAR[ours])
        at = (0.0, 0.0, 0.0) if ours in drop else xyz
        lines.append(f"{i:4d}   0   0  {at[0]:10.3f} {at[1]:10.3f} {at[2]:10.3f}  {name}")
    for j, (name, xyz) in enumerate(others.items(), len(markers) + 1):
        lines.append(f"{j:4d}   0   1  {xyz[0]:10.3f} {xyz[1]:10.3f} {xyz[2]:10.3f}  {name}")
    if header:
        lines.append("END =")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_every_mapped_landmark_is_one_of_the_templates():
    assert set(CAESAR_TO_TEMPLATE.values()) <= set(load_template().landmarks)
    assert len(set(CAESAR_TO_TEMPLATE.values())) == len(CAESAR_TO_TEMPLATE)
    assert len({normalize(k) for k in CAESAR_TO_TEMPLATE}) == len(CAESAR_TO_TEMPLATE)


def test_the_mapping_is_documented_in_full():
    from pathlib import Path

    doc = (Path(__file__).parents[1] / "docs" / "FITTING.md").read_text()
    for caesar, ours in CAESAR_TO_TEMPLATE.items():
        assert f"| {caesar} | `{ours}` |" in doc, caesar


def test_an_lnd_file_gives_the_templates_markers_and_says_what_it_left_out(tmp_path):
    t = load_template()
    rng = np.random.default_rng(0)
    ours = {n: rng.normal(size=3) * 300 for n in CAESAR_TO_TEMPLATE.values()}
    path = write_lnd(tmp_path / "p.lnd", ours, drop=("crotch",))
    notes = []
    got = read_markers(path, notes)
    assert set(got) == set(ours) - {"crotch"}
    for n, xyz in got.items():
        np.testing.assert_allclose(xyz, ours[n], atol=1e-3)
    assert set(got) <= set(t.landmarks)
    assert any("not found by the measurers" in n and "Crotch" in n for n in notes)
    assert any("no counterpart" in n and "Sellion" in n and "4 landmark" in n for n in notes)
    # Spelling and the header are not what matches: case, dots and hyphens vary.
    alt = write_lnd(tmp_path / "q.lnd", ours, header=False,
                    spell=lambda n: n.upper().replace("-", " ").replace(".", ""))
    again, _ = read_lnd(alt)
    assert set(again) == set(ours)


@pytest.mark.parametrize("text, message", [
    ("AUX =\n  1 0 0 1.0 2.0\nEND =\n", "expected an index, x, y, z"),
    ("AUX =\n  1 0 0 1.0 2.0 3.0\nEND =\n", "expected an index, x, y, z"),
    ("AUX =\n  1 2.0 3.0 Sellion\nEND =\n", "expected an index, x, y, z"),
    ("AUX =\n 1 0 0 1 2 3 Sellion\n 2 0 0 1.0 2.0 Rt. Tragion\nEND =\n",
     "line 3: 5 numbers before the name, where the landmark on line 2 has 6"),
    ("AUX =\n  1 0 0 1.0 nan 3.0 Sellion\nEND =\n", "not finite"),
    ("AUX =\n 1 0 0 1 2 3 Rt. Acromion\n 2 0 0 4 5 6 RT ACROMION\nEND =\n", "listed twice"),
    ("AUX =\nEND =\n", "no landmarks"),
    ("", "no landmarks"),
])
def test_a_bad_lnd_file_is_one_clear_error(tmp_path, text, message):
    path = tmp_path / "bad.lnd"
    path.write_text(text)
    with pytest.raises(BodyShapeError, match=message):
        read_lnd(path)


@pytest.fixture(scope="module")
def scan_with_lnd(tmp_path_factory):
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.model.synthesis import synthesize

    d = tmp_path_factory.mktemp("lnd")
    model = ShapeModel.load("female")
    v = synthesize(model, {"stature": 1.58, "weight": 70.0}).vertices
    write_mesh(d / "body.ply", v, model.faces, dtype=np.float64)
    # In millimetres, as a survey's scans and landmark files are.
    simulate_scan_files(d / "body.ply", d / "s.ply", n_points=60_000, seed=2, unit="mm")
    markers = read_markers(d / "s_markers.csv")
    write_lnd(d / "s.lnd", {n: p for n, p in markers.items() if n in OURS_TO_CAESAR})
    return d


@pytest.mark.slow
def test_a_survey_scan_fits_from_its_lnd_landmarks(scan_with_lnd):
    d = scan_with_lnd
    proc = run_main(build_main, "fit", str(d / "s.ply"), "--markers", str(d / "s.lnd"),
                    "-o", str(d / "fit.ply"), "--report", str(d / "fit.json"))
    assert_clean_exit(proc, ok=(0,))
    rep = json.loads((d / "fit.json").read_text())
    # The 38 landmarks the survey shares with the template (of the CSV's 58):
    # 2.1 mm here when written, beside 1.9 mm from the CSV.
    assert rep["truth"]["correspondence"]["mean_mm"] < 3
    assert any("no counterpart" in n for n in rep["notes"])


def test_a_bad_lnd_file_exits_2_and_writes_nothing(scan_with_lnd, tmp_path):
    d = scan_with_lnd
    bad = tmp_path / "bad.lnd"
    bad.write_text("AUX =\n 1 0 0 1 2 3 Sellion\n 2 0 0 1.0 2.0 Rt. Tragion\nEND =\n")
    out = tmp_path / "fit.ply"
    proc = run_main(build_main, "fit", str(d / "s.ply"), "--markers", str(bad), "-o", str(out))
    assert_clean_exit(proc, ok=(2,))
    assert proc.returncode == 2 and "line 3" in proc.stderr
    assert not out.exists() and not (tmp_path / "fit.ply.seen.json").exists()
