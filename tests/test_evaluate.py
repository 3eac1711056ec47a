"""``bodyshape-build evaluate``: the report, its statistics, its errors."""

import dataclasses
import json

import numpy as np
import pytest

from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.core.vocabulary import ESSENTIAL_NAMES
from model_builder import evaluate as ev
from model_builder.build import build_model, write_model
from model_builder.cli import main as build_main
from model_builder.corpus import load_corpus
from model_builder.evaluate import plots
from model_builder.evaluate.report import json_default
from model_builder.pca import PCA

K = 4  # components of the tiny model


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, male_corpus):
    """8 male bodies, a 4-component model of them and its evaluation report."""
    root = tmp_path_factory.mktemp("evaluate")
    corpus_dir = male_corpus
    corpus = load_corpus(corpus_dir)
    # The twelve essentials: the table below was written for them (a default model
    # now regresses on every measurement of the corpus).
    built = build_model(corpus, "male", n_components=K, attributes=[*ESSENTIAL_NAMES, "age"])
    model_path = write_model(root / "male.npz", built)
    out = root / "report"
    report = ev.evaluate(model_path, corpus_dir, out, holdout=0.25, seed=0, n_samples=30)
    return {"root": root, "corpus_dir": corpus_dir, "corpus": corpus, "built": built,
            "model": model_path, "out": out, "report": report}


@pytest.mark.slow
def test_report_files_exist_and_agree(tiny):
    out, report = tiny["out"], tiny["report"]
    assert (out / "report.md").is_file() and (out / "report.json").is_file()
    assert json.loads((out / "report.json").read_text()) == json.loads(
        json.dumps(report, default=json_default))
    md = (out / "report.md").read_text()
    for name in report["plots"].values():
        png = out / name
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"({name})" in md  # embedded by relative path
    for section in ("Compactness", "Generalization", "Specificity", "Measurement control",
                    "Fig. 2"):
        assert section in md
    # No temporary folders left beside the report.
    assert sorted(p.name for p in tiny["root"].iterdir() if p.name.startswith(".")) == []


def test_compactness_is_monotone_and_at_most_one(tiny):
    comp = tiny["report"]["compactness"]
    cum = np.array(comp["cumulative_all"])
    assert np.all(np.diff(cum) >= -1e-12)
    assert cum[-1] <= 1 + 1e-9 and cum[-1] == pytest.approx(1.0)
    assert comp["k"] == [1, 2, K, 5] and len(cum) == 7  # n - 1 ratios
    assert all(0 < v <= 1 + 1e-9 for v in comp["cumulative"])


def test_generalization_error_does_not_grow_with_k(tiny):
    gen = tiny["report"]["generalization"]
    assert gen["k"] == [1, 2, K, 5]  # 8 subjects: leave-one-out allows k <= 6
    mean = np.array(gen["mean_mm"])
    assert np.all(np.diff(mean) <= 1e-9), mean
    assert np.all(np.array(gen["p95_mm"]) >= mean)
    assert 0 < mean[-1] < mean[0] < 100
    assert len(gen["per_subject_mean_mm"]) == 8


def test_gram_shortcut_matches_a_brute_force_refit(tiny):
    corpus = tiny["corpus"]
    X = corpus.vertices[corpus.sex == "male"]
    ks = [1, 3, 6]
    loo = ev.loo_reconstruction(X, ks)
    flat = X.reshape(len(X), -1)
    for i in (0, 5):
        rest = np.delete(flat, i, axis=0)
        for j, k in enumerate(ks):
            pca = PCA(n_components=k).fit(rest)
            w = pca.transform(flat[i:i + 1])
            dist = np.linalg.norm((pca.inverse_transform(w) - flat[i]).reshape(-1, 3), axis=1)
            assert loo.mean[i, j] == pytest.approx(dist.mean(), rel=1e-6, abs=1e-9)
            assert loo.p95[i, j] == pytest.approx(np.percentile(dist, 95), rel=1e-6)
            # Same coefficients up to each component's sign.
            np.testing.assert_allclose(np.abs(loo.coefficients[i][:k]), np.abs(w[0]),
                                       rtol=1e-6, atol=1e-9)


def test_specificity_is_finite_and_positive(tiny):
    spec = tiny["report"]["specificity"]
    assert spec["n_samples"] == 30 and spec["k"] == [1, 2, K, 5]
    assert all(0 < m < 100 for m in spec["mean_mm"])
    assert np.array(spec["samples_mm"]).shape == (4, 30)


def test_measurement_control_table(tiny):
    mc = tiny["report"]["measurement_control"]
    assert mc["n_test"] == 2 and mc["n_train"] == 6 and mc["k"] == K
    # 6 bodies cannot determine a regression on 12 measurements: flagged.
    assert mc["underdetermined"] and "underdetermined" in (tiny["out"] / "report.md").read_text()
    rows = {r["name"]: r for r in mc["measurements"]}
    # Age is a default attribute but not measurable on a mesh: reported as skipped.
    assert list(rows) == list(ESSENTIAL_NAMES) and mc["skipped"] == ["age"]
    assert rows["weight"]["unit"] == "kg" and rows["stature"]["unit"] == "mm"
    # (The exact solver, started from (a), is not compared with (a) here: this
    # tiny model's few components hit the population wall before the held-out
    # twins' real measurement vectors, and where it stops depends on the bodies.)
    for r in rows.values():
        assert np.isfinite(r["exact_mean"]) and r["exact_mean"] <= r["exact_p95"] + 1e-9
        for key in ("all", "alone"):
            errs = np.array(r[f"{key}_errors"])
            assert errs.shape == (2,) and np.all(np.isfinite(errs)) and np.all(errs >= 0)
            assert r[f"{key}_mean"] == pytest.approx(errs.mean())
            assert r[f"{key}_mean"] <= r[f"{key}_p95"] + 1e-9 <= errs.max() + 2e-9


@pytest.mark.slow
def test_all_attribute_errors_are_sane(tiny, tmp_path):
    # Three attributes on six training bodies: a determined regression.
    names = ["stature", "weight", "hip_circumference"]
    built = build_model(tiny["corpus"], "male", n_components=K, attributes=names)
    path = write_model(tmp_path / "m3.npz", built)
    rep = ev.evaluate(path, tiny["corpus_dir"], tmp_path / "r", holdout=0.25, n_samples=2)
    mc = rep["measurement_control"]
    assert not mc["underdetermined"]
    rows = {r["name"]: r for r in mc["measurements"]}
    assert list(rows) == names
    # Stature is linear in the vertices: the regression reproduces it.
    assert rows["stature"]["all_mean"] < 1.0 and rows["stature"]["alone_mean"] < 1.0  # mm
    assert rows["weight"]["all_mean"] < 5.0                                             # kg
    assert rows["hip_circumference"]["all_mean"] < 30.0                                 # mm


def test_pc1_against_stature(tiny):
    pc = tiny["report"]["pc1_stature"]
    assert pc["n"] == 8 and 0 <= pc["r2"] <= 1
    w1 = tiny["built"].train_weights[:, 0]
    s = tiny["built"].train_attributes[:, 0]
    assert pc["r2"] == pytest.approx(np.corrcoef(s, w1)[0, 1] ** 2)


def test_missing_model_exits_2(tiny, tmp_path, capsys):
    rc = build_main(["evaluate", str(tmp_path / "nope.npz"), str(tiny["corpus_dir"]),
                     "-o", str(tmp_path / "r")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "nope.npz" in err and "no such model file" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()


def test_too_few_subjects_of_the_models_sex(tiny, tmp_path, capsys):
    built = tiny["built"]
    path = write_model(tmp_path / "female.npz",
                       dataclasses.replace(built, metadata=dict(built.metadata, sex="female")))
    rc = build_main(["evaluate", str(path), str(tiny["corpus_dir"]), "-o", str(tmp_path / "r")])
    assert rc == 2
    assert "0 female subject(s)" in capsys.readouterr().err


def test_bad_holdout_and_foreign_folder_are_refused(tiny, tmp_path):
    with pytest.raises(BodyShapeError, match="holdout"):
        ev.evaluate(tiny["model"], tiny["corpus_dir"], tmp_path / "r", holdout=1.0)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(BodyShapeError, match="refusing to replace"):
        ev.evaluate(tiny["model"], tiny["corpus_dir"], busy)
    assert (busy / "notes.txt").read_text() == "mine"


@pytest.mark.slow
def test_a_failure_leaves_the_old_report(tiny, tmp_path, monkeypatch):
    out = tmp_path / "r"
    out.mkdir()
    (out / "report.json").write_text('{"old": true}')

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots, "plot_pc1", boom)
    with pytest.raises(RuntimeError):
        ev.evaluate(tiny["model"], tiny["corpus_dir"], out, n_samples=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    assert [p.name for p in out.iterdir()] == ["report.json"]
    assert json.loads((out / "report.json").read_text()) == {"old": True}


def test_wrong_topology_is_one_clear_error(tiny, tmp_path, capsys):
    import shutil

    from bodyshape_app.io.meshes import write_mesh

    bad = tmp_path / "corpus"
    shutil.copytree(tiny["corpus_dir"], bad)
    v = tiny["corpus"].vertices[0]
    write_mesh(bad / f"{tiny['corpus'].ids[0]}.ply", v[:-10],
               np.array([[0, 1, 2]]))
    rc = build_main(["evaluate", str(tiny["model"]), str(bad), "-o", str(tmp_path / "r")])
    assert rc == 2
    assert "vertices" in capsys.readouterr().err
