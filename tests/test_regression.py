"""The regression's pure functions, and the one-way dependency of the runtime on nothing of the builder."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from bodyshape_app.model import regression, typicality
from bodyshape_app.model.shape_model import ShapeModel
from hostile import REPO
from model_builder.evaluate import fit_line


@pytest.fixture(scope="module")
def male():
    return ShapeModel.load("male")


def test_line_fit_exact_line():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    fit = regression.line_fit(x, 2.5 * x - 1.0)
    assert fit.slope == pytest.approx(2.5) and fit.intercept == pytest.approx(-1.0)
    assert fit.r2 == pytest.approx(1.0) and fit.n == 4
    np.testing.assert_allclose(fit([0.0, 10.0]), [-1.0, 24.0])


def test_line_fit_constant_y_has_undefined_r2():
    # Nothing to explain: the flat line is exact but R^2 is NaN, in the app
    # and in the builder's report alike.
    x = np.array([1.0, 2.0, 3.0, 5.0])
    fit = regression.line_fit(x, np.full(4, 7.0))
    assert fit.slope == pytest.approx(0.0, abs=1e-12)
    assert fit.intercept == pytest.approx(7.0)
    assert math.isnan(fit.r2)
    assert math.isnan(fit_line(x, np.full(4, 7.0))["r2"])


def test_builder_fit_line_is_line_fit():
    rng = np.random.default_rng(3)
    x = rng.normal(size=50)
    y = 0.7 * x + rng.normal(size=50)
    fit = regression.line_fit(x, y)
    assert fit_line(x, y) == {"slope": fit.slope, "intercept": fit.intercept,
                              "r2": fit.r2, "n": 50}
    assert fit.r2 == pytest.approx(np.corrcoef(x, y)[0, 1] ** 2)


def test_regression_matrix_is_least_squares(male):
    names = ["stature", "weight"]
    cols = [male.attribute_names.index(n) for n in names]
    X = male.train_attributes[:, cols]
    M = regression.regression_matrix(male.train_weights, X)
    A = np.column_stack([X, np.ones(len(X))])
    expected = np.linalg.lstsq(A, male.train_weights, rcond=None)[0].T
    np.testing.assert_allclose(M, expected, rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(male.regression(names), M)
    # No attributes: the mean weights.
    M0 = regression.regression_matrix(male.train_weights, X[:, :0])
    np.testing.assert_allclose(M0[:, 0], male.train_weights.mean(axis=0), atol=1e-9)


def test_inverse_regression_recovers_a_linear_attribute():
    rng = np.random.default_rng(5)
    W = rng.normal(size=(30, 4))
    A = np.column_stack([W @ [1.0, -2.0, 0.5, 0.0] + 3.0, W[:, 2]])
    coef = regression.inverse_regression(W, A)
    assert coef.shape == (5, 2)
    np.testing.assert_allclose(regression.predict_attributes(coef, W[7]), A[7], atol=1e-9)


def test_typicality_helpers(male):
    w = male.stdev * 0.5
    assert typicality.mahalanobis(w, male.stdev) == pytest.approx(0.5 * math.sqrt(len(w)))
    assert typicality.typicality(np.zeros(len(w)), male.stdev) == 0.0
    assert male.typicality(w) == typicality.typicality(w, male.stdev)
    assert typicality.chi2_share(1.0, 1) == pytest.approx(0.6826894921370859)
    mean, prec = typicality.attribute_moments(male.train_attributes[:, :2])
    assert typicality.attribute_typicality(mean, mean, prec) == 0.0


def test_gaussian_conditional_of_a_pair():
    mean, cov = regression.gaussian_conditional([0.0, 1.0], [[4.0, 2.0], [2.0, 2.0]], {1: 3.0})
    np.testing.assert_allclose(mean, [2.0, 3.0])
    np.testing.assert_allclose(cov, [[2.0, 0.0], [0.0, 0.0]])


@pytest.mark.slow  # a fresh interpreter; lint-imports checks the same statically
def test_the_runtime_imports_nothing_of_the_builder():
    code = ("import importlib, pkgutil, sys\n"
            "import bodyshape_app\n"
            "for m in pkgutil.walk_packages(bodyshape_app.__path__, 'bodyshape_app.'):\n"
            "    importlib.import_module(m.name)\n"
            "print(sorted(k for k in sys.modules if k.split('.')[0] == 'model_builder'))\n")
    env = dict(os.environ, PYTHONPATH=str(REPO), QT_QPA_PLATFORM="offscreen")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_follow_factor_counts_the_followed_attributes_moves():
    # Two components; attribute 0 is given, attribute 1 follows.  A step
    # that moves attribute 1 by its conditional spread costs as much as one
    # standard deviation of shape, on top of the step's own length.
    slopes = np.array([[1.0, 0.0], [0.0, 2.0]])
    cov = np.array([[1.0, 0.6], [0.6, 1.0]])
    R = regression.follow_factor(slopes, cov, [0], [1])
    np.testing.assert_allclose(np.triu(R), R)
    sd = math.sqrt(1.0 - 0.6 ** 2)
    step = np.array([0.0, sd / 2.0])       # attribute 1 moves by sd
    assert float(step @ R.T @ R @ step) == pytest.approx(step @ step + 1.0)
    # Nothing followed: plain standard deviations.
    np.testing.assert_allclose(regression.follow_factor(slopes, cov, [0, 1], []), np.eye(2))
    # An attribute the given ones pin exactly keeps a tenth of its spread.
    pinned = np.array([[1.0, 1.0], [1.0, 1.0]])
    R = regression.follow_factor(slopes, pinned, [0], [1])
    assert float((R @ step) @ (R @ step)) == pytest.approx(step @ step + (sd / 0.1) ** 2)
