"""A posed body is known as posed: each limb's turn from the rest pose, fitted."""

import numpy as np
import pytest

from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.rig.poses import pose_body
from bodyshape_app.rig.rest_pose import POSED_ANGLE, fit_pose
from bodyshape_app.model.solver import solve_exact


@pytest.fixture(scope="module", params=["male", "female"])
def bodies(request):
    """A model's mean and its four corner bodies (stature, weight at the 1st and 99th
    percentiles, exact), and every 50th training body."""
    m = ShapeModel.load(request.param)
    out = {}
    for st in (1, 99):
        for wt in (1, 99):
            req = {"stature": m.attribute("stature").percentile(st),
                   "weight": m.attribute("weight").percentile(wt)}
            out[f"stature p{st}, weight p{wt}"] = solve_exact(m, req,
                                                              m.predict_weights(req)).vertices
    for i in range(0, len(m.train_weights), 50):
        out[f"training body {i}"] = m.vertices(m.train_weights[i])
    return m.mean.reshape(-1, 3), out


def test_rest_bodies_are_not_posed(bodies):
    ref, out = bodies
    for name, v in out.items():
        fit = fit_pose(v, ref)
        assert not fit.posed, (name, fit.worst)
        assert fit.worst[1] < 17, (name, fit.worst)


@pytest.mark.parametrize("pose", ["t-pose", "seated"])
def test_posed_bodies_are_posed(bodies, pose):
    ref, out = bodies
    for name, v in list(out.items())[:4]:
        fit = fit_pose(pose_body(v, pose).vertices, ref)
        assert fit.posed and fit.worst[1] > 2 * POSED_ANGLE, (name, fit.worst)


def test_a_body_turned_as_a_whole_is_not_posed(bodies):
    ref, out = bodies
    v = next(iter(out.values()))
    lying = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    fit = fit_pose(v @ lying.T + [0.3, 0.2, -1.0], ref)
    assert not fit.posed, fit.worst


def test_one_raised_forearm_is_found():
    """A pose other than the named ones (not the skinning that made them): the
    left forearm's vertices turned 45 degrees about the elbow by hand."""
    from bodyshape_app.rig.rest_pose import _cores

    m = ShapeModel.load("male")
    ref = m.mean.reshape(-1, 3)
    v = ref.copy()
    idx = _cores()["LeftForeArm"]
    elbow = v[idx][np.argmax(v[idx, 1])]          # the forearm's highest vertex
    c, s = np.cos(np.radians(45)), np.sin(np.radians(45))
    turn = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    v[idx] = (v[idx] - elbow) @ turn.T + elbow
    fit = fit_pose(v, ref)
    assert fit.posed and fit.worst[0] == "LeftForeArm"
    assert fit.worst[1] == pytest.approx(45, abs=3)
