"""One corpus body: MakeHuman modifiers solved to reproduce a real person's measurements.

For each subject: take its twin's measurement vector and age; draw the free
controls (the shape no measurement pins) and a start for the solved ones at
random; then solve the solved controls by bounded least squares on the
measurements' analytic Jacobians (scaled by the corpus tolerances), with a
weak pull towards the random start, so the bodies differ only in the
directions the measurements leave open.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from bodyshape_app.measure import Measurer
from bodyshape_app.vocabulary import BY_NAME, MEASUREMENT_NAMES
from model_builder.corpus.controls import Control, age_modifier, controls_for

# Weight of the pull towards the random start, relative to the measurements
# (a control moved by its spread costs as much as sqrt(PRIOR_WEIGHT) times a
# miss of one corpus tolerance): weak, so the measurements are met to a
# fraction of a millimetre wherever the targets can follow them.
PRIOR_WEIGHT = 0.1
# Evaluations (mesh + measurements + Jacobians) per body at most.
MAX_EVALUATIONS = 60


@dataclass
class Subject:
    """One corpus body: what was asked, what was used, what was measured.

    Attributes
    ----------
    id : str
    sex : str
    age : float
    requested : dict of str to float
        The twin's measurements (NaN: nothing requested).
    macro, local : dict of str to float
        The MakeHuman modifier values.
    twin : int
        The twin's ANSUR II ``subjectid`` (-1: none).
    achieved : dict of str to float
        Measured on the body.
    vertices : (V, 3) float32 or None
    solver_cost : float
    n_evaluations : int
    """

    id: str
    sex: str
    age: float
    requested: dict[str, float]
    macro: dict[str, float]
    local: dict[str, float]
    twin: int = -1
    achieved: dict[str, float] = field(default_factory=dict)
    vertices: np.ndarray | None = None
    solver_cost: float = 0.0
    n_evaluations: int = 0


class BodySolver:
    """Solve MakeHuman modifiers for requested measurements.

    Parameters
    ----------
    body : MakeHumanBody
    measurer : Measurer
    """

    def __init__(self, body, measurer: Measurer):
        self.body = body
        self.measurer = measurer
        self.tol = np.array([BY_NAME[n].tolerance.corpus for n in MEASUREMENT_NAMES])

    @staticmethod
    def _apply(controls, x, macro, local):
        macro, local = dict(macro), dict(local)
        for c, val in zip(controls, x):
            if c.macro:
                macro[c.macro] = float(val)
            for m in c.local:
                local[m] = float(val)
        return macro, local

    def solve(self, requested: np.ndarray, controls: list[Control], x0: np.ndarray,
              macro: dict, local: dict, prior_centre: np.ndarray | None = None,
              max_nfev: int = MAX_EVALUATIONS, prior_weight: float = PRIOR_WEIGHT):
        """Least-squares fit of ``controls`` to ``requested`` measurements.

        Parameters
        ----------
        requested : (M,) float
            Target values in :data:`MEASUREMENT_NAMES` order (NaN = free).
        controls : list of Control
        x0 : (k,) float
            Start.
        macro, local : dict
            The other modifier values, held fixed.
        prior_centre : (k,) float, optional
            Where the weak prior pulls each control (``x0`` by default).
        max_nfev : int
        prior_weight : float

        Returns
        -------
        x : (k,) float
        macro, local : dict
            The full modifier values.
        result : scipy OptimizeResult
        """
        macro_vars = [c.macro for c in controls if c.macro]
        local_mods = [m for c in controls for m in c.local]
        req = np.asarray(requested, float)
        use = np.isfinite(req)
        names = [n for n, u in zip(MEASUREMENT_NAMES, use) if u]
        target, tol = req[use], self.tol[use]
        lo = np.array([c.bounds[0] for c in controls])
        hi = np.array([c.bounds[1] for c in controls])
        prior = np.sqrt(prior_weight) / np.array([max(c.spread, 0.25) for c in controls])
        centre = x0 if prior_centre is None else np.asarray(prior_centre, float)
        # Columns of the modifiers' Jacobian summed into controls: a control
        # drives one macro variable or several local modifiers at once.
        to_ctrl = np.zeros((len(macro_vars) + len(local_mods), len(controls)))
        for i, c in enumerate(controls):
            if c.macro:
                to_ctrl[macro_vars.index(c.macro), i] = 1.0
            for m in c.local:
                to_ctrl[len(macro_vars) + local_mods.index(m), i] = 1.0
        cache: dict = {}

        def evaluate(x):
            key = x.tobytes()
            if cache.get("key") != key:
                mac, loc = self._apply(controls, x, macro, local)
                v = self.body.vertices(mac, loc)
                vals, jac = self.measurer.evaluate(v, names=names)
                jv = self.body.jacobian(mac, loc, macro_vars, local_mods)
                jc = (jac.reshape(len(vals), -1) @ jv) @ to_ctrl
                cache.update(key=key, vals=vals, jc=jc)
            return cache["vals"], cache["jc"]

        def fun(x):
            vals, _ = evaluate(x)
            return np.concatenate([(vals - target) / tol, prior * (x - centre)])

        def jac(x):
            _, jc = evaluate(x)
            return np.vstack([jc / tol[:, None], np.diag(prior)])

        x0c = np.clip(x0, lo, hi)
        res = least_squares(fun, x0c, jac=jac, bounds=(lo, hi), method="trf",
                            x_scale=1.0, max_nfev=max_nfev, xtol=1e-6, ftol=1e-6)
        mac, loc = self._apply(controls, res.x, macro, local)
        return res.x, mac, loc, res


def subject_id(sex: str, index: int) -> str:
    """``M0000``, ``F0012``: the corpus id of a sex's ``index``-th subject."""
    return f"{'M' if sex == 'male' else 'F'}{index:04d}"


def subject_seed(seed: int, sex: str, index: int) -> np.random.SeedSequence:
    """The random stream of one subject: the same whatever the corpus's size."""
    return np.random.SeedSequence([int(seed), 0 if sex == "male" else 1, int(index)])


def make_subject(index: int, sex: str, requested: np.ndarray, age: float,
                 seed_seq: np.random.SeedSequence, solver: BodySolver,
                 twin: int = -1) -> Subject:
    """Solve and measure one subject (deterministic for its inputs).

    Parameters
    ----------
    index : int
        The subject's place among its sex (its id).
    sex : str
    requested : (M,) float
        Measurements to reproduce, :data:`MEASUREMENT_NAMES` order (NaN: free).
    age : float
        Years.
    seed_seq : SeedSequence
        Draws the free controls, the ethnic blend and the start.
    solver : BodySolver
    twin : int
        The twin's survey id, recorded.
    """
    rng = np.random.default_rng(seed_seq)
    requested = np.asarray(requested, float)
    solved, free = controls_for(sex)
    race = rng.dirichlet([2.0, 2.0, 2.0])
    macro = {"gender": 1.0 if sex == "male" else 0.0, "age": age_modifier(age),
             "african": float(race[0]), "asian": float(race[1]), "caucasian": float(race[2])}
    local: dict[str, float] = {}
    for c in free:
        lo, hi = c.bounds
        val = float(np.clip(c.centre + c.spread * rng.standard_normal(), lo * 0.8, hi * 0.8))
        if c.macro:
            macro[c.macro] = val
        for m in c.local:
            local[m] = val
    x0 = np.array([np.clip(c.centre + c.spread * rng.standard_normal(), *c.bounds)
                   for c in solved])
    # Macro variables are pulled towards their random start (bodies differ
    # in build where the measurements allow); local targets towards zero, so
    # a target is used only as far as a measurement needs it.
    centre = np.array([x if c.macro else c.centre for c, x in zip(solved, x0)])
    _, mac, loc, res = solver.solve(requested, solved, x0, macro, local, prior_centre=centre)
    vertices = solver.body.vertices(mac, loc).astype(np.float32)
    achieved = solver.measurer(vertices.astype(np.float64))
    return Subject(subject_id(sex, index), sex, float(age),
                   dict(zip(MEASUREMENT_NAMES, requested.tolist())), mac, loc, int(twin),
                   achieved, vertices, float(res.cost), int(res.nfev))
