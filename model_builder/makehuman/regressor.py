"""Joint regressors: bone ends MakeHuman places on helper geometry, from body vertices alone.

Fitted over random MakeHuman bodies (as SMPL fits its joint regressor):
each bone end becomes a sparse combination of body vertices whose weights
sum to one, so the joint follows the body under translation, rotation and
scaling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls
from scipy.spatial import cKDTree

from model_builder.makehuman.blend import MakeHumanBody
from model_builder.makehuman.source import N_BODY_VERTICES


@dataclass
class Regressor:
    """One bone end as a sparse affine combination of body vertices.

    Attributes
    ----------
    vertices : (n,) int
    weights : (n,) float
        Sum to one.
    kind : str
        ``"exact"`` (MakeHuman's own rule on body vertices), ``"convex"``
        (non-negative weights) or ``"affine"`` (signed weights).
    error_mm : float
        Mean distance to MakeHuman's joint on held-out bodies.
    """

    vertices: np.ndarray
    weights: np.ndarray
    kind: str
    error_mm: float = 0.0


@dataclass
class TrainingSet:
    """Random MakeHuman bodies and their bone-end positions, as MakeHuman places them.

    Attributes
    ----------
    body : (N, V, 3) float64
        Body vertices.
    helpers : (N, H, 3) float64
        The helper vertices the rigs use.
    helper_index : dict of int to int
        ``base.obj`` vertex index to its column in ``helpers``.
    n_train : int
        The first ``n_train`` bodies fit the regressors, the rest test them.
    """

    body: np.ndarray
    helpers: np.ndarray
    helper_index: dict[int, int]
    n_train: int

    def position(self, vertices: tuple[int, ...]) -> np.ndarray:
        """(N, 3) mean of these ``base.obj`` vertices on every body."""
        idx = np.asarray(vertices)
        parts = []
        body = idx[idx < N_BODY_VERTICES]
        if len(body):
            parts.append(self.body[:, body])
        helpers = [self.helper_index[i] for i in idx if i >= N_BODY_VERTICES]
        if helpers:
            parts.append(self.helpers[:, helpers])
        return np.concatenate(parts, axis=1).mean(axis=1)


def random_settings(body: MakeHumanBody, rng: np.random.Generator) -> tuple[dict, dict]:
    """Macro values uniform over MakeHuman's adult range, a third of the local modifiers set."""
    race = rng.dirichlet([1.0, 1.0, 1.0])
    macro = {"gender": rng.uniform(), "age": rng.uniform(0.5, 1.0), "muscle": rng.uniform(),
             "weight": rng.uniform(), "height": rng.uniform(), "proportions": rng.uniform(),
             "cupsize": rng.uniform(), "firmness": rng.uniform(),
             "african": race[0], "asian": race[1], "caucasian": race[2]}
    local = {m: rng.uniform(-1.0, 1.0) for m in body.local_modifiers if rng.uniform() < 0.3}
    return macro, local


def training_set(body: MakeHumanBody, helper_base: np.ndarray, helper_delta: np.ndarray,
                 helper_index: dict[int, int], n_train: int, n_test: int,
                 seed: int = 0) -> TrainingSet:
    """Blend ``n_train + n_test`` random bodies with their helper vertices.

    Parameters
    ----------
    helper_base : (H, 3)
        The helper vertices on the base mesh, metres, template frame.
    helper_delta : (n_targets, H, 3)
        Each named target's offsets of those vertices, metres.
    """
    rng = np.random.default_rng(seed)
    n = n_train + n_test
    verts = np.empty((n, body.n_vertices, 3))
    helpers = np.empty((n, len(helper_base), 3))
    flat = helper_delta.reshape(len(helper_delta), -1)
    for i in range(n):
        macro, local = random_settings(body, rng)
        verts[i] = body.vertices(macro, local, floor=False)
        helpers[i] = helper_base + (body.target_weights(macro, local) @ flat).reshape(-1, 3)
    return TrainingSet(verts, helpers, helper_index, n_train)


def _design(data: TrainingSet, cols: np.ndarray, rows: slice) -> np.ndarray:
    """(3N, len(cols)): column c holds vertex c's x, y, z on each body."""
    return data.body[rows][:, cols].transpose(0, 2, 1).reshape(-1, len(cols))


def _affine(A: np.ndarray, b: np.ndarray, ridge: float) -> np.ndarray:
    """Least squares with weights summing to one, ridge relative to A's scale (KKT system)."""
    k = A.shape[1]
    G = A.T @ A
    G += ridge * np.trace(G) / k * np.eye(k)
    M = np.zeros((k + 1, k + 1))
    M[:k, :k], M[:k, k], M[k, :k] = G, 1.0, 1.0
    return np.linalg.solve(M, np.append(A.T @ b, 1.0))[:k]


def _convex(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Non-negative least squares, the sum-to-one constraint as a heavy extra row."""
    lam = 1e3
    w, _ = nnls(np.vstack([A, np.full(A.shape[1], lam)]), np.append(b, lam),
                maxiter=100 * A.shape[1])
    return w / w.sum()


def fit_regressor(data: TrainingSet, vertices: tuple[int, ...], at: np.ndarray,
                  tree: cKDTree, n_candidates: int = 600, n_affine: int = 64,
                  margin_mm: float = 1.0) -> Regressor:
    """The regressor of one bone end (the mean of ``vertices`` on each body).

    A convex combination of nearby vertices stays inside their hull, the
    safest for a joint; where it misses MakeHuman's joint by more than
    ``margin_mm`` beyond the affine fit (the spine's joints do not follow
    the belly and back under the weight targets), a signed affine
    combination of ``n_affine`` vertices, lightly ridge-regularised, is
    kept instead.

    Parameters
    ----------
    at : (3,)
        Where the end is on the template (the base mesh).
    tree : cKDTree
        Of the template's vertices: the candidates are the ``n_candidates``
        nearest to ``at``.
    """
    if max(vertices) < N_BODY_VERTICES:
        idx = np.asarray(vertices)
        return Regressor(idx, np.full(len(idx), 1.0 / len(idx)), "exact")
    y = data.position(vertices)
    tr, te = slice(0, data.n_train), slice(data.n_train, None)
    cand = np.asarray(tree.query(at, n_candidates)[1])
    A, b = _design(data, cand, tr), y[tr].reshape(-1)

    def test_error(cols, w):
        pred = np.einsum("c,ncd->nd", w, data.body[te][:, cols])
        return float(np.linalg.norm(pred - y[te], axis=1).mean() * 1000)

    wc = _convex(A, b)
    keep = wc > 0
    convex = Regressor(cand[keep], wc[keep], "convex", test_error(cand[keep], wc[keep]))
    w0 = _affine(A, b, 1e-5)
    top = cand[np.argsort(-np.abs(w0))[:n_affine]]
    wa = _affine(_design(data, top, tr), b, 1e-4)
    affine = Regressor(top, wa, "affine", test_error(top, wa))
    return convex if convex.error_mm <= affine.error_mm + margin_mm else affine
