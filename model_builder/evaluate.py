"""How good is a shape model?  Compactness, generalization, specificity, control.

``bodyshape-build evaluate MODEL CORPUS_DIR -o REPORT_DIR`` measures a model
built by ``bodyshape-build model`` against the corpus it was built from (the
subjects of the model's sex), in the terms of statistical shape modelling
(Styner et al. 2003; Davies 2002) and of the paper (Allen, Curless & Popovic
2004):

1. **Compactness**: the share of the variance the first k components explain.
2. **Generalization**: how well a model of the others represents a body it
   has not seen (leave-one-out reconstruction error by k).
3. **Specificity**: how close random bodies of the model are to a real one
   (mean distance of samples to the nearest training body by k).
4. **Measurement control**: asked for a held-out subject's measurements, how
   close does the synthesized body measure -- all measurements requested
   together, and each alone with the others following the population trend.
5. **The paper's Fig. 2**: the first component's weight against stature.

Distances are per vertex (Euclidean, mm) between bodies in correspondence.

The leave-one-out refit works on the n x n Gram matrix of the corpus: the
PCA of the n - 1 others is an (n - 1) x (n - 1) eigendecomposition of a
re-centred block of it, and the held-out body's coefficients and
reconstruction are combinations of the training rows (see
:func:`loo_reconstruction`).

The report folder is written in a temporary folder beside it and renamed into
place at the end, so a failure leaves an older report as it was.
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from bodyshape_app.atomic import check_writable
from bodyshape_app.output_dir import atomic_dir
from bodyshape_app.errors import BodyShapeError
from bodyshape_app.regression import line_fit
from bodyshape_app.units import UNITS

log = logging.getLogger(__name__)

#: Numbers of components at which the curves are tabulated.
DEFAULT_KS = (1, 2, 5, 10, 20, 40)
#: Random bodies drawn per k for specificity.
N_SAMPLES = 100
#: Fewest subjects of the model's sex the evaluation accepts (leave-one-out
#: needs >= 3, the held-out split >= 3 to train on and >= 1 to test).
MIN_SUBJECTS = 5

_PLOTS = {
    "compactness": "compactness.png",
    "generalization": "generalization.png",
    "specificity": "specificity.png",
    "measurement_control": "measurement_control.png",
    "pc1_stature": "pc1_stature.png",
}


# ----------------------------------------------------------------------
# The statistics, on arrays (metres in, metres out)
def _per_vertex(residual: np.ndarray) -> np.ndarray:
    """(..., 3V) coordinate differences -> (..., V) Euclidean distances."""
    r = residual.reshape(*residual.shape[:-1], -1, 3)
    return np.sqrt(np.einsum("...j,...j->...", r, r))


def loo_reconstruction(X: np.ndarray, ks, progress=None) -> dict:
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
    dict
        ``mean`` (n, len(ks)): each subject's mean per-vertex distance;
        ``p95`` (n, len(ks)): its 95th percentile of per-vertex distances;
        ``p95_pooled`` (len(ks),): the 95th percentile over every subject's
        vertices; ``coefficients``: list over subjects of (max k,) arrays.
        All in the units of ``X``.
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
    return {"mean": mean, "p95": p95,
            "p95_pooled": np.array([np.percentile(dists[j], 95) for j in range(len(ks))]),
            "coefficients": coefs}


def specificity(X: np.ndarray, ks, n_samples: int = N_SAMPLES, seed: int = 0) -> dict:
    """Mean per-vertex distance of random model bodies to the nearest training body.

    The PCA is fitted on all of ``X``; for each k, ``n_samples`` weight
    vectors ``w ~ N(0, diag(stdev_k^2))`` are drawn (the same standard-normal
    draws for every k, so the curves are paired) and reconstructed; each
    sample's distance is the smallest mean per-vertex distance to a body of
    ``X``.

    Returns
    -------
    dict
        ``mean``, ``std`` (len(ks),) over the samples; ``samples``
        (len(ks), n_samples) each sample's distance, in the units of ``X``.
    """
    from model_builder.pca import PCA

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
    return {"mean": out.mean(axis=1), "std": out.std(axis=1, ddof=1) if n_samples > 1
            else np.zeros(len(ks)), "samples": out}


def measurement_control(corpus, sex: str, k: int, names: list[str], train: np.ndarray,
                        test: np.ndarray) -> dict:
    """Synthesize held-out subjects from their attributes and measure the result.

    A model of ``k`` components is built on the ``train`` rows of the corpus;
    for each ``test`` row its true attributes are requested (a) all together
    and (b) each alone, the others following the population trend.

    Returns
    -------
    dict
        ``k`` (as built), ``names`` (the measured attributes),
        ``true``, ``all``, ``alone``: (n_test, len(names)) arrays of values.
    """
    from bodyshape_app.model import ShapeModel
    from model_builder.build import attribute_matrix, build_model

    built = build_model(corpus, sex, n_components=k, attributes=names, rows=train)
    model = ShapeModel.from_arrays(**built)
    truth = attribute_matrix(corpus, names, test)
    measured = [a.name for a in model.attributes if a.measured]
    unknown = [n for n in measured if n not in model.measurer.names]
    if unknown:
        log.warning("attribute(s) %s cannot be measured on a mesh; skipped",
                    ", ".join(unknown))
        measured = [n for n in measured if n not in unknown]
    col = [names.index(n) for n in measured]
    from bodyshape_app.solve import solve_exact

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
    return {"k": model.n_components, "names": measured, "true": truth[kept][:, col],
            "all": np.reshape(got_all, shape), "alone": np.reshape(got_alone, shape),
            "exact": np.reshape(got_exact, shape), "model": model, "failed": failed}


def fit_line(x: np.ndarray, y: np.ndarray) -> dict:
    """:func:`bodyshape_app.regression.line_fit` as the report's JSON record
    (``slope``, ``intercept``, ``r2`` (NaN for a constant y), ``n``)."""
    f = line_fit(x, y)
    return {"slope": f.slope, "intercept": f.intercept, "r2": f.r2, "n": f.n}


# ----------------------------------------------------------------------
# Plots (matplotlib's object API on the Agg canvas: no display, no pyplot state)
def _figure(width=6.0, height=4.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _plot_compactness(path, cumulative, k_model, table_ks):
    fig = _figure()
    ax = fig.add_subplot()
    ks = np.arange(1, len(cumulative) + 1)
    ax.plot(ks, cumulative, "-", color="C0", lw=1.5, label="cumulative variance")
    tk = [k for k in table_ks if k <= len(cumulative)]
    ax.plot(tk, [cumulative[k - 1] for k in tk], "o", color="C0")
    for k in tk:
        ax.annotate(f"{cumulative[k - 1]:.4f}", (k, cumulative[k - 1]), xytext=(0, -14),
                    textcoords="offset points", ha="center", fontsize=8)
    if 1 <= k_model <= len(cumulative):
        ax.axvline(k_model, color="0.5", ls="--", lw=1, label=f"model: k = {k_model}")
    ax.set_xscale("log")
    ax.set_xticks(tk)
    ax.set_xticklabels([str(k) for k in tk])
    ax.minorticks_off()
    ax.set_xlabel("number of components k")
    ax.set_ylabel("cumulative variance explained")
    # The curve starts high (stature dominates): zoom on its range.
    low = max(0.0, math.floor((cumulative[0] - 0.02) * 20) / 20)
    ax.set_ylim(low, 1.005)
    ax.set_xlim(0.8, len(cumulative) * 1.1)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title("Compactness")
    fig.savefig(path)


def _plot_curve(path, ks, series, ylabel, title):
    fig = _figure()
    ax = fig.add_subplot()
    for label, values, style, *err in series:
        if err:
            ax.errorbar(ks, values, yerr=err[0], fmt=style, capsize=3, label=label)
        else:
            ax.plot(ks, values, style, label=label)
    ax.set_xlabel("number of components k")
    ax.set_ylabel(ylabel)
    ax.set_xscale("log")
    ax.set_xticks(ks)
    ax.set_xticklabels([str(k) for k in ks])
    ax.minorticks_off()
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.savefig(path)


def _plot_measurement_control(path, rows):
    lengths = [r for r in rows if r["unit"] == "mm"]
    masses = [r for r in rows if r["unit"] != "mm"]
    fig = _figure(8.0, 4.5)
    gs = fig.add_gridspec(1, 2, width_ratios=[max(len(lengths), 1), max(len(masses), 1) + 0.5])
    for spec, group, unit in ((gs[0, 0], lengths, "mm"), (gs[0, 1], masses, "kg")):
        if not group:
            continue
        ax = fig.add_subplot(spec)
        x = np.arange(len(group))
        ax.bar(x - 0.2, [r["all_mean"] for r in group], 0.4, label="all requested")
        ax.bar(x + 0.2, [r["alone_mean"] for r in group], 0.4, label="alone (others: trend)")
        ax.set_xticks(x)
        ax.set_xticklabels([r["name"].replace("_", " ") for r in group], rotation=60,
                           ha="right", fontsize=8)
        ax.set_ylabel(f"mean absolute error ({unit})")
        ax.grid(alpha=0.3, axis="y")
        if unit == "mm":
            ax.legend(fontsize=8)
    fig.suptitle("Measurement control on held-out subjects")
    fig.savefig(path)


def _plot_pc1(path, stature, w1, line):
    fig = _figure(5.5, 4.5)
    ax = fig.add_subplot()
    ax.scatter(stature, w1, s=12, alpha=0.7, label="training bodies")
    xs = np.linspace(stature.min(), stature.max(), 2)
    ax.plot(xs, line["slope"] * xs + line["intercept"], color="C3",
            label=f"fit: R² = {line['r2']:.3f}")
    ax.set_xlabel("stature (m)")
    ax.set_ylabel("weight of principal component 1")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"First component vs stature (R² = {line['r2']:.3f})")
    fig.savefig(path)


# ----------------------------------------------------------------------
# The report
def _check_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise BodyShapeError(f"{out_dir}: exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / "report.json").is_file():
        raise BodyShapeError(f"{out_dir}: folder is not empty and holds no earlier report; "
                             "refusing to replace it (choose another -o)")


def _unit(attr) -> tuple[str, float]:
    """Display unit and factor from SI for an attribute's errors."""
    mm = UNITS["mm"]
    return (mm.label, mm.scale) if attr.unit == "m" else (attr.unit or "-", 1.0)


def _markdown(rep: dict) -> str:
    m, c = rep["model"], rep["corpus"]
    out = [f"# Shape model evaluation: {m['name']}", ""]
    who = "" if m["sex"] == "all" else f" {m['sex']}"
    out += [f"- Model: `{m['path']}` ({m['sex']}, k = {m['k']}, {m['n_subjects']} subjects)",
            f"- Corpus: `{c['path']}`, {c['n_subjects']}{who} subjects used",
            f"- Run time: {rep['run_time_s']:.1f} s", ""]
    if not c["matches_model"]:
        out += ["> **Note:** the model's provenance names another corpus "
                f"(sha256 `{m['corpus_sha256']}`); the figures below compare it with this one.", ""]

    comp = rep["compactness"]
    out += ["## 1. Compactness", "",
            "Share of the shape variance explained by the first k components "
            "(from the model file's `explained_variance_ratio`).", "",
            "| k | cumulative variance |", "|---:|---:|"]
    out += [f"| {k} | {v:.4f} |" for k, v in zip(comp["k"], comp["cumulative"])]
    out += ["", f"![compactness]({_PLOTS['compactness']})", ""]

    gen = rep["generalization"]
    out += ["## 2. Generalization", "",
            "Leave-one-out: the PCA refitted without each subject, the subject projected on "
            "its first k components and reconstructed.  Per-vertex Euclidean distance to the "
            "true body, mm: mean over subjects of their mean, and the 95th percentile of all "
            "subjects' per-vertex distances.", "",
            "| k | mean (mm) | 95th percentile (mm) |", "|---:|---:|---:|"]
    out += [f"| {k} | {a:.2f} | {b:.2f} |"
            for k, a, b in zip(gen["k"], gen["mean_mm"], gen["p95_mm"])]
    out += ["", f"![generalization]({_PLOTS['generalization']})", ""]

    spec = rep["specificity"]
    out += ["## 3. Specificity", "",
            f"{spec['n_samples']} random bodies per k, weights ~ N(0, diag(stdev²)) of a model "
            "refitted on all the subjects; mean per-vertex distance to the nearest training "
            "body, mm (mean ± standard deviation over the samples).", "",
            "| k | mean (mm) | std (mm) |", "|---:|---:|---:|"]
    out += [f"| {k} | {a:.2f} | {b:.2f} |"
            for k, a, b in zip(spec["k"], spec["mean_mm"], spec["std_mm"])]
    out += ["", f"![specificity]({_PLOTS['specificity']})", ""]

    mc = rep["measurement_control"]
    out += ["## 4. Measurement control", "",
            f"A model of k = {mc['k']} components built on {mc['n_train']} subjects; each of "
            f"the {mc['n_test']} held-out subjects (holdout {mc['holdout']:g}, seed {mc['seed']}) "
            "synthesized from its true attributes, (a) all requested together, (b) each "
            "alone with the others following the population trend, (c) all together "
            "through the exact solver (bodyshape_app.solve), and measured on the mesh. "
            "Absolute error: mm, kg for weight.", "",
            "| measurement | unit | (a) all: mean | (a) all: p95 | (b) alone: mean "
            "| (b) alone: p95 | (c) exact: mean | (c) exact: p95 |",
            "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in mc["measurements"]:
        out.append(f"| {r['name']} | {r['unit']} | {r['all_mean']:.2f} | {r['all_p95']:.2f} "
                   f"| {r['alone_mean']:.2f} | {r['alone_p95']:.2f} "
                   f"| {r['exact_mean']:.2f} | {r['exact_p95']:.2f} |")
    if mc.get("failed"):
        out += ["", f"> **Note:** {len(mc['failed'])} held-out subject(s) could not be "
                f"measured on their synthesized body and are left out: {', '.join(mc['failed'])}."]
    if mc["underdetermined"]:
        out += ["", f"> **Note:** {mc['n_train']} training subjects for "
                f"{len(mc['measurements']) + len(mc['skipped'])} attributes plus an intercept: "
                "the regression on all of them is underdetermined, so (a) is not meaningful "
                "here."]
    if mc["skipped"]:
        out += ["", f"Not measurable on a mesh, skipped: {', '.join(mc['skipped'])}."]
    out += ["", f"![measurement control]({_PLOTS['measurement_control']})", ""]

    pc = rep["pc1_stature"]
    out += ["## 5. First component vs stature (the paper's Fig. 2)", ""]
    if pc is None:
        out += ["The model has no `stature` attribute; skipped.", ""]
    else:
        out += [f"Weight of principal component 1 against stature over the {pc['n']} training "
                f"bodies: weight = {pc['slope']:.4f} × stature {pc['intercept']:+.4f}, "
                f"R² = {pc['r2']:.3f}.", "",
                f"![PC 1 vs stature]({_PLOTS['pc1_stature']})", ""]
    return "\n".join(out)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


def evaluate(model_path, corpus_dir, out_dir, holdout: float = 0.2, seed: int = 0, *,
             ks=None, n_samples: int = N_SAMPLES) -> dict:
    """Evaluate a shape model against its corpus; write the report folder.

    Parameters
    ----------
    model_path : path-like
        A model file of ``bodyshape-build model``.
    corpus_dir : path-like
        The corpus (``bodyshape-build corpus`` output); its subjects of the
        model's sex are used.
    out_dir : path-like
        Report folder: ``report.md``, ``report.json`` and PNG plots.  An
        earlier report there is replaced at the end; any other non-empty
        folder is refused.
    holdout : float
        Share of the subjects held out for measurement control (0 < h < 1).
    seed : int
        Seeds the held-out split and the specificity samples.
    ks : sequence of int, optional
        Numbers of components for generalization and specificity (default
        1, 2, 5, 10, 20, 40 and the model's k, those the corpus allows).
    n_samples : int
        Random bodies per k for specificity.

    Returns
    -------
    dict
        What ``report.json`` holds.

    Raises
    ------
    BodyShapeError
        A missing or invalid model, a corpus that is missing, of another
        topology or with too few subjects of the model's sex, a bad holdout.
    """
    from bodyshape_app.model import ShapeModel
    from model_builder.build import load_corpus

    t0 = time.monotonic()
    if not (isinstance(holdout, (int, float)) and 0.0 < holdout < 1.0):
        raise BodyShapeError(f"holdout must be between 0 and 1 (exclusive), got {holdout}")
    if n_samples < 1:
        raise BodyShapeError(f"need at least one specificity sample, got {n_samples}")
    out_dir = Path(out_dir)
    _check_out_dir(out_dir)
    check_writable(out_dir)
    model_path = Path(model_path)
    if not model_path.is_file():
        raise BodyShapeError(f"{model_path}: no such model file")
    model = ShapeModel.load(model_path)
    sex = str(model.metadata["sex"])
    if sex not in ("male", "female", "all"):
        raise BodyShapeError(f"{model_path}: model sex {sex!r} is not male, female or all")
    k_model = model.n_components
    ratio = np.asarray(model.metadata.get("explained_variance_ratio", []), float)
    if ratio.ndim != 1 or ratio.size < k_model or not np.isfinite(ratio).all():
        raise BodyShapeError(f"{model_path}: metadata lacks a valid 'explained_variance_ratio'")

    log.info("reading corpus %s", corpus_dir)
    try:
        corpus = load_corpus(corpus_dir, template=model.template)
    except BodyShapeError as exc:
        raise BodyShapeError(f"corpus does not fit the model: {exc}") from None
    rows = np.flatnonzero(corpus.sex == sex) if sex != "all" else np.arange(len(corpus.ids))
    n = len(rows)
    if n < MIN_SUBJECTS:
        who = "" if sex == "all" else f" {sex}"
        raise BodyShapeError(f"{corpus_dir}: {n}{who} subject(s); the evaluation of the "
                             f"{sex} model needs at least {MIN_SUBJECTS}")
    X = corpus.vertices[rows]
    matches = model.metadata["provenance"].get("corpus_sha256") == corpus.sha256
    if not matches:
        log.warning("the model was built from another corpus (sha256 differs); "
                    "evaluating against %s anyway", corpus_dir)

    # 1. Compactness ------------------------------------------------------
    cumulative = np.cumsum(ratio)
    comp_ks = sorted({k for k in (*DEFAULT_KS, k_model) if k <= ratio.size})
    compactness = {"k": comp_ks, "cumulative": [float(cumulative[k - 1]) for k in comp_ks],
                   "explained_variance_ratio": ratio.tolist(),
                   "cumulative_all": cumulative.tolist()}

    # 2. Generalization ---------------------------------------------------
    wanted = DEFAULT_KS + (k_model,) if ks is None else tuple(ks)
    eval_ks = sorted({int(k) for k in wanted if 1 <= int(k) <= n - 2})
    if not eval_ks:
        raise BodyShapeError(f"no usable k among {list(wanted)} for {n} subjects "
                             f"(leave-one-out allows 1..{n - 2})")
    dropped = sorted({int(k) for k in wanted} - set(eval_ks))
    if dropped:
        log.info("k = %s left out: %d subjects allow k <= %d", dropped, n, n - 2)
    log.info("generalization: leave-one-out over %d subjects, k = %s", n, eval_ks)

    def _loo_progress(done, total):
        if done % 25 == 0 or done == total:
            log.info("  leave-one-out %d/%d", done, total)

    loo = loo_reconstruction(X, eval_ks, progress=_loo_progress)
    generalization = {
        "k": eval_ks,
        "mean_mm": (1000 * loo["mean"].mean(axis=0)).tolist(),
        "p95_mm": (1000 * loo["p95_pooled"]).tolist(),
        "per_subject_mean_mm": {sid: (1000 * loo["mean"][i]).tolist()
                                for i, sid in enumerate(corpus.ids[rows])},
    }

    # 3. Specificity ------------------------------------------------------
    log.info("specificity: %d samples per k", n_samples)
    spec = specificity(X, eval_ks, n_samples=n_samples, seed=seed)
    specificity_rep = {"k": eval_ks, "n_samples": int(n_samples),
                       "mean_mm": (1000 * spec["mean"]).tolist(),
                       "std_mm": (1000 * spec["std"]).tolist(),
                       "samples_mm": (1000 * spec["samples"]).tolist()}

    # 4. Measurement control ---------------------------------------------
    rng = np.random.default_rng(seed)
    perm = rng.permutation(rows)
    n_test = min(max(1, int(round(holdout * n))), n - 3)
    test, train = np.sort(perm[:n_test]), np.sort(perm[n_test:])
    k_mc = min(k_model, len(train) - 1)
    log.info("measurement control: model of k = %d on %d subjects, %d held out",
             k_mc, len(train), len(test))
    mc = measurement_control(corpus, sex, k_mc, list(model.attribute_names), train, test)
    skipped = [a.name for a in model.attributes if a.name not in mc["names"]]
    underdetermined = len(train) <= len(model.attribute_names) + 1
    if underdetermined:
        log.warning("only %d training subjects for %d attributes + intercept: the regression "
                    "on all of them is underdetermined", len(train), len(model.attribute_names))
    rows_mc = []
    for j, name in enumerate(mc["names"]):
        unit, factor = _unit(model.attribute(name))
        err_all = factor * np.abs(mc["all"][:, j] - mc["true"][:, j])
        err_alone = factor * np.abs(mc["alone"][:, j] - mc["true"][:, j])
        err_exact = factor * np.abs(mc["exact"][:, j] - mc["true"][:, j])
        rows_mc.append({"name": name, "unit": unit,
                        "exact_mean": float(err_exact.mean()),
                        "exact_p95": float(np.percentile(err_exact, 95)),
                        "all_mean": float(err_all.mean()),
                        "all_p95": float(np.percentile(err_all, 95)),
                        "alone_mean": float(err_alone.mean()),
                        "alone_p95": float(np.percentile(err_alone, 95)),
                        "all_errors": err_all.tolist(), "alone_errors": err_alone.tolist()})
    measurement = {"k": int(mc["k"]), "holdout": float(holdout), "seed": int(seed),
                   "n_train": int(len(train)), "n_test": int(len(test)),
                   "test_ids": corpus.ids[test].tolist(), "measurements": rows_mc,
                   "failed": mc["failed"],
                   "skipped": skipped, "underdetermined": bool(underdetermined)}

    # 5. Fig. 2 -----------------------------------------------------------
    pc1 = None
    if "stature" in model.attribute_names:
        stature = model.train_attributes[:, model.attribute_names.index("stature")]
        w1 = model.train_weights[:, 0]
        pc1 = fit_line(stature, w1)

    report = {
        "model": {"path": str(model_path), "name": model.name, "sex": sex, "k": k_model,
                  "n_subjects": int(model.metadata["n_subjects"]),
                  "corpus_sha256": model.metadata["provenance"].get("corpus_sha256")},
        "corpus": {"path": str(corpus_dir), "sha256": corpus.sha256, "n_subjects": int(n),
                   "matches_model": bool(matches)},
        "units": "mm (distances, lengths, girths), kg (weight)",
        "compactness": compactness,
        "generalization": generalization,
        "specificity": specificity_rep,
        "measurement_control": measurement,
        "pc1_stature": pc1,
        "plots": dict(_PLOTS) if pc1 is not None
        else {k: v for k, v in _PLOTS.items() if k != "pc1_stature"},
    }

    # Write everything in a folder beside out_dir, then swap it in (an
    # earlier report is replaced, anything else was refused above).
    with atomic_dir(out_dir, force=True,
                    known=["report.json", "report.md", *_PLOTS.values()]) as tmp:
        log.info("plotting")
        _plot_compactness(tmp / _PLOTS["compactness"], cumulative, k_model, comp_ks)
        _plot_curve(tmp / _PLOTS["generalization"], eval_ks,
                    [("mean", generalization["mean_mm"], "o-"),
                     ("95th percentile", generalization["p95_mm"], "s--")],
                    "per-vertex error (mm)", "Generalization (leave-one-out)")
        _plot_curve(tmp / _PLOTS["specificity"], eval_ks,
                    [("mean ± std over samples", specificity_rep["mean_mm"], "o-",
                      specificity_rep["std_mm"])],
                    "distance to nearest training body (mm)", "Specificity")
        _plot_measurement_control(tmp / _PLOTS["measurement_control"], rows_mc)
        if pc1 is not None:
            _plot_pc1(tmp / _PLOTS["pc1_stature"], stature, w1, pc1)
        report["run_time_s"] = time.monotonic() - t0
        (tmp / "report.json").write_text(
            json.dumps(report, indent=1, default=_json_default) + "\n", encoding="utf-8")
        (tmp / "report.md").write_text(_markdown(report) + "\n", encoding="utf-8")
        _check_out_dir(out_dir)
    log.info("wrote %s in %.1f s", out_dir / "report.md", report["run_time_s"])
    return report
