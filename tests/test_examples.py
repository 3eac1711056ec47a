"""The runnable examples in examples/ work as their docstrings say."""

import subprocess
import sys
from pathlib import Path

import pytest

from bodyshape_app.io.meshes import read_body, read_mesh
from bodyshape_app.measurement.measurer import measure

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(name: str, *args: str) -> str:
    res = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                         text=True, timeout=600, cwd=EXAMPLES.parent)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    return res.stdout


@pytest.mark.slow  # a fresh interpreter per example
def test_synthesize_and_export(tmp_path):
    out = _run("synthesize_and_export.py", str(tmp_path))
    assert "stature                170.0 cm" in out
    # The exported files are the body it printed, at both resolutions.
    base = measure(read_mesh(tmp_path / "body.obj")[0])
    assert base["stature"] == pytest.approx(1.70, abs=1e-3)
    assert base["hip_circumference"] == pytest.approx(1.00, abs=1e-3)
    # The fine GLB: the 53,514 subdivided vertices, then the copies its UV
    # seams need (a vertex with two texture coordinates is stored twice).
    fine = read_mesh(tmp_path / "body_fine.glb")[0]
    assert 53514 < len(fine) < 1.1 * 53514
    assert measure(read_body(tmp_path / "body_fine.glb"))["weight"] == pytest.approx(65, abs=0.1)


@pytest.mark.slow  # a fresh interpreter per example
def test_edit_an_individual(tmp_path):
    out = _run("edit_an_individual.py", str(tmp_path))
    before = measure(read_mesh(tmp_path / "person.ply")[0])
    after = measure(read_mesh(tmp_path / "person_plus_8kg.ply")[0])
    assert after["stature"] == pytest.approx(before["stature"], abs=1e-3)
    assert after["shoulder_breadth"] == pytest.approx(before["shoulder_breadth"], abs=1e-3)
    assert after["weight"] - before["weight"] == pytest.approx(8, abs=0.1)
    assert "weight" in out


@pytest.mark.slow
def test_build_a_model(tmp_path):
    out = _run("build_a_model.py", str(tmp_path), "3")
    assert "4 components from 6 bodies" in out
    assert (tmp_path / "small.npz").is_file() and (tmp_path / "corpus" / "attributes.csv").is_file()
