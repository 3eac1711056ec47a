"""Builders of small valid input files, and byte-level damage to them, for the
hostile-input and fuzz tests."""

from __future__ import annotations

import contextlib
import io
import os
import resource
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np

from bodyshape_app.model.model_file import save_model
from bodyshape_app.core.vocabulary import ESSENTIAL_NAMES, MEASUREMENTS

PERCENTILES = ("1", "5", "10", "25", "50", "75", "90", "95", "99")
REPO = Path(__file__).resolve().parents[1]


def tiny_model(path: Path) -> Path:
    """A valid four-vertex model file (a tetrahedron, 2 components, 1 attribute)."""
    mean = np.array([0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1], float)
    comps = np.zeros((2, 12))
    comps[0, 3], comps[1, 7] = 1.0, 1.0
    faces = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    meta = {
        "name": "tiny", "sex": "all",
        "attributes": [{"name": "age", "unit": "year", "kind": "demographic",
                        "definition": "Age in years.", "mean": 30.0, "std": 5.0,
                        "min": 20.0, "max": 40.0,
                        "percentiles": {q: 20.0 + 0.2 * float(q) for q in PERCENTILES},
                        "percentiles_source": "corpus"}],
        "landmarks": {"top": 3}, "n_subjects": 3, "n_components": 2,
        "explained_variance_ratio": [0.6, 0.4], "subject_ids": ["a", "b", "c"],
        "units": "metres", "provenance": {"corpus": "tiny", "corpus_sha256": "0" * 64,
                                          "builder": "test", "date": "2026-01-01T00:00:00Z",
                                          "population": None},
    }
    return save_model(path, mean=mean, components=comps, stdev=np.array([1.0, 0.5]),
                      faces=faces, train_weights=np.array([[1, 0], [0, 0.5], [-1, -0.5]]),
                      train_attributes=np.array([[20.0], [30.0], [40.0]]), metadata=meta)


def members(path: Path) -> dict[str, bytes]:
    """Raw bytes of each member of a zip file, by name."""
    with zipfile.ZipFile(path) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist()}


def write_zip(path: Path, files: dict[str, bytes],
              compression: int = zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return path


def npy_bytes(header: str, data: bytes = b"") -> bytes:
    """A version 1.0 .npy member with a literal header text (padded, newline-ended)."""
    text = header.encode("latin1")
    pad = (-(10 + len(text) + 1)) % 64
    text = text + b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text + data


def npy_of(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def zip_entries(data: bytes) -> list[tuple[int, int]]:
    """(central directory offset, local header offset) of each member."""
    zf = zipfile.ZipFile(io.BytesIO(data))
    pos, out = zf.start_dir, []
    for _ in zf.infolist():
        assert data[pos:pos + 4] == b"PK\x01\x02"
        name_len, extra_len, comment_len = struct.unpack_from("<HHH", data, pos + 28)
        (local,) = struct.unpack_from("<I", data, pos + 42)
        out.append((pos, local))
        pos += 46 + name_len + extra_len + comment_len
    return out


def patch_member(data: bytes, index: int, *, flags: int | None = None,
                 method: int | None = None, file_size: int | None = None) -> bytes:
    """Set a member's flag bits, compression method or uncompressed size in both
    its central directory entry and its local header."""
    b = bytearray(data)
    central, local = zip_entries(data)[index]
    if flags is not None:
        struct.pack_into("<H", b, central + 8, flags)
        struct.pack_into("<H", b, local + 6, flags)
    if method is not None:
        struct.pack_into("<H", b, central + 10, method)
        struct.pack_into("<H", b, local + 8, method)
    if file_size is not None:
        struct.pack_into("<I", b, central + 24, file_size)
        struct.pack_into("<I", b, local + 22, file_size)
    return bytes(b)


# --------------------------------------------------------------------------
# CSV files

def attribute_means() -> dict[str, float]:
    """Plausible adult values of the essential measurements (SI units)."""
    return {"stature": 1.75, "head_breadth": 0.155, "shoulder_breadth": 0.40,
            "arm_length": 0.58, "hip_breadth": 0.28, "leg_length": 0.82, "weight": 80.0,
            "chest_circumference": 1.0, "waist_circumference": 0.90,
            "hip_circumference": 1.0, "neck_circumference": 0.38,
            "thigh_circumference": 0.60}


def attributes_csv(rows: list[tuple[str, str]] | None = None) -> str:
    """A corpus attributes.csv: ``rows`` of (id, sex)."""
    rows = rows or [("s1", "male"), ("s2", "female")]
    m = attribute_means()
    lines = [",".join(["id", "sex", "age", *ESSENTIAL_NAMES])]
    for sid, sex in rows:
        lines.append(",".join([sid, sex, "30", *(f"{m[n]:g}" for n in ESSENTIAL_NAMES)]))
    return "\n".join(lines) + "\n"


def ansur_columns() -> list[str]:
    cols = []
    for info in MEASUREMENTS:
        cols += [c for c in info.ansur if c not in cols]
    return cols + ["Age"]


def ansur_csv(n: int = 3) -> str:
    """An ANSUR-II-style table of ``n`` plausible subjects (survey units)."""
    cols = ansur_columns()
    m = attribute_means()
    survey = {}
    for info in MEASUREMENTS:
        each = m.get(info.name, 0.3) / info.ansur_scale / len(info.ansur)
        for c in info.ansur:
            survey[c] = each
    survey["Age"] = 30
    lines = [",".join(["subjectid", *cols])]
    for i in range(n):
        lines.append(",".join([str(i + 1), *(f"{survey[c] * (1 + 0.01 * i):.0f}" for c in cols)]))
    return "\n".join(lines) + "\n"


def markers_csv() -> str:
    return "name,x,y,z\nnose,0,1.6,0.1\nnavel,0,1.05,0.12\n"


# --------------------------------------------------------------------------
# The real command lines, in a child process with a memory cap

def limit_memory(limit: int):
    """A ``preexec_fn`` capping the child's address space at ``limit`` bytes."""
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    return apply


def run_cli(module: str, *args: str, memory: int = 2 << 30, timeout: float = 300):
    """Run ``python -m module args`` under an address-space cap.

    Returns the CompletedProcess (text mode).  The cap turns a reader that
    would allocate without bound into a failing test instead of a swapping
    machine.
    """
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1", PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True,
                          text=True, cwd=REPO, env=env, timeout=timeout,
                          preexec_fn=limit_memory(memory))


def run_main(main, *args: str) -> subprocess.CompletedProcess:
    """Run a CLI's ``main(args)`` in this process, as :func:`run_cli` would report it.

    For inputs that cannot exhaust memory: the same entry point and error
    handling as the console script, without a second of interpreter start.
    """
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def assert_clean_exit(proc, ok=(0, 2)) -> None:
    """Exit 0, or 2 with one ``prog: error:`` line on stderr; never a traceback."""
    err = proc.stderr
    assert "Traceback" not in err, err[-2000:]
    assert proc.returncode in ok, (proc.returncode, err[-2000:])
    if proc.returncode == 2:
        lines = [ln for ln in err.splitlines() if ": error: " in ln]
        assert len(lines) == 1 and len(lines[0]) < 2000, err[-2000:]
