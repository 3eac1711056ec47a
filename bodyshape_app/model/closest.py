"""The closest plausible body: refining a body towards requests it cannot all meet.

:func:`refine` is the last stage of :func:`bodyshape_app.model.solver.solve_exact`
for requests beyond the plausibility wall (or more of them than the model
has components): Gauss-Newton steps on the linearised measurements, each
solved as a small quadratic programme in the k weights (SLSQP) with the
wall kept exactly.  Pure numpy and scipy: the solver passes in how to
measure a body and how far beyond the wall it lies.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from ..core.errors import BodyShapeError

# How close to the wall a stopped request ends (share of the wall's radius):
# the search along the path stops within this of the wall, inside it.
WALL_MARGIN = 1e-3
# Refinement of a body beyond reach: at most this many Gauss-Newton steps,
# stopping once a step gains less than this share of the remaining miss.
# (1e-4: along the wall's slabs the steps are short, and at 1e-3 a 250 kg
# request stopped 2.7 kg short of the heaviest plausible body.)
REFINE_ITERATIONS = 20
REFINE_GAIN = 1e-4


def try_body(evaluate, z):
    """``evaluate(z, jacobian=False)``, or None for a body a tape cannot be put
    round (a trial step gone too far: rejected like any other worse step)."""
    try:
        return evaluate(z, jacobian=False)
    except BodyShapeError:
        return None


def miss(vals, t, tol, held):
    """Sum of squared scaled misses of the requested (not held) measurements."""
    r = ((vals - t) / tol)[~held]
    return float(r @ r)


def pull_back(problem, z, v, vals, J, lo, hi, tol):
    """Pull a trial back onto held values, the bounds ``lo``/``hi`` and the wall
    (minimum-norm steps with ``J``, the Jacobian (m, k) of the step's start;
    misses in ``tol``).  Returns (z, vertices, values, ok)."""
    t, met, held = problem.targets, problem.met, problem.held
    wall = problem.wall
    zr, radius, limit, slab = wall.centre, wall.radius, wall.limit, wall.slab
    req = ~held
    slack = 0.05 * met  # overshoot allowed in a result: well inside "met"
    r_in = radius * (1 - WALL_MARGIN)
    l_in = limit * (1 - WALL_MARGIN)
    P, s_in = slab[0], slab[1] * (1 - WALL_MARGIN)
    ident = np.eye(len(z))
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
        got = try_body(problem.evaluate, z + dz)
        if got is None:
            return z, v, vals, False
        z = z + dz
        v, vals, _ = got
    return z, v, vals, False


def refine(problem, z, v, vals, lo, hi, scale=None, least_gain=1.0,
           iterations=REFINE_ITERATIONS):
    """From a plausible ``z``, the closest plausible body to the problem's targets.

    Minimises :func:`miss` (each miss in ``scale``, the problem's
    tolerances by default) subject to the held values, the wall
    (``problem.beyond`` <= 0: the ball, the box and the attributes' slabs
    about its centre) and ``lo <= values <= hi`` for the requests (no
    overshoot), by Gauss-Newton steps whose linearised problem is solved by
    SLSQP.  Only plausible, closer bodies are accepted, so the result is
    never further than ``z``.

    Parameters
    ----------
    problem : bodyshape_app.model.problem.Problem
    z : (k,) float
        A plausible start, and its vertices ``v`` (V, 3) and values ``vals`` (m,).
    lo, hi : (m,) float
        Bounds on the requested values (``-inf``, ``inf``: none).
    scale : (m,) float, optional
    least_gain : float
        Stop once a step gains less than this (in scaled misses).
    iterations : int

    Returns
    -------
    (z, vertices, values, steps)
    """
    t, held = problem.targets, problem.held
    tol = problem.tol if scale is None else scale
    evaluate, beyond = problem.evaluate, problem.beyond
    wall = problem.wall
    zr, radius, limit, slab = wall.centre, wall.radius, wall.limit, wall.slab
    req = ~held
    # The programme's wall lies a little inside the real one, so the
    # correction of a step has room to move without leaving it.
    r_in = radius * (1 - WALL_MARGIN)
    l_in = limit * (1 - WALL_MARGIN)
    P, s_in = slab[0], slab[1] * (1 - WALL_MARGIN)
    k = len(z)

    F = miss(vals, t, tol, held)
    steps = 0
    for _ in range(iterations):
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
        hi_r = np.minimum((hi - vals) / tol / norm, 1e9)   # finite for SLSQP
        lo_r = np.maximum((lo - vals) / tol / norm, -1e9)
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
            got = try_body(evaluate, trial)
            if got is None:
                step = step / 2
                continue
            v_t, vals_t, _ = got
            trial, v_t, vals_t, ok = pull_back(problem, trial, v_t, vals_t, J, lo, hi, tol)
            F_t = miss(vals_t, t, tol, held)
            if ok and beyond(trial) <= 0 and F_t < F:
                break
            step = step / 2
        else:
            break
        gain = np.sqrt(F) - np.sqrt(F_t)
        z, v, vals, F = trial, v_t, vals_t, F_t
        if gain < max(least_gain, REFINE_GAIN * np.sqrt(F)):
            break
    return z, v, vals, steps
