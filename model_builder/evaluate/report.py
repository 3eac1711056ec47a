"""The evaluation report: the metric dataclasses rendered as JSON and Markdown (mm, kg)."""

from __future__ import annotations

import json

import numpy as np

from bodyshape_app.core.units import UNITS
from model_builder.evaluate.posed import posed_markdown
from model_builder.evaluate.fidelity import (CASES, TARGET_GIRTH_BIAS, TARGET_RATIO,
                                             Fidelity)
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


def report_dict(ev: Evaluation, fid: Fidelity | None = None) -> dict:
    """What ``report.json`` holds (``run_time_s`` is added by the caller): mm and kg.

    Parameters
    ----------
    ev : Evaluation
    fid : Fidelity, optional
        The fidelity on held-out survey people.

    Returns
    -------
    dict
        ``model``, ``corpus``, ``units``, ``compactness``, ``generalization``,
        ``specificity``, ``measurement_control`` (these three and ``corpus``
        None without a corpus), ``pc1_stature`` (None without a stature
        attribute), ``fidelity`` (None without survey tables) and ``plots``
        (name -> file, those drawn).
    """
    comp = ev.compactness
    pc1 = ev.pc1_stature.line if ev.pc1_stature is not None else None
    drawn = {"compactness"} | ({"pc1_stature"} if pc1 is not None else set())
    if ev.corpus is not None:
        drawn |= {"generalization", "specificity", "measurement_control"}
    if fid is not None:
        drawn.add("fidelity")
    return {
        "model": dict(ev.model),
        "corpus": None if ev.corpus is None else dict(ev.corpus),
        "units": "mm (distances, lengths, girths), kg (weight)",
        "compactness": {"k": comp.k, "cumulative": comp.cumulative,
                        "explained_variance_ratio": comp.ratio.tolist(),
                        "cumulative_all": comp.cumulative_all.tolist()},
        **_corpus_sections(ev),
        "pc1_stature": pc1,
        "fidelity": None if fid is None else fidelity_dict(fid),
        "plots": {k: v for k, v in PLOTS.items() if k in drawn},
    }


def _corpus_sections(ev: Evaluation) -> dict:
    """The statistics that need the corpus's bodies (None each without a corpus)."""
    if ev.corpus is None:
        return {"generalization": None, "specificity": None, "measurement_control": None}
    loo, spec, mc = ev.generalization, ev.specificity, ev.measurement_control
    return {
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
            f"- Corpus: `{c['path']}`, {c['n_subjects']}{who} subjects used" if c else
            "- Corpus: none given (generalization, specificity and measurement control "
            "need its bodies: not run)",
            f"- Run time: {rep['run_time_s']:.1f} s"]
    if rep.get("command"):
        out.append(f"- Rerun: `{rep['command']}`")
    out.append("")
    if c and not c["matches_model"]:
        out += ["> **Note:** the model's provenance names another corpus "
                f"(sha256 `{m['corpus_sha256']}`); the figures below compare it with this one.", ""]

    comp = rep["compactness"]
    out += ["## 1. Compactness", "",
            "Share of the shape variance explained by the first k components "
            "(from the model file's `explained_variance_ratio`).", "",
            "| k | cumulative variance |", "|---:|---:|"]
    out += [f"| {k} | {v:.4f} |" for k, v in zip(comp["k"], comp["cumulative"])]
    out += ["", f"![compactness]({PLOTS['compactness']})", ""]
    if c:
        out += _corpus_markdown(rep)
    out += _pc1_markdown(rep["pc1_stature"])
    if rep.get("fidelity") is not None:
        out += fidelity_markdown(rep["fidelity"], PLOTS["fidelity"])
    if rep.get("posed") is not None:
        out += posed_markdown(rep["posed"])
    return "\n".join(out)


def _corpus_markdown(rep: dict) -> list[str]:
    """Sections 2-4: generalization, specificity, measurement control."""
    gen = rep["generalization"]
    out = []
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
            "through the exact solver (bodyshape_app.model.solver), and measured on the mesh. "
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
    return out


def _pc1_markdown(pc) -> list[str]:
    """Section 5: the paper's Fig. 2."""
    out = ["## 5. First component vs stature (the paper's Fig. 2)", ""]
    if pc is None:
        out += ["The model has no `stature` attribute; skipped.", ""]
    else:
        out += [f"Weight of principal component 1 against stature over the {pc['n']} training "
                f"bodies: weight = {pc['slope']:.4f} × stature {pc['intercept']:+.4f}, "
                f"R² = {pc['r2']:.3f}.", "",
                f"![PC 1 vs stature]({PLOTS['pc1_stature']})", ""]
    return out



def _case_rows(fid: Fidelity, case, factors) -> list[dict]:
    """Per measurement: the synthesized body's, the linear limit's and the mean's errors."""
    rows = []
    ok = np.isfinite(case.synthesized).all(axis=1)
    for j, name in enumerate(fid.names):
        f = factors[j]
        truth = fid.truth[ok, j]
        err = f * (case.synthesized[ok, j] - truth)
        lin = f * (case.linear[ok, j] - truth)
        mean = f * (fid.mean[j] - truth)
        corpus = f * (case.corpus[ok, j] - case.linear[ok, j])
        mae, lin_mae = float(np.abs(err).mean()), float(np.abs(lin).mean())
        # Given: both meet it (nearly) exactly, a ratio would be noise.
        free = name not in case.inputs and lin_mae > 0
        rows.append({"name": name, "unit": _unit(fid.units[j])[0], "kind": fid.kinds[j],
                     "given": name in case.inputs,
                     "mae": mae, "bias": float(err.mean()),
                     "bias_corpus": float(corpus.mean()),
                     "bias_synthesis": float((err - lin - corpus).mean()),
                     "linear_mae": lin_mae, "linear_bias": float(lin.mean()),
                     "mean_mae": float(np.abs(mean).mean()), "mean_bias": float(mean.mean()),
                     "ratio": mae / lin_mae if free else None,
                     # The body with the corpus's conditional error taken out:
                     # what a corpus of the survey's own people would give.
                     "ratio_survey_conditional": float(np.abs(err - corpus).mean()) / lin_mae
                     if free else None})
    return rows


def _verdict(rows: list[dict]) -> dict:
    """The targets on the measurements not given: ratio and girth bias, and who misses."""
    free = [r for r in rows if not r["given"]]
    over = [r["name"] for r in free if r["ratio"] is not None and r["ratio"] > TARGET_RATIO]
    biased = [r["name"] for r in free if r["kind"] == "girth"
              and not abs(r["bias"]) <= 1000 * TARGET_GIRTH_BIAS]
    return {"met": not over and not biased, "ratio_over": over, "girth_biased": biased,
            "worst_ratio": max((r["ratio"] for r in free if r["ratio"] is not None),
                               default=None)}


def fidelity_dict(fid: Fidelity) -> dict:
    """The report's ``fidelity`` entry: per case and measurement, errors in mm and kg."""
    factors = [_unit(u)[1] for u in fid.units]
    cases = []
    for case in fid.cases:
        rows = _case_rows(fid, case, factors)
        cases.append({"key": case.key, "label": case.label, "inputs": case.inputs,
                      "failed": case.failed, "measurements": rows,
                      "targets": _verdict(rows) if case.key in ("a", "b") else None})
    mo = fid.moments
    f = np.array(factors)
    return {
        "exact": fid.exact, "n_train": fid.n_train, "n_test": int(len(fid.truth)),
        "sources": fid.sources, "overlap": fid.overlap,
        "targets": {"ratio": TARGET_RATIO, "girth_bias_mm": 1000 * TARGET_GIRTH_BIAS},
        "cases": cases,
        "at_mean": {k: [{"name": n, "unit": _unit(u)[0], "survey": float(fc * v["survey"][j]),
                         "corpus": float(fc * v["corpus"][j]),
                         "synthesized": float(fc * v["synthesized"][j])}
                        for j, (n, u, fc) in enumerate(zip(fid.names, fid.units, factors))]
                    for k, v in fid.at_mean.items()},
        "moments": {"names": fid.names, "units": [_unit(u)[0] for u in fid.units],
                    "corpus_mean": (f * mo.corpus_mean).tolist(),
                    "survey_mean": (f * mo.survey_mean).tolist(),
                    "corpus_sd": (f * mo.corpus_sd).tolist(),
                    "survey_sd": (f * mo.survey_sd).tolist(),
                    "corpus_corr": mo.corpus_corr.tolist(),
                    "survey_corr": mo.survey_corr.tolist()},
    }


def fidelity_markdown(fd: dict, plot: str) -> list[str]:
    """Section 6 of ``report.md``: fidelity on held-out survey people."""
    how = "through the exact solver" if fd["exact"] else "by the regression (no exact solve)"
    out = ["## 6. Fidelity on held-out survey people", "",
           f"{fd['n_test']} held-out survey people of the model's sex (the fifth "
           "`model_builder.population.holdout_mask` keeps back) from "
           f"{', '.join(f'`{s}`' for s in fd['sources'])}, each synthesized {how} from "
           + ", ".join(f"({k}) {label}" for k, (label, _) in CASES.items())
           + ", and measured.  Beside it: a linear regression on the same inputs fitted "
           f"on the survey's {fd['n_train']} training people of that sex (the linear "
           "limit), and the training mean.  MAE: mean absolute error; bias: mean of "
           "(value - truth), split into the corpus's share (its conditional expectation, "
           "what the body is asked to measure, minus the survey's) and the synthesis's "
           "(the body's measurement minus that expectation), the rest being the linear "
           "limit's own bias; ratio: the body's MAE over the linear limit's; ratio*: the "
           "same with the corpus's share taken out of each person's error (an estimate of "
           "what a corpus of the survey's own people would give).  mm, kg for weight.", ""]
    if fd["overlap"]:
        out += [f"> **Note:** {fd['overlap']} of the model's subject ids name held-out "
                "survey people: the model has seen some of the people it is tested on.", ""]
    t = fd["targets"]
    for case in fd["cases"]:
        out += [f"### ({case['key']}) given {case['label']}", "",
                "| measurement | MAE | bias | of it: corpus | of it: synthesis | linear MAE "
                "| linear bias | mean-only MAE | ratio | ratio* |",
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in case["measurements"]:
            mark = " (given)" if r["given"] else ""
            ratio, star = ("-" if r[k] is None else f"{r[k]:.3f}"
                           for k in ("ratio", "ratio_survey_conditional"))
            out.append(f"| {r['name']}{mark} | {r['mae']:.2f} | {r['bias']:+.2f} "
                       f"| {r['bias_corpus']:+.2f} | {r['bias_synthesis']:+.2f} "
                       f"| {r['linear_mae']:.2f} | {r['linear_bias']:+.2f} "
                       f"| {r['mean_mae']:.2f} | {ratio} | {star} |")
        v = case["targets"]
        if v is not None:
            misses = ([f"ratio over: {', '.join(v['ratio_over'])}"] if v["ratio_over"] else []) \
                + ([f"girth biased: {', '.join(v['girth_biased'])}"] if v["girth_biased"] else [])
            out += ["", f"Targets (ratio <= {t['ratio']:.2f} on every measurement not given, "
                    f"no girth biased by more than {t['girth_bias_mm']:g} mm): "
                    + ("**met**" if v["met"] else "**not met**: " + "; ".join(misses))
                    + ("" if v["worst_ratio"] is None
                       else f" (worst ratio {v['worst_ratio']:.3f})") + "."]
        if case["failed"]:
            out += ["", f"{len(case['failed'])} held-out people's bodies could not be measured "
                    "and are left out."]
        out.append("")
    out += [f"![fidelity]({plot})", "", "### At the survey's mean inputs", "",
            "The survey's linear conditional there (its mean), the corpus's (the model's "
            "training attributes) and what the synthesized body measures: the corpus's "
            "share of a bias and the synthesis's.", "",
            "| case | measurement | survey | corpus | synthesized | corpus - survey "
            "| synthesized - corpus |", "|---|---|---:|---:|---:|---:|---:|"]
    for case in fd["cases"]:
        given = {r["name"] for r in case["measurements"] if r["given"]}
        for r in fd["at_mean"][case["key"]]:
            if r["name"] not in given:
                out.append(f"| ({case['key']}) | {r['name']} | {r['survey']:.1f} "
                           f"| {r['corpus']:.1f} | {r['synthesized']:.1f} "
                           f"| {r['corpus'] - r['survey']:+.1f} "
                           f"| {r['synthesized'] - r['corpus']:+.1f} |")
    out += ["", *_moments_markdown(fd["moments"]), ""]
    return out


def _moments_markdown(mo: dict) -> list[str]:
    """The corpus's means, SDs and correlations beside the survey's."""
    names = mo["names"]
    out = ["### The corpus beside the survey", "",
           "The model's training attributes (its corpus's people, as measured) beside the "
           "survey's training people.", "",
           "| measurement | unit | corpus mean | survey mean | corpus SD | survey SD |",
           "|---|---|---:|---:|---:|---:|"]
    for j, n in enumerate(names):
        out.append(f"| {n} | {mo['units'][j]} | {mo['corpus_mean'][j]:.1f} "
                   f"| {mo['survey_mean'][j]:.1f} | {mo['corpus_sd'][j]:.1f} "
                   f"| {mo['survey_sd'][j]:.1f} |")
    cc, sc = np.array(mo["corpus_corr"]), np.array(mo["survey_corr"])
    diff = np.abs(cc - sc)
    pairs = sorted(((diff[i, j], i, j) for i in range(len(names)) for j in range(i)),
                   reverse=True)[:10]
    out += ["", "Correlations: the pairs where the corpus differs most from the survey "
            "(every pair in `report.json`).", "",
            "| pair | corpus r | survey r |", "|---|---:|---:|"]
    out += [f"| {names[i]} - {names[j]} | {cc[i, j]:.3f} | {sc[i, j]:.3f} |"
            for _, i, j in pairs]
    if len(names) <= 15:
        out += ["", "Correlation matrix: the corpus above the diagonal, the survey below.", "",
                "| | " + " | ".join(str(k + 1) for k in range(len(names))) + " |",
                "|---|" + "---:|" * len(names)]
        for i, n in enumerate(names):
            cells = ["" if i == j else f"{(cc if j > i else sc)[i, j]:.2f}"
                     for j in range(len(names))]
            out.append(f"| {i + 1} {n} | " + " | ".join(cells) + " |")
    return out


def json_default(o):
    """numpy arrays and scalars as JSON lists and numbers (``json.dumps(default=...)``)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)
