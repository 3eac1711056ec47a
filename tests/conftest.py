"""Settings every test needs, applied before any Qt or VTK window exists, and
the fixtures several modules share."""

import os

import pytest

# The tests' arrays are small: OpenBLAS's threads gain little on them and,
# on a busy machine, spin against each other (the quick run takes a third
# longer with them).  Set before numpy's first import (no plugin here loads
# it earlier); an explicit setting in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

if not os.environ.get("DISPLAY"):
    # No X server (e.g. pytest run without xvfb-run): let Qt create windows
    # anyway instead of aborting on the missing xcb display.  Pixel-checking
    # GUI tests still need Xvfb; QOpenGLWidget does not render offscreen.
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    # Render VTK through EGL (Mesa) directly, skipping the X attempt and its
    # "bad X server connection" warning.
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


@pytest.fixture(scope="session")
def male_corpus(tmp_path_factory):
    """A corpus folder of 8 male bodies (seed 1), generated once per run.

    Shared by every module that only reads a corpus (evaluate, fitting, the
    scan-folder builder): copy it before changing anything in it.  Male i
    of a seed is the same body whatever the corpus's size, so M0000 is the
    body the fitting tests were written against.  The bodies reproduce their
    twins' twelve essential measurements only (four times quicker to solve
    than all of them; these tests need bodies, not every measurement met).
    """
    from bodyshape_app.core.vocabulary import ESSENTIAL_NAMES
    from model_builder.corpus import generate_corpus

    folder = tmp_path_factory.mktemp("shared") / "corpus"
    generate_corpus(folder, n_male=8, n_female=0, seed=1, jobs=1, measurements=ESSENTIAL_NAMES)
    return folder
