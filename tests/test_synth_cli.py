"""``bodyshape info / synth / edit``: the commands a user types."""

import csv
import re

import numpy as np
import pytest

from bodyshape_app.cli.commands import main
from bodyshape_app.io.output_folder import MANIFEST
from bodyshape_app.io.meshes import read_mesh
from bodyshape_app.measurement.measurer import measure


def test_info(capsys):
    assert main(["info", "female"]) == 0
    out = capsys.readouterr().out
    assert "female" in out and "40 components" in out and "stature" in out


def test_synth_writes_the_body_it_reports(tmp_path, capsys):
    out = tmp_path / "body.obj"
    assert main(["synth", "--model", "male", "--set", "stature=1.80", "--set", "weight=75",
                 "-o", str(out)]) == 0
    table = capsys.readouterr().out
    assert "180.0 cm" in table
    v, f = read_mesh(out)
    m = measure(v)
    assert m["stature"] == pytest.approx(1.80, abs=0.005)
    assert m["weight"] == pytest.approx(75, abs=2)


def test_synth_units_and_fine_resolution(tmp_path):
    out = tmp_path / "body.ply"
    assert main(["synth", "--model", "female", "--set", "stature=165", "--units", "cm",
                 "--resolution", "fine", "-o", str(out)]) == 0
    v, f = read_mesh(out)
    assert len(v) == 53514 and len(f) == 4 * 26756
    assert 1.63 < v[:, 1].max() - v[:, 1].min() < 1.67  # Loop subdivision shrinks ~2 mm


@pytest.mark.parametrize("args, message", [
    (["--set", "height=1.8"], "unknown attribute 'height'"),
    (["--set", "stature=nan"], "finite"),
    (["--set", "stature=-1.7"], "positive"),
    (["--set", "stature"], "NAME=VALUE"),
    (["--model", "nope.npz", "--set", "stature=1.7"], "no such model"),
])
def test_synth_bad_input(tmp_path, capsys, args, message):
    out = tmp_path / "body.ply"
    assert main(["synth", *args, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_synth_warns_outside_the_population(tmp_path, capsys):
    assert main(["synth", "--model", "male", "--set", "stature=2.2",
                 "-o", str(tmp_path / "b.ply")]) == 0
    err = capsys.readouterr().err
    assert "outside the population" in err
    # The value and the range in the table's units, at the same decimals.
    assert "stature = 220.0 cm" in err and re.search(r"\(\d+\.\d-\d+\.\d cm\)", err)


@pytest.mark.parametrize("args, hint", [
    (["--set", "stature=180"], "did you mean --units cm?"),
    (["--set", "stature=180", "--exact"], "did you mean --units cm?"),
    (["--units", "in", "--set", "stature=1.7"], "did you mean --units m?"),
    (["--units", "cm", "--set", "stature=1.8"], "did you mean --units m?"),
    (["--units", "mm", "--set", "hip_breadth=33"], "did you mean --units cm?"),
])
def test_unit_slips_are_refused_with_a_hint(tmp_path, capsys, args, hint):
    out = tmp_path / "body.ply"
    assert main(["synth", "--model", "male", *args, "-o", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # refused before any body is made
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("bodyshape: error: ")
    assert hint in lines[0]
    assert not out.exists()


def test_unit_slip_in_a_batch_csv_names_the_line(tmp_path, capsys):
    req = tmp_path / "req.csv"
    req.write_text("id,stature\na,1.75\nb,180\n")
    assert main(["synth", "--model", "male", "--batch", str(req), "-o",
                 str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "line 3" in err and "did you mean --units cm?" in err
    assert not (tmp_path / "out").exists()


def test_edit_and_predict_catch_slips_too(tmp_path, capsys):
    assert main(["predict", "--model", "male", "--set", "stature=180"]) == 2
    assert "--units cm" in capsys.readouterr().err
    start = tmp_path / "start.ply"
    assert main(["synth", "--model", "male", "-o", str(start)]) == 0
    capsys.readouterr()
    assert main(["edit", str(start), "--model", "male", "--units", "in",
                 "--set", "stature=1.8", "-o", str(tmp_path / "e.ply")]) == 2
    assert "--units m?" in capsys.readouterr().err


def test_unsupported_output_is_refused_before_any_work(tmp_path, capsys):
    assert main(["synth", "--set", "stature=1.8", "-o", str(tmp_path / "x.fbx")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # no table computed and printed first
    assert captured.err.count("\n") == 1 and "unsupported mesh format 'fbx'" in captured.err
    # edit refuses it before even reading the individual.
    assert main(["edit", str(tmp_path / "absent.ply"), "--set", "stature=1.8",
                 "-o", str(tmp_path / "x.fbx")]) == 2
    assert "'fbx'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_inches_give_a_table_in_inches(tmp_path, capsys):
    assert main(["synth", "--model", "male", "--units", "in", "--set", "stature=70",
                 "-o", str(tmp_path / "b.ply")]) == 0
    table = capsys.readouterr().out
    assert re.search(r"stature +70\.00 in +70\.\d\d in", table)
    assert "lb" in table and " cm" not in table


def test_demographics_are_labelled_predicted(tmp_path, capsys):
    assert main(["synth", "--model", "male", "--set", "stature=1.8",
                 "-o", str(tmp_path / "b.ply")]) == 0
    age = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("age ")]
    assert age and "predicted" in age[0]


@pytest.mark.slow
def test_batch(tmp_path):
    req = tmp_path / "req.csv"
    req.write_text("id,stature,weight,hip_breadth\n"
                   "small,1.60,55,\n"
                   "tall,1.95,,\n"
                   ",1.75,80,0.29\n")
    out = tmp_path / "crowd"
    assert main(["synth", "--model", "male", "--batch", str(req), "-o", str(out),
                 "--format", "obj"]) == 0
    names = sorted(p.name for p in out.iterdir())
    # The manifest marks the folder as BodyShape's own (what --force may replace).
    assert names == sorted(["small.obj", "tall.obj", "body0003.obj", "achieved.csv", MANIFEST])
    rows = {r["id"]: r for r in csv.DictReader(open(out / "achieved.csv"))}
    # Demographics are predicted from the shape, not achieved: headed so.
    header = next(csv.reader(open(out / "achieved.csv")))
    assert "age_predicted" in header and "age" not in header and "stature" in header
    assert float(rows["tall"]["stature"]) == pytest.approx(1.95, abs=0.01)
    # 55 kg at 1.60 m is below the 1st percentile: the regression's body
    # extrapolates (about 3 kg heavier; --exact meets it).
    assert float(rows["small"]["weight"]) == pytest.approx(55, abs=3.5)
    v, _ = read_mesh(out / "tall.obj")
    assert measure(v)["stature"] == pytest.approx(float(rows["tall"]["stature"]), abs=1e-5)


def test_batch_bad_csv_writes_nothing(tmp_path, capsys):
    req = tmp_path / "req.csv"
    req.write_text("id,stature,shoe_size\na,1.7,42\n")
    out = tmp_path / "crowd"
    assert main(["synth", "--model", "male", "--batch", str(req), "-o", str(out)]) == 2
    assert "shoe_size" in capsys.readouterr().err
    req.write_text("id,stature\na,1.7\nb,abc\n")
    assert main(["synth", "--model", "male", "--batch", str(req), "-o", str(out)]) == 2
    assert "line 3" in capsys.readouterr().err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["req.csv"]


def test_edit_holds_and_keeps_the_file_on_error(tmp_path, capsys):
    start = tmp_path / "start.ply"
    assert main(["synth", "--model", "male", "--set", "stature=1.75", "-o", str(start)]) == 0
    out = tmp_path / "out.ply"
    assert main(["edit", str(start), "--model", "male", "--set", "hip_breadth=0.29",
                 "--hold", "stature,weight,shoulder_breadth", "-o", str(out)]) == 0
    assert "held" in capsys.readouterr().out
    before, after = measure(read_mesh(start)[0]), measure(read_mesh(out)[0])
    assert after["hip_breadth"] == pytest.approx(0.29, abs=0.002)
    assert abs(after["stature"] - before["stature"]) < 0.002
    assert abs(after["shoulder_breadth"] - before["shoulder_breadth"]) < 0.003
    # Bad edits: nothing written over an existing output.
    out.write_bytes(b"keep")
    assert main(["edit", str(start), "--model", "male", "--set", "hip_breadth=nan",
                 "-o", str(out)]) == 2
    assert main(["edit", str(start), "--model", "male", "--set", "hip_breadth=0.3",
                 "--hold", "elbow", "-o", str(out)]) == 2
    assert "unknown attribute 'elbow'" in capsys.readouterr().err
    box = tmp_path / "box.ply"
    import trimesh
    trimesh.creation.box().export(box)
    assert main(["edit", str(box), "--model", "male", "--set", "hip_breadth=0.3",
                 "-o", str(out)]) == 2
    assert out.read_bytes() == b"keep"


def test_many_measurements_without_exact_warn_that_the_regression_extrapolates(tmp_path, capsys):
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.population.statistics import load_population

    model, pop = ShapeModel.load("male"), load_population()
    x = pop.sample("male", 1, np.random.default_rng(1))[0]
    names = [a.name for a in model.attributes if a.measured][:25]
    sets = [f"--set={n}={x[pop.index(n)]:.4f}" for n in names]
    assert main(["synth", "--model", "male", "--no-exact", *sets,
                 "-o", str(tmp_path / "a.ply")]) == 0
    err = capsys.readouterr().err
    if len(names) == 25:        # a model of many measurements
        assert "less typical than 99.9 % of people" in err and "--exact" in err
    assert main(["synth", "--model", "male", "--set", "stature=1.8", "--set", "weight=80",
                 "-o", str(tmp_path / "b.ply")]) == 0
    assert "typical" not in capsys.readouterr().err


def test_synth_marks_the_approximate_measurements_it_did_not_set(tmp_path, capsys):
    from bodyshape_app.model.shape_model import ShapeModel

    model = ShapeModel.load("male")
    asked = {"stature": "1.80", "chest_breadth": "0.30"}
    argv = ["synth", "--model", "male", "-o", str(tmp_path / "b.ply")]
    for k, v in asked.items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()[1:]
    assert len(lines) == len(model.attributes)
    for line, a in zip(lines, model.attributes):
        assert line.split()[0] == a.name
        assert ("~ approximate: corpus off by" in line) == (a.approximate
                                                             and a.name not in asked), line


def test_every_command_meets_its_requests_exactly_by_default(tmp_path, capsys):
    # One --exact default for every command and the window (README): on.
    from bodyshape_app.app.state import AppState
    from bodyshape_app.cli.commands import build_parser
    from bodyshape_app.io.meshes import read_mesh
    from bodyshape_app.measurement.measurer import measure
    from bodyshape_app.model.shape_model import ShapeModel

    parser = build_parser()
    for argv in (["synth", "-o", "x.ply"], ["edit", "a.ply", "-o", "x.ply"],
                 ["render", "-o", "x.png"], ["trend", "stature", "-o", "x.png"],
                 ["family", "--dims", "stature,weight", "-o", "f"], ["accommodate", "--limit", "stature<=1.9"]):
        assert parser.parse_args(argv).exact is True, argv
        assert parser.parse_args([*argv, "--no-exact"]).exact is False, argv
    assert AppState(ShapeModel.load("male")).exact is True
    out = tmp_path / "body.ply"
    assert main(["synth", "--model", "male", "--set", "stature=1.83", "--set",
                 "chest_circumference=1.10", "-o", str(out)]) == 0
    got = measure(read_mesh(out)[0], names=["stature", "chest_circumference"])
    assert got["stature"] == pytest.approx(1.83, abs=1e-3)
    assert got["chest_circumference"] == pytest.approx(1.10, abs=1e-3)
