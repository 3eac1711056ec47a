"""Accommodation: the share inside design limits, checked against closed forms and Monte Carlo."""

import csv
import json
import math

import numpy as np
import pytest

from bodyshape_app.population.accommodation import accommodation, boundary_points, share_inside
from bodyshape_app.population.limits import parse_limits
from bodyshape_app.cli.commands import main
from bodyshape_app.population.statistics import load_population


@pytest.fixture(scope="module")
def population():
    return load_population()


def _stats(population, sex, names):
    idx = [population.index(n) for n in names]
    return population.mean(sex)[idx], population.cov(sex)[np.ix_(idx, idx)]


def _monte_carlo(population, sex, limits, n=1_000_000, seed=11):
    """Share of ``n`` people drawn from the normal inside the limits, and its SE."""
    names = list(dict.fromkeys(lim.name for lim in limits))
    mu, cov = _stats(population, sex, names)
    x = np.random.default_rng(seed).multivariate_normal(mu, cov, size=n)
    inside = np.ones(n, bool)
    for lim in limits:
        col = x[:, names.index(lim.name)]
        inside &= col <= lim.value if lim.op == "<=" else col >= lim.value
    p = inside.mean()
    return p, math.sqrt(p * (1 - p) / n)


def test_one_limit_at_the_mean_plus_one_sd_is_84_13_percent(population, capsys):
    # The normal's sd is the covariance's (the stored std is rounded apart).
    mu, sd = population.mean("female")[0], math.sqrt(population.cov("female")[0, 0])
    assert population.variables[0] == "stature"
    limit = f"stature<={float(mu + sd)!r}"
    assert main(["accommodate", "--model", "female", "--limit", limit, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (share,) = out["shares"]
    # Phi(1) = (1 + erf(1 / sqrt 2)) / 2 = 0.841344746...
    assert share["share"] == pytest.approx(0.5 * (1 + math.erf(1 / math.sqrt(2))), abs=1e-9)
    assert share["se"] == 0.0 and "closed form" in share["method"]
    # The survey's error: the delta method's sd of Phi((c - mu^) / sd^) at z = 1.
    delta = math.exp(-0.5) / math.sqrt(2 * math.pi) * math.sqrt(1.5 / population.n("female"))
    assert share["survey_se"] == pytest.approx(delta, rel=0.2)
    assert main(["accommodate", "--model", "female", "--limit", limit]) == 0
    assert "84.13 %" in capsys.readouterr().out


def test_two_limits_agree_with_a_million_draws(population):
    limits = parse_limits(["stature<=1.75", "hip_breadth<=0.32"], population)
    share = share_inside(population, "male", limits, survey_draws=0)
    p, se = _monte_carlo(population, "male", limits)
    assert 0.2 < share.share < 0.9  # both limits bind
    assert abs(share.share - p) < 4 * se
    assert "bivariate" in share.method


def test_three_dimensions_agree_with_a_million_draws(population):
    limits = parse_limits(["stature>=1.55", "stature<=1.75", "weight<=80", "hip_breadth<=0.32"],
                          population)
    share = share_inside(population, "female", limits, survey_draws=0)
    p, se = _monte_carlo(population, "female", limits)
    assert abs(share.share - p) < 4 * math.hypot(se, share.se)
    assert 0 < share.se < 1e-4 and "quasi-Monte Carlo" in share.method


def test_the_mix_weighs_the_sexes(population, capsys):
    args = ["accommodate", "--limit", "stature<=1.80", "--mix", "male=0.3,female=0.7", "--json"]
    assert main(args) == 0
    shares = {s["who"]: s for s in json.loads(capsys.readouterr().out)["shares"]}
    assert shares["mixed"]["share"] == pytest.approx(
        0.3 * shares["male"]["share"] + 0.7 * shares["female"]["share"], abs=1e-12)
    assert shares["male"]["share"] < shares["female"]["share"]


def test_boundary_manikins_are_the_most_likely_points_on_each_limit(population):
    limits = parse_limits(["stature<=1.80", "hip_breadth<=0.32"], population)
    points = boundary_points(population, "male", limits)
    assert [p.id for p in points] == ["male_stature_max", "male_hip_breadth_max"]
    mu, cov = _stats(population, "male", ["stature", "hip_breadth"])
    prec = np.linalg.inv(cov)
    rng = np.random.default_rng(2)
    for p, lim, other in zip(points, limits, limits[::-1]):
        x = np.array([p.values["stature"], p.values["hip_breadth"]])
        assert p.values[lim.name] == pytest.approx(lim.value)
        assert p.values[other.name] <= other.value + 1e-9  # inside the other limit
        # No point of the face (this limit, within the other) is more likely.
        j = ["stature", "hip_breadth"].index(other.name)
        face = np.tile(x, (500, 1))
        face[:, j] = rng.uniform(mu[j] - 4 * math.sqrt(cov[j, j]), other.value, 500)
        d, d0 = face - mu, x - mu
        assert np.all(np.einsum("ij,jk,ik->i", d, prec, d) >= d0 @ prec @ d0 - 1e-9)
    # The tall man's expected hip breadth is within its limit: the plain conditional.
    i = 0
    expected = mu[1] + cov[1, i] / cov[i, i] * (1.80 - mu[0])
    assert points[0].values["hip_breadth"] == pytest.approx(expected)
    # The wide-hipped man is expected taller than 1.80 m: held at that limit.
    assert points[1].values["stature"] == pytest.approx(1.80)


@pytest.mark.slow
def test_accommodate_writes_the_limit_manikins_as_a_family(tmp_path, capsys):
    out = tmp_path / "limits"
    rc = main(["accommodate", "--model", "female", "--units", "cm", "--limit", "stature<=175",
               "--limit", "hip_breadth<=32", "--no-exact", "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "stature <= 175.0 cm" in text and "female" in text
    with open(out / "family.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["id"] for r in rows] == ["female_stature_max", "female_hip_breadth_max"]
    assert float(rows[0]["stature_requested"]) == pytest.approx(1.75)
    assert (out / "family.png").stat().st_size > 0 and (out / "female_stature_max.ply").exists()


def test_accommodation_is_seeded(population):
    limits = parse_limits(["stature<=1.75", "weight<=80", "hip_breadth<=0.32"], population)
    a = accommodation(population, ["female", "male"], limits, seed=3, survey_draws=20)
    b = accommodation(population, ["female", "male"], limits, seed=3, survey_draws=20)
    assert a == b and len(a) == 3 and a[-1].who == "mixed"


@pytest.mark.parametrize("args, message", [
    (["--limit", "stature<1.9"], "--limit expects NAME<=VALUE or NAME>=VALUE"),
    (["--limit", "stature=1.9"], "--limit expects NAME<=VALUE or NAME>=VALUE"),
    (["--limit", "stature<=tall"], "not a number"),
    (["--limit", "wingspan<=1.9"], "unknown population variable 'wingspan'"),
    (["--limit", "stature<=190"], "did you mean --units cm?"),
    (["--limit", "stature<=1.9", "--limit", "stature<=1.8"], "stature has two limits <="),
    (["--limit", "stature>=1.9", "--limit", "stature<=1.8"], "leave no one inside"),
    (["--limit", "stature<=1.9", "--mix", "male=0.5,female=0.4"], "sum to 0.9, not 1"),
    (["--limit", "stature<=1.9", "--mix", "male=0.5,other=0.5"], "unknown sex 'other'"),
    (["--limit", "stature<=1.9", "--mix", "male:1"], "--mix expects SEX=SHARE"),
    (["--model", "male", "--limit", "stature<=1.9", "--mix", "male=1"], "--mix weighs"),
    ([], "give at least one --limit"),
])
def test_bad_accommodate_input_is_one_clear_error(tmp_path, capsys, args, message):
    out = tmp_path / "a"
    rc = main(["accommodate", *args, "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err
    assert err.count("\n") == 1 and err.startswith("bodyshape: error:")
    assert not out.exists()
