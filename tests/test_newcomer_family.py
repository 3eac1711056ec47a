"""Families as a new user meets them: the contact sheet shows what was written, in the units asked.

Issue 21's item 13 (``family --pose seated`` drew standing bodies on
family.png beside seated meshes; ``--units in`` kept a ruler in cm without a
unit) and the family parts of 16 ("wrote 1 manikins"; a role "stature <=
1.75 m" beside "175.0 cm"; the Family window's status leaving out the
plausibility warnings; the printed table showing the requested key values,
not the measured).  Each case is run as the user runs it, its folder built
in ``tmp_path``; the fixed behaviour is asserted.  The fuzz target
(hypothesis) runs ``BODYSHAPE_FUZZ_EXAMPLES`` inputs (default 25).
"""

import csv
import os
import re

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bodyshape_app.population import family_files
from bodyshape_app.render import scene as render_mod
from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.population.family import build_family, family_models, member_warnings
from bodyshape_app.population.keydims import family_points
from bodyshape_app.population.statistics import load_population
from bodyshape_app.core.units import fmt
from hostile import assert_clean_exit, run_main

EXAMPLES = int(os.environ.get("BODYSHAPE_FUZZ_EXAMPLES", "25"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])
#: Display unit of the ruler per --units, and metres per ruler unit.
RULER = {"in": ("in", 0.0254), "m": ("cm", 0.01), "cm": ("cm", 0.01)}


def _rows(folder):
    with open(folder / "family.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _file_vertices(path) -> np.ndarray:
    """The vertices a mesh file holds, (V, 3), read by trimesh as any viewer would."""
    return np.asarray(trimesh.load(path, process=False).vertices, float)


class _Recorder:
    """A plotter standing in for (or in front of) a real one: records each
    ``add_point_labels`` call by its name, passes everything on."""

    def __init__(self, real=None):
        self.real, self.labels = real, {}

    def add_mesh(self, *args, **kwargs):
        return self.real.add_mesh(*args, **kwargs) if self.real is not None else None

    def add_point_labels(self, points, labels, **kwargs):
        self.labels[kwargs["name"]] = (np.asarray(points, float), [str(x) for x in labels])
        if self.real is not None:
            return self.real.add_point_labels(points, labels, **kwargs)
        return None

    def __getattr__(self, name):
        return getattr(self.real, name)


@pytest.fixture()
def rulers(monkeypatch):
    """Every floor ruler drawn while the fixture is active: (system, recorded labels)."""
    drawn = []
    real = render_mod._floor_ruler

    def spy(plotter, *args, **kwargs):
        rec = _Recorder(plotter)
        system = args[4] if len(args) > 4 else kwargs.get("system", "metric")
        drawn.append((system, rec.labels))
        return real(rec, *args, **kwargs)

    monkeypatch.setattr(render_mod, "_floor_ruler", spy)
    return drawn


@pytest.fixture()
def strips(monkeypatch):
    """The bodies of every contact sheet drawn: a list of [(label, (V, 3)), ...]."""
    drawn = []
    real = family_files.render_strip

    def spy(bodies, *args, **kwargs):
        drawn.append([(label, np.array(v, float)) for label, v in bodies])
        return real(bodies, *args, **kwargs)

    monkeypatch.setattr(family_files, "render_strip", spy)
    return drawn


def _assert_ruler_reads(labels, unit_label, metres, least=3):
    """The ruler's numbers (at least ``least``) stand at the heights they say, in
    ``metres`` a unit, and its unit is written above the top number."""
    points, numbers = labels["ruler_labels"]
    assert len(numbers) >= least
    values = np.array([float(n) for n in numbers])
    assert values[0] == 0 and np.all(np.diff(values) > 0)
    np.testing.assert_allclose(points[:, 1], values * metres, atol=1e-6)
    (where,), (unit,) = labels["ruler_unit"]
    assert unit == unit_label
    assert where[1] > points[:, 1].max()


# --- 13: the contact sheet shows the bodies as written ---------------------------

def test_a_seated_family_is_drawn_seated_as_its_meshes_are(tmp_path, strips):
    out = tmp_path / "seated"
    proc = run_main(main, "family", "--model", "female", "--dims", "stature", "--pose",
                    "seated", "--format", "ply", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    (drawn,) = strips
    rows = _rows(out)
    assert len(drawn) == len(rows) == 3
    for (_, shown), row in zip(drawn, rows):
        # The sheet's body is the file's, vertex for vertex (float32 in the file).
        written = _file_vertices(out / f"{row['id']}.ply")
        np.testing.assert_allclose(shown, written, atol=1e-5)
        # ... and seated: well below the standing stature.
        assert np.ptp(shown[:, 1]) < 0.85 * float(row["stature_measured"])
    assert (out / "family.png").stat().st_size > 0


def test_a_family_at_rest_is_drawn_as_made(tmp_path, strips):
    out = tmp_path / "standing"
    proc = run_main(main, "family", "--model", "male", "--dims", "stature", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    for (_, shown), row in zip(strips[0], _rows(out)):
        assert np.ptp(shown[:, 1]) == pytest.approx(float(row["stature_measured"]), abs=2e-3)
        np.testing.assert_allclose(shown, _file_vertices(out / f"{row['id']}.ply"), atol=1e-5)


@pytest.mark.parametrize("units", ["in", "m", "cm"])
def test_the_family_ruler_follows_the_units_and_says_them(tmp_path, rulers, strips, units):
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims", "stature", "--units",
                    units, "--no-exact", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    (system, labels), = rulers
    assert system == ("imperial" if units == "in" else "metric")
    _assert_ruler_reads(labels, *RULER[units])
    # The labels over the bodies are in the same units as the ruler.
    assert all(label.endswith(f" {RULER[units][0]}") for label, _ in strips[0])


def test_the_accommodate_sheet_rules_in_inches_for_inches(tmp_path, rulers):
    out = tmp_path / "acc"
    proc = run_main(main, "accommodate", "--model", "female", "--units", "in", "--limit",
                    "stature<=68.9", "--no-exact", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    (system, labels), = rulers
    assert system == "imperial"
    _assert_ruler_reads(labels, "in", 0.0254)


def test_the_trend_strip_ruler_says_its_unit(tmp_path, rulers):
    out = tmp_path / "trend.png"
    proc = run_main(main, "trend", "--model", "female", "stature", "-n", "2", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    (system, labels), = rulers
    _assert_ruler_reads(labels, "cm", 0.01)
    assert out.stat().st_size > 0


def test_an_unknown_unit_system_is_refused_before_drawing(tmp_path):
    model = family_models("female")["female"]
    path = tmp_path / "x.png"
    with pytest.raises(BodyShapeError, match="unknown unit system") as exc:
        render_mod.render_strip([("a", model.template.vertices)], model.faces, path,
                                system="furlongs")
    assert "\n" not in str(exc.value) and not path.exists()


@FUZZ
@given(st.floats(0.3, 2.6), st.floats(15.0, 3000.0), st.sampled_from(["metric", "imperial"]))
def test_fuzz_floor_ruler(top, px_per_m, system):
    # Whatever its length and scale on screen: whole numbers of its unit at
    # the heights they say, reaching the top, the unit written above them,
    # the labels apart as far as the coarsest step allows.
    rec = _Recorder()
    render_mod._floor_ruler(rec, np.zeros(3), np.array([1.0, 0.0, 0.0]), top, px_per_m,
                            system)
    label, metres = {"metric": ("cm", 0.01), "imperial": ("in", 0.0254)}[system]
    _assert_ruler_reads(rec.labels, label, metres, least=2)
    points, numbers = rec.labels["ruler_labels"]
    assert all(n.isdigit() for n in numbers)
    assert points[-1, 1] >= top - 1e-9
    steps = np.array(render_mod.RULER_STEPS[system], float) * metres
    step = np.diff(points[:, 1])
    assert np.allclose(step, step[0]) and np.isclose(steps, step[0]).any()
    assert step[0] * px_per_m >= render_mod.RULER_LABEL_PX or np.isclose(step[0], steps[-1])


# --- 16: words and values in the user's units -------------------------------------

@pytest.mark.parametrize("units,limit,role,value", [
    ("m", "stature<=1.75", "stature <= 175.0 cm", "175.0 cm"),
    ("in", "stature<=68.9", "stature <= 68.90 in", "68.90 in"),
])
def test_a_limit_manikin_is_one_and_its_role_is_in_the_units_shown(tmp_path, units, limit,
                                                                     role, value):
    out = tmp_path / "acc"
    proc = run_main(main, "accommodate", "--model", "female", "--units", units, "--limit",
                    limit, "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    assert f"wrote 1 manikin, family.csv and family.png to {out}" in proc.stderr
    assert "manikins," not in proc.stderr
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("female_stature_max")]
    assert line.split("  ")[1].strip() == role
    assert line.count(value) >= 2  # in the role and asked (measured: within 1 mm)
    assert " m " not in line
    (row,) = _rows(out)
    assert row["role"] == role


def test_more_manikins_are_counted_in_the_plural(tmp_path):
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims", "stature", "--no-exact",
                    "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    assert "wrote 3 manikins, family.csv" in proc.stderr


def test_the_printed_table_shows_what_was_made_beside_what_was_asked(tmp_path, strips):
    # 150 kg is beyond the plausibility wall for a woman: the manikin stops
    # short of it, and the table must say what it weighs, not what was asked.
    out = tmp_path / "heavy"
    proc = run_main(main, "accommodate", "--model", "female", "--limit", "weight>=150",
                    "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    (row,) = _rows(out)
    made = float(row["weight_measured"])
    assert made < 149
    lines = proc.stdout.splitlines()
    (header,) = [ln for ln in lines if ln.startswith("manikin")]
    assert "asked" in header and "measured" in header
    (line,) = [ln for ln in lines if ln.startswith("female_weight_min")]
    # The role's limit, then asked, then measured.
    assert re.findall(r"\d+\.\d kg", line) == ["150.0 kg", "150.0 kg", fmt(made, "kg")]
    # The contact sheet labels the body drawn: its role, then what it weighs.
    assert strips[0][0][0].splitlines() == ["weight >= 150.0 kg", fmt(made, "kg")]
    # The distance printed is the measured key values'.
    assert float(line.split()[-1]) == pytest.approx(float(row["key_mahalanobis_measured"]),
                                                    abs=1e-3)


def test_an_age_key_is_labelled_predicted(tmp_path):
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims", "age", "--no-exact",
                    "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    (header,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("manikin")]
    assert "predicted" in header and "measured" in header  # the distance: measured


# --- 16: the Family window's status ----------------------------------------------

@pytest.fixture(scope="module")
def wide_family():
    """Women at 99.5 % stature x weight, the regression's bodies: two of them
    beyond the 1st-99th percentiles, which synth warns of."""
    population = load_population()
    models = family_models("female")
    _, points = family_points(population, ["female"], ["stature", "weight"], 0.995)
    return build_family(points, models, population, exact=False)


def test_the_window_status_lists_every_warning(wide_family):
    from bodyshape_app.qt.family_window import status_text

    warned = {m.id: member_warnings(m) for m in wide_family if member_warnings(m)}
    assert warned and not any(m.message for m in wide_family)  # none the solver's
    text = status_text(wide_family)
    assert text.splitlines()[0].startswith("5 manikins;")
    for mid, warnings in warned.items():
        for w in warnings:
            assert f"{mid}: {w}" in text
    assert "1 manikin;" in status_text(wide_family[:1])


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("DISPLAY"),
                    reason="GUI tests need a display: run the suite under xvfb-run")
def test_the_family_window_says_its_warnings_and_draws_full_width(qtbot):
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.qt.main_window import MainWindow

    win = MainWindow(ShapeModel.load("female"))
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    win.exact_box.setChecked(False)
    win.state.set_units("imperial")
    dialog = win.open_family()
    qtbot.addWidget(dialog)
    errors = []
    dialog.show_error = lambda title, message: errors.append(message)
    with qtbot.waitSignal(dialog.drawn, timeout=30000):
        pass
    dialog.coverage.setValue(99.5)
    with qtbot.waitSignal(dialog.drawn, timeout=30000):
        assert dialog.draw()
    assert not errors
    text = dialog.status.text()
    assert "extrapolation" in text and "female_pc1_plus:" in text and " lb" in text
    # The strip spans the window above the table, not a column beside it.
    assert dialog.plotter.interactor.width() > 0.9 * dialog.width()
    assert dialog.table.item(1, 2).text().endswith(" in")
    dialog.close()
    win.close()


@pytest.mark.skipif(not os.environ.get("DISPLAY"),
                    reason="GUI tests need a display: run the suite under xvfb-run")
def test_the_accommodation_bar_example_is_in_the_units_typed(qtbot):
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.qt.accommodation_bar import AccommodationBar
    from bodyshape_app.app.state import AppState

    state = AppState(ShapeModel.load("female"))
    bar = AccommodationBar(state)
    qtbot.addWidget(bar)
    assert "stature<=190, hip_breadth<=32 (cm, kg)" in bar.edit.placeholderText()
    state.set_units("imperial")
    assert "stature<=75, hip_breadth<=13 (in, lb)" in bar.edit.placeholderText()
