"""Exploring the population: how measurements, demographics and shape relate.

All Qt-free, over a model's training bodies (their attributes A (n, p) and
PCA weights W (n, k)).  The seed's caveat applies: a linear model is only a
rough approximation of these relationships.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import BodyShapeError
from ..model.shape_model import ShapeModel
# Fit, line_fit and gaussian_conditional are re-exported: they lived here
# before they moved beside the model's other statistics.
from ..model.regression import Fit, gaussian_conditional, line_fit  # noqa: F401
from ..model.synthesis import synthesize
from .statistics import load_population


def attribute_table(model: ShapeModel) -> np.ndarray:
    """(n, p) attribute values of the training bodies."""
    return model.train_attributes


def correlation_matrix(model: ShapeModel) -> np.ndarray:
    """(p, p) Pearson correlations between the model's attributes."""
    return np.corrcoef(model.train_attributes, rowvar=False)


def column(model: ShapeModel, name: str) -> np.ndarray:
    """(n,) values of attribute ``name`` over the training bodies."""
    model.attribute(name)  # a clear error for an unknown name
    return model.train_attributes[:, model.attribute_names.index(name)]


def attribute_fit(model: ShapeModel, x_name: str, y_name: str) -> Fit:
    """The regression line of attribute ``y_name`` on ``x_name`` over the training bodies."""
    return line_fit(column(model, x_name), column(model, y_name))


def component_fit(model: ShapeModel, component: int, name: str) -> Fit:
    """The paper's Fig. 2: weight of principal component ``component`` (0-based)
    against attribute ``name``, with its fitted line."""
    if not 0 <= component < model.n_components:
        raise BodyShapeError(f"component {component + 1} does not exist; the model has "
                             f"{model.n_components}")
    return line_fit(column(model, name), model.train_weights[:, component])


def shape_variance_explained(model: ShapeModel, name: str) -> float:
    """Share (0-1) of the training bodies' shape variance that ``name`` alone explains.

    The R^2 of regressing every PCA weight on the attribute, pooled over the
    components (each weighs by its variance, so this is the share of the
    total squared vertex displacement explained).
    """
    x = column(model, name)
    X = np.column_stack([x, np.ones_like(x)])
    W = model.train_weights
    coef, *_ = np.linalg.lstsq(X, W, rcond=None)
    resid = W - X @ coef
    total = np.sum((W - W.mean(axis=0)) ** 2)
    return float(1.0 - np.sum(resid ** 2) / total) if total > 0 else 0.0


def conditional(model: ShapeModel, given: dict[str, float]) -> tuple[dict, dict]:
    """Expected value and standard deviation of every attribute given some.

    The Gaussian conditional of the training bodies' attributes (their mean
    and covariance, :meth:`ShapeModel.conditional`): what the model expects
    of a person with these values, and what the body it synthesizes from
    them measures.

    Returns
    -------
    mean, sd : dict
        Attribute -> value (given ones returned as given, with sd 0).
    """
    names = model.attribute_names
    mean, cov = model.conditional(given)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    return dict(zip(names, mean.tolist())), dict(zip(names, sd.tolist()))


def survey_conditional(model: ShapeModel, given: dict[str, float],
                       population=None) -> dict[str, tuple[float, float]]:
    """The survey's own expected value and standard deviation of every variable
    given some (ANSUR II's Gaussian conditional for the model's sex), beside
    what the model expects (:func:`conditional`): ``predict --population``.

    Returns
    -------
    dict
        Variable -> (mean, sd), SI units.

    Raises
    ------
    BodyShapeError
        The model is the combined one: the survey's statistics are per sex.
    """
    sex = model.metadata["sex"]
    if sex not in ("male", "female"):
        raise BodyShapeError("--population needs a per-sex model (male or female)")
    population = load_population() if population is None else population
    usable = {k: v for k, v in given.items() if k in population.variables}
    pm, pc = population.conditional(sex, usable)
    return {n: (float(pm[i]), float(np.sqrt(max(pc[i, i], 0.0))))
            for i, n in enumerate(population.variables)}


def trend_values(model: ShapeModel, name: str, n: int = 5,
                 low: int = 5, high: int = 95) -> np.ndarray:
    """``n`` values of ``name`` from its ``low``-th to ``high``-th population percentile."""
    a = model.attribute(name)
    return np.linspace(a.percentile(low), a.percentile(high), n)


def held_at(model: ShapeModel, names, values: dict[str, float]) -> dict[str, float]:
    """What a trend strip holds: each of ``names`` at its value in ``values``
    (the ``--set`` ones), else at the model's mean."""
    return {n: values.get(n, model.attribute(n).mean) for n in names}


def trend_bodies(model: ShapeModel, name: str, n: int = 5, hold: dict | None = None,
                 exact: bool = False) -> list[tuple[float, np.ndarray]]:
    """The paper's Fig. 3 rows: bodies along one attribute's range.

    Parameters
    ----------
    name : str
        The attribute varied from its 5th to 95th percentile.
    hold : dict, optional
        Attributes held at these values (Fig. 3b); the others follow the
        population trend (Fig. 3a).
    exact : bool
        Make the varied and held measurements exact on each mesh.

    Returns
    -------
    list of (value, (V, 3) vertices)
    """
    hold = dict(hold or {})
    if name in hold:
        raise BodyShapeError(f"{name} cannot be both varied and held")
    out = []
    for value in trend_values(model, name, n):
        body = synthesize(model, dict(hold, **{name: float(value)}), exact=exact)
        out.append((float(value), body.vertices))
    return out
