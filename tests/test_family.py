"""Manikin families: on the population's coverage ellipse, exact, written whole (``bodyshape family``)."""

import csv
import math

import numpy as np
import pytest

from bodyshape_app.cli.commands import main
from bodyshape_app.population.keydims import coverage_ellipsoid, family_points
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.io.meshes import read_mesh
from bodyshape_app.io.output_folder import MANIFEST
from bodyshape_app.population.statistics import load_population

KEYS = ("stature", "weight")


@pytest.fixture(scope="module")
def population():
    return load_population()


@pytest.fixture(scope="module")
def women(tmp_path_factory):
    """``bodyshape family`` for women, stature x weight at 90 %, exact: its folder and output."""
    out = tmp_path_factory.mktemp("family") / "women"
    rc = main(["family", "--model", "female", "--dims", "stature,weight", "--coverage", "0.90",
               "-o", str(out)])
    assert rc == 0
    with open(out / "family.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return out, rows


def _key_stats(population, sex):
    idx = [population.index(k) for k in KEYS]
    return population.mean(sex)[idx], population.cov(sex)[np.ix_(idx, idx)]


@pytest.mark.slow
def test_the_family_lies_on_the_survey_ellipse(women, population):
    out, rows = women
    mu, cov = _key_stats(population, "female")
    # The 90 % ellipse of a 2-D normal: r^2 = -2 ln(1 - 0.90), chi-square's
    # closed form for two degrees of freedom.
    r = math.sqrt(-2.0 * math.log(0.10))
    sd = np.sqrt(np.diag(cov))
    rho = cov[0, 1] / (sd[0] * sd[1])
    # Semi-axes in standard deviations along the standardised diagonals.
    axes = {"pc1": (np.array([1.0, 1.0]) / math.sqrt(2), r * math.sqrt(1 + rho)),
            "pc2": (np.array([1.0, -1.0]) / math.sqrt(2), r * math.sqrt(1 - rho))}
    assert [row["role"] for row in rows] == ["centre", "pc1+", "pc1-", "pc2+", "pc2-"]
    for row in rows:
        for kind in ("requested", "measured"):
            x = np.array([float(row[f"{k}_{kind}"]) for k in KEYS])
            z = (x - mu) / sd
            if row["role"] == "centre":
                assert np.abs(z).max() < 1e-3
                continue
            direction, length = axes[row["role"][:3]]
            sign = 1.0 if row["role"].endswith("+") else -1.0
            # Within 0.5 % of the axis's length of where the axis ends.
            miss = np.linalg.norm(z - sign * length * direction) / length
            assert miss < 0.005, (row["id"], kind, miss)
        assert float(row["key_mahalanobis_requested"]) == pytest.approx(
            0.0 if row["role"] == "centre" else r, abs=1e-4)
        assert float(row["key_mahalanobis_measured"]) == pytest.approx(
            float(row["key_mahalanobis_requested"]), abs=0.005 * r)


def test_each_exact_mesh_measures_its_requested_key_values(women):
    out, rows = women
    for row in rows:
        vertices, _ = read_mesh(out / f"{row['id']}.ply")
        got = measure(vertices)
        assert abs(got["stature"] - float(row["stature_requested"])) <= 1e-3
        assert abs(got["weight"] - float(row["weight_requested"])) <= 0.1
        # The CSV's measured column is the mesh's.
        assert float(row["weight_measured"]) == pytest.approx(got["weight"], abs=1e-4)


def test_the_csv_has_every_measurement_and_its_percentile(women, population):
    out, rows = women
    for name in population.variables:
        assert f"{name}_requested" in rows[0]
        assert f"{name}_percentile" in rows[0]
    assert "age_predicted" in rows[0] and "stature_measured" in rows[0]
    centre = rows[0]
    # The centre is the average woman: every variable at its mean, the 50th percentile.
    for name in population.variables:
        assert float(centre[f"{name}_requested"]) == pytest.approx(
            population.mean("female")[population.index(name)], rel=1e-5)
    assert float(centre["stature_percentile"]) == pytest.approx(50.0, abs=0.1)
    tall = rows[1]  # pc1+: tall and heavy, so long-legged too
    assert float(tall["leg_length_percentile"]) > 80
    assert sorted(p.name for p in out.iterdir() if p.name != MANIFEST) == sorted(
        ["family.csv", "family.png", *(f"{r['id']}.ply" for r in rows)])


def test_the_contact_sheet_shows_the_family_side_by_side(women):
    from PIL import Image

    out, rows = women
    img = np.asarray(Image.open(out / "family.png").convert("RGB")).astype(int)
    assert img.shape[1] > 2 * img.shape[0]  # a strip
    # Skin is warm; the background, floor, ruler and labels are grey.
    skin = img[..., 0] - img[..., 2] > 20
    columns = skin.any(axis=0)
    # One run of skin-coloured columns per manikin, apart from each other.
    runs = np.count_nonzero(np.diff(columns.astype(int)) == 1)
    assert runs == len(rows)
    # To scale: the tallest (pc1+) stands higher than the shortest (pc1-).
    heights = []
    edges = np.flatnonzero(np.diff(columns.astype(int)))
    for start, stop in zip(edges[::2], edges[1::2]):
        rows_with_skin = np.flatnonzero(skin[:, start + 1:stop + 1].any(axis=1))
        heights.append(rows_with_skin[-1] - rows_with_skin[0])
    statures = [float(r["stature_measured"]) for r in rows]
    assert np.argmax(heights) == np.argmax(statures)
    assert np.argmin(heights) == np.argmin(statures)
    ratio = max(heights) / min(heights)
    assert ratio == pytest.approx(max(statures) / min(statures), rel=0.03)


def test_a_three_dimensional_family_has_2d_plus_1_points_on_its_ellipsoid(population):
    names = ("stature", "weight", "hip_breadth")
    ells, points = family_points(population, ["female", "male"], names, 0.95)
    assert len(points) == 2 * 7
    # chi-square quantile of 0.95 for 3 degrees of freedom (tables: 7.8147).
    r = math.sqrt(7.814727903)
    for p in points:
        mu, cov = population.mean(p.sex), population.cov(p.sex)
        idx = [population.index(n) for n in names]
        d = np.array([p.values[n] for n in names]) - mu[idx]
        m = math.sqrt(d @ np.linalg.solve(cov[np.ix_(idx, idx)], d))
        assert m == pytest.approx(0.0 if p.role == "centre" else r, abs=1e-6)
    # Each sex on its own ellipsoid: the men's centre is taller.
    assert points[7].values["stature"] > points[0].values["stature"] + 0.1


def test_ellipse_points_split_the_population_into_equal_sectors(population):
    n = 6
    _, points = family_points(population, ["female"], KEYS, 0.9, "ellipse", n)
    assert len(points) == n
    mu, cov = _key_stats(population, "female")
    sd = np.sqrt(np.diag(cov))
    # Rays from the centre through consecutive points: a linear map keeps
    # which sector a person is in, so angles are taken on standardised axes.
    ray = np.array([np.arctan2(*((np.array([p.values[k] for k in KEYS]) - mu) / sd)[::-1])
                    for p in points])
    people = np.random.default_rng(5).multivariate_normal(mu, cov, size=60_000)
    ang = np.arctan2(*((people - mu) / sd).T[::-1])
    sector = np.searchsorted(np.sort(ray), ang) % n
    share = np.bincount(sector, minlength=n) / len(people)
    se = math.sqrt((1 / n) * (1 - 1 / n) / len(people))
    assert np.all(np.abs(share - 1 / n) < 5 * se), share


def test_the_ellipse_ends_are_the_ellipsoid_axes(population):
    ell = coverage_ellipsoid(population, "female", KEYS, 0.9)
    _, axes = family_points(population, ["female"], KEYS, 0.9, "axes")
    _, around = family_points(population, ["female"], KEYS, 0.9, "ellipse", 4)
    # Four points around the ellipse are the four ends of its axes.
    for a, b in zip([axes[1], axes[3], axes[2], axes[4]], around):
        assert np.allclose(list(a.values.values()), list(b.values.values()))
    assert ell.radius == pytest.approx(math.sqrt(-2 * math.log(0.1)))


def test_a_no_exact_family_is_the_regression_s(tmp_path, capsys):
    out = tmp_path / "f"
    rc = main(["family", "--model", "male", "--dims", "stature", "--coverage", "0.9",
               "--no-exact", "--units", "in", "-o", str(out)])
    assert rc == 0
    table = capsys.readouterr().out
    # 1-D, 90 %: the centre and the 5th and 95th percentiles, shown in inches.
    assert "male_pc1_plus" in table and " in " in table and " cm " not in table
    with open(out / "family.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    pct = [float(r["stature_percentile"]) for r in rows]
    assert pct[1] == pytest.approx(95.0, abs=0.5) and pct[2] == pytest.approx(5.0, abs=0.5)


def test_a_rigged_seated_family_carries_its_skeleton(tmp_path):
    import pygltflib

    out = tmp_path / "f"
    rc = main(["family", "--model", "male", "--dims", "stature", "--coverage", "0.9",
               "--no-exact", "--format", "glb", "--rig", "mixamo", "--pose", "seated",
               "-o", str(out)])
    assert rc == 0
    g = pygltflib.GLTF2().load(str(out / "male_pc1_plus.glb"))
    names = {n.name for n in g.nodes}
    assert g.skins and "mixamorig:Hips" in names
    # Read back onto the template, the member is its rest body (as measured).
    from bodyshape_app.measurement.measurer import measure
    from bodyshape_app.io.meshes import read_body
    with open(out / "family.csv", newline="", encoding="utf-8") as fh:
        row = next(r for r in csv.DictReader(fh) if r["id"] == "male_pc1_plus")
    stature = measure(read_body(out / "male_pc1_plus.glb"))["stature"]
    assert stature == pytest.approx(float(row["stature_measured"]), abs=1e-4)


@pytest.mark.parametrize("args, message", [
    (["--dims", "stature,wingspan"], "unknown population variable 'wingspan'"),
    (["--dims", "stature,stature"], "stature is given twice"),
    (["--dims", "stature,weight", "--coverage", "0"], "strictly between 0 and 1"),
    (["--dims", "stature,weight", "--coverage", "1.5"], "strictly between 0 and 1"),
    (["--dims", "stature,weight,hip_breadth", "--method", "ellipse"],
     "two-dimensional ellipse; 3 key dimensions"),
    (["--dims", "stature,weight", "--method", "ellipse", "--points", "2"],
     "--points must be a whole number from 3"),
])
def test_bad_family_input_is_one_clear_error(tmp_path, capsys, args, message):
    out = tmp_path / "f"
    rc = main(["family", "--model", "female", *args, "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err
    assert err.count("\n") == 1 and err.startswith("bodyshape: error:")
    assert not out.exists()


@pytest.mark.slow  # two solves beyond reach: ~2-3 s
def test_key_dimensions_are_met_first_when_the_others_cannot_all_be():
    from bodyshape_app.model.shape_model import ShapeModel
    from bodyshape_app.model.synthesis import synthesize

    male = ShapeModel.load("male")
    # A short, heavy man with a slim waist: not all three can be had.
    values = {"stature": 1.70, "weight": 120.0, "waist_circumference": 0.75}
    free = synthesize(male, values, exact=True)
    held = synthesize(male, values, exact=True, hold=("stature", "weight"))
    assert free.message and held.message
    assert abs(held.achieved["stature"] - 1.70) <= 1e-3
    assert abs(held.achieved["weight"] - 120.0) <= 0.1
    assert abs(free.achieved["stature"] - 1.70) > 1e-3 or abs(free.achieved["weight"] - 120) > 0.1


def test_an_output_folder_in_use_is_refused_before_any_manikin_is_made(tmp_path, capsys):
    out = tmp_path / "f"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    rc = main(["family", "--model", "female", "--dims", "stature", "-o", str(out), "--force"])
    err = capsys.readouterr()
    assert rc == 2 and "not written by BodyShape" in err.err
    assert "manikin" not in err.out  # refused before the family was made
    assert (out / "notes.txt").read_text() == "mine"
