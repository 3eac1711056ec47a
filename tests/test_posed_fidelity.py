"""``bodyshape-build evaluate --ansur-*``: the seated and reach measurements of held-out people."""

import csv

import pytest

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.posture.posed_measures import POSED_MEASUREMENTS, posed_measure
from model_builder.evaluate.posed import posed_dict, posed_fidelity, posed_markdown
from model_builder.population import holdout_mask
from test_fidelity import _survey_csv

N_PEOPLE = 120
#: The survey's people sit this much taller than the model's bodies of
#: their stature and weight do (m): case (a)'s bias, known.
OFFSET = 0.005


@pytest.fixture(scope="module")
def male():
    return ShapeModel.load("male")


@pytest.fixture(scope="module")
def survey(tmp_path_factory, male):
    """A survey whose posed values are the model's own bodies' (of each person's
    stature and weight), sitting height OFFSET taller."""
    d = tmp_path_factory.mktemp("posed_survey")
    plain = d / "plain.csv"
    ids, values = _survey_csv(plain, male, N_PEOPLE, seed=5)
    rows = list(csv.reader(plain.open()))
    posed = []
    for i in range(N_PEOPLE):
        body = synthesize(male, {"stature": float(values["stature"][i]),
                                 "weight": float(values["weight"][i])})
        got = posed_measure(body.vertices)
        got["sitting_height"] += OFFSET
        posed.append([f"{1000 * got[m.name]:.4f}" for m in POSED_MEASUREMENTS])
    path = d / "ANSUR_II_MALE.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(rows[0] + [m.ansur for m in POSED_MEASUREMENTS])
        for row, extra in zip(rows[1:], posed):
            w.writerow(row + extra)
    return path, plain, ids


@pytest.mark.slow
def test_held_out_people_posed_beside_the_linear_limit(male, survey):
    path, _, ids = survey
    pf = posed_fidelity(male, {"male": path})
    assert len(pf.truth) == holdout_mask(ids).sum()
    rep = posed_dict(pf)
    a = rep["cases"]["a"]["measurements"]
    # From stature and weight the body is the survey's own, sitting OFFSET lower.
    assert a["sitting_height"]["bias_mm"] == pytest.approx(-1000 * OFFSET, abs=0.01)
    assert a["sitting_height"]["mae_mm"] == pytest.approx(1000 * OFFSET, abs=0.01)
    assert a["knee_height_sitting"]["mae_mm"] == pytest.approx(0, abs=0.01)
    for row in a.values():
        assert row["ratio"] == pytest.approx(row["mae_mm"] / row["linear_mae_mm"])
        assert sum(t["n"] for t in row["terciles"]) == row["n"] == len(pf.truth)
    assert a["knee_height_sitting"]["meets"] and not a["sitting_height"]["meets"]
    text = "\n".join(posed_markdown(rep))
    assert "## 7. Seated and reach" in text
    assert all(f"| {m.name} |" in text for m in POSED_MEASUREMENTS)


def test_a_survey_without_the_seated_columns_is_one_clear_error(male, survey):
    _, plain, _ = survey
    with pytest.raises(BodyShapeError, match="lacks the column 'sittingheight'"):
        posed_fidelity(male, {"male": plain})
    with pytest.raises(BodyShapeError, match="no survey table of the model's sex"):
        posed_fidelity(male, {"female": plain})
