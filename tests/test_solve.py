"""The exact-measurement solver: requests met on the mesh, plausibly."""

import numpy as np
import pytest

from bodyshape_app.cli.commands import main
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.io.meshes import read_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.solver import solve_exact
from bodyshape_app.model.edit import edit_body
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.core.vocabulary import BY_NAME


@pytest.fixture(scope="module")
def female():
    return ShapeModel.load("female")


def _requests(model, n, size, seed):
    """Requests inside the population's 5th-95th percentiles."""
    from bodyshape_app.population.statistics import load_population

    pop = load_population()
    rng = np.random.default_rng(seed)
    names = [a.name for a in model.attributes if a.measured]
    out = []
    while len(out) < n:
        x = pop.sample(model.metadata["sex"], 1, rng)[0]
        sub = rng.choice(names, size=size, replace=False)
        req = {k: float(x[pop.index(k)]) for k in sub}
        if all(model.attribute(k).percentile(5) <= v <= model.attribute(k).percentile(95)
               for k, v in req.items()):
            out.append(req)
    return out


@pytest.mark.slow
def test_requests_are_met_exactly(female):
    for req in _requests(female, 8, 5, seed=11):
        linear = synthesize(female, req)
        exact = synthesize(female, req, exact=True)
        assert not exact.message
        for k, v in req.items():
            tol = 0.1 if k == "weight" else 1e-3
            assert abs(exact.achieved[k] - v) < tol, (k, v, exact.achieved[k])
        # The unrequested measurements stay near the trend's answer.
        for k in female.attribute_names:
            if k not in req and k != "weight" and female.attribute(k).measured:
                assert abs(exact.achieved[k] - linear.achieved[k]) < 0.02, k


def test_jacobian_chain_matches_finite_differences(female):
    # float64 bodies here: the model's float32 synthesis would drown the
    # finite differences in rounding.
    def body(w):
        return (female.mean + w @ female.components).reshape(-1, 3)

    w = female.stdev * 0.3
    names = ["waist_circumference", "weight", "arm_length", "thigh_circumference"]
    vals, jac = female.measurer.evaluate(body(w), names=names)
    Jw = jac.reshape(len(names), -1) @ female.components.T
    for j in (0, 3, 17):
        h = 1e-3 * female.stdev[j]
        e = np.zeros_like(w)
        e[j] = h
        up, _ = female.measurer.evaluate(body(w + e), jacobian=False, names=names)
        dn, _ = female.measurer.evaluate(body(w - e), jacobian=False, names=names)
        np.testing.assert_allclose(Jw[:, j], (up - dn) / (2 * h), rtol=1e-3, atol=1e-7)


def test_hold_is_exact(female):
    start = synthesize(female, {"stature": 1.64, "weight": 66.0})
    # Every essential measurement held (a model of all 58 has more of them
    # than components: they cannot all be held at once).
    others = [a.name for a in female.attributes if a.measured and a.name != "hip_breadth"
              and BY_NAME[a.name].group == "essentials"]
    target = start.achieved["hip_breadth"] + 0.02
    edited = edit_body(female, start.vertices, {"hip_breadth": target}, hold=others,
                       exact=True)
    assert edited.achieved["hip_breadth"] == pytest.approx(target, abs=1e-3)
    for n in others:
        tol = 0.1 if n == "weight" else 1e-3
        assert abs(edited.achieved[n] - start.achieved[n]) < tol, n


def test_unreachable_request_ends_plausible_with_a_message(female):
    req = {"stature": 1.95, "shoulder_breadth": 0.30, "hip_breadth": 0.36}
    res = solve_exact(female, req, female.predict_weights(req))
    assert res.unmet and set(res.unmet) <= set(req)
    assert "could not meet" in res.message
    assert female.typicality(res.weights) < 0.9999
    assert np.all(np.abs(res.weights / female.stdev) < 4.5)


def test_demographic_attributes_are_refused():
    from bodyshape_app.core.errors import BodyShapeError

    model = ShapeModel.load("all")
    with pytest.raises(BodyShapeError, match="not measurable"):
        solve_exact(model, {"sex": 1.0}, np.zeros(model.n_components))
    body = synthesize(model, {"sex": 1.0, "stature": 1.80}, exact=True)
    assert body.achieved["stature"] == pytest.approx(1.80, abs=1e-3)


def test_cli_exact(tmp_path):
    out = tmp_path / "b.ply"
    assert main(["synth", "--model", "male", "--set", "stature=1.82", "--set",
                 "waist_circumference=0.85", "--set", "weight=78", "--exact", "-o", str(out)]) == 0
    m = measure(read_mesh(out)[0])
    assert m["stature"] == pytest.approx(1.82, abs=1e-3)
    assert m["waist_circumference"] == pytest.approx(0.85, abs=1e-3)
    assert m["weight"] == pytest.approx(78, abs=0.1)


def test_a_trial_body_no_tape_goes_round_is_a_rejected_step(female, monkeypatch):
    # A trial step can go so far that a cross-section loses its loop (seen
    # on held-out survey women asked for all twelve): that step is rejected
    # and halved like any worse one, not an error for the user.
    from bodyshape_app.core.errors import BodyShapeError

    req = {"stature": 1.70, "weight": 75.0, "waist_circumference": 0.90}
    measurer = female.measurer
    real = type(measurer).evaluate
    calls = {"trials": 0}

    def flaky(self, v, jacobian=True, names=None):
        if not jacobian:
            calls["trials"] += 1
            if calls["trials"] % 3 == 1:  # every third trial fails
                raise BodyShapeError("hip_circumference: no cross-section loop of the "
                                     "expected kind")
        return real(self, v, jacobian=jacobian, names=names)

    monkeypatch.setattr(type(measurer), "evaluate", flaky)
    res = solve_exact(female, req, female.predict_weights(req))
    assert calls["trials"] > 1
    for k, v in req.items():
        assert res.achieved[k] == pytest.approx(v, abs=0.1 if k == "weight" else 1e-3), k


def test_requests_along_a_curving_surface_path_are_met():
    # A short trunk's vertical girth with an average waist back length: the
    # step back towards the linear answer overshot the back's length by a
    # centimetre each time (the path curves), and 60 iterations ended 8 cm
    # off the girth; the plain Gauss-Newton step meets both in a few.
    male = ShapeModel.load("male")
    req = {"vertical_trunk_circumference": 1.546, "waist_back_length": 0.4612}
    res = solve_exact(male, req, male.predict_weights(req))
    assert not res.unmet
    for k, v in req.items():
        assert abs(res.achieved[k] - v) < 1e-4, k
