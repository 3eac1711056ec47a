"""A synthetic population of bodies in correspondence, driven by real statistics.

For each subject: draw a measurement vector (and age) from the population's
joint normal distribution for that sex; draw the body-shape details that no
measurement pins (limb fat and muscle, buttock and breast shape, the ethnic
blend...) at random; then solve for the MakeHuman modifiers that reproduce
the drawn measurements (bounded Gauss-Newton on the measurements' analytic
Jacobians, with a weak pull towards a random start so the bodies differ in
the directions the measurements do not fix).  Every body is written in the
template topology, feet on the floor.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

from bodyshape_app import __version__
from bodyshape_app.assets_path import asset_path
from bodyshape_app.errors import BodyShapeError
from bodyshape_app.measure import Measurer
from bodyshape_app.meshes import write_mesh
from bodyshape_app.output_dir import atomic_dir
from bodyshape_app.population import default_population_path, load_population
from bodyshape_app.template import load_template
from bodyshape_app.vocabulary import BY_NAME, ESSENTIAL_NAMES
from model_builder.corpus.schema import (FORMAT_VERSION, CorpusRow, measurement_record,
                                         write_corpus)
from model_builder.makehuman import MACRO_DEFAULTS, MakeHumanBody, default_asset_path
from model_builder.population import file_sha256

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Control:
    """One solved parameter: a macro variable or a (symmetric) local modifier.

    Attributes
    ----------
    name : str
    macro : str or None
        The macro variable it sets.
    local : tuple of str
        The local modifiers it sets to the same value (left and right twins).
    bounds : (float, float)
    spread : float
        Standard deviation of the random start around ``centre``.
    centre : float
    """

    name: str
    macro: str | None = None
    local: tuple[str, ...] = ()
    bounds: tuple[float, float] = (-1.0, 1.0)
    spread: float = 0.25
    centre: float = 0.0


def _sym(name: str) -> tuple[str, ...]:
    return (f"l-{name}", f"r-{name}")


def _pair(stem: str) -> str:
    return f"{stem}-decr|incr"


# MakeHuman's arms are about a sixth shorter than ANSUR's acromion-radiale-
# stylion lengths for the same stature; its two arm-length targets are
# therefore extrapolated (linearly, up to 2.5 times their nominal size).
ARM_LIMIT = 2.5
# MakeHuman's heaviest bodies are lighter than many soldiers; its weight
# macro is extrapolated up to this value (1 is MakeHuman's maximum).
WEIGHT_LIMIT = 1.4

SOLVED: tuple[Control, ...] = (
    Control("height", macro="height", bounds=(0.0, 1.0), spread=0.0, centre=0.5),
    Control("weight", macro="weight", bounds=(0.0, WEIGHT_LIMIT), spread=0.15, centre=0.7),
    Control("muscle", macro="muscle", bounds=(0.0, 1.0), spread=0.15, centre=0.55),
    Control("proportions", macro="proportions", bounds=(0.0, 1.0), spread=0.15, centre=0.5),
    Control("upperarm-length", local=(_pair("measure-upperarm-length"),), bounds=(-1.0, ARM_LIMIT)),
    Control("lowerarm-length", local=(_pair("measure-lowerarm-length"),), bounds=(-1.0, ARM_LIMIT)),
    Control("shoulder-dist", local=(_pair("measure-shoulder-dist"),)),
    Control("hip-scale-horiz", local=(_pair("hip-scale-horiz"),)),
    Control("head-scale-horiz", local=(_pair("head-scale-horiz"),)),
    Control("upperleg-height", local=(_pair("measure-upperleg-height"),)),
    Control("lowerleg-height", local=(_pair("measure-lowerleg-height"),)),
    Control("bust-circ", local=(_pair("measure-bust-circ"),)),
    Control("waist-circ", local=(_pair("measure-waist-circ"),)),
    Control("hips-circ", local=(_pair("measure-hips-circ"),)),
    Control("neck-circ", local=(_pair("measure-neck-circ"),)),
    Control("thigh-circ", local=(_pair("measure-thigh-circ"),)),
    # A little belly, not a pregnancy: the heavy get it from the weight macro.
    Control("stomach-pregnant", local=(_pair("stomach-pregnant"),), bounds=(-1.0, 0.5),
            spread=0.15),
    Control("torso-scale-depth", local=(_pair("torso-scale-depth"),), spread=0.15),
    Control("torso-scale-horiz", local=(_pair("torso-scale-horiz"),), spread=0.15),
    Control("upperleg-fat", local=tuple(_pair(s) for s in _sym("upperleg-fat")), spread=0.25),
)
FEMALE_ONLY = (Control("cupsize", macro="cupsize", bounds=(0.0, 1.0), spread=0.15, centre=0.5),)

# Details no measurement pins: drawn at random, then held while solving.
FREE: tuple[Control, ...] = tuple(
    [Control(n, local=tuple(_pair(s) for s in _sym(n)), spread=0.2) for n in (
        "upperarm-fat", "upperarm-muscle", "lowerarm-fat", "lowerarm-muscle",
        "upperleg-muscle", "lowerleg-fat", "lowerleg-muscle",
        "upperarm-shoulder-muscle", "leg-valgus")]
    + [Control(n, local=(_pair(n),), spread=0.2) for n in (
        "buttocks-volume", "torso-muscle-dorsi", "torso-muscle-pectoral", "torso-vshape",
        "neck-double", "stomach-tone", "pelvis-tone", "head-fat", "head-age",
        "head-scale-depth", "head-scale-vert", "measure-napetowaist-dist",
        "measure-frontchest-dist", "measure-underbust-circ", "measure-calf-circ",
        "measure-knee-circ", "measure-upperarm-circ", "measure-neck-height")]
)
FEMALE_FREE = (Control("firmness", macro="firmness", bounds=(0.0, 1.0), spread=0.2, centre=0.5),
               Control("breast-point", local=(_pair("breast-point"),), spread=0.3),
               Control("breast-dist", local=(_pair("breast-dist"),), spread=0.3))

# Weight of the pull towards the random start, relative to the measurements.
PRIOR_WEIGHT = 4.0

AGE_YOUNG, AGE_OLD = 25.0, 90.0  # MakeHuman's age 0.5 and 1.0


def age_modifier(age: float) -> float:
    """MakeHuman's age value for an age in years (adults: 25 y -> 0.5, 90 y -> 1)."""
    return float(np.clip(0.5 + 0.5 * (age - AGE_YOUNG) / (AGE_OLD - AGE_YOUNG), 0.5, 1.0))


@dataclass
class Subject:
    """One corpus body: what was asked, what was used, what was measured."""

    id: str
    sex: str
    age: float
    requested: dict[str, float]
    macro: dict[str, float]
    local: dict[str, float]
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
        self.tol = np.array([BY_NAME[n].tolerance.corpus for n in ESSENTIAL_NAMES])

    def _apply(self, controls, x, macro, local):
        macro, local = dict(macro), dict(local)
        for c, val in zip(controls, x):
            if c.macro:
                macro[c.macro] = float(val)
            for m in c.local:
                local[m] = float(val)
        return macro, local

    def solve(self, requested: np.ndarray, controls: list[Control], x0: np.ndarray,
              macro: dict, local: dict, prior_centre: np.ndarray | None = None,
              max_nfev: int = 40):
        """Least-squares fit of ``controls`` to ``requested`` measurements.

        Parameters
        ----------
        requested : (M,) float
            Target values in :data:`ESSENTIAL_NAMES` order (NaN = free).
        controls : list of Control
        x0 : (k,) float
            Start.
        prior_centre : (k,) float, optional
            Where the weak prior pulls each control (``x0`` by default).
        macro, local : dict
            The other modifier values, held fixed.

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
        lo = np.array([c.bounds[0] for c in controls])
        hi = np.array([c.bounds[1] for c in controls])
        prior = np.sqrt(PRIOR_WEIGHT) / np.array([max(c.spread, 0.25) for c in controls])
        centre = x0 if prior_centre is None else np.asarray(prior_centre, float)
        cache: dict = {}

        def evaluate(x):
            key = x.tobytes()
            if cache.get("key") != key:
                mac, loc = self._apply(controls, x, macro, local)
                v = self.body.vertices(mac, loc)
                vals, jac = self.measurer.evaluate(v, names=ESSENTIAL_NAMES)
                jv = self.body.jacobian(mac, loc, macro_vars, local_mods)
                jm = jac.reshape(len(vals), -1) @ jv
                # Columns back to controls: a control drives one macro or
                # several local modifiers at once.
                jc = np.zeros((len(vals), len(controls)))
                for i, c in enumerate(controls):
                    if c.macro:
                        jc[:, i] = jm[:, macro_vars.index(c.macro)]
                for i, c in enumerate(controls):
                    for m in c.local:
                        jc[:, i] += jm[:, len(macro_vars) + local_mods.index(m)]
                cache.update(key=key, vals=vals, jc=jc)
            return cache["vals"], cache["jc"]

        def fun(x):
            vals, _ = evaluate(x)
            r = (vals - np.nan_to_num(req)) / self.tol
            return np.concatenate([r[use], prior * (x - centre)])

        def jac(x):
            _, jc = evaluate(x)
            return np.vstack([jc[use] / self.tol[use, None], np.diag(prior)])

        x0c = np.clip(x0, lo, hi)
        res = least_squares(fun, x0c, jac=jac, bounds=(lo, hi), method="trf",
                            x_scale=1.0, max_nfev=max_nfev, xtol=1e-6, ftol=1e-6)
        mac, loc = self._apply(controls, res.x, macro, local)
        return res.x, mac, loc, res


# ----------------------------------------------------------------------------
# Drawing subjects
# ----------------------------------------------------------------------------

# Draws farther than this from the mean (Mahalanobis distance squared, the
# chi-square 99th percentile for 13 variables) are redrawn: the 1 % of
# combinations MakeHuman's targets can only meet with a distorted body.
MAX_MAHALANOBIS2 = 27.69


def draw_request(population, sex: str, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """One measurement vector and age drawn from the population.

    Draws outside the survey's observed range of any variable, or farther
    from the mean than :data:`MAX_MAHALANOBIS2`, are redrawn.

    Returns
    -------
    measurements : (M,) float
        In :data:`ESSENTIAL_NAMES` order.
    age : float
        Years.
    """
    names = list(population.variables)
    lo = population.percentile(sex, 0)
    hi = population.percentile(sex, 100)
    mean, prec = population.mean(sex), np.linalg.inv(population.cov(sex))
    for _ in range(1000):
        x = population.sample(sex, 1, rng)[0]
        d2 = (x - mean) @ prec @ (x - mean)
        if np.all(x >= lo) and np.all(x <= hi) and d2 <= MAX_MAHALANOBIS2:
            break
    idx = [names.index(n) for n in ESSENTIAL_NAMES]
    return x[idx], float(x[names.index("age")])


def _controls_for(sex: str) -> tuple[list[Control], list[Control]]:
    solved = list(SOLVED) + (list(FEMALE_ONLY) if sex == "female" else [])
    free = list(FREE) + (list(FEMALE_FREE) if sex == "female" else [])
    return solved, free


def make_subject(index: int, sex: str, seed_seq: np.random.SeedSequence, population,
                 solver: BodySolver) -> Subject:
    """Draw, solve and measure one subject (deterministic for its seed)."""
    rng = np.random.default_rng(seed_seq)
    requested, age = draw_request(population, sex, rng)
    solved, free = _controls_for(sex)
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
    achieved = solver.measurer(vertices.astype(np.float64), ESSENTIAL_NAMES)
    sid = f"{'M' if sex == 'male' else 'F'}{index:04d}"
    return Subject(sid, sex, age, dict(zip(ESSENTIAL_NAMES, requested.tolist())),
                   mac, loc, achieved, vertices, float(res.cost), int(res.nfev))


# Worker-process state: each process loads the body and template once.
_WORKER: dict = {}


def _worker_init(body_path, population_path):
    body = MakeHumanBody(body_path)
    _WORKER["solver"] = BodySolver(body, Measurer(load_template()))
    _WORKER["population"] = load_population(population_path)


def _worker_run(job):
    index, sex, seed_seq = job
    return make_subject(index, sex, seed_seq, _WORKER["population"], _WORKER["solver"])


# ----------------------------------------------------------------------------
# The corpus on disk
# ----------------------------------------------------------------------------

def modifier_columns(body) -> list[str]:
    """Every modifier column of ``attributes.csv`` (prefixed ``mh_``)."""
    return [f"mh_{k}" for k in MACRO_DEFAULTS] + [f"mh_{m}" for m in body.local_modifiers]


def corpus_row(subject: Subject, mod_cols: list[str]) -> CorpusRow:
    """A subject's row of ``attributes.csv``: measured, requested, every modifier."""
    mods = {f"mh_{k}": subject.macro.get(k, v) for k, v in MACRO_DEFAULTS.items()}
    mods.update({f"mh_{k}": v for k, v in subject.local.items()})
    return CorpusRow(subject.id, subject.sex, subject.age, subject.achieved, subject.requested,
                     {c: mods.get(c, 0.0) for c in mod_cols})


def generate_corpus(out_dir: str | Path, n_male: int = 125, n_female: int = 125, seed: int = 0,
                    jobs: int | None = None, force: bool = False,
                    body_path: str | Path | None = None,
                    population_path: str | Path | None = None,
                    progress: Callable[[int, int], None] | None = None) -> list[Subject]:
    """Generate a corpus into ``out_dir``.

    Writes ``<id>.ply`` per subject, ``attributes.csv`` and ``corpus.json``
    (settings and provenance).  The corpus is built in a temporary folder
    beside ``out_dir`` and renamed into place at the end, so an interrupted
    or failed run leaves ``out_dir`` as it was.

    Parameters
    ----------
    out_dir : path-like
        Must not exist or be empty, unless ``force``.
    n_male, n_female : int
        Subjects per sex (>= 0, not both 0).
    seed : int
        Same seed, same corpus, byte for byte.
    jobs : int, optional
        Worker processes (default: the machine's cores).
    progress : callable(done, total), optional
    """
    for label, n in (("n_male", n_male), ("n_female", n_female)):
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise BodyShapeError(f"{label} must be a whole number >= 0, got {n}")
    if n_male + n_female == 0:
        raise BodyShapeError("the corpus needs at least one subject (n_male + n_female >= 1)")
    body_path = Path(body_path) if body_path else default_asset_path()
    population_path = Path(population_path) if population_path else default_population_path()
    for p in (body_path, population_path):
        if not Path(p).is_file():
            raise BodyShapeError(f"{p}: missing (run bodyshape-build import-makehuman / population)")

    root = np.random.SeedSequence(seed)
    seeds = root.spawn(n_male + n_female)
    jobs_list = [(i, "male", seeds[i]) for i in range(n_male)] + \
                [(i, "female", seeds[n_male + i]) for i in range(n_female)]
    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(jobs_list)))

    with atomic_dir(out_dir, force=force) as tmp:
        template = load_template()
        body = MakeHumanBody(body_path)
        # One BLAS thread per worker: the processes already fill the cores,
        # and single-threaded sums keep results identical for any job count.
        saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                 "MKL_NUM_THREADS")}
        os.environ.update({k: "1" for k in saved})
        try:
            ctx = mp.get_context("spawn")
            pool = ctx.Pool(n_jobs, initializer=_worker_init,
                            initargs=(str(body_path), str(population_path)))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        subjects: list[Subject] = []
        with pool:
            for s in pool.imap(_worker_run, jobs_list):
                write_mesh(tmp / f"{s.id}.ply", s.vertices, template.faces)
                s.vertices = None
                subjects.append(s)
                if progress:
                    progress(len(subjects), len(jobs_list))
        mod_cols = modifier_columns(body)
        manifest = {
            "format_version": FORMAT_VERSION,
            "generator": f"bodyshape-build corpus {__version__}",
            "seed": seed, "n_male": n_male, "n_female": n_female,
            "template_sha256": file_sha256(body_path),
            "landmarks_sha256": file_sha256(asset_path("landmarks.json")),
            "population_sha256": file_sha256(population_path),
            **measurement_record(),
            "solved_controls": [c.name for c in SOLVED] + [c.name for c in FEMALE_ONLY],
            "arm_length_target_limit": ARM_LIMIT,
        }
        write_corpus(tmp, [corpus_row(s, mod_cols) for s in subjects], manifest, mod_cols)
    return subjects
