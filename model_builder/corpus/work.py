"""The work folder of a corpus run: each subject's solved body, kept so a rerun resumes.

A corpus of a thousand bodies takes many minutes; an interrupted run
(Ctrl-C, a crash, a full disk) should not lose what was solved.  Each
finished subject is written at once, atomically, as ``<id>.npz`` in a work
folder beside the output: its vertices (float32, as the corpus writes them),
modifier values and a *key*, the hash of everything that decides the body
(the subject's inputs, the seed, the MakeHuman data, the landmarks, the
controls, the solver's settings and the source of the code that solves and
measures).  A rerun reuses a result only if its key matches and it reads back
whole; anything else is solved again.  The folder is locked while a run uses
it and removed once the corpus (or the models built from it) is written.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import importlib
import json
import logging
import math
import os
import re
from pathlib import Path

import numpy as np

from bodyshape_app import __version__
from bodyshape_app.core import atomic
from bodyshape_app.core.atomic import OutputError
from bodyshape_app.core.vocabulary import MEASUREMENT_NAMES
from model_builder.corpus import controls, solver
from model_builder.corpus.solver import Subject

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

log = logging.getLogger(__name__)

#: Layout of a per-subject result; part of every key.
WORK_FORMAT = 1
#: What a result file is called: the subject's id, ``.npz``.
RESULT = re.compile(r"[MF]\d{4,}\.npz")
README = "README.txt"
LOCK = ".lock"
#: Modules whose source decides a body (by name: the package ``bodyshape_app``
#: exports a function called ``measure``, which hides its module).
CODE = ("model_builder.corpus.solver", "model_builder.corpus.controls",
        "model_builder.makehuman.blend", "bodyshape_app.measurement.measurer", "bodyshape_app.measurement.table",
        "bodyshape_app.measurement.sections", "bodyshape_app.core.vocabulary")


def work_folder_for(output: str | Path) -> Path:
    """The default work folder of an output: ``.<name>.work`` beside it."""
    out = Path(os.path.abspath(output))
    return out.with_name(f".{out.name}.work")


def _code_sha256() -> str:
    """Hash of the source that decides a body: solver, controls, blending, measurements."""
    h = hashlib.sha256()
    for name in CODE:
        h.update(Path(importlib.import_module(name).__file__).read_bytes())
    return h.hexdigest()


def run_key(body_sha256: str, landmarks_sha256: str, seed: int) -> str:
    """The part of every subject's key shared by a run."""
    doc = {"format": WORK_FORMAT, "version": __version__, "code": _code_sha256(),
           "body": body_sha256, "landmarks": landmarks_sha256, "seed": int(seed),
           "prior_weight": solver.PRIOR_WEIGHT, "max_evaluations": solver.MAX_EVALUATIONS,
           "measurements": list(MEASUREMENT_NAMES), "controls": controls.record()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def subject_key(run: str, sid: str, sex: str, index: int, requested: np.ndarray, age: float,
                twin: int) -> str:
    """The key of one subject's result (see the module docstring)."""
    doc = {"run": run, "id": sid, "sex": sex, "index": int(index), "twin": int(twin),
           "age": float(age).hex(),
           "requested": [None if not math.isfinite(x) else float(x).hex()
                         for x in np.asarray(requested, float)]}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


class WorkFolder:
    """Per-subject results of one corpus run; a context manager that holds its lock.

    Parameters
    ----------
    path : path-like
    n_vertices : int
        Vertices of a body (a result of another count is not reused).
    """

    def __init__(self, path: str | Path, n_vertices: int):
        self.path = Path(path)
        self.n_vertices = int(n_vertices)
        self._fd: int | None = None

    def __enter__(self) -> "WorkFolder":
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot use the work folder "
                              f"({exc.strerror or exc})") from None
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputError(f"{self.path}: another corpus run is using this work "
                                  "folder; wait for it to finish") from None
            raise OutputError(f"{self.path}: cannot lock the work folder "
                              f"({exc.strerror or exc})") from None
        self._fd = fd
        (self.path / README).write_text(
            "Per-subject results of a bodyshape-build corpus / default-models run, kept so\n"
            "that the same command, started again, resumes where it stopped.  Removed when\n"
            "the run finishes; safe to delete.\n", encoding="utf-8")
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def _file(self, sid: str) -> Path:
        return self.path / f"{sid}.npz"

    def save(self, subject: Subject, key: str) -> None:
        """Write one subject's result atomically."""
        meta = {"sex": subject.sex, "age": subject.age, "twin": subject.twin,
                "macro": subject.macro, "local": subject.local,
                "solver_cost": subject.solver_cost, "n_evaluations": subject.n_evaluations}
        with atomic.atomic_path(self._file(subject.id)) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, key=np.array(key), meta=np.array(json.dumps(meta)),
                     vertices=np.asarray(subject.vertices, np.float32))

    def load(self, sid: str, key: str, requested: np.ndarray, measurer) -> Subject | None:
        """The result saved for ``sid`` under ``key``, measured again; None if unusable."""
        path = self._file(sid)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) != key:
                    log.info("%s: solved with other inputs or code; solving it again", sid)
                    return None
                meta = json.loads(str(z["meta"]))
                v = z["vertices"]
            if v.dtype != np.float32 or v.shape != (self.n_vertices, 3) \
                    or not np.isfinite(v).all():
                raise ValueError("vertices of the wrong shape, type or not finite")
            subject = Subject(sid, str(meta["sex"]), float(meta["age"]),
                              dict(zip(MEASUREMENT_NAMES, np.asarray(requested).tolist())),
                              {str(k): float(x) for k, x in meta["macro"].items()},
                              {str(k): float(x) for k, x in meta["local"].items()},
                              int(meta["twin"]), vertices=v,
                              solver_cost=float(meta["solver_cost"]),
                              n_evaluations=int(meta["n_evaluations"]))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            log.warning("%s: unreadable saved result (%s); solving it again", path, exc)
            return None
        subject.achieved = measurer(v.astype(np.float64))
        return subject

    def remove(self) -> None:
        """Delete what runs wrote here, then the folder (kept if anything else is in it)."""
        with contextlib.suppress(FileNotFoundError):
            for p in self.path.iterdir():
                if RESULT.fullmatch(p.name) or p.name in (README, LOCK) \
                        or (p.name.startswith(".") and p.name.endswith(".npz")):
                    p.unlink(missing_ok=True)
            try:
                self.path.rmdir()
            except OSError:
                log.warning("kept %s: it holds files a corpus run did not write", self.path)
