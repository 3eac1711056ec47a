"""Per-vertex affine registration of the template onto the scan (Allen, Curless & Popovic 2003).

Every template vertex i gets an affine transform A_i (3 x 4); the fitted
vertex is x_i = A_i [v_i, 1].  The energy, for fixed correspondences, is

    E = alpha * sum_i w_i |x_i - c_i|^2          data: the scan near x_i
      + beta  * sum_(i,j) |A_i - A_j|_F^2        smoothness over mesh edges
      + gamma * sum_m |x_(k_m) - m|^2            markers on their landmarks

It is quadratic in the A_i and separates per output coordinate: each of x,
y and z is one sparse linear system of 4V unknowns with the same matrix, so
one sparse LU (``scipy.sparse.linalg.splu``) per iteration solves all three.

Coarse to fine, as in the paper: markers and smoothness alone first, then
the data term on while the smoothness and marker weights fall,
correspondences recomputed each iteration (:func:`~bodyshape_app.fitting.
correspond.match_scan`: a point-to-plane target, matches over holes and
behind the body rejected, so holes are filled by the smooth template).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from bodyshape_app.mesh.geometry import unique_edges, vertex_face_incidence, vertex_normals
from bodyshape_app.fitting.correspond import TANGENT_TOL, ScanTarget, match_scan


@dataclass(frozen=True)
class Stage:
    """One stage of the schedule: weights, rejection distance, iterations.

    Attributes
    ----------
    alpha, beta, gamma : float
        Weights of the data, smoothness and marker terms (0 alpha: no data).
    max_dist : float
        Data matches farther than this (metres) are rejected.
    iterations : int
    """

    alpha: float
    beta: float
    gamma: float
    max_dist: float
    iterations: int


# Weights are per term as written above (sums over vertices, edges, markers).
DEFAULT_SCHEDULE = (
    Stage(0.0, 1.0, 10.0, np.inf, 1),        # markers + smoothness
    Stage(1.0, 3.0, 10.0, 0.03, 2),          # then the data term, stiff ...
    Stage(1.0, 1.0, 3.0, 0.02, 2),
    Stage(1.0, 0.3, 1.0, 0.015, 2),
    Stage(1.0, 0.1, 0.3, 0.01, 2),           # ... to supple, markers fading
)


class AffineSystem:
    """The sparse normal equations of the affine-per-vertex energy.

    Unknowns per output coordinate: u[4i:4i+4] = that row of A_i.

    Parameters
    ----------
    rest : (V, 3) float
        The vertices the transforms apply to.
    faces : (F, 3) int
        Their triangles; the smoothness runs over their edges.
    """

    def __init__(self, rest: np.ndarray, faces: np.ndarray):
        self.rest = np.asarray(rest, float)
        V = len(self.rest)
        self.V = V
        e = unique_edges(faces)[0]
        E = len(e)
        inc = sp.csr_matrix((np.r_[np.ones(E), -np.ones(E)],
                             (np.r_[np.arange(E), np.arange(E)], np.r_[e[:, 0], e[:, 1]])),
                            shape=(E, V))
        self.K = sp.kron((inc.T @ inc).tocsr(), sp.eye(4)).tocsc()
        self.vh = np.c_[self.rest, np.ones(V)]
        base = 4 * np.arange(V)
        r = base[:, None, None] + np.arange(4)[None, :, None]
        c = base[:, None, None] + np.arange(4)[None, None, :]
        self._rows = np.broadcast_to(r, (V, 4, 4)).ravel()
        self._cols = np.broadcast_to(c, (V, 4, 4)).ravel()

    def point_term(self, idx: np.ndarray, weights: np.ndarray, targets: np.ndarray):
        """Matrix and right-hand sides of ``sum w |x_idx - target|^2``.

        Parameters
        ----------
        idx : (n,) int
        weights : (n,) float
        targets : (n, 3) float

        Returns
        -------
        M : (4V, 4V) sparse
        rhs : (4V, 3) float
        """
        V = self.V
        w = np.zeros(V)
        tgt = np.zeros((V, 3))
        np.add.at(w, idx, weights)
        np.add.at(tgt, idx, weights[:, None] * targets)
        blk = w[:, None, None] * np.einsum("ij,ik->ijk", self.vh, self.vh)
        M = sp.csc_matrix((blk.ravel(), (self._rows, self._cols)), shape=(4 * V, 4 * V))
        rhs = (tgt[:, None, :] * self.vh[:, :, None]).reshape(4 * V, 3)
        return M, rhs

    def solve(self, terms, beta: float, prior: np.ndarray, eps: float = 1e-7) -> np.ndarray:
        """Minimise the weighted terms + beta * smoothness (+ eps |A - prior|^2).

        Parameters
        ----------
        terms : sequence of (M, rhs) from :meth:`point_term`
        beta : float
        prior : (V, 4, 3) float
            The transforms the tiny ``eps`` pull keeps undetermined ones at.

        Returns
        -------
        (V, 4, 3) float
            The transforms, ``x_i = vh_i @ A[i]``.
        """
        V = self.V
        A = beta * self.K + eps * sp.eye(4 * V, format="csc")
        b = eps * prior.reshape(4 * V, 3)
        for M, rhs in terms:
            A = A + M
            b = b + rhs
        lu = splu(A.tocsc(), permc_spec="COLAMD")
        return lu.solve(b).reshape(V, 4, 3)

    def apply(self, T: np.ndarray) -> np.ndarray:
        """(V, 3) vertices of the (V, 4, 3) transforms ``T``."""
        return np.einsum("ij,ijk->ik", self.vh, T)


@dataclass
class Registration:
    """The registered body and how the iterations went.

    Attributes
    ----------
    vertices : (V, 3) float
        Work frame.
    accepted : (V,) bool
        Vertices with a data match in the last iteration.
    history : list of dict
        Per data iteration: weights, accepted count, data RMS and step (mm).
    last_step : float
        99th percentile of the vertex moves of the last iteration, metres.
    """

    vertices: np.ndarray
    accepted: np.ndarray
    history: list
    last_step: float


def register(rest: np.ndarray, faces: np.ndarray, lm_idx: np.ndarray, markers: np.ndarray,
             scan: ScanTarget, schedule=DEFAULT_SCHEDULE, tangent_tol: float = TANGENT_TOL,
             progress=None) -> Registration:
    """Deform ``rest`` onto the scan by per-vertex affine transforms, stage by stage.

    Parameters
    ----------
    rest : (V, 3) float
        The start body, work frame; the transforms start at identity on it.
    faces : (F, 3) int
    lm_idx : (n,) int
        The markers' landmark vertices.
    markers : (n, 3) float
        Work frame.
    scan : ScanTarget
    schedule : sequence of Stage
    tangent_tol : float
        See :func:`~bodyshape_app.fitting.correspond.match_scan`.
    progress : callable(done, total), optional

    Returns
    -------
    Registration
    """
    system = AffineSystem(rest, faces)
    V = len(system.rest)
    incidence = vertex_face_incidence(faces, V)
    T = np.zeros((V, 4, 3))
    T[:, :3, :] = np.eye(3)
    x = system.apply(T)
    total = sum(s.iterations for s in schedule)
    done = 0
    history = []
    accepted = np.zeros(V, bool)
    step = np.inf
    for stage in schedule:
        for _ in range(stage.iterations):
            terms = [system.point_term(lm_idx, np.full(len(lm_idx), stage.gamma), markers)]
            if stage.alpha > 0:
                xn = vertex_normals(x, faces, incidence)
                accepted, target, d = match_scan(x, xn, scan, stage.max_dist, tangent_tol)
                idx = np.flatnonzero(accepted)
                terms.append(system.point_term(idx, np.full(len(idx), stage.alpha),
                                               target[idx]))
                # What the data term sees: the RMS distance of accepted matches.
                rms = float(np.sqrt(np.mean(d[accepted] ** 2))) if accepted.any() else np.nan
                history.append({"alpha": stage.alpha, "beta": stage.beta,
                                "gamma": stage.gamma, "accepted": int(accepted.sum()),
                                "data_rms_mm": round(1000 * rms, 3)})
            T = system.solve(terms, stage.beta, prior=T)
            x_new = system.apply(T)
            # The 99th percentile: a few fingertips may flip between fingers.
            step = float(np.percentile(np.linalg.norm(x_new - x, axis=1), 99))
            x = x_new
            done += 1
            if history:
                history[-1]["max_step_mm"] = round(1000 * step, 3)
            if progress:
                progress(done, total)
    return Registration(x, accepted, history, step)
