"""How well a corpus reproduces what it was asked for, and its population.

``bodyshape-build corpus-report DIR`` reads ``DIR/attributes.csv`` and prints

- requested vs achieved, per measurement (median, 95th percentile and
  largest absolute error);
- per sex, the corpus's means and standard deviations beside the
  population's, with the difference in standard errors (|z| < 2 is within
  sampling error), and the correlations with stature.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bodyshape_app.errors import BodyShapeError
from bodyshape_app.readers import SAFE_ID, MiB, parse_number, read_csv_rows
from bodyshape_app.units import UNITS
from bodyshape_app.vocabulary import BY_NAME, MEASUREMENT_NAMES


#: attributes.csv holds a row of ~40 short cells per subject.
ATTRIBUTES_LIMIT = 256 * MiB


def read_attributes(folder: str | Path) -> dict[str, np.ndarray]:
    """Columns of a corpus folder's ``attributes.csv``.

    The measurements, their ``requested_`` columns and ``age`` are float
    arrays (measurements positive; ``age`` >= 0, or NaN where unknown, as
    :func:`model_builder.from_scans.write_corpus` writes it); ``id`` and
    ``sex`` are strings; other columns are floats where every cell is a
    finite number, strings otherwise.

    Raises
    ------
    BodyShapeError
        ``folder`` is not a folder; ``attributes.csv`` is missing,
        unreadable or malformed, lacks a column, has a non-numeric or
        out-of-range value (line and column named), or an id that is
        duplicated or not a safe file name (meshes are ``<id>.ply``).
    """
    folder = Path(folder)
    if not folder.is_dir():
        what = "not a folder" if folder.exists() else "no such folder"
        raise BodyShapeError(f"{folder}: {what}; a corpus is a folder holding attributes.csv "
                             "and one <id>.ply per subject")
    path = folder / "attributes.csv"
    table = read_csv_rows(path, "corpus attributes.csv (is this a corpus folder?)",
                          limit=ATTRIBUTES_LIMIT)
    if not table.rows:
        raise BodyShapeError(f"{path}: no subjects")
    need = ["id", "sex", "age", *MEASUREMENT_NAMES]
    missing = [c for c in need if c not in table.header]
    if missing:
        raise BodyShapeError(f"{path}: missing column(s) {', '.join(missing)}")
    seen: dict[str, int] = {}
    for line, cells in table.rows:
        sid = cells[table.column("id")]
        if not SAFE_ID.fullmatch(sid):
            raise BodyShapeError(f"{path}: line {line}: id {sid[:40]!r} is not a safe file name "
                                 "(letters, digits, '.', '_', '-'; not starting with '.')")
        if sid in seen:
            raise BodyShapeError(f"{path}: line {line}: id {sid!r} already on line {seen[sid]}")
        seen[sid] = line
    out: dict[str, np.ndarray] = {}
    for j, key in enumerate(table.header):
        col = [cells[j] for _, cells in table.rows]
        if key in MEASUREMENT_NAMES or key.removeprefix("requested_") in MEASUREMENT_NAMES:
            out[key] = np.array([parse_number(c, f"{path}: line {line}, column {key}",
                                              positive=True)
                                 for (line, _), c in zip(table.rows, col)])
        elif key == "age":
            out[key] = np.array([_age(c, f"{path}: line {line}, column age")
                                 for (line, _), c in zip(table.rows, col)])
        elif key in ("id", "sex"):
            out[key] = np.array(col)
        else:
            try:
                values = np.array([float(c) for c in col])
            except ValueError:
                out[key] = np.array(col)
            else:
                out[key] = values if np.isfinite(values).all() else np.array(col)
    return out


def _age(cell: str, where: str) -> float:
    if cell.lower() == "nan":
        return math.nan  # unknown: write_corpus's placeholder
    x = parse_number(cell, where)
    if not 0 <= x <= 150:
        raise BodyShapeError(f"{where}: age {cell!r} is not 0-150 years")
    return x


def _scale(name: str) -> tuple[float, str]:
    unit = UNITS["kg"] if BY_NAME[name].unit == "kg" else UNITS["mm"]
    return unit.scale, unit.label


def report(corpus_dir: str | Path, population=None) -> str:
    """The report as Markdown text."""
    from bodyshape_app.population import load_population

    a = read_attributes(corpus_dir)
    pop = population or load_population()
    lines = ["## Requested vs achieved (all subjects)", "",
             "| measurement | median abs error | 95th pct | max |", "|---|---|---|---|"]
    for n in MEASUREMENT_NAMES:
        if f"requested_{n}" not in a:
            continue
        k, unit = _scale(n)
        e = np.abs(a[n] - a[f"requested_{n}"]) * k
        lines.append(f"| {n} | {np.median(e):.2f} {unit} | {np.percentile(e, 95):.2f} {unit} "
                     f"| {e.max():.2f} {unit} |")
    var = list(pop.variables)
    for sex in ("male", "female"):
        m = a["sex"] == sex
        if m.sum() < 3:
            continue
        n_s = int(m.sum())
        lines += ["", f"## {sex}: corpus (n={n_s}) vs population (n={pop.n(sex)})", "",
                  "| variable | corpus mean | population mean | z | corpus sd | population sd | "
                  "sd ratio | r(stature) corpus | r(stature) population |",
                  "|---|---|---|---|---|---|---|---|---|"]
        mean, std, corr = pop.mean(sex), pop.std(sex), pop.correlation(sex)
        st = a["stature"][m]
        for name in [*MEASUREMENT_NAMES, "age"]:
            i = var.index(name)
            x = a[name][m]
            z = (x.mean() - mean[i]) / (std[i] / np.sqrt(n_s))
            r = np.corrcoef(st, x)[0, 1] if name != "stature" else 1.0
            lines.append(
                f"| {name} | {x.mean():.4g} | {mean[i]:.4g} | {z:+.2f} | {x.std(ddof=1):.3g} | "
                f"{std[i]:.3g} | {x.std(ddof=1) / std[i]:.2f} | {r:.2f} | "
                f"{corr[var.index('stature'), i]:.2f} |")
    lines.append("")
    lines.append("z: difference of means in standard errors of the corpus mean; |z| < 2 is "
                 "within sampling error. The sd ratio's sampling spread is about "
                 "1 +- 1.4/sqrt(2(n-1)) at 95 %.")
    return "\n".join(lines) + "\n"
