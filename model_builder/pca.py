"""Principal component analysis of bodies in correspondence (Turk & Pentland).

With n bodies of 3V coordinates each (n = 125, 3V = 40,140) the n x n Gram
matrix of the centred shape vectors has the same non-zero eigenvalues as the
3V x 3V covariance, at a fraction of the cost: its eigenvectors U give the
components as ``U.T @ Xc / sqrt(eigenvalue)``.
"""

from __future__ import annotations

import numpy as np

from bodyshape_app.core.errors import BodyShapeError


class PCA:
    """PCA of shape vectors, keeping components by count or explained variance.

    Parameters
    ----------
    n_components : int, optional
        Keep this many components (at most n - 1).
    variance : float, optional
        Keep the fewest components explaining at least this fraction of the
        variance (0 < variance <= 1).  With neither, keep n - 1.

    Attributes
    ----------
    mean_ : (D,) float64
    components_ : (k, D) float64
        Orthonormal rows, in order of decreasing variance; each row's sign is
        fixed so that its largest-magnitude entry is positive.
    explained_variance_ : (k,) float64
        Variance along each component (ddof = 1).
    explained_variance_ratio_ : (k,) float64
    all_variance_ratio_ : (n - 1,) float64
        Every component's share, kept or not (for compactness plots).
    weights_ : (n, k) float64
        The training bodies' coordinates in the components.
    """

    def __init__(self, n_components: int | None = None, variance: float | None = None):
        if n_components is not None and variance is not None:
            raise BodyShapeError("give either a number of components or a variance, not both")
        if n_components is not None and n_components < 1:
            raise BodyShapeError(f"n_components must be >= 1, got {n_components}")
        if variance is not None and not 0.0 < variance <= 1.0:
            raise BodyShapeError(f"variance must be in (0, 1], got {variance}")
        self.n_components = n_components
        self.variance = variance

    def fit(self, X: np.ndarray) -> "PCA":
        """Fit to the rows of ``X``, shape (n, D); returns self."""
        X = np.asarray(X, dtype=np.float64)
        n = X.shape[0]
        if n < 2:
            raise BodyShapeError(f"PCA needs at least 2 bodies, got {n}")
        self.mean_ = X.mean(axis=0)
        Xc = X - self.mean_
        gram = Xc @ Xc.T
        evals, evecs = np.linalg.eigh(gram)
        order = np.argsort(evals)[::-1][: n - 1]  # centring leaves rank n - 1
        evals = np.clip(evals[order], 0.0, None)
        evecs = evecs[:, order]
        total = evals.sum()
        if total <= 0:
            raise BodyShapeError("all bodies are identical: nothing to analyse")
        ratio = evals / total
        if self.n_components is not None:
            k = min(self.n_components, n - 1)
        elif self.variance is not None:
            k = int(np.searchsorted(np.cumsum(ratio), self.variance - 1e-12) + 1)
            k = min(k, n - 1)
        else:
            k = n - 1
        keep = evals[:k] > total * 1e-14
        k = int(keep.sum())
        comps = (evecs[:, :k].T @ Xc) / np.sqrt(evals[:k])[:, None]
        # Deterministic signs: the largest-magnitude entry of each is positive.
        big = np.argmax(np.abs(comps), axis=1)
        signs = np.sign(comps[np.arange(k), big])
        comps *= signs[:, None]
        self.components_ = comps
        self.explained_variance_ = evals[:k] / (n - 1)
        self.explained_variance_ratio_ = ratio[:k]
        self.all_variance_ratio_ = ratio
        self.weights_ = Xc @ comps.T
        return self

    def transform(self, X: np.ndarray) -> np.ndarray:
        """Weights of the rows of ``X`` (n, D) -> (n, k)."""
        return (np.asarray(X, float) - self.mean_) @ self.components_.T

    def inverse_transform(self, W: np.ndarray) -> np.ndarray:
        """Shape vectors of weights (n, k) -> (n, D)."""
        return self.mean_ + np.asarray(W, float) @ self.components_
