"""The evaluation report: the metric dataclasses rendered as JSON and Markdown (mm, kg)."""

from __future__ import annotations

import json

import numpy as np

from bodyshape_app.units import UNITS
from model_builder.evaluate.metrics import Evaluation, MeasurementControl
from model_builder.evaluate.plots import PLOTS

#: The report files, beside the plots.
REPORT_JSON, REPORT_MD = "report.json", "report.md"


def _unit(unit: str) -> tuple[str, float]:
    """Display unit and factor from SI for an attribute's errors."""
    mm = UNITS["mm"]
    return (mm.label, mm.scale) if unit == "m" else (unit or "-", 1.0)


def _control_rows(mc: MeasurementControl) -> list[dict]:
    held = mc.held_out
    rows = []
    for j, (name, si_unit) in enumerate(zip(held.names, mc.units)):
        unit, factor = _unit(si_unit)
        err_all = factor * np.abs(held.all[:, j] - held.true[:, j])
        err_alone = factor * np.abs(held.alone[:, j] - held.true[:, j])
        err_exact = factor * np.abs(held.exact[:, j] - held.true[:, j])
        rows.append({"name": name, "unit": unit,
                     "exact_mean": float(err_exact.mean()),
                     "exact_p95": float(np.percentile(err_exact, 95)),
                     "all_mean": float(err_all.mean()),
                     "all_p95": float(np.percentile(err_all, 95)),
                     "alone_mean": float(err_alone.mean()),
                     "alone_p95": float(np.percentile(err_alone, 95)),
                     "all_errors": err_all.tolist(), "alone_errors": err_alone.tolist()})
    return rows


def report_dict(ev: Evaluation) -> dict:
    """What ``report.json`` holds (``run_time_s`` is added by the caller): mm and kg.

    Parameters
    ----------
    ev : Evaluation

    Returns
    -------
    dict
        ``model``, ``corpus``, ``units``, ``compactness``, ``generalization``,
        ``specificity``, ``measurement_control``, ``pc1_stature`` (None
        without a stature attribute) and ``plots`` (name -> file).
    """
    comp, loo, spec = ev.compactness, ev.generalization, ev.specificity
    mc = ev.measurement_control
    pc1 = ev.pc1_stature.line if ev.pc1_stature is not None else None
    return {
        "model": dict(ev.model),
        "corpus": dict(ev.corpus),
        "units": "mm (distances, lengths, girths), kg (weight)",
        "compactness": {"k": comp.k, "cumulative": comp.cumulative,
                        "explained_variance_ratio": comp.ratio.tolist(),
                        "cumulative_all": comp.cumulative_all.tolist()},
        "generalization": {
            "k": loo.k,
            "mean_mm": (1000 * loo.mean.mean(axis=0)).tolist(),
            "p95_mm": (1000 * loo.p95_pooled).tolist(),
            "per_subject_mean_mm": {sid: (1000 * loo.mean[i]).tolist()
                                    for i, sid in enumerate(ev.ids)},
        },
        "specificity": {"k": spec.k, "n_samples": spec.n_samples,
                        "mean_mm": (1000 * spec.mean).tolist(),
                        "std_mm": (1000 * spec.std).tolist(),
                        "samples_mm": (1000 * spec.samples).tolist()},
        "measurement_control": {
            "k": int(mc.held_out.k), "holdout": mc.holdout, "seed": mc.seed,
            "n_train": mc.n_train, "n_test": mc.n_test, "test_ids": mc.test_ids,
            "measurements": _control_rows(mc), "failed": mc.held_out.failed,
            "skipped": mc.skipped, "underdetermined": mc.underdetermined},
        "pc1_stature": pc1,
        "plots": dict(PLOTS) if pc1 is not None
        else {k: v for k, v in PLOTS.items() if k != "pc1_stature"},
    }


def json_text(rep: dict) -> str:
    """``report.json``: the rendered report as indented JSON."""
    return json.dumps(rep, indent=1, default=json_default) + "\n"


def markdown(rep: dict) -> str:
    """``report.md``: the rendered report (:func:`report_dict`) as Markdown, plots embedded."""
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
    out += ["", f"![compactness]({PLOTS['compactness']})", ""]

    gen = rep["generalization"]
    out += ["## 2. Generalization", "",
            "Leave-one-out: the PCA refitted without each subject, the subject projected on "
            "its first k components and reconstructed.  Per-vertex Euclidean distance to the "
            "true body, mm: mean over subjects of their mean, and the 95th percentile of all "
            "subjects' per-vertex distances.", "",
            "| k | mean (mm) | 95th percentile (mm) |", "|---:|---:|---:|"]
    out += [f"| {k} | {a:.2f} | {b:.2f} |"
            for k, a, b in zip(gen["k"], gen["mean_mm"], gen["p95_mm"])]
    out += ["", f"![generalization]({PLOTS['generalization']})", ""]

    spec = rep["specificity"]
    out += ["## 3. Specificity", "",
            f"{spec['n_samples']} random bodies per k, weights ~ N(0, diag(stdev²)) of a model "
            "refitted on all the subjects; mean per-vertex distance to the nearest training "
            "body, mm (mean ± standard deviation over the samples).", "",
            "| k | mean (mm) | std (mm) |", "|---:|---:|---:|"]
    out += [f"| {k} | {a:.2f} | {b:.2f} |"
            for k, a, b in zip(spec["k"], spec["mean_mm"], spec["std_mm"])]
    out += ["", f"![specificity]({PLOTS['specificity']})", ""]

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
    out += ["", f"![measurement control]({PLOTS['measurement_control']})", ""]

    pc = rep["pc1_stature"]
    out += ["## 5. First component vs stature (the paper's Fig. 2)", ""]
    if pc is None:
        out += ["The model has no `stature` attribute; skipped.", ""]
    else:
        out += [f"Weight of principal component 1 against stature over the {pc['n']} training "
                f"bodies: weight = {pc['slope']:.4f} × stature {pc['intercept']:+.4f}, "
                f"R² = {pc['r2']:.3f}.", "",
                f"![PC 1 vs stature]({PLOTS['pc1_stature']})", ""]
    return "\n".join(out)



def json_default(o):
    """numpy arrays and scalars as JSON lists and numbers (``json.dumps(default=...)``)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)
