"""Exact anthropometric control: PCA weights whose mesh has the requested measurements.

The paper's regression gives a body whose measurements are only near those
asked for (girths are not linear in the shape, and regression leaves
residuals).  This solver moves a body's weights until the *measured* values
are the requested ones.  An edit is a change from an *origin* body (the
individual being edited, or the population's average for a body made from
measurements) towards the requests:

- **held** measurements are hard equality constraints: they keep their
  values whatever else happens;
- **requested** measurements travel a straight path from the origin's values
  (``s = 0``) to the requested ones (``s = 1``); at each point of the path the
  body is the one nearest the linear answer for that point (the regression's
  or the paper's ``w + M (a' - a)``, itself on a path from the origin)
  that meets the path's values exactly (Gauss-Newton on the analytic
  Jacobians of :meth:`bodyshape_app.measure.Measurer.evaluate`, minimum-norm
  steps in standard-deviation units);
- **plausibility** limits how far along the path the body may go: the
  result must lie inside the population's 99.9 % ellipsoid (chi-square),
  within 4 standard deviations per component, and with every measured
  attribute (as the inverse regression predicts it from the shape) within 4
  of the people's standard deviations, all measured from a
  *reference* body (the population's average, or the individual being
  edited: an individual far from the average may change as much as the
  population varies).  The wall is widened to include the origin, so a body
  already outside it can still be edited.
- **beyond reach**: when the requests' end lies beyond the wall, the last
  plausible point of the path (or the start itself, when it is plausible,
  holds what is held and overshoots nothing, and is closer) is refined into
  the *closest plausible body*: the one that minimises the remaining scaled
  misses ``sum_i ((m_i - t_i) / tol_i)^2`` of the requests subject to the
  held values (equalities), the wall, and no overshoot (each requested
  measurement stays between the origin's value and its target).  Each step
  is a Gauss-Newton step on the linearised measurements, solved as a small
  quadratic programme in the k weights (SLSQP) with the wall's ellipsoid and
  box kept exactly (the wall is convex, so every shorter step stays inside
  it); measured values the step's curvature pushed over a bound or off a
  held value are pulled back by a minimum-norm correction, and a step is
  kept only if the result is plausible and closer.  The result falls short
  of the requests it cannot meet, never overshoots one, and is never
  further from them than the path's stop or the (plausible) start; the
  requests are reported as unmet.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import minimize

from .errors import BodyShapeError
from .vocabulary import BY_NAME

# What counts as met, by unit (1 mm, 0.1 kg), for callers holding a unit
# (the app state's held values): the vocabulary's table, whose kinds of one
# unit share it.
MET = {info.unit: info.tolerance.met for info in BY_NAME.values()}
WALL_QUANTILE = 0.999
# ... and no single component beyond this many standard deviations: the
# chi-square ball alone would allow 8 SD along one axis (a 2.3 m man).
COMPONENT_LIMIT = 4.0
# ... and no measured attribute, as the shape predicts it, beyond this many
# of the people's standard deviations from the reference's: with many
# measurements in the model, weight is spread over many components, and
# the ball and the box alone admitted a 250 kg man.
ATTRIBUTE_LIMIT = 4.0
# How close to the wall a stopped request ends (share of the wall's radius):
# the search along the path stops within this of the wall, inside it.
WALL_MARGIN = 1e-3
# Refinement of a body beyond reach: at most this many Gauss-Newton steps,
# stopping once a step gains less than this share of the remaining miss.
# (1e-4: along the wall's slabs the steps are short, and at 1e-3 a 250 kg
# request stopped 2.7 kg short of the heaviest plausible body.)
REFINE_ITERATIONS = 20
REFINE_GAIN = 1e-4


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
    # Deferred on purpose: scipy.stats costs ~0.9 s to import, and only the
    # first exact solve needs it (once per component count).
    from scipy.stats import chi2

    return float(np.sqrt(chi2.ppf(WALL_QUANTILE, df=n_components)))


def solve_exact(model, targets: dict[str, float], start: np.ndarray,
                offset: np.ndarray | None = None, hold: tuple[str, ...] | list[str] = (),
                origin: np.ndarray | None = None, reference: np.ndarray | None = None,
                max_iterations: int = 12) -> SolveResult:
    """Weights whose mesh has exactly ``targets`` (measurement -> value).

    Parameters
    ----------
    model : ShapeModel
    targets : dict
        Measurements to meet (SI units); demographic attributes (sex, age)
        are not measurable and are refused.
    start : (k,) float
        The linear answer to the requests (the regression's, or the paper's
        edit ``w + M (a' - a)``): among the bodies that meet them, the
        result is the one nearest it.
    offset : (V, 3) float, optional
        Added to the model body before measuring: an individual's detail
        outside the model (``vertices - model.vertices(model.project(vertices))``),
        so the mesh that is met is the one the user gets.
    hold : sequence of str
        Names in ``targets`` that are hard constraints: met whatever the
        other requests and the wall allow.
    origin : (k,) float, optional
        The body the change starts from (the individual being edited); the
        population's average (zeros) by default.  Requests that cannot all
        be met stop on the path from its measured values.
    reference : (k,) float, optional
        Centre of the plausibility wall: ``origin`` by default.  Pass zeros
        to keep the result within the population itself.
    max_iterations : int
        Gauss-Newton iterations per point of the path.
    """
    targets = model.check_values(targets)
    measurer = model.measurer
    names = [n for n in model.attribute_names if n in targets]
    bad = [n for n in names if n not in measurer.names]
    if bad:
        raise BodyShapeError(f"{', '.join(bad)}: not measurable on a mesh; the exact solver "
                             "takes measurements only")
    unknown = [h for h in hold if h not in targets]
    if unknown:
        raise BodyShapeError(f"held {', '.join(unknown)}: no value given to hold")
    sigma = model.stdev
    zs = np.asarray(start, float) / sigma
    zo = np.zeros_like(zs) if origin is None else np.asarray(origin, float) / sigma
    zr = zo if reference is None else np.asarray(reference, float) / sigma
    if not names:
        w = zs * sigma
        v = model.vertices(w) + (0.0 if offset is None else offset)
        return SolveResult(w, v, {})
    t = np.array([targets[n] for n in names])
    held = np.array([n in hold for n in names])
    tol = np.array([BY_NAME[n].tolerance.exact for n in names])   # residual scales
    met = np.array([BY_NAME[n].tolerance.met for n in names])
    comps_t = (model.components * sigma[:, None]).T  # d vertices / d z, (3V, k)
    # Steps are shortest where the measurements nobody asked for move least.
    r_inv = solve_triangular(model.follow_factor(names), np.eye(len(zs)))
    # The wall, widened to include the origin.
    radius = max(wall_radius(model.n_components), float(np.linalg.norm(zo - zr)))
    limit = np.maximum(COMPONENT_LIMIT, np.abs(zo - zr))
    slab = _attribute_slab(model, zo - zr)

    def evaluate(z, jacobian):
        v = model.vertices(z * sigma)
        if offset is not None:
            v = v + offset
        vals, jac = measurer.evaluate(v, jacobian=jacobian, names=names)
        J = jac.reshape(len(names), -1) @ comps_t if jacobian else None
        return v, vals, J

    def beyond(z):
        """How far beyond the wall (<= 0 inside), in shares of its size."""
        d = z - zr
        return max(np.linalg.norm(d) / radius, float(np.max(np.abs(d) / limit)),
                   float(np.max(np.abs(slab[0] @ d) / slab[1], initial=0.0))) - 1.0

    iterations = 0

    def meet(goal, centre, z, first=None):
        """The body nearest ``centre`` whose measurements are ``goal``, from ``z``.

        ``first`` is ``evaluate(z, True)`` when already known.  Returns
        (z, vertices, values, converged).
        """
        nonlocal iterations
        v, vals, J = evaluate(z, jacobian=True) if first is None else first
        for _ in range(max_iterations):
            if np.all(np.abs(vals - goal) < 0.1 * met):
                return z, v, vals, True
            iterations += 1
            if J is None:  # trials are measured without it (half the cost)
                _, _, J = evaluate(z, jacobian=True)
            Js = J / tol[:, None]
            r = (goal - vals) / tol
            # Minimum-norm step onto the linearised constraints from the
            # centre, in the metric R^T R (the shape and the measurements
            # that follow the trend): at convergence R (z - centre) lies in
            # the span of the rows of Js R^-1, so z is the constrained point
            # nearest the centre.
            y = r_inv @ np.linalg.lstsq(Js @ r_inv, r - Js @ (centre - z), rcond=1e-10)[0]
            step = centre - z + y
            err = np.max(np.abs(r))

            def misfit(got):
                return np.inf if got is None else np.max(np.abs((goal - got[1]) / tol))

            got = _trial(evaluate, z + step)
            if misfit(got) > 0.5 * err:
                # The step back towards the centre reaches over the
                # measurements' curvature (a surface path's, 1 cm off its
                # linear prediction over a standard deviation) and can
                # oscillate: the plain Gauss-Newton step from z competes.
                plain = r_inv @ np.linalg.lstsq(Js @ r_inv, r, rcond=1e-10)[0]
                got_p = _trial(evaluate, z + plain)
                if misfit(got_p) < misfit(got):
                    step, got = plain, got_p
            for _ in range(8):  # halve the step until the misfit shrinks
                z_new = z + step
                if got is None or misfit(got) >= err:
                    got = None
                if got is not None:
                    v_new, vals_new, _ = got
                    break
                step = step / 2
                got = _trial(evaluate, z + step)
            else:
                return z, v, vals, False
            z, v, vals, J = z_new, v_new, vals_new, None
        return z, v, vals, bool(np.all(np.abs(vals - goal) < 0.1 * met))

    first = evaluate(zs, jacobian=True)
    z, v, vals, ok = meet(t, zs, zs, first)
    if not (ok and beyond(z) <= 0):
        # The origin's own values start the path of the requested
        # measurements; held ones keep their targets all along it.
        _, a0, _ = evaluate(zo, jacobian=False)
        a0 = np.where(held, t, a0)

        def point(s, z):
            return meet(a0 + s * (t - a0), zo + s * (zs - zo), z)

        lo = point(0.0, zo)
        best = lo
        if len(names) <= len(zs):
            # Beyond the wall (or not reachable): the last plausible point
            # of the path, by regula falsi (Illinois) on the wall's function
            # of s.  (With more measurements than components the path's
            # inner points cannot be met, so it stays at the origin.)
            s_lo, f_lo = 0.0, min(beyond(lo[0]), 0.0)
            s_hi, f_hi = 1.0, beyond(z) if ok else 1.0
            side = 0
            for _ in range(30):
                if s_hi - s_lo < 1e-4:
                    break
                s = s_lo + (s_hi - s_lo) * (-f_lo) / (f_hi - f_lo)
                s = min(max(s, s_lo + 0.02 * (s_hi - s_lo)), s_hi - 0.02 * (s_hi - s_lo))
                trial = point(s, best[0])
                f = beyond(trial[0]) if trial[3] else 1.0
                if f <= 0:
                    s_lo, f_lo, best = s, f, trial
                    if f >= -WALL_MARGIN:
                        break
                    if side == -1:
                        f_hi /= 2
                    side = -1
                else:
                    s_hi, f_hi = s, f
                    if side == 1:
                        f_lo /= 2
                    side = 1
        z, v, vals, _ = best
        # The start (the linear answer) competes when it is itself a body
        # the user could be given: plausible, holding what is held and
        # overshooting nothing.
        lo_b, hi_b = np.minimum(a0, t), np.maximum(a0, t)
        slack = 0.05 * met
        v_s, vals_s, _ = first
        if (beyond(zs) <= 0 and np.all(np.abs(vals_s - t)[held] <= 0.1 * met[held])
                and np.all(((vals_s >= lo_b - slack) & (vals_s <= hi_b + slack))[~held])
                and _miss(vals_s, t, tol, held) < _miss(vals, t, tol, held)):
            z, v, vals = zs, v_s, vals_s
        z, v, vals, steps = _refine(z, v, vals, t, tol, met, held, lo_b, hi_b, evaluate,
                                    beyond, zr, radius, limit, slab)
        iterations += steps
    w = z * sigma
    achieved = dict(zip(names, vals.tolist()))
    unmet = {n: float(a - b) for n, a, b, m in zip(names, vals, t, met) if abs(a - b) > m}
    return SolveResult(w, v, achieved, unmet, iterations)


def _attribute_slab(model, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wall's slabs: (P (p, k), L (p,)) with ``|P (z - reference)| <= L``.

    ``P`` is each measured attribute's change, in the people's standard
    deviations, per standard deviation of each component; ``L`` is
    :data:`ATTRIBUTE_LIMIT`, widened to include the origin (``origin`` is
    its offset from the reference, in standard deviations).
    """
    idx = [i for i, a in enumerate(model.attributes) if a.measured]
    if not idx:
        return np.zeros((0, model.n_components)), np.zeros(0)
    sd = np.maximum(np.std(model.train_attributes[:, idx], axis=0), 1e-12)
    P = model.attribute_slopes[idx] / sd[:, None]
    return P, np.maximum(ATTRIBUTE_LIMIT, np.abs(P @ origin))


def _trial(evaluate, z):
    """``evaluate(z, jacobian=False)``, or None for a body a tape cannot be put
    round (a trial step gone too far: rejected like any other worse step)."""
    try:
        return evaluate(z, jacobian=False)
    except BodyShapeError:
        return None


def _miss(vals, t, tol, held):
    """Sum of squared scaled misses of the requested (not held) measurements."""
    r = ((vals - t) / tol)[~held]
    return float(r @ r)


def _refine(z, v, vals, t, tol, met, held, lo, hi, evaluate, beyond, zr, radius, limit,
            slab):
    """From a plausible ``z``, the closest plausible body to the targets ``t``.

    Minimises :func:`_miss` subject to the held values, the wall (``beyond``
    <= 0: the ball of ``radius``, the box ``limit`` about ``zr`` and the
    attributes' ``slab``) and
    ``lo <= values <= hi`` for the requests (no overshoot), by Gauss-Newton
    steps whose linearised problem is solved by SLSQP.  Only plausible,
    closer bodies are accepted, so the result is never further than ``z``.

    Returns (z, vertices, values, steps).
    """
    req = ~held
    slack = 0.05 * met  # overshoot allowed in a result: well inside "met"
    # The programme's wall lies a little inside the real one, so the
    # correction of a step has room to move without leaving it.
    r_in = radius * (1 - WALL_MARGIN)
    l_in = limit * (1 - WALL_MARGIN)
    P, s_in = slab[0], slab[1] * (1 - WALL_MARGIN)
    k = len(z)
    ident = np.eye(k)

    def correct(z, v, vals, J):
        """Pull a trial back onto held values and bounds (minimum norm, with
        the Jacobian of the step's start).  Returns (z, v, vals, ok)."""
        for _ in range(3):
            over = req & (vals > hi + slack)
            under = req & (vals < lo - slack)
            off = held & (np.abs(vals - t) > 0.1 * met)
            d = z - zr
            outside = np.linalg.norm(d) > radius
            boxed = np.abs(d) > limit
            slabbed = np.abs(P @ d) > slab[1]
            if not (over.any() or under.any() or off.any() or outside or boxed.any()
                    or slabbed.any()):
                return z, v, vals, True
            rows = held | over | under
            goal = np.where(over, hi, np.where(under, lo, t))
            A = [J[rows] / tol[rows, None]]
            b = [(goal - vals)[rows] / tol[rows]]
            # Rows normalised so the wall's (in standard deviations) weigh
            # alike with the measurements'.
            scale = np.maximum(np.linalg.norm(A[0], axis=1, keepdims=True), 1e-12)
            A, b = [A[0] / scale], [b[0] / scale[:, 0]]
            if outside:
                n = d / np.linalg.norm(d)
                A.append(n[None])
                b.append([r_in - np.linalg.norm(d)])
            if boxed.any():
                A.append(ident[boxed])
                b.append(np.sign(d[boxed]) * l_in[boxed] - d[boxed])
            if slabbed.any():
                Pd = P[slabbed] @ d
                A.append(P[slabbed])
                b.append(np.sign(Pd) * s_in[slabbed] - Pd)
            dz = np.linalg.lstsq(np.vstack(A), np.concatenate(b), rcond=1e-10)[0]
            got = _trial(evaluate, z + dz)
            if got is None:
                return z, v, vals, False
            z = z + dz
            v, vals, _ = got
        return z, v, vals, False

    F = _miss(vals, t, tol, held)
    steps = 0
    for _ in range(REFINE_ITERATIONS):
        if F <= 0.0:
            break
        _, _, J = evaluate(z, jacobian=True)
        Js = J / tol[:, None]
        r = (t - vals) / tol
        A, b = Js[req], r[req]
        c = 1.0 / (b @ b + 1.0)  # the programme's objective is O(1) at d = 0
        AtA, Atb = c * (A.T @ A), c * (A.T @ b)
        mu = 1e-8  # a touch of damping: a unique step where the misses allow many
        norm = np.linalg.norm(Js, axis=1)
        norm[norm == 0] = 1.0
        G, g = Js / norm[:, None], r / norm  # rows in standard deviations
        hi_r, lo_r = (hi - vals) / tol / norm, (lo - vals) / tol / norm
        cons = [{"type": "ineq", "fun": lambda d: (hi_r - G @ d)[req], "jac": lambda d: -G[req]},
                {"type": "ineq", "fun": lambda d: (G @ d - lo_r)[req], "jac": lambda d: G[req]},
                {"type": "ineq", "fun": lambda d: 1.0 - np.sum((z + d - zr) ** 2) / r_in ** 2,
                 "jac": lambda d: -2.0 * (z + d - zr) / r_in ** 2}]
        if len(P):
            cons += [{"type": "ineq", "fun": lambda d: s_in - P @ (z + d - zr),
                      "jac": lambda d: -P},
                     {"type": "ineq", "fun": lambda d: s_in + P @ (z + d - zr),
                      "jac": lambda d: P}]
        if held.any():
            cons.append({"type": "eq", "fun": lambda d: (G @ d - g)[held],
                         "jac": lambda d: G[held]})
        bounds = list(zip(zr - l_in - z, zr + l_in - z))
        sol = minimize(lambda d: (d @ AtA @ d - 2 * Atb @ d + mu * d @ d,
                                  2 * (AtA @ d - Atb + mu * d)),
                       np.zeros(k), jac=True, method="SLSQP", bounds=bounds,
                       constraints=cons, options={"maxiter": 100, "ftol": 1e-12})
        step = sol.x
        if not np.all(np.isfinite(step)) or np.linalg.norm(step) < 1e-9:
            break
        steps += 1
        for _ in range(6):  # halve the step until the result is plausible and closer
            trial = z + step
            got = _trial(evaluate, trial)
            if got is None:
                step = step / 2
                continue
            v_t, vals_t, _ = got
            trial, v_t, vals_t, ok = correct(trial, v_t, vals_t, J)
            F_t = _miss(vals_t, t, tol, held)
            if ok and beyond(trial) <= 0 and F_t < F:
                break
            step = step / 2
        else:
            break
        gain = np.sqrt(F) - np.sqrt(F_t)
        z, v, vals, F = trial, v_t, vals_t, F_t
        if gain < max(1.0, REFINE_GAIN * np.sqrt(F)):
            break
    return z, v, vals, steps
