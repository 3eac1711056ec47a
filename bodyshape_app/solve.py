"""Exact anthropometric control: PCA weights whose mesh has the requested measurements.

The paper's regression gives a body whose measurements are only near those
asked for (girths are not linear in the shape, and regression leaves
residuals).  This solver starts from any body (the regression's answer, the
average, a projected individual) and moves its weights until the *measured*
values are the requested ones, staying as close as possible to the start and
inside the population:

    minimise   sum_i ((m_i(w) - t_i) / tol_i)^2            (the requests)
             + lam * ||(w - w0) / sigma||^2                (stay near the start)
             + wall(||w / sigma||)                         (stay plausible)

by Levenberg-Marquardt on the analytic Jacobians of the measurements
(:meth:`bodyshape_app.measure.Measurer.evaluate`) chained through the PCA
components.  The residual scale ``tol`` (0.1 mm, 0.01 kg) makes the requests
dominate; the small ``lam`` picks, among the bodies that meet them, the one
nearest the start; the wall, a steep penalty beyond the population's 99.9 %
ellipsoid, stops unreachable requests from producing monsters: they end at
the closest plausible body and are reported as unmet.  (The wall is the
chi-square ellipsoid plus a limit of 4 standard deviations per component.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .errors import BodyShapeError

# Residual scale per unit: requests are met to a fraction of these.
TOLERANCE = {"m": 1e-4, "kg": 0.01}
# What counts as met in the result: 1 mm and 0.1 kg.
MET = {"m": 1e-3, "kg": 0.1}
PRIOR = 1e-2
WALL = 1e8  # per squared SD beyond the wall: ~1 cm of miss costs 0.01 SD
WALL_QUANTILE = 0.999
# ... and no single component beyond this many standard deviations: the
# chi-square ball alone would allow 8 SD along one axis (a 2.3 m man).
COMPONENT_LIMIT = 4.0


@dataclass
class SolveResult:
    """What the solver did.

    Attributes
    ----------
    weights : (k,) float64
    vertices : (V, 3) float64
    achieved : dict
        The requested measurements as measured on the result.
    unmet : dict
        Requested measurement -> achieved minus requested, for those missed
        by more than 1 mm (0.1 kg); empty when every request is met.
    iterations : int
    """

    weights: np.ndarray
    vertices: np.ndarray
    achieved: dict
    unmet: dict = field(default_factory=dict)
    iterations: int = 0

    @property
    def message(self) -> str:
        """One line for the user; empty when every request is met."""
        if not self.unmet:
            return ""
        parts = []
        for name, d in self.unmet.items():
            parts.append(f"{name} by {d:+.2f} kg" if name == "weight"
                         else f"{name} by {100 * d:+.1f} cm")
        return ("could not meet every request within the population's range; closest "
                "plausible body misses " + ", ".join(parts))


@lru_cache(maxsize=8)
def wall_radius(n_components: int) -> float:
    """Mahalanobis radius of the population's 99.9 % ellipsoid (chi-square)."""
    from scipy.stats import chi2

    return float(np.sqrt(chi2.ppf(WALL_QUANTILE, df=n_components)))


def solve_exact(model, targets: dict[str, float], start: np.ndarray,
                offset: np.ndarray | None = None, max_iterations: int = 12) -> SolveResult:
    """Weights whose mesh has exactly ``targets`` (measurement -> value).

    Parameters
    ----------
    model : ShapeModel
    targets : dict
        Measurements to meet (SI units); demographic attributes (sex, age)
        are not measurable and are refused.
    start : (k,) float
        The starting body; the result stays as close to it as the requests
        allow.
    offset : (V, 3) float, optional
        Added to the model body before measuring: an individual's detail
        outside the model (``vertices - model.vertices(model.project(vertices))``),
        so the mesh that is met is the one the user gets.
    """
    targets = model.check_values(targets)
    measurer = model.measurer
    names = [n for n in model.attribute_names if n in targets]
    bad = [n for n in names if n not in measurer.names]
    if bad:
        raise BodyShapeError(f"{', '.join(bad)}: not measurable on a mesh; the exact solver "
                             "takes measurements only")
    sigma = model.stdev
    z0 = np.asarray(start, float) / sigma
    w = np.asarray(start, float).copy()
    if not names:
        v = model.vertices(w) + (0.0 if offset is None else offset)
        return SolveResult(w, v, {})
    t = np.array([targets[n] for n in names])
    units = [model.attribute(n).unit for n in names]
    tol = np.array([TOLERANCE[u] for u in units])
    met = np.array([MET[u] for u in units])
    radius = wall_radius(model.n_components)
    comps_t = (model.components * sigma[:, None]).T  # d vertices / d z, (3V, k)

    def evaluate(z, jacobian):
        v = model.vertices(z * sigma)
        if offset is not None:
            v = v + offset
        vals, jac = measurer.evaluate(v, jacobian=jacobian, names=names)
        J = jac.reshape(len(names), -1) @ comps_t if jacobian else None
        return v, vals, J

    def cost_parts(z, vals):
        r = (vals - t) / tol
        c = r @ r + PRIOR * np.sum((z - z0) ** 2)
        nz = np.linalg.norm(z)
        if nz > radius:
            c += WALL * (nz - radius) ** 2
        over = np.abs(z) - COMPONENT_LIMIT
        c += WALL * np.sum(np.clip(over, 0, None) ** 2)
        return c, r

    # Start inside the wall: an extreme request's regression answer can lie
    # far outside it, where the wall's steepness would stall the iterations.
    z = np.clip(z0, -COMPONENT_LIMIT, COMPONENT_LIMIT)
    if np.linalg.norm(z) > radius:
        z *= radius / np.linalg.norm(z)
    v, vals, J = evaluate(z, jacobian=True)
    cost, r = cost_parts(z, vals)
    damping = 1e-3
    it = 0
    for it in range(1, max_iterations + 1):
        if np.all(np.abs(vals - t) < 0.1 * met):
            break
        if J is None:  # the last accepted trial was evaluated without it
            v, vals, J = evaluate(z, jacobian=True)
        Js = J / tol[:, None]
        H = Js.T @ Js + PRIOR * np.eye(len(z))
        g = Js.T @ r + PRIOR * (z - z0)
        nz = np.linalg.norm(z)
        if nz > radius:
            u = z / nz
            H += WALL * np.outer(u, u)
            g += WALL * (nz - radius) * u
        over = np.abs(z) - COMPONENT_LIMIT
        out = over > 0
        H[out, out] += WALL
        g[out] += WALL * over[out] * np.sign(z[out])
        accepted = False
        for _ in range(6):
            step = np.linalg.solve(H + damping * np.diag(np.diag(H) + 1e-9), -g)
            z_new = z + step
            # Trials are measured without the Jacobian (half the cost); it
            # is computed only if another iteration needs it.
            v_new, vals_new, _ = evaluate(z_new, jacobian=False)
            cost_new, r_new = cost_parts(z_new, vals_new)
            if cost_new < cost:
                progress = (cost - cost_new) / cost
                z, v, vals, J, cost, r = z_new, v_new, vals_new, None, cost_new, r_new
                damping = max(damping / 10, 1e-9)
                accepted = True
                break
            damping *= 10
        if not accepted or progress < 1e-4:
            break
    w = z * sigma
    achieved = dict(zip(names, vals.tolist()))
    unmet = {n: float(a - b) for n, a, b, m in zip(names, vals, t, met) if abs(a - b) > m}
    return SolveResult(w, v, achieved, unmet, it)
