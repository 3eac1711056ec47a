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
  Jacobians of :meth:`bodyshape_app.measurement.measurer.Measurer.evaluate`, minimum-norm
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
- **more requests than components** (a whole measurement vector): no body
  meets them all and no path leads there; the linear answer, pulled
  straight back inside the wall when beyond it, is refined into the
  plausible body whose misses, each in the people's spread, are least
  (no overshoot bound: there is no path to overshoot along).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.linalg import solve_triangular

from ..core.errors import BodyShapeError, some_names
from ..core.vocabulary import BY_NAME
from .closest import WALL_MARGIN
from .closest import miss as _miss
from .closest import refine as _refine
from .closest import try_body as _trial
from .problem import Problem, Trial
from .wall import ATTRIBUTE_LIMIT, COMPONENT_LIMIT, WALL_QUANTILE, Wall, wall_radius

__all__ = ["ATTRIBUTE_LIMIT", "COMPONENT_LIMIT", "MET", "SolveResult", "WALL_QUANTILE",
           "solve_exact", "wall_radius"]

# What counts as met, by unit (1 mm, 0.1 kg), for callers holding a unit
# (the app state's held values): the vocabulary's table, whose kinds of one
# unit share it.
MET = {info.unit: info.tolerance.met for info in BY_NAME.values()}
# With more requests than components each step measures them all: fewer steps.
OVERDETERMINED_ITERATIONS = 4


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
        why = "within the population's range"
        if len(self.achieved) > len(self.weights):
            # More equations than unknowns: no body of the model meets them all.
            why = (f"of {len(self.achieved)} at once (the model's {len(self.weights)} "
                   "components set at most as many)")
        return (f"could not meet every request {why}; closest plausible body misses "
                + some_names(parts))


def solve_exact(model, targets: dict[str, float], start: np.ndarray,
                offset: np.ndarray | None = None, hold: tuple[str, ...] | list[str] = (),
                origin: np.ndarray | None = None, reference: np.ndarray | None = None,
                max_iterations: int = 12, measurer=None) -> SolveResult:
    """Weights whose mesh has exactly ``targets`` (measurement -> value).

    ``measurer`` measures the mesh the user is given (the model's own by
    default; a :class:`~bodyshape_app.measurement.fine.FineMeasurer` for a fine
    mesh). Requests that cannot all be met keep the ordinary ones (within the
    population's 1st-99th percentiles) and stop the extreme ones short
    (module docstring); the parameters are :func:`_solve`'s.
    """
    result = _solve(model, targets, start, offset, hold, origin, reference, max_iterations,
                    measurer)
    if not result.unmet or len(result.achieved) > len(result.weights):
        return result
    ordinary = [n for n in result.achieved if n not in hold and _ordinary(model, n,
                                                                         targets[n])]
    if not ordinary or len(ordinary) + len(hold) == len(result.achieved) \
            or not any(n in result.unmet for n in ordinary):
        return result
    try:
        kept = _solve(model, targets, start, offset, [*hold, *ordinary], origin, reference,
                      max_iterations, measurer)
    except BodyShapeError:
        return result
    if any(n in kept.unmet for n in [*hold, *ordinary]):
        return result        # the ordinary requests are not plausible together
    kept.iterations += result.iterations
    return kept


def _ordinary(model, name: str, value: float) -> bool:
    """Whether ``value`` lies within the population's 1st-99th percentiles of ``name``."""
    a = model.attribute(name)
    try:
        return a.percentile(1) <= value <= a.percentile(99)
    except (KeyError, TypeError, ValueError):
        return False


def _problem(model, targets: dict[str, float], start: np.ndarray,
             offset: np.ndarray | None, hold, origin: np.ndarray | None,
             reference: np.ndarray | None, max_iterations: int, measurer) -> Problem | None:
    """The frozen :class:`~bodyshape_app.model.problem.Problem` of a solve (its
    parameters are :func:`_solve`'s), or None when nothing measurable is asked."""
    targets = model.check_values(targets)
    measurer = measurer or model.measurer
    names = [n for n in model.attribute_names if n in targets]
    bad = [n for n in names if n not in measurer.names]
    if bad:
        raise BodyShapeError(f"{', '.join(bad)}: not measurable on a mesh; the exact solver "
                             "takes measurements only")
    unknown = [h for h in hold if h not in targets]
    if unknown:
        raise BodyShapeError(f"held {', '.join(unknown)}: no value given to hold")
    if not names:
        return None
    sigma = model.stdev
    zs = np.asarray(start, float) / sigma
    zo = np.zeros_like(zs) if origin is None else np.asarray(origin, float) / sigma
    zr = zo if reference is None else np.asarray(reference, float) / sigma
    # Steps are shortest where the measurements nobody asked for move least.
    r_inv = solve_triangular(model.follow_factor(names), np.eye(len(zs)))
    return Problem(
        model=model, measurer=measurer, names=tuple(names),
        targets=np.array([targets[n] for n in names]),
        held=np.array([n in hold for n in names]),
        tol=np.array([BY_NAME[n].tolerance.exact for n in names]),   # residual scales
        met=np.array([BY_NAME[n].tolerance.met for n in names]),
        start=zs, origin=zo, offset=offset, r_inv=r_inv,
        comps=(model.components * sigma[:, None]).T,   # d vertices / d z, (3V, k)
        wall=Wall.around(model, zo, zr),               # widened to include the origin
        max_iterations=max_iterations)


class Met(NamedTuple):
    """Where :func:`meet` ended: the body, what it measures, whether it met the goal."""

    z: np.ndarray
    vertices: np.ndarray
    values: np.ndarray
    converged: bool
    iterations: int


def _misfit(p: Problem, goal: np.ndarray, got: Trial | None) -> float:
    return np.inf if got is None else np.max(np.abs((goal - got[1]) / p.tol))


def meet(p: Problem, goal: np.ndarray, centre: np.ndarray, z: np.ndarray,
         first: Trial | None = None) -> Met:
    """The body nearest ``centre`` whose measurements are ``goal``, from ``z``.

    Gauss-Newton on the analytic Jacobians; ``first`` is ``p.evaluate(z, True)``
    when already known.
    """
    iterations = 0
    v, vals, J = p.evaluate(z, jacobian=True) if first is None else first
    tol, met, r_inv = p.tol, p.met, p.r_inv
    for _ in range(p.max_iterations):
        if np.all(np.abs(vals - goal) < 0.1 * met):
            return Met(z, v, vals, True, iterations)
        iterations += 1
        if J is None:  # trials are measured without it (half the cost)
            _, _, J = p.evaluate(z, jacobian=True)
        Js = J / tol[:, None]
        r = (goal - vals) / tol
        # Minimum-norm step onto the linearised constraints from the
        # centre, in the metric R^T R (the shape and the measurements
        # that follow the trend): at convergence R (z - centre) lies in
        # the span of the rows of Js R^-1, so z is the constrained point
        # nearest the centre.
        Jr = Js @ r_inv
        step = centre - z + r_inv @ np.linalg.lstsq(Jr, r - Js @ (centre - z), rcond=1e-10)[0]
        err = np.max(np.abs(r))
        got = _trial(p.evaluate, z + step)
        if _misfit(p, goal, got) > 0.5 * err:
            # The step back towards the centre reaches over the
            # measurements' curvature (a surface path's, 1 cm off its
            # linear prediction over a standard deviation) and can
            # oscillate: the plain Gauss-Newton step from z competes.
            plain = r_inv @ np.linalg.lstsq(Jr, r, rcond=1e-10)[0]
            got_p = _trial(p.evaluate, z + plain)
            if _misfit(p, goal, got_p) < _misfit(p, goal, got):
                step, got = plain, got_p
        for halvings in range(8):  # halve the step until the misfit shrinks
            if halvings:
                step = step / 2
                got = _trial(p.evaluate, z + step)
            if _misfit(p, goal, got) < err:
                break
        else:
            return Met(z, v, vals, False, iterations)
        z, (v, vals, _), J = z + step, got, None
    return Met(z, v, vals, bool(np.all(np.abs(vals - goal) < 0.1 * met)), iterations)


def _pull_inside(p: Problem, zs: np.ndarray) -> np.ndarray:
    """``zs``, or, beyond the wall, the last point inside it on the line from the
    wall's centre (bisection)."""
    zr = p.wall.centre
    if p.beyond(zs) <= 0:
        return zs
    lo_s, hi_s = 0.0, 1.0
    while hi_s - lo_s > 1e-3:
        mid = 0.5 * (lo_s + hi_s)
        lo_s, hi_s = (mid, hi_s) if p.beyond(zr + mid * (zs - zr)) <= 0 else (lo_s, mid)
    return zr + lo_s * (zs - zr)


def _path_stop(p: Problem, a0: np.ndarray, end: Met) -> tuple[Met, int]:
    """The last plausible point of the path from the origin (``s = 0``, values
    ``a0``) to the requests (``s = 1``, where ``end`` was reached), by regula
    falsi (Illinois) on the wall's function of ``s``.  Returns (the point,
    iterations)."""
    zo, zs, t = p.origin, p.start, p.targets

    def point(s, z):
        return meet(p, a0 + s * (t - a0), zo + s * (zs - zo), z)

    lo = point(0.0, zo)
    best, iterations = lo, lo.iterations
    if len(p.names) > len(zs):
        # With more measurements than components the path's inner points
        # cannot be met, so it stays at the origin.
        return best, iterations
    s_lo, f_lo = 0.0, min(p.beyond(lo.z), 0.0)
    s_hi, f_hi = 1.0, p.beyond(end.z) if end.converged else 1.0
    side = 0
    for _ in range(30):
        if s_hi - s_lo < 1e-4:
            break
        s = s_lo + (s_hi - s_lo) * (-f_lo) / (f_hi - f_lo)
        s = min(max(s, s_lo + 0.02 * (s_hi - s_lo)), s_hi - 0.02 * (s_hi - s_lo))
        trial = point(s, best.z)
        iterations += trial.iterations
        f = p.beyond(trial.z) if trial.converged else 1.0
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
    return best, iterations


def _start_competes(p: Problem, first: Trial, a0: np.ndarray, vals: np.ndarray) -> bool:
    """Whether the start (the linear answer, measured as ``first``) is a body
    the user could be given instead of one measuring ``vals``: plausible,
    holding what is held, overshooting nothing, and closer."""
    t, met, held = p.targets, p.met, p.held
    lo_b, hi_b = np.minimum(a0, t), np.maximum(a0, t)
    slack = 0.05 * met
    vals_s = first.values
    return bool(p.beyond(p.start) <= 0
                and np.all(np.abs(vals_s - t)[held] <= 0.1 * met[held])
                and np.all(((vals_s >= lo_b - slack) & (vals_s <= hi_b + slack))[~held])
                and _miss(vals_s, t, p.tol, held) < _miss(vals, t, p.tol, held))


def _solve(model, targets: dict[str, float], start: np.ndarray,
           offset: np.ndarray | None = None, hold: tuple[str, ...] | list[str] = (),
           origin: np.ndarray | None = None, reference: np.ndarray | None = None,
           max_iterations: int = 12, measurer=None) -> SolveResult:
    """One solve: every request weighed alike (see :func:`solve_exact`).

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
    p = _problem(model, targets, start, offset, hold, origin, reference, max_iterations,
                 measurer)
    if p is None:
        w = np.asarray(start, float) / model.stdev * model.stdev   # as a solve's z * sigma
        v = model.vertices(w) + (0.0 if offset is None else offset)
        return SolveResult(w, v, {})
    t, held = p.targets, p.held
    zs, iterations = p.start, 0
    overdetermined = len(p.names) > len(zs)
    if overdetermined:
        # More requests than components: no body meets them all, and a path
        # that may overshoot none of them barely leaves the origin (all 58
        # of a man's measurements ended 14 cm short in stature).  The
        # compromise instead: from the linear answer (pulled straight back
        # inside the wall when beyond it), the plausible body whose misses,
        # each in the people's spread, are least, holding what is held.
        zs = _pull_inside(p, zs)
    first = p.evaluate(zs, jacobian=True)
    if overdetermined:
        spread = np.array([max(model.attribute(n).std, 1e-9) for n in p.names])
        free = np.full(len(p.names), np.inf)
        z, v, vals, steps = _refine(p, zs, first[0], first[1], -free, free, scale=spread,
                                    least_gain=1e-3, iterations=OVERDETERMINED_ITERATIONS)
        iterations += steps
        ok = True
    else:
        end = meet(p, t, zs, zs, first)
        z, v, vals, ok, iterations = end
    if not (ok and p.beyond(z) <= 0):
        # The origin's own values start the path of the requested
        # measurements; held ones keep their targets all along it.
        a0 = np.where(held, t, p.evaluate(p.origin, jacobian=False).values)
        end = Met(z, v, vals, ok, 0)
        best, steps = _path_stop(p, a0, end)
        iterations += steps
        z, v, vals = best.z, best.vertices, best.values
        # The start (the linear answer) competes when it is itself a body
        # the user could be given.
        if _start_competes(p, first, a0, vals):
            z, v, vals = zs, first.vertices, first.values
        z, v, vals, steps = _refine(p, z, v, vals, np.minimum(a0, t), np.maximum(a0, t))
        iterations += steps
    w = z * p.sigma
    achieved = dict(zip(p.names, vals.tolist()))
    unmet = {n: float(a - b) for n, a, b, m in zip(p.names, vals, t, p.met) if abs(a - b) > m}
    return SolveResult(w, v, achieved, unmet, iterations)
