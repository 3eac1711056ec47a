"""Offline builder: MakeHuman import, population statistics, corpus, fitting, model.

The public face for a researcher's own scripts::

    import model_builder as mb

    mb.generate_corpus("corpus/", n_male=125, n_female=125, seed=0)   # bodies from ANSUR II
    fit = mb.fit_files("scan.ply", "scan_markers.csv", "fitted.ply")  # template -> scan
    corpus = mb.load_corpus("corpus/")
    built = mb.build_model(corpus, sex="male", n_components=40)
    mb.write_model("male.npz", built)          # what bodyshape_app.load_model reads

It depends on :mod:`bodyshape_app` (the model format, measurements, mesh
I/O); the runtime never imports the builder.
"""

from bodyshape_app import __version__
from model_builder.build import build_model, write_model
from model_builder.corpus import generate_corpus, load_corpus
from bodyshape_app.fitting import fit_files, fit_scan

__all__ = ["__version__", "build_model", "fit_files", "fit_scan", "generate_corpus",
           "load_corpus", "write_model"]
