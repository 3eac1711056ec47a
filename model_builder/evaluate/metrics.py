"""The model-quality statistics: compactness, generalization, specificity, control.

In the terms of statistical shape modelling (Styner et al. 2003; Davies
2002) and of the paper (Allen, Curless & Popovic 2004):

1. **Compactness**: the share of the variance the first k components explain.
2. **Generalization**: how well a model of the others represents a body it
   has not seen (leave-one-out reconstruction error by k).
3. **Specificity**: how close random bodies of the model are to a real one
   (mean distance of samples to the nearest training body by k).
4. **Measurement control**: asked for a held-out subject's measurements, how
   close does the synthesized body measure -- all measurements requested
   together, and each alone with the others following the population trend.
5. **The paper's Fig. 2**: the first component's weight against stature.

Distances are per vertex (Euclidean) between bodies in correspondence; every
result is in SI units (metres, kilograms), rendered in mm by
:mod:`model_builder.evaluate.report`.

The leave-one-out refit works on the n x n Gram matrix of the corpus: the
PCA of the n - 1 others is an (n - 1) x (n - 1) eigendecomposition of a
re-centred block of it, and the held-out body's coefficients and
reconstruction are combinations of the training rows (see
:func:`loo_reconstruction`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.regression import line_fit
from bodyshape_app.model.solver import solve_exact
from model_builder.build import attribute_matrix, build_model
from model_builder.corpus import Corpus
from model_builder.pca import PCA

log = logging.getLogger(__name__)

#: Numbers of components at which the curves are tabulated.
DEFAULT_KS = (1, 2, 5, 10, 20, 40)
#: Random bodies drawn per k for specificity.
N_SAMPLES = 100


@dataclass(frozen=True)
class Compactness:
    """Share of the shape variance the first k components explain.

    Attributes
    ----------
    k : list of int
        The tabulated numbers of components.
    ratio : (n - 1,) float
        Every component's share of the variance, kept by the model or not.
    """

    k: list
    ratio: np.ndarray

    @property
    def cumulative_all(self) -> np.ndarray:
        """(n - 1,) cumulative share."""
        return np.cumsum(self.ratio)

    @property
    def cumulative(self) -> list[float]:
        """Cumulative share at each tabulated k."""
        return [float(self.cumulative_all[k - 1]) for k in self.k]


def compactness(ratio: np.ndarray, k_model: int, ks=DEFAULT_KS) -> Compactness:
    """Compactness from a model's ``explained_variance_ratio`` (n - 1,), at ``ks`` and k."""
    ratio = np.asarray(ratio, float)
    return Compactness(sorted({k for k in (*ks, k_model) if k <= ratio.size}), ratio)


@dataclass(frozen=True)
class Reconstruction:
    """Leave-one-out reconstruction errors (see :func:`loo_reconstruction`).

    Attributes
    ----------
    k : list of int
        The numbers of components, K of them.
    mean : (n, K) float
        Each subject's mean per-vertex distance.
    p95 : (n, K) float
        Its 95th percentile of per-vertex distances.
    p95_pooled : (K,) float
        The 95th percentile over every subject's vertices.
    coefficients : list of (max k,) float
        Each subject's coefficients in the refitted components.
    """

    k: list
    mean: np.ndarray
    p95: np.ndarray
    p95_pooled: np.ndarray
    coefficients: list


@dataclass(frozen=True)
class Specificity:
    """Distances of random model bodies to the nearest training body (see :func:`specificity`).

    Attributes
    ----------
    k : list of int
    mean, std : (K,) float
        Over the samples.
    samples : (K, n_samples) float
        Each sample's distance.
    """

    k: list
    mean: np.ndarray
    std: np.ndarray
    samples: np.ndarray

    @property
    def n_samples(self) -> int:
        """Random bodies per k."""
        return int(self.samples.shape[1])


@dataclass(frozen=True)
class HeldOut:
    """Held-out subjects synthesized from their true attributes and measured.

    Attributes
    ----------
    k : int
        Components of the model built on the others.
    names : list of str
        The measured attributes, m of them.
    true, all, alone, exact : (n_kept, m) float
        The true values; measured on the body of (a) all attributes
        requested together, (b) each alone with the others following the
        population trend, (c) (a)'s request through the exact solver.
    failed : list of str
        Ids of held-out subjects whose body could not be measured (left out).
    """

    k: int
    names: list
    true: np.ndarray
    all: np.ndarray
    alone: np.ndarray
    exact: np.ndarray
    failed: list


@dataclass(frozen=True)
class MeasurementControl:
    """Measurement control on a held-out split of a model's subjects.

    Attributes
    ----------
    held_out : HeldOut
    units : list of str
        SI unit of each of ``held_out.names``.
    holdout : float
        Share of the subjects held out.
    seed : int
    n_train, n_test : int
    test_ids : list of str
    skipped : list of str
        The model's attributes not measurable on a mesh.
    underdetermined : bool
        Too few training subjects for a regression on every attribute.
    """

    held_out: HeldOut
    units: list
    holdout: float
    seed: int
    n_train: int
    n_test: int
    test_ids: list
    skipped: list
    underdetermined: bool


@dataclass(frozen=True)
class Pc1Stature:
    """The paper's Fig. 2: first-component weight against stature.

    Attributes
    ----------
    stature, w1 : (n,) float
        Over the training bodies.
    line : dict
        :func:`fit_line` of ``w1`` on ``stature``.
    """

    stature: np.ndarray
    w1: np.ndarray
    line: dict


@dataclass(frozen=True)
class Evaluation:
    """Every statistic of one model against one corpus, and what they were computed on.

    Attributes
    ----------
    model : dict
        ``path``, ``name``, ``sex``, ``k``, ``n_subjects``, ``corpus_sha256``.
    corpus : dict or None
        ``path``, ``sha256``, ``n_subjects`` (of the model's sex), ``matches_model``;
        None when no corpus was given: then the statistics that need its
        bodies (generalization, specificity, measurement control) are None.
    ids : list of str
        The subjects evaluated.
    """

    model: dict
    corpus: dict | None
    ids: list
    compactness: Compactness
    generalization: Reconstruction | None
    specificity: Specificity | None
    measurement_control: MeasurementControl | None
    pc1_stature: Pc1Stature | None


# ----------------------------------------------------------------------
# The statistics, on arrays

def _per_vertex(residual: np.ndarray) -> np.ndarray:
    """(..., 3V) coordinate differences -> (..., V) Euclidean distances."""
    r = residual.reshape(*residual.shape[:-1], -1, 3)
    return np.sqrt(np.einsum("...j,...j->...", r, r))



def loo_reconstruction(X: np.ndarray, ks, progress=None) -> Reconstruction:
    """Leave-one-out reconstruction error of the PCA, by number of components.

    For each subject i the PCA is refitted on the other n - 1, the subject is
    projected on its first k components and reconstructed.  With ``Y`` the
    corpus centred on its mean and ``Z`` its rows without i (centred on their
    own mean by ``H = I - 11'/(n-1)``), the refit is the eigendecomposition
    ``H G_ZZ H = U L U'`` of the Gram block; the components are
    ``L^-1/2 U' H Z``, so with ``g = Z (y_i - mean Z)`` the coefficients are
    ``c = L^-1/2 U' g`` and the reconstruction ``mean Z + (U L^-1 U' g)' Z``.

    Parameters
    ----------
    X : (n, V, 3) or (n, 3V) float
        Bodies in correspondence.
    ks : sequence of int
        Numbers of components, each <= n - 2 (the rank of n - 1 centred bodies).
    progress : callable(done, total), optional

    Returns
    -------
    Reconstruction
        In the units of ``X``.
    """
    X = np.asarray(X, dtype=np.float64)
    n = X.shape[0]
    Y = X.reshape(n, -1)
    Y = Y - Y.mean(axis=0)
    ks = [int(k) for k in ks]
    if n < 3:
        raise BodyShapeError(f"leave-one-out needs at least 3 bodies, got {n}")
    if not ks or min(ks) < 1 or max(ks) > n - 2:
        raise BodyShapeError(f"k must be in 1..{n - 2} for {n} bodies, got {ks}")
    G = Y @ Y.T
    kmax = max(ks)
    m = n - 1
    H = np.eye(m) - 1.0 / m
    mean = np.empty((n, len(ks)))
    p95 = np.empty((n, len(ks)))
    dists = np.empty((len(ks), n, Y.shape[1] // 3))
    coefs = []
    for i in range(n):
        rest = np.delete(np.arange(n), i)
        Grr = G[np.ix_(rest, rest)]
        evals, evecs = np.linalg.eigh(H @ Grr @ H)
        order = np.argsort(evals)[::-1][:kmax]
        evals, U = evals[order], evecs[:, order]
        # A component of (numerically) zero variance would divide by zero:
        # it is not a direction of the data, drop it (as PCA.fit does).
        usable = evals > max(evals[0], 0.0) * 1e-12
        g = G[rest, i] - Grr.mean(axis=1)           # Z (y_i - mean Z)
        c = np.where(usable, U.T @ g / np.sqrt(np.where(usable, evals, 1.0)), 0.0)
        coefs.append(c)
        # Row combination of Z for each k: U_k L_k^-1 U_k' g = U_k L_k^-1/2 c_k.
        scaled = U * np.where(usable, c / np.sqrt(np.where(usable, evals, 1.0)), 0.0)
        A = np.stack([scaled[:, :k].sum(axis=1) for k in ks])       # (len(ks), m)
        d = Y[i] - Y[rest].mean(axis=0)
        residual = d[None, :] - A @ Y[rest]
        dv = _per_vertex(residual)                                   # (len(ks), V)
        dists[:, i] = dv
        mean[i] = dv.mean(axis=1)
        p95[i] = np.percentile(dv, 95, axis=1)
        if progress:
            progress(i + 1, n)
    return Reconstruction(ks, mean, p95,
                          np.array([np.percentile(dists[j], 95) for j in range(len(ks))]), coefs)



def specificity(X: np.ndarray, ks, n_samples: int = N_SAMPLES, seed: int = 0) -> Specificity:
    """Mean per-vertex distance of random model bodies to the nearest training body.

    The PCA is fitted on all of ``X``; for each k, ``n_samples`` weight
    vectors ``w ~ N(0, diag(stdev_k^2))`` are drawn (the same standard-normal
    draws for every k, so the curves are paired) and reconstructed; each
    sample's distance is the smallest mean per-vertex distance to a body of
    ``X``.

    Returns
    -------
    Specificity
        In the units of ``X``.
    """
    X = np.asarray(X, dtype=np.float64)
    n = X.shape[0]
    flat = X.reshape(n, -1)
    ks = [int(k) for k in ks]
    pca = PCA(n_components=max(ks)).fit(flat)
    kfit = pca.components_.shape[0]
    if max(ks) > kfit:
        raise BodyShapeError(f"specificity: only {kfit} components for {n} bodies, "
                             f"asked for k up to {max(ks)}")
    stdev = np.sqrt(pca.explained_variance_)
    z = np.random.default_rng(seed).standard_normal((n_samples, max(ks)))
    bodies = flat.reshape(n, -1, 3).astype(np.float32)
    out = np.empty((len(ks), n_samples))
    for j, k in enumerate(ks):
        S = (pca.mean_ + (z[:, :k] * stdev[:k]) @ pca.components_[:k]).astype(np.float32)
        for s in range(n_samples):
            diff = bodies - S[s].reshape(-1, 3)
            out[j, s] = np.sqrt(np.einsum("nvc,nvc->nv", diff, diff)).mean(axis=1).min()
    return Specificity(ks, out.mean(axis=1), out.std(axis=1, ddof=1) if n_samples > 1
                       else np.zeros(len(ks)), out)



def synthesize_held_out(corpus: Corpus, sex: str, k: int, names: list[str],
                        train: np.ndarray, test: np.ndarray) -> HeldOut:
    """Synthesize held-out subjects from their attributes and measure the result.

    A model of ``k`` components is built on the ``train`` rows of the corpus;
    for each ``test`` row its true attributes are requested (a) all together,
    (b) each alone, the others following the population trend, and (c) all
    together through the exact solver, started from (a)'s body.

    Parameters
    ----------
    corpus : Corpus
    sex : {"male", "female", "all"}
    k : int
    names : list of str
        The model's attributes.
    train, test : (n_train,), (n_test,) int
        Rows of the corpus.

    Raises
    ------
    BodyShapeError
        No held-out subject could be synthesized and measured.
    """
    built = build_model(corpus, sex, n_components=k, attributes=names, rows=train)
    model = ShapeModel.from_arrays(**built.arrays())
    truth = attribute_matrix(corpus, names, test)
    measured = [a.name for a in model.attributes if a.measured]
    unknown = [n for n in measured if n not in model.measurer.names]
    if unknown:
        log.warning("attribute(s) %s cannot be measured on a mesh; skipped",
                    ", ".join(unknown))
        measured = [n for n in measured if n not in unknown]
    col = [names.index(n) for n in measured]
    got_all, got_alone, got_exact, kept, failed = [], [], [], [], []
    for r in range(len(test)):
        values = dict(zip(names, truth[r].tolist()))
        try:
            w_all = model.predict_weights(values)
            m = model.measurer(model.vertices(w_all))
            row_all = [m[n] for n in measured]
            # (c) the same request through the exact solver, from (a)'s body.
            res = solve_exact(model, {n: values[n] for n in measured}, w_all)
            m = model.measurer(res.vertices)
            row_exact = [m[n] for n in measured]
            row_alone = []
            for name in measured:
                w = model.predict_weights({name: values[name]}, others="trend")
                row_alone.append(model.measurer(model.vertices(w))[name])
        except BodyShapeError as exc:
            # A body the regression makes so wrong that a tape cannot be put
            # round it (seen with underdetermined models): reported, not fatal.
            log.warning("held-out subject %s: %s", corpus.ids[test[r]], exc)
            failed.append(str(corpus.ids[test[r]]))
            continue
        got_all.append(row_all)
        got_exact.append(row_exact)
        got_alone.append(row_alone)
        kept.append(r)
    if not kept:
        raise BodyShapeError("no held-out subject could be synthesized and measured")
    shape = (len(kept), len(measured))
    return HeldOut(model.n_components, measured, truth[kept][:, col],
                   np.reshape(got_all, shape), np.reshape(got_alone, shape),
                   np.reshape(got_exact, shape), failed)


def measurement_control(model: ShapeModel, corpus: Corpus, rows: np.ndarray,
                        holdout: float, seed: int) -> MeasurementControl:
    """Hold out a share of ``rows``, rebuild the model on the rest, synthesize the held out.

    Parameters
    ----------
    model : ShapeModel
        The model evaluated: its sex, k and attributes are rebuilt.
    corpus : Corpus
    rows : (n,) int
        The corpus rows of the model's sex.
    holdout : float
        Share held out (at least 1 subject, at most n - 3).
    seed : int
        Seeds the split.
    """
    n = len(rows)
    perm = np.random.default_rng(seed).permutation(rows)
    n_test = min(max(1, int(round(holdout * n))), n - 3)
    test, train = np.sort(perm[:n_test]), np.sort(perm[n_test:])
    k = min(model.n_components, len(train) - 1)
    log.info("measurement control: model of k = %d on %d subjects, %d held out",
             k, len(train), len(test))
    held = synthesize_held_out(corpus, str(model.metadata["sex"]), k,
                               list(model.attribute_names), train, test)
    skipped = [a.name for a in model.attributes if a.name not in held.names]
    underdetermined = len(train) <= len(model.attribute_names) + 1
    if underdetermined:
        log.warning("only %d training subjects for %d attributes + intercept: the regression "
                    "on all of them is underdetermined", len(train), len(model.attribute_names))
    return MeasurementControl(held, [model.attribute(n).unit for n in held.names],
                              float(holdout), int(seed), int(len(train)), int(len(test)),
                              corpus.ids[test].tolist(), skipped, bool(underdetermined))


def pc1_stature(model: ShapeModel) -> Pc1Stature | None:
    """The first component's weight against stature (None: no stature attribute)."""
    if "stature" not in model.attribute_names:
        return None
    stature = model.train_attributes[:, model.attribute_names.index("stature")]
    w1 = model.train_weights[:, 0]
    return Pc1Stature(stature, w1, fit_line(stature, w1))


def fit_line(x: np.ndarray, y: np.ndarray) -> dict:
    """:func:`bodyshape_app.model.regression.line_fit` as the report's JSON record
    (``slope``, ``intercept``, ``r2`` (NaN for a constant y), ``n``)."""
    f = line_fit(x, y)
    return {"slope": f.slope, "intercept": f.intercept, "r2": f.r2, "n": f.n}
