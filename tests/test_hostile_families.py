"""Hostile accommodation and family input: many limits, bad seeds, absurd coverages, manikins beyond synth's rules, age keys.

Issue 20's items 7 (the share's cost grew exponentially with the limits),
10 (``--seed -1`` was a traceback), 13 (families and ``accommodate -o``
made manikins ``synth`` refuses or would not make) and 15's age family
(missed by 1.5 y without a word).  Each case is built here; the fixed
behaviour is asserted: one line of error and exit 2 where refused, nothing
written, a warning naming each manikin beyond the rules, the coverage the
manikins span.  The fuzz targets (hypothesis) run ``BODYSHAPE_FUZZ_EXAMPLES``
inputs each (default 25).
"""

import csv
import io
import json
import math
import os

import numpy as np
import pytest

from bodyshape_app.model.shape_model import ShapeModel
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bodyshape_app.population import family as family_mod
from bodyshape_app.population.accommodation import accommodation, share_inside
from bodyshape_app.population.limits import check_seed, parse_limits
from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.population.family import check_points, family_models
from bodyshape_app.population.keydims import family_points, moments
from bodyshape_app.population.normal_box import GENZ_DIMENSIONS, genz_share
from bodyshape_app.population.statistics import load_population
from bodyshape_app.core.units import plausible_range
from hostile import assert_clean_exit, run_cli, run_main

EXAMPLES = int(os.environ.get("BODYSHAPE_FUZZ_EXAMPLES", "25"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def population():
    return load_population()


@pytest.fixture(scope="module")
def women():
    return family_models("female")


def _limits(population, k: int, band: bool = False) -> list[str]:
    """``k`` upper limits (the men's 95th percentile) on the first ``k`` variables;
    ``band``: a lower one (the women's 5th) on each as well."""
    hi, lo = population.percentile("male", 95), population.percentile("female", 5)
    out = []
    for i, name in enumerate(population.variables[:k]):
        if band:
            out.append(f"{name}>={lo[i]:.6g}")
        out.append(f"{name}<={hi[i]:.6g}")
    return out


def _rows(folder):
    with open(folder / "family.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _one_error(proc, *words):
    """Exit 2, one ``bodyshape: error:`` line naming every word, no traceback."""
    assert_clean_exit(proc, ok=(2,))
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("bodyshape: error:"), proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


# --- 10: seeds --------------------------------------------------------------

@pytest.mark.parametrize("seed", ["-1", "-9999999999999999999999", str(2 ** 130)])
def test_a_bad_seed_is_one_line_and_exit_2(tmp_path, seed):
    out = tmp_path / "a"
    proc = run_main(main, "accommodate", "--limit", "stature<=1.8", "--seed", seed,
                    "-o", str(out))
    _one_error(proc, "--seed must be a whole number from 0")
    assert not out.exists() and proc.stdout == ""


@pytest.mark.parametrize("seed", [-1, True, 1.5, "3", None, 2 ** 128])
def test_the_api_refuses_a_bad_seed(population, seed):
    limits = parse_limits(["stature<=1.8"], population)
    with pytest.raises(BodyShapeError, match="--seed must be a whole number"):
        accommodation(population, ["female"], limits, seed=seed, survey_draws=0)
    with pytest.raises(BodyShapeError, match="--seed must be a whole number"):
        share_inside(population, "female", limits, seed=seed, survey_draws=0)


def test_large_and_numpy_seeds_are_taken(population):
    limits = parse_limits(["stature<=1.8", "weight<=80"], population)
    assert check_seed(np.int64(7)) == 7
    a = accommodation(population, ["female"], limits, seed=2 ** 100, survey_draws=5)
    assert 0 < a[0].share < 1


# --- 7: many limits ---------------------------------------------------------

def test_beyond_three_dimensions_the_share_is_plain_qmc_and_agrees_with_genz(population):
    # Four limited dimensions: the first the new method takes; Genz's
    # algorithm (the old one) is still quick here to compare with.
    limits = parse_limits(_limits(population, GENZ_DIMENSIONS + 1), population)
    share = share_inside(population, "male", limits, survey_draws=0)
    assert "scrambled Sobol" in share.method
    names = list(dict.fromkeys(lim.name for lim in limits))
    mu, cov = moments(population, "male", names)
    hi = np.array([lim.value for lim in limits])
    old, old_se = genz_share(mu, cov, np.full(len(hi), -np.inf), hi,
                             np.random.default_rng(1))
    assert 0.2 < old < 0.95  # the limits bind
    assert 0 < share.se < 1e-3
    assert abs(share.share - old) < 4 * math.hypot(share.se, old_se)


@pytest.mark.slow
def test_fifty_nine_limits_agree_with_plain_draws(population):
    limits = parse_limits(_limits(population, 59), population)
    share = share_inside(population, "female", limits, seed=5, survey_draws=20)
    names = list(dict.fromkeys(lim.name for lim in limits))
    mu, cov = moments(population, "female", names)
    x = np.random.default_rng(9).multivariate_normal(mu, cov, size=200_000)
    hi = np.array([lim.value for lim in limits])
    p = float(np.mean(np.all(x <= hi, axis=1)))
    se = math.sqrt(p * (1 - p) / len(x))
    assert 0.3 < p < 0.95
    assert abs(share.share - p) < 4 * math.hypot(se, share.se)
    assert 0 < share.se < 1e-3 and share.survey_se > 5 * share.se


def test_the_progress_counts_every_step_to_its_total(population):
    limits = parse_limits(_limits(population, 12), population)
    seen = []
    accommodation(population, ["female", "male"], limits, survey_draws=10,
                  progress=lambda done, total: seen.append((done, total)))
    total = seen[-1][1]
    assert [d for d, _ in seen] == list(range(1, total + 1))
    assert total == 2 * (8 + 10)  # each sex: 8 scrambles, 10 survey draws


@pytest.mark.slow
@pytest.mark.parametrize("k, band", [(16, False), (20, True), (59, False)])
def test_many_limits_finish_with_a_stated_error_in_bounded_memory(k, band):
    # 40 band limits took over 120 s, 59 over 600 s; the timeout only
    # guards against a hang, the cap against the work growing with them.
    population = load_population()
    args = [a for t in _limits(population, k, band) for a in ("--limit", t)]
    proc = run_cli("bodyshape_app.cli", "accommodate", *args, "--json", memory=2 << 30,
                   timeout=300)
    assert_clean_exit(proc, ok=(0,))
    shares = json.loads(proc.stdout)["shares"]
    assert [s["who"] for s in shares] == ["female", "male", "mixed"]
    for s in shares:
        assert 0 < s["share"] < 1 and 0 < s["se"] < 1e-3 and "Sobol" in s["method"]
    assert proc.stderr == ""  # no bar off a terminal
    proc = run_cli("bodyshape_app.cli", "accommodate", *args, timeout=300)
    assert_clean_exit(proc, ok=(0,))
    assert "95 % interval" in proc.stdout and "plain quasi-Monte Carlo" in proc.stdout


def test_a_long_share_shows_a_bar_on_a_terminal(population, monkeypatch):
    from bodyshape_app.cli import family as family_cli

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr(family_cli.sys, "stderr", term)
    monkeypatch.setenv("COLUMNS", "80")
    clock = iter(range(0, 10_000, 2))  # two seconds a step: past the bar's delay
    import tqdm.std

    monkeypatch.setattr(tqdm.std, "time", lambda: next(clock))
    bar = family_cli._Bar("bodyshape: accommodation")
    for done in range(1, 11):
        bar(done, 10)
    bar.close()
    assert "bodyshape: accommodation" in term.getvalue() and "10/10" in term.getvalue()


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 58), st.sampled_from(["<=", ">="]),
                          st.floats(0.2, 3.0)), min_size=1, max_size=12),
       # Text that is no integer is argparse's to refuse (type=int); every
       # integer it passes on is ours.
       st.one_of(st.integers(-2 ** 130, 2 ** 130), st.sampled_from(["-0", "+3", " 7 "])),
       st.sampled_from(["male", "female", "all"]))
def test_fuzz_accommodate_arguments(limits, seed, model):
    population = load_population()
    args = ["accommodate", "--model", model, "--seed", str(seed)]
    for i, op, factor in limits:
        name = population.variables[i]
        value = population.mean("female")[i] * factor
        args += ["--limit", f"{name}{op}{value:.6g}"]
    proc = run_main(main, *args, "--json")
    assert_clean_exit(proc)
    if proc.returncode == 0:
        for s in json.loads(proc.stdout)["shares"]:
            assert 0.0 <= s["share"] <= 1.0 and s["se"] >= 0.0


# --- 13: manikins beyond synth's rules ----------------------------------------

def test_an_absurd_coverage_is_refused_with_the_widest_that_makes_bodies(tmp_path,
                                                                          population,
                                                                          women):
    (tmp_path / "keep.txt").write_text("mine")
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims", "stature,weight",
                    "--coverage", "0.9999999999", "-o", str(out))
    _one_error(proc, "--coverage 0.9999999999", "female_pc1_minus", "weight",
               "which no body has", "at most --coverage")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]
    assert (tmp_path / "keep.txt").read_text() == "mine"
    # The hint is a coverage whose manikins are all bodies; a little more is not.
    widest = float(proc.stderr.split("at most --coverage ")[1].split()[0])
    assert 0.999 < widest < 0.9999999999
    check_points(family_points(population, ["female"], ["stature", "weight"], widest)[1],
                 women)
    with pytest.raises(BodyShapeError, match="no body has"):
        beyond = 1 - (1 - widest) / 2
        check_points(family_points(population, ["female"], ["stature", "weight"],
                                   beyond)[1], women)


def test_a_five_dimension_family_near_full_coverage_is_refused(tmp_path):
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims",
                    "stature,weight,chest_circumference,waist_circumference,hip_circumference",
                    "--coverage", "0.9999", "-o", str(out))
    _one_error(proc, "which no body has", "at most --coverage")
    assert not out.exists()


def test_a_manikin_beyond_the_wall_is_the_closest_plausible_body(tmp_path, women):
    out = tmp_path / "heavy"
    proc = run_main(main, "accommodate", "--model", "female", "--limit", "weight>=150",
                    "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    warned = [ln for ln in proc.stderr.splitlines() if "warning: female_weight_min:" in ln]
    assert any("closest plausible body misses weight" in ln for ln in warned), proc.stderr
    (row,) = _rows(out)
    model = women["female"]
    # Not a 150 kg woman with an 86 cm waist: what synth --exact makes of 150 kg.
    assert 120 < float(row["weight_measured"]) < 149
    assert float(row["waist_circumference_measured"]) > 1.0
    for a in model.attributes:
        value = row.get(f"{a.name}_measured") or row.get(f"{a.name}_predicted")
        rng = plausible_range(a)
        if value and rng:
            assert rng[0] <= float(value) <= rng[1], (a.name, value)


@pytest.mark.slow
def test_a_family_beyond_the_wall_says_the_coverage_its_manikins_span(tmp_path):
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims", "stature,weight",
                    "--coverage", "0.99995", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    err = proc.stderr
    assert "warning: female_pc1_minus: could not meet every request" in err
    assert "outside the population's 1st-99th percentiles" in err
    assert "span" in err and "not the 99.9950 % asked" in err
    rows = {r["id"]: r for r in _rows(out)}
    short = float(rows["female_pc1_minus"]["key_coverage_measured"])
    assert short < 0.99995
    assert float(rows["female_pc1_plus"]["key_coverage_measured"]) == pytest.approx(
        0.99995, abs=2e-6)


def test_an_ordinary_family_spans_its_coverage_without_a_warning(tmp_path):
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "male", "--dims", "stature",
                    "--coverage", "0.9", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    assert "warning" not in proc.stderr
    rows = _rows(out)
    for r in rows[1:]:
        assert float(r["key_coverage_measured"]) == pytest.approx(0.9, abs=2e-3)


@FUZZ
@given(st.one_of(st.floats(min_value=-1.0, max_value=2.0), st.floats(0.99, 1.0),
                 st.sampled_from([math.nan, math.inf, -math.inf])),
       st.lists(st.integers(0, 58), min_size=1, max_size=6, unique=True),
       st.sampled_from(["axes", "ellipse"]))
def test_fuzz_family_coverage(coverage, dims, method):
    # Every coverage is refused in one clear error or gives manikins that
    # are all bodies synth would make (no key value beyond the plausible).
    population = load_population()
    models = family_models("female")
    names = [population.variables[i] for i in dims]
    names = [n for n in names if n in models["female"].attribute_names] or ["stature"]
    try:
        _, points = family_points(population, ["female"], names, coverage, method)
        check_points(points, models)
    except BodyShapeError as exc:
        assert "\n" not in str(exc)
        return
    for p in points:
        for n, v in p.values.items():
            lo, hi = plausible_range(models["female"].attribute(n))
            assert lo <= v <= hi


# --- 15: age ------------------------------------------------------------------

def test_a_family_keyed_on_age_meets_it(tmp_path):
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims", "stature,age",
                    "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    assert "age is" not in proc.stderr  # no miss to warn of
    age = ShapeModel.load("female").attribute("age")
    for r in _rows(out):
        asked = float(r["age_requested"])
        if age.min <= asked <= age.max:
            # Was 1.5 y off; met to 0.01 of age's standard deviation.
            assert abs(float(r["age_predicted"]) - asked) < 0.1, r["id"]
        else:
            # The Gaussian's tail below the survey's youngest: made at the
            # model's people's end, as synth would make it, and said so.
            end = age.min if asked < age.min else age.max
            assert abs(float(r["age_predicted"]) - end) < 0.1, r["id"]
            assert f"{r['id']}: age = " in proc.stderr and "beyond the model's people" \
                in proc.stderr
        assert abs(float(r["stature_measured"]) - float(r["stature_requested"])) < 1e-3


def test_an_age_not_met_is_warned_naming_the_manikin(tmp_path, monkeypatch):
    # No correcting steps: the shape's prediction is left where the first
    # body puts it, and the miss must be said.
    monkeypatch.setattr(family_mod, "DEMOGRAPHIC_STEPS", 0)
    out = tmp_path / "fam"
    proc = run_main(main, "family", "--model", "female", "--dims", "stature,age",
                    "--coverage", "0.9", "-o", str(out))
    assert_clean_exit(proc, ok=(0,))
    rows = {r["id"]: r for r in _rows(out)}
    missed = [i for i, r in rows.items()
              if abs(float(r["age_predicted"]) - float(r["age_requested"])) > 0.1]
    assert missed
    for i in missed:
        line = next(ln for ln in proc.stderr.splitlines() if f"warning: {i}: age " in ln)
        # A miss within the model's people's ages, or an age beyond them made at their end.
        assert ("as the shape predicts it" in line and "asked" in line) or \
            "beyond the model's people" in line
