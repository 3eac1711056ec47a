"""Exact edits of individuals: held values hold, requests never overshoot.

The individuals are built away from the population's mean (at the 5th and
95th percentiles, pushed out along random components to or beyond the
plausibility wall, with smooth detail outside the model added, as a fitted
scan has), since that is where a wall centred on the mean used to move what
was held.
"""

import numpy as np
import pytest
from scipy.optimize import minimize

from bodyshape_app.model import solver as solve
from bodyshape_app.cli.commands import main
from bodyshape_app.measurement.measurer import measure
from bodyshape_app.io.meshes import read_mesh, write_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.app.session import read_session
from bodyshape_app.model.solver import ATTRIBUTE_LIMIT, COMPONENT_LIMIT, solve_exact, wall_radius
from bodyshape_app.app.state import AppState
from bodyshape_app.model.edit import edit_body
from bodyshape_app.model.synthesis import synthesize
from bodyshape_app.core.vocabulary import BY_NAME


@pytest.fixture(scope="module")
def female():
    return ShapeModel.load("female")


@pytest.fixture(scope="module")
def male():
    return ShapeModel.load("male")


def _individual(model, values, seed, norm, detail=0.003):
    """A body with ``values``, pushed out to Mahalanobis ``norm``, plus smooth
    detail of about ``detail`` metres that the model cannot represent."""
    rng = np.random.default_rng(seed)
    base = synthesize(model, values).weights / model.stdev
    d = rng.normal(size=model.n_components)
    d -= d @ base / (base @ base) * base if base @ base > 0 else 0.0
    # The norm is reached along d, orthogonal to the body's own direction.
    extra = np.sqrt(max(norm ** 2 - base @ base, 0.0))
    z = base + extra * d / np.linalg.norm(d)
    v = model.vertices(z * model.stdev)
    bumps = sum(np.sin(v @ rng.normal(scale=8.0, size=3) + rng.uniform(0, 2 * np.pi))[:, None]
                * rng.normal(size=3) for _ in range(6))
    return v + detail * bumps / 6


def _individuals(model):
    p5 = {"stature": model.attribute("stature").percentile(5),
          "weight": model.attribute("weight").percentile(5)}
    p95 = {"stature": model.attribute("stature").percentile(95),
           "weight": model.attribute("weight").percentile(95)}
    r = wall_radius(model.n_components)
    return {"5th, at the wall": _individual(model, p5, 1, r),
            "95th, beyond the wall": _individual(model, p95, 2, r + 1.5),
            "scan-like 157.6 cm": _individual(model, {"stature": 1.576, "weight": 57.7}, 3,
                                              r + 0.8)}


@pytest.fixture(scope="module")
def individuals(female):
    return _individuals(female)


def test_individuals_lie_away_from_the_mean(female, individuals):
    for label, v in individuals.items():
        assert female.mahalanobis(female.project(v)) > 0.95 * wall_radius(female.n_components)


@pytest.mark.parametrize("label", ["5th, at the wall", "95th, beyond the wall",
                                   "scan-like 157.6 cm"])
def test_held_stature_holds_while_weight_moves(female, individuals, label):
    v = individuals[label]
    before = measure(v)
    for gain in (8.0, -6.0):
        target = before["weight"] + gain
        body = edit_body(female, v, {"weight": target}, hold=["stature"], exact=True)
        after = measure(body.vertices)
        assert abs(after["stature"] - before["stature"]) < 1e-3, (label, gain)
        assert abs(after["weight"] - target) < 0.1, (label, gain)
        assert not body.message


def test_held_values_hold_when_the_request_is_beyond_reach(female, individuals):
    v = individuals["scan-like 157.6 cm"]
    before = measure(v)
    target = before["weight"] + 150.0
    body = edit_body(female, v, {"weight": target}, hold=["stature", "hip_breadth"],
                     exact=True)
    after = measure(body.vertices)
    assert abs(after["stature"] - before["stature"]) < 1e-3
    assert abs(after["hip_breadth"] - before["hip_breadth"]) < 1e-3
    # The request moved as far as is plausible, short of the target.
    assert before["weight"] + 5 < after["weight"] < target
    assert "weight" in body.message and "stature" not in body.message


def test_a_request_beyond_the_wall_falls_short_never_over(male):
    base = measure(male.vertices(np.zeros(male.n_components)))["weight"]
    for target in (130.0, 250.0):
        body = synthesize(male, {"weight": target}, exact=True)
        got = measure(body.vertices)["weight"]
        assert got <= target + 0.01, target
        assert got > base + 20, target  # it went towards the request
    body = synthesize(male, {"weight": 250.0}, exact=True)
    assert body.message and "weight by -" in body.message


def test_several_requests_beyond_reach_each_stop_between_start_and_target(female):
    req = {"stature": 1.95, "shoulder_breadth": 0.30, "hip_breadth": 0.36}
    start = measure(female.vertices(np.zeros(female.n_components)))
    res = solve_exact(female, req, female.predict_weights(req))
    assert res.unmet
    for k, t in req.items():
        lo, hi = sorted((start[k], t))
        assert lo - 1e-4 <= res.achieved[k] <= hi + 1e-4, k


def test_app_drag_with_a_loaded_individual_keeps_what_is_held(female, individuals, tmp_path):
    path = tmp_path / "scan.ply"
    write_mesh(path, individuals["95th, beyond the wall"], female.faces)
    state = AppState(female)
    state.load_individual(path)
    stature = state.measured["stature"]
    weight = state.measured["weight"]
    state.set_hold("stature", True)
    state.begin_edit()
    for step in range(1, 9):  # a slider dragged up 8 kg, 1 kg a frame
        state.set_value("weight", weight + step, remeasure=False)
    state.remeasure()
    assert state.exact
    assert abs(state.measured["stature"] - stature) < 1e-3
    assert abs(state.measured["weight"] - (weight + 8)) < 0.1
    assert abs(measure(state.vertices())["stature"] - stature) < 1e-3


def test_cli_edit_holds_and_measure_agrees(female, individuals, tmp_path, capsys):
    scan = tmp_path / "fitted.ply"
    write_mesh(scan, individuals["scan-like 157.6 cm"], female.faces)
    before = measure(read_mesh(scan)[0])
    out = tmp_path / "edited.ply"
    for weight in (before["weight"] + 8, before["weight"] + 12):
        assert main(["edit", str(scan), "--model", "female", "--set", f"weight={weight}",
                     "--hold", "stature", "--exact", "-o", str(out)]) == 0
        assert "could not meet" not in capsys.readouterr().err
        after = measure(read_mesh(out)[0])
        assert abs(after["stature"] - before["stature"]) < 1e-3
        assert abs(after["weight"] - weight) < 0.1


def test_cli_synth_beyond_the_wall_undershoots(tmp_path, capsys):
    # 240 kg: past what the male model can make plausibly (~227 kg), yet
    # inside what the CLI accepts as a weight at all (values past twice the
    # 99th percentile are refused as slips).
    out = tmp_path / "big.ply"
    assert main(["synth", "--model", "male", "--set", "weight=240", "--exact",
                 "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "could not meet" in err and "weight by -" in err
    assert measure(read_mesh(out)[0])["weight"] < 240


# ----------------------------------------------------------------------
# Beyond reach: the closest plausible body, not merely the last one on a path.

def _miss(model, achieved, targets, hold=()):
    """Total scaled miss of the requests (0.1 mm or 0.01 kg = 1)."""
    return float(np.sqrt(sum(((achieved[n] - t) / BY_NAME[n].tolerance.exact) ** 2
                              for n, t in targets.items() if n not in hold)))


def _slab(model):
    """(P, L): every measured attribute within ATTRIBUTE_LIMIT of its spread,
    ``|P z| <= L`` (from the average; the inverse regression's slopes)."""
    idx = [i for i, a in enumerate(model.attributes) if a.measured]
    P = model.attribute_slopes[idx] / model.train_attributes[:, idx].std(axis=0)[:, None]
    return P, np.full(len(idx), ATTRIBUTE_LIMIT)


def _inside_wall(model, weights, reference):
    z = (weights - reference) / model.stdev
    P, L = _slab(model)
    return (np.linalg.norm(z) <= wall_radius(model.n_components) * (1 + 1e-9)
            and np.max(np.abs(z)) <= COMPONENT_LIMIT * (1 + 1e-9)
            and np.all(np.abs(P @ z) <= L * (1 + 1e-9)))


def _path_stop(monkeypatch, *args, **kwargs):
    """What the solver gives without its refinement: the better of the path's
    last plausible point and the (plausible) start."""
    with monkeypatch.context() as m:
        m.setattr(solve, "_refine", lambda p, z, v, vals, *a, **k: (z, v, vals, 0))
        return solve_exact(*args, **kwargs)


def _heaviest_plausible(model):
    """The heaviest body inside the wall, by an independent optimiser."""
    sigma = model.stdev
    comps = (model.components * sigma[:, None]).T
    r = wall_radius(model.n_components)

    def f(z):
        vals, jac = model.measurer.evaluate(model.vertices(z * sigma), jacobian=True,
                                            names=["weight"])
        return -vals[0], -(jac.reshape(1, -1) @ comps)[0]

    P, L = _slab(model)
    sol = minimize(f, np.zeros(model.n_components), jac=True, method="SLSQP",
                   bounds=[(-COMPONENT_LIMIT, COMPONENT_LIMIT)] * model.n_components,
                   constraints=[{"type": "ineq", "fun": lambda z: r ** 2 - z @ z,
                                 "jac": lambda z: -2 * z},
                                {"type": "ineq", "fun": lambda z: L - P @ z, "jac": lambda z: -P},
                                {"type": "ineq", "fun": lambda z: L + P @ z, "jac": lambda z: P}],
                   options={"maxiter": 200, "ftol": 1e-10})
    return -sol.fun


@pytest.mark.slow
def test_a_weight_beyond_reach_gives_the_heaviest_plausible_body(male, monkeypatch):
    req = {"weight": 250.0}
    start = male.predict_weights(req)
    origin = measure(male.vertices(np.zeros(male.n_components)))["weight"]
    res = solve_exact(male, req, start)
    got = measure(res.vertices)["weight"]
    assert _inside_wall(male, res.weights, np.zeros(male.n_components))
    assert origin < got <= 250.0 + 0.01 and res.unmet
    # As heavy as any plausible male body (give or take the wall's margin),
    # not where the straight path from the average first hit the wall.
    assert got > _heaviest_plausible(male) - 0.5
    stop = _path_stop(monkeypatch, male, req, start)
    # (the slabs stop the straight path a dozen kilograms lighter)
    assert got > measure(stop.vertices)["weight"] + 5
    if _inside_wall(male, start, np.zeros(male.n_components)):
        assert abs(got - 250) <= abs(measure(male.vertices(start))["weight"] - 250)


@pytest.mark.slow
def test_a_plausible_start_is_never_bettered_by_a_worse_result(male, monkeypatch):
    # A plausible start for a 250 kg request heavier than where the path from
    # the average stops: the answer may be no further from 250 kg than the start.
    lighter = _path_stop(monkeypatch, male, {"weight": 250.0},
                         male.predict_weights({"weight": 250.0})).achieved["weight"]
    between = 0.5 * (lighter + _heaviest_plausible(male))
    start = solve_exact(male, {"weight": between}, male.predict_weights({"weight": between}))
    assert start.achieved["weight"] > lighter + 1.0
    assert not start.unmet and _inside_wall(male, start.weights, np.zeros(male.n_components))
    stop = _path_stop(monkeypatch, male, {"weight": 250.0}, start.weights)
    assert stop.achieved["weight"] == pytest.approx(start.achieved["weight"], abs=1e-6)
    res = solve_exact(male, {"weight": 250.0}, start.weights)
    assert start.achieved["weight"] <= res.achieved["weight"] <= 250.0 + 0.01


def test_conflicting_requests_on_an_individual_end_at_the_closest_plausible_body(
        female, individuals, monkeypatch):
    # Much heavier with narrower hips and shoulders, stature held: beyond reach.
    v = individuals["scan-like 157.6 cm"]
    w = female.project(v)
    offset = v - female.vertices(w)
    current = female.attributes_of(w, v)
    before = measure(v)
    changes = {"weight": before["weight"] + 60, "hip_breadth": before["hip_breadth"] - 0.06,
               "shoulder_breadth": before["shoulder_breadth"] - 0.05}
    hold = ["stature"]
    start = female.edit(w, changes, current, hold=hold)
    targets = {"stature": current["stature"], **changes}
    args = (female, targets, start)
    kwargs = {"offset": offset, "hold": hold, "origin": w}
    res = solve_exact(*args, **kwargs)
    after = measure(res.vertices)
    assert res.unmet and set(res.unmet) <= set(changes)
    assert abs(after["stature"] - before["stature"]) < 1e-3
    assert _inside_wall(female, res.weights, w)  # the wall is centred on the individual
    for n, t in changes.items():  # each falls short or is met, never overshoots
        lo, hi = sorted((before[n], t))
        slack = 0.01 if n == "weight" else 1e-4
        assert lo - slack <= after[n] <= hi + slack, n
    miss = _miss(female, after, targets, hold)
    stop = _path_stop(monkeypatch, *args, **kwargs)
    assert miss <= _miss(female, measure(stop.vertices), targets, hold) + 1e-6
    assert miss < 0.9 * _miss(female, measure(stop.vertices), targets, hold)
    if _inside_wall(female, start, w):
        assert miss <= _miss(female, measure(female.vertices(start) + offset), targets, hold)


def test_app_repeating_a_request_beyond_reach_on_a_loaded_individual_goes_no_further(
        female, individuals, tmp_path):
    # The wall is centred on the individual as loaded (the state remembers
    # its weights), not on the body the last edit left: asking again for
    # what could not be reached leaves the body where it stopped.
    path = tmp_path / "scan.ply"
    write_mesh(path, individuals["5th, at the wall"], female.faces)
    state = AppState(female)
    state.load_individual(path)
    np.testing.assert_allclose(state.reference, state.weights)
    # +150 kg: beyond what the female model can make from this body.
    target = state.measured["weight"] + 150.0
    state.set_value("weight", target, undoable=True)
    assert state.message and "weight by -" in state.message
    # Repeats refine from where the last one stopped: they may settle about a
    # tenth of a kilogram apart on the wall (of a ~100 kg change), never further out.
    first, weights = state.measured["weight"], state.weights.copy()
    assert first < target
    for _ in range(2):
        state.set_value("weight", target, undoable=True)
        assert state.message
        assert state.measured["weight"] == pytest.approx(first, abs=0.5)
        # Still inside the wall centred on the body as loaded (a wall centred
        # on each edit's result would let every repeat walk further out).
        assert _inside_wall(female, state.weights, state.reference)
    # The refinement may settle elsewhere on the wall, but not far.
    assert np.linalg.norm((state.weights - weights) / female.stdev) < 0.5
    # The session keeps the reference: a restored edit goes no further either.
    state.save_session(tmp_path / "s.json")
    other = AppState(female)
    other.load_session(read_session(tmp_path / "s.json"))
    np.testing.assert_allclose(other.reference, state.reference)
    other.set_value("weight", target)
    assert other.measured["weight"] == pytest.approx(first, abs=0.5)


def test_more_requests_than_components_say_so(male):
    # Every measurement of a real person at once: more than the model's
    # components can set; the closest plausible body, and a message that says why.
    from bodyshape_app.population.statistics import load_population

    pop = load_population()
    x = pop.sample("male", 1, np.random.default_rng(3))[0]
    req = {a.name: float(x[pop.index(a.name)]) for a in male.attributes if a.measured}
    if len(req) <= male.n_components:
        pytest.skip("a model of fewer measurements than components")
    start = male.predict_weights(req)
    res = solve_exact(male, req, start)
    assert res.unmet and f"of {len(req)} at once" in res.message
    assert len(res.message) < 400
    assert _inside_wall(male, res.weights, np.zeros(male.n_components))
    # The compromise: misses, each in the people's spread, smaller than the
    # linear answer's (which, with every measurement given, lies far
    # beyond the wall), and the stature near the request.
    sd = np.array([male.attribute(k).std for k in req])
    t = np.array(list(req.values()))
    lin = male.measurer.evaluate(male.vertices(start), jacobian=False, names=list(req))[0]
    got = np.array([res.achieved[k] for k in req])
    assert np.sqrt(np.mean(((got - t) / sd) ** 2)) < 0.5 * np.sqrt(np.mean(((lin - t) / sd) ** 2))
    assert abs(res.achieved["stature"] - req["stature"]) < 0.03


@pytest.mark.parametrize("exact", [True, False])
def test_the_window_and_the_api_edit_alike(tmp_path, female, exact):
    # One edit path (bodyshape_app.model.edit): a scan loaded into the window
    # and edited there is the body bs.edit makes of the same file and request.
    import bodyshape_app as bs

    v = _individual(female, {"stature": 1.74, "weight": 78.0}, seed=3, norm=4.0)
    path = tmp_path / "scan.ply"
    write_mesh(path, v, female.faces)
    state = AppState(female, exact=exact)
    state.load_individual(path)
    state.set_hold("stature", True)
    state.set_value("weight", 70.0)
    api = bs.edit(female, str(path), {"weight": 70.0}, hold=["stature"], exact=exact)
    np.testing.assert_allclose(state.vertices(), api.vertices, atol=1e-9)
    assert state.message == api.message
    if exact:
        assert state.measured["weight"] == pytest.approx(70.0, abs=0.1)
        assert state.measured["stature"] == pytest.approx(
            measure(read_mesh(path)[0], names=["stature"])["stature"], abs=1e-3)
