"""The evaluation report's plots, drawn from the rendered report (PNG files).

matplotlib's object API on the Agg canvas: no display, no pyplot state.
matplotlib is imported when a figure is made, on purpose: it is slow to
import, and only ``bodyshape-build evaluate`` draws.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bodyshape_app.core.errors import missing_extra

#: Plot -> file name in the report folder.
PLOTS = {
    "compactness": "compactness.png",
    "generalization": "generalization.png",
    "specificity": "specificity.png",
    "measurement_control": "measurement_control.png",
    "pc1_stature": "pc1_stature.png",
    "fidelity": "fidelity.png",
}


def write_plots(folder: Path, report: dict, stature: np.ndarray | None = None,
                w1: np.ndarray | None = None) -> None:
    """Draw every plot of ``report`` (see :func:`model_builder.evaluate.report.report_dict`).

    Parameters
    ----------
    folder : Path
        Where the PNG files go (:data:`PLOTS`).
    report : dict
        The rendered report; its ``plots`` name the plots to draw.
    stature, w1 : (n,) float, optional
        The training bodies' stature and first-component weight, for the
        paper's Fig. 2 (drawn when ``report["pc1_stature"]`` is not None).
    """
    comp, gen, spec = report["compactness"], report["generalization"], report["specificity"]
    plot_compactness(folder / PLOTS["compactness"], comp["cumulative_all"],
                     report["model"]["k"], comp["k"])
    if "generalization" in report["plots"]:
        plot_curve(folder / PLOTS["generalization"], gen["k"],
                   [("mean", gen["mean_mm"], "o-"), ("95th percentile", gen["p95_mm"], "s--")],
                   "per-vertex error (mm)", "Generalization (leave-one-out)")
        plot_curve(folder / PLOTS["specificity"], spec["k"],
                   [("mean ± std over samples", spec["mean_mm"], "o-", spec["std_mm"])],
                   "distance to nearest training body (mm)", "Specificity")
        plot_measurement_control(folder / PLOTS["measurement_control"],
                                 report["measurement_control"]["measurements"])
    if report["pc1_stature"] is not None:
        plot_pc1(folder / PLOTS["pc1_stature"], stature, w1, report["pc1_stature"])
    if report.get("fidelity") is not None:
        plot_fidelity(folder / PLOTS["fidelity"], report["fidelity"])


def _figure(width=6.0, height=4.0):
    """A matplotlib Figure on its own Agg canvas (inches)."""
    # Deferred on purpose: see the module docstring (and the builder's extra
    # brings matplotlib).
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ModuleNotFoundError as exc:
        raise missing_extra(exc, "builder", "the evaluation's plots") from None

    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_compactness(path, cumulative, k_model, table_ks):
    """Cumulative variance (n - 1,) against k, the tabulated ks marked, the model's k dashed."""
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


def plot_curve(path, ks, series, ylabel, title):
    """Curves against k: ``series`` of (label, values (len(ks),), style[, error bars])."""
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


def plot_measurement_control(path, rows):
    """Mean absolute errors per measurement (report rows), lengths in mm beside weight in kg."""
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


def plot_fidelity(path, fidelity):
    """Per measurement not given, the body's MAE over the linear limit's, case by case."""
    cases = fidelity["cases"]
    names = [r["name"] for r in cases[0]["measurements"]]
    fig = _figure(max(6.0, 0.3 * len(names) + 2), 4.5)
    ax = fig.add_subplot()
    x = np.arange(len(names))
    width = 0.8 / len(cases)
    for i, case in enumerate(cases):
        ratio = [np.nan if r["ratio"] is None else r["ratio"] for r in case["measurements"]]
        ax.bar(x + (i - (len(cases) - 1) / 2) * width, ratio, width,
               label=f"({case['key']}) given {case['label']}")
    ax.axhline(1.0, color="0.3", lw=1)
    ax.axhline(fidelity["targets"]["ratio"], color="C3", ls="--", lw=1, label="target")
    ax.set_xticks(x)
    ax.set_xticklabels([n.replace("_", " ") for n in names], rotation=60, ha="right",
                       fontsize=8)
    ax.set_ylabel("MAE / linear limit's MAE")
    ax.set_ylim(0.8, max(1.3, 1.05 * max([r["ratio"] for c in cases for r in c["measurements"]
                                          if r["ratio"] is not None] + [1.0])))
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    ax.set_title("Fidelity on held-out survey people")
    fig.savefig(path)


def plot_pc1(path, stature, w1, line):
    """PC 1 weight (n,) against stature (n,) with the fitted line (the paper's Fig. 2)."""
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
