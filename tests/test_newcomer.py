"""What a new user trips over (issue 21): each case as the user typed it."""

import pytest

from model_builder.cli import main as build_main


def test_default_models_needs_o_and_never_overwrites_without_force(tmp_path, capsys,
                                                                  monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        build_main(["default-models"])
    assert exc.value.code == 2
    assert "-o" in capsys.readouterr().err
    out = tmp_path / "models"
    out.mkdir()
    (out / "male.npz").write_bytes(b"the user's model")
    import model_builder.cli as cli
    monkeypatch.setattr(cli, "generate_corpus", lambda *a, **k: pytest.fail("worked first"))
    assert build_main(["default-models", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "male.npz" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert (out / "male.npz").read_bytes() == b"the user's model"


@pytest.mark.slow
def test_an_unguarded_builder_script_fails_fast_with_one_reason(tmp_path):
    """The README's builder snippet as a top-level script: spawned workers
    re-run it; the run stops at once, saying why, instead of respawning."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    script = tmp_path / "build.py"
    script.write_text("import model_builder as mb\n"
                      "mb.generate_corpus('corpus/', n_male=2, n_female=0, seed=0, jobs=2)\n")
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=240, env={**__import__("os").environ,
                                                       "PYTHONPATH": str(root)})
    assert proc.returncode != 0
    assert '__name__ == "__main__"' in proc.stderr
    assert proc.stderr.count("Traceback") <= 1       # the script's own, not one per worker
    assert not (tmp_path / "corpus").exists()


def test_exact_keeps_an_ordinary_request_and_stops_the_extreme_one_short():
    """150 cm and 130 kg: the stature (ordinary) is met, the weight stops at
    the heaviest plausible 150 cm woman, short of 130 and never past it."""
    import numpy as np

    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.model.solver import solve_exact

    female = ShapeModel.load("female")
    req = {"stature": 1.50, "weight": 130.0}
    res = solve_exact(female, req, female.predict_weights(req))
    assert abs(res.achieved["stature"] - 1.50) < 1e-3
    assert set(res.unmet) == {"weight"}
    assert 90.0 < res.achieved["weight"] < 130.0
    assert female.typicality(res.weights) < 0.9999
    assert np.all(np.abs(res.weights / female.stdev) < 4.5)
    # Every request within range is still met as before.
    ok = solve_exact(female, {"stature": 1.60, "weight": 60.0},
                     female.predict_weights({"stature": 1.60, "weight": 60.0}))
    assert not ok.unmet


def _skin_rows(path):
    import numpy as np
    from PIL import Image

    image = np.asarray(Image.open(path).convert("RGB")).astype(int)
    rows = np.nonzero((image[..., 0] - image[..., 2] > 40).any(axis=1))[0]
    return image.shape[0], rows.min(), rows.max()


def test_the_default_render_shows_the_body_large(tmp_path):
    from bodyshape_app.cli.commands import main

    out = tmp_path / "body.png"
    assert main(["render", "--model", "male", "-o", str(out)]) == 0
    height, top, bottom = _skin_rows(out)
    assert (bottom - top) / height > 0.75          # was 0.53 at 600 x 900


def test_the_ruler_stands_as_deep_as_the_bodys_top():
    """In perspective a seated head reads true against the ruler only at its own depth."""
    import numpy as np
    import pyvista as pv

    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.render.scene import BodyScene

    male = ShapeModel.load("male")
    v = male.mean.reshape(-1, 3).copy()
    v[:, 2] += np.where(v[:, 1] > 1.2, -0.3, 0.0)       # the head and shoulders 30 cm back
    plotter = pv.Plotter(off_screen=True, window_size=[400, 450])
    try:
        scene = BodyScene(plotter, v, male.faces)
        scene.set_view("front")
        base = np.array(scene.ruler_actor.GetPositionCoordinate().GetValue())
        assert base[2] == pytest.approx(v[np.argmax(v[:, 1]), 2], abs=1e-6)
        assert base[1] == 0.0
    finally:
        plotter.close()


@pytest.mark.parametrize("fmt", ["obj", "ply", "stl"])
def test_a_posed_mesh_is_never_measured_or_edited_as_standing(tmp_path, capsys, fmt):
    from bodyshape_app.cli.commands import main

    posed = tmp_path / f"s.{fmt}"
    assert main(["synth", "--model", "male", "--set", "stature=1.80", "--pose", "seated",
                 "-o", str(posed)]) == 0
    capsys.readouterr()
    for argv in (["measure", str(posed)],
                 ["edit", str(posed), "--set", "weight=80", "--hold", "stature", "--exact",
                  "-o", str(tmp_path / "e.ply")],
                 ["render", "--mesh", str(posed), "--pose", "seated",
                  "-o", str(tmp_path / "r.png")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "is posed" in err and "thigh" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [posed.name]


def test_a_posed_glb_is_read_in_its_rest_pose(tmp_path, capsys):
    """A GLB keeps the rest pose under its skeleton's pose: that is what is measured."""
    from bodyshape_app.cli.commands import main

    glb = tmp_path / "s.glb"
    assert main(["synth", "--model", "male", "--set", "stature=1.80", "--rig", "mixamo",
                 "--pose", "seated", "-o", str(glb)]) == 0
    capsys.readouterr()
    assert main(["measure", str(glb), "--json"]) == 0
    import json
    assert abs(json.loads(capsys.readouterr().out)["stature"] - 1.80) < 0.01


def test_inches_mean_pounds_and_any_value_may_carry_its_unit(tmp_path, capsys):
    from bodyshape_app.cli.commands import main

    out = tmp_path / "b.ply"
    assert main(["synth", "--model", "male", "--units", "in", "--set", "stature=70.87",
                 "--set", "weight=165", "--exact", "-o", str(out)]) == 0
    table = capsys.readouterr().out
    weight = next(ln for ln in table.splitlines() if ln.startswith("weight "))
    assert weight.split()[1:5] == ["165.0", "lb", "165.0", "lb"]      # not 165 kg
    assert main(["synth", "--model", "male", "--set", "stature=180cm", "--set", "weight=165lb",
                 "--exact", "-o", str(out)]) == 0
    table = capsys.readouterr().out
    assert "180.0 cm    180.0 cm" in table and "74.8 kg     74.8 kg" in table
    assert main(["synth", "--set", "weight=180cm", "-o", str(out)]) == 2
    assert "cm is a length unit" in capsys.readouterr().err
    assert main(["accommodate", "--units", "in", "--limit", "weight<=180"]) == 0
    assert "weight <= 180.0 lb" in capsys.readouterr().out
    assert main(["accommodate", "--limit", "weight<=80kg", "--limit", "stature<=70in"]) == 0
    assert "stature <= 177.8 cm" in capsys.readouterr().out


def test_a_batch_csv_cell_may_carry_its_unit(tmp_path, capsys):
    import csv

    from bodyshape_app.cli.commands import main

    req = tmp_path / "req.csv"
    req.write_text("id,stature,weight\na,70in,165lb\nb,1.6,60\n")
    assert main(["synth", "--model", "male", "--batch", str(req), "--exact",
                 "-o", str(tmp_path / "out")]) == 0
    rows = {r["id"]: r for r in csv.DictReader(open(tmp_path / "out" / "achieved.csv"))}
    assert float(rows["a"]["stature"]) == pytest.approx(70 * 0.0254, abs=1e-3)
    assert float(rows["a"]["weight"]) == pytest.approx(165 * 0.45359237, abs=0.1)
    assert float(rows["b"]["stature"]) == pytest.approx(1.6, abs=1e-3)


@pytest.mark.parametrize("units, stature, weight", [
    (None, "175.0 cm", "kg"), ("m", "1.750 m", "kg"), ("mm", "1750 mm", "kg"),
    ("cm", "175.0 cm", "kg"), ("in", "68.90 in", "lb")])
def test_measure_shows_the_units_asked(tmp_path, capsys, units, stature, weight):
    from bodyshape_app.cli.commands import main

    body = tmp_path / "b.ply"
    assert main(["synth", "--model", "male", "--set", "stature=1.75", "--exact",
                 "-o", str(body)]) == 0
    capsys.readouterr()
    assert main(["measure", str(body), *(["--units", units] if units else [])]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.split()[0] == "stature")
    assert line.split(None, 1)[1].strip() == stature
    assert next(ln for ln in out.splitlines() if ln.split()[0] == "weight").endswith(weight)


@pytest.mark.parametrize("value", ["2", "-1", "5"])
def test_sex_outside_its_coding_is_refused(tmp_path, capsys, value):
    from bodyshape_app.cli.commands import main

    assert main(["synth", "--set", f"sex={value}", "-o", str(tmp_path / "x.ply")]) == 2
    assert "outside its coding" in capsys.readouterr().err
    assert not (tmp_path / "x.ply").exists()


def _file_height_and_weight(path):
    """A mesh file's own height (bounding box, m) and weight (trimesh's volume x density)."""
    import numpy as np
    import trimesh

    from bodyshape_app.core.vocabulary import BODY_DENSITY

    m = trimesh.load(path, process=False, force="mesh")
    return float(np.ptp(m.vertices[:, 1])), float(m.volume * BODY_DENSITY)


@pytest.mark.parametrize("argv, stature, weight", [
    (["--model", "male", "--set", "stature=1.75", "--set", "weight=80"], 1.75, 80.0),
    (["--model", "female", "--units", "cm", "--set", "stature=165", "--set", "weight=62"],
     1.65, 62.0),
])
@pytest.mark.parametrize("fmt", ["ply", "glb"])
def test_a_fine_mesh_measures_what_was_asked(tmp_path, capsys, argv, stature, weight, fmt):
    from bodyshape_app.cli.commands import main

    out = tmp_path / f"f.{fmt}"
    assert main(["synth", *argv, "--exact", "--resolution", "fine", "-o", str(out)]) == 0
    assert "measured on the fine mesh" in capsys.readouterr().out
    height, mass = _file_height_and_weight(out)
    assert abs(height - stature) < 1e-3 and abs(mass - weight) < 0.05
    assert main(["measure", str(out)]) == 0
    out_text = capsys.readouterr().out
    assert "measured on the fine mesh" in out_text


def test_a_fine_individual_is_edited_and_written_fine(tmp_path, capsys):
    from bodyshape_app.cli.commands import main
    from bodyshape_app.io.meshes import read_body_file

    fine = tmp_path / "f.ply"
    assert main(["synth", "--model", "male", "--set", "stature=1.75", "--set", "weight=80",
                 "--exact", "--resolution", "fine", "-o", str(fine)]) == 0
    edited = tmp_path / "e.ply"
    assert main(["edit", str(fine), "--model", "male", "--set", "weight=85", "--hold",
                 "stature", "--exact", "-o", str(edited)]) == 0
    assert "measured on the fine mesh" in capsys.readouterr().out
    assert read_body_file(edited).resolution == "fine"
    height, mass = _file_height_and_weight(edited)
    assert abs(height - 1.75) < 1e-3 and abs(mass - 85.0) < 0.05


def test_the_windows_fine_export_measures_what_it_shows(tmp_path):
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.app.state import AppState

    state = AppState(ShapeModel.load("male"))
    state.set_value("stature", 1.88)
    state.set_hold("stature", True)
    state.set_value("weight", 95.0)
    path = state.export(tmp_path / "w.ply", resolution="fine")
    height, mass = _file_height_and_weight(path)
    assert abs(height - state.measured["stature"]) < 1e-3
    assert abs(mass - state.measured["weight"]) < 0.05


def test_the_api_makes_and_measures_fine_bodies(tmp_path):
    import bodyshape_app as bs

    model = bs.load_model("female")
    body = bs.synthesize(model, stature=1.65, weight=60, exact=True, resolution="fine")
    path = body.export(tmp_path / "b.glb")
    height, mass = _file_height_and_weight(path)
    assert abs(height - 1.65) < 1e-3 and abs(mass - 60.0) < 0.05
    assert abs(bs.measure(path)["weight"] - 60.0) < 0.05
    assert bs.edit(model, path, {"weight": 62}, exact=True).resolution == "fine"


@pytest.mark.slow
def test_a_fine_family_measures_what_it_was_keyed_on(tmp_path, capsys):
    import csv

    from bodyshape_app.cli.commands import main

    out = tmp_path / "fam"
    assert main(["family", "--model", "female", "--dims", "stature,weight",
                 "--resolution", "fine", "-o", str(out)]) == 0
    for row in csv.DictReader(open(out / "family.csv")):
        height, mass = _file_height_and_weight(out / f"{row['id']}.ply")
        assert abs(height - float(row["stature_measured"])) < 1e-3
        assert abs(mass - float(row["weight_measured"])) < 0.05
        assert abs(float(row["stature_measured"]) - float(row["stature_requested"])) < 1e-3


@pytest.mark.parametrize("command", [
    ["synth", "--model", "male", "--set", "stature=1.80", "--set", "weight=75"],
    ["render", "--model", "male", "--size", "100x150"],
    ["trend", "stature", "--model", "male", "-n", "2"],
])
def test_a_bad_output_is_refused_before_any_work(capsys, command):
    from bodyshape_app.cli.commands import main

    target = "/proc/x.png" if command[0] != "synth" else "/proc/x.ply"
    assert main([*command, "-o", target]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "cannot write /proc/x" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_a_closed_stdout_never_costs_the_file(tmp_path):
    """`synth ... -o p.obj | head -2`: the reader has gone before the table is printed."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "p.obj"
    for _ in range(3):
        out.unlink(missing_ok=True)
        proc = subprocess.Popen(
            [sys.executable, "-m", "bodyshape_app.cli", "synth", "--model", "male", "--set",
             "stature=1.80", "--set", "weight=75", "-o", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env={**os.environ, "PYTHONPATH": str(root)})
        proc.stdout.close()                      # as head does once it has its lines
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert out.is_file() and out.stat().st_size > 100000


def test_a_typo_gets_the_name_it_nearly_is(tmp_path, capsys):
    from bodyshape_app.cli.commands import main

    assert main(["synth", "--set", "statur=1.8", "-o", str(tmp_path / "x.ply")]) == 2
    assert "did you mean stature?" in capsys.readouterr().err
    assert main(["synth", "--set", "waist=0.9", "-o", str(tmp_path / "x.ply")]) == 2
    assert "did you mean waist_circumference" in capsys.readouterr().err


def test_predict_has_no_exact_that_changes_nothing(capsys):
    from bodyshape_app.cli.commands import main

    with pytest.raises(SystemExit) as exc:
        main(["predict", "--model", "male", "--set", "stature=1.8", "--exact"])
    assert exc.value.code == 2
    assert "--exact" in capsys.readouterr().err
