"""Exploring the population: conditionals, fits, trend strips, predict/trend commands."""

import json

import numpy as np
import pytest

from bodyshape_app.population import explore
from bodyshape_app.cli.commands import main
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.core.vocabulary import BY_NAME


@pytest.fixture(scope="module")
def male():
    return ShapeModel.load("male")


def test_conditional_matches_the_survey_within_sampling_error(male):
    from bodyshape_app.population.statistics import load_population

    pop = load_population()
    for given in ({"stature": 1.80, "weight": 80.0}, {"stature": 1.65},
                  {"waist_circumference": 1.05}, {"hip_breadth": 0.30, "age": 40.0}):
        mean, sd = explore.conditional(male, given)
        pm, pc = pop.conditional("male", given)
        n = male.metadata["n_subjects"]
        # Standard error of a regression's prediction grows with the distance
        # of the given values from the mean: sd * sqrt((1 + d^2) / n).
        g = [pop.index(k) for k in given]
        dg = np.array(list(given.values())) - pop.mean("male")[g]
        d2 = float(dg @ np.linalg.solve(pop.cov("male")[np.ix_(g, g)], dg))
        checked = 0
        for i, name in enumerate(pop.variables):
            if name not in mean:
                continue   # a survey measurement the model was not built on
            if male.attribute(name).approximate:
                # MakeHuman cannot carry some measurements as the survey's
                # people do (its heads are 16 mm longer, ...): the model marks
                # them approximate, with their miss; every other one (the
                # essentials and the faithful rest) it must follow.
                continue
            if name in given:
                assert mean[name] == given[name] and sd[name] == 0
                continue
            psd = float(np.sqrt(pc[i, i]))
            # The corpus is a sample of n people: allow 4 standard errors
            # of its conditional mean and a 35 % error on its spread.  Beyond
            # the twelve essentials the corpus is faithful on its median miss
            # but may carry a bias, which the model file records (the mean
            # miss, shown by `bodyshape info`; lower thigh girth +5.7 mm): the
            # model follows the survey within that too.
            allowed = 4 * psd * np.sqrt((1 + d2) / n)
            miss = male.attribute(name).corpus_miss
            if name in BY_NAME and BY_NAME[name].group != "essentials" and miss:
                allowed += abs(miss["mean"])
            assert abs(mean[name] - pm[i]) < allowed, (given, name)
            assert 0.65 < sd[name] / psd < 1.35, (given, name)
            checked += 1
        # Every faithful measurement the model carries, not only the twelve.
        faithful = [a for a in male.attributes if not a.approximate
                    and a.name in pop.variables and a.name not in given]
        assert checked == len(faithful) > 12


def test_fits_and_variance_explained(male):
    fig2 = explore.component_fit(male, 0, "stature")
    assert fig2.r2 > 0.9  # the first component is mostly stature (the paper's Fig. 2)
    fit = explore.attribute_fit(male, "stature", "leg_length")
    assert fit.slope > 0 and fit.r2 > 0.6
    c = explore.correlation_matrix(male)
    assert np.allclose(np.diag(c), 1) and np.allclose(c, c.T)
    assert explore.shape_variance_explained(male, "stature") > 0.5
    assert explore.shape_variance_explained(male, "head_breadth") < 0.2


def test_trend_bodies_follow_or_hold(male):
    follow = explore.trend_bodies(male, "stature", n=3)
    held = explore.trend_bodies(male, "stature", n=3, hold={"weight": 85.0}, exact=True)
    wf = [measure(v)["weight"] for _, v in follow]
    wh = [measure(v)["weight"] for _, v in held]
    assert wf[2] - wf[0] > 10  # following the trend: taller is heavier
    assert max(wh) - min(wh) < 0.2  # held
    st = [measure(v)["stature"] for _, v in held]
    assert st == sorted(st) and st[0] == pytest.approx(male.attribute("stature").percentile(5),
                                                       abs=1e-3)


def test_predict_command(capsys):
    assert main(["predict", "--model", "male", "--set", "stature=1.80", "--set", "weight=80",
                 "--json", "--population"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["weight"]["sd"] == 0 and out["leg_length"]["sd"] > 0
    assert out["leg_length"]["mean"] == pytest.approx(out["leg_length"]["population_mean"],
                                                      abs=0.01)
    assert main(["predict", "--model", "male"]) == 2
    assert main(["predict", "--model", "all", "--set", "stature=1.7", "--population"]) == 2


def test_trend_command(tmp_path, capsys):
    out = tmp_path / "strip.png"
    assert main(["trend", "stature", "--model", "female", "--hold", "weight", "-n", "3",
                 "-o", str(out)]) == 0
    assert "held: weight" in capsys.readouterr().err
    from PIL import Image

    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    skin = np.abs(img - [212, 173, 143]).sum(axis=2) < 90
    assert img.shape[1] > img.shape[0] and skin.mean() > 0.02
    assert main(["trend", "stature", "--model", "female", "--hold", "stature",
                 "-o", str(tmp_path / "x.png")]) == 2
    assert main(["trend", "elbow", "-o", str(tmp_path / "y.png")]) == 2
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "y.png").exists()
