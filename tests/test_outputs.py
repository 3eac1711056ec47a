"""The output writer: nothing lost, nothing left behind, every failure one line."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from bodyshape_app.io import output_folder as output_dir
from bodyshape_app.core.atomic import OutputError
from bodyshape_app.io.output_folder import MANIFEST, atomic_dir
from bodyshape_app.cli.commands import main
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.io.meshes import read_body, write_mesh
from bodyshape_app.model.shape_model import ShapeModel
from bodyshape_app.model.batch import read_requests, synthesize_batch
from bodyshape_app.mesh.template import load_template
from model_builder.cli import main as build_main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def male():
    return ShapeModel.load("male")


@pytest.fixture()
def req(tmp_path):
    path = tmp_path / "req.csv"
    path.write_text("id,stature\na,1.70\nb,1.80\n")
    return path


def batch(req, out, *extra):
    return main(["synth", "--model", "male", "--batch", str(req), "-o", str(out), *extra])


def hidden(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith("."))


def run_python(code, cwd):
    """Start a child Python running ``code`` with this checkout first on the path."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True)


def test_second_run_into_the_same_output_is_refused_while_the_first_runs(tmp_path, req,
                                                                        capsys):
    out = tmp_path / "crowd"
    with atomic_dir(out) as tmp:          # a run in progress
        (tmp / "x.ply").write_text("first")
        assert batch(req, out) == 2
        err = capsys.readouterr().err
        assert "another BodyShape run" in err and str(os.getpid()) in err
        assert len(err.splitlines()) == 1
    # The first run's output is whole; a plain second run may not replace it.
    assert (out / "x.ply").read_text() == "first"
    assert batch(req, out) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "x.ply").read_text() == "first"
    # With --force, an earlier BodyShape output is replaced.
    assert batch(req, out, "--force") == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "a.ply", "b.ply",
                                                             "achieved.csv"])
    assert hidden(tmp_path) == []


def test_the_lock_is_held_across_processes(tmp_path, req, capsys):
    out = tmp_path / "crowd"
    child = run_python(f"""
        from bodyshape_app.io.output_folder import atomic_dir
        with atomic_dir({str(out)!r}) as tmp:
            print("ready", flush=True)
            input()
    """, tmp_path)
    try:
        assert child.stdout.readline().strip() == "ready"
        assert batch(req, out) == 2
        assert f"pid {child.pid}" in capsys.readouterr().err
    finally:
        child.communicate("\n")
    assert child.returncode == 0 and out.is_dir()


def test_a_file_put_into_the_output_during_a_run_survives(tmp_path, male):
    out = tmp_path / "crowd"

    def drop(done, total):
        if done == 1:
            out.mkdir()
            (out / "notes.txt").write_text("mine")

    requests = read_requests(_csv(tmp_path), male)
    with pytest.raises(BodyShapeError, match="appeared during the run"):
        synthesize_batch(male, requests, out, progress=drop)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "mine"
    assert hidden(tmp_path) == []

    # Also when --force replaces an earlier output: the earlier output stays.
    (out / "notes.txt").unlink()
    synthesize_batch(male, requests, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def drop_again(done, total):
        if done == 1:
            (out / "notes.txt").write_text("mine")

    with pytest.raises(BodyShapeError, match="notes.txt"):
        synthesize_batch(male, requests, out, force=True, progress=drop_again)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == dict(before, **{"notes.txt": b"mine"})


def _csv(tmp_path):
    path = tmp_path / "two.csv"
    path.write_text("id,stature\na,1.70\nb,1.80\n")
    return path


def test_force_replaces_only_what_bodyshape_wrote(tmp_path, req, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    assert batch(req, mine, "--force") == 2
    assert "not written by BodyShape" in capsys.readouterr().err
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]

    out = tmp_path / "crowd"
    assert batch(req, out) == 0
    (out / "thesis.tex").write_text("years of work")
    assert batch(req, out, "--force") == 2
    err = capsys.readouterr().err
    assert "thesis.tex" in err and "did not write" in err
    assert (out / "thesis.tex").read_text() == "years of work" and (out / "a.ply").is_file()


def test_a_killed_run_leaves_nothing_the_next_run_does_not_clean(tmp_path, req):
    out = tmp_path / "crowd"
    child = run_python(f"""
        from bodyshape_app.io.output_folder import atomic_dir
        with atomic_dir({str(out)!r}) as tmp:
            (tmp / "big.ply").write_bytes(b"x" * 100000)
            print("ready", flush=True)
            input()
    """, tmp_path)
    assert child.stdout.readline().strip() == "ready"
    child.send_signal(signal.SIGKILL)
    child.wait()
    left = hidden(tmp_path)
    assert any(n.startswith(".crowd.partial-") for n in left)
    assert not out.exists()
    assert batch(req, out) == 0
    assert hidden(tmp_path) == []
    assert (out / "a.ply").is_file()


def test_a_crash_between_the_two_renames_is_undone_by_the_next_run(tmp_path, req, capsys):
    out = tmp_path / "crowd"
    assert batch(req, out) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # The process dies right after the old folder is moved aside.
    child = run_python(f"""
        import os
        from bodyshape_app.io.output_folder import atomic_dir
        real = os.rename
        def rename(src, dst):
            if ".partial-" in str(src):
                os._exit(9)
            real(src, dst)
        os.rename = rename
        with atomic_dir({str(out)!r}, force=True) as tmp:
            (tmp / "new.ply").write_text("new")
    """, tmp_path)
    child.communicate()
    assert child.returncode == 9
    assert not out.exists()
    assert [n for n in hidden(tmp_path) if n.startswith(".crowd.old-")]
    # The next run puts the earlier output back (and, without --force, keeps it).
    assert batch(req, out) == 2
    assert "not empty" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert hidden(tmp_path) == []


@pytest.mark.parametrize("argv", [
    ["synth", "--model", "male", "--set", "stature=1.7", "-o", "/proc/nope/b.ply"],
    ["synth", "--model", "male", "--batch", "REQ", "-o", "/proc/b"],
    ["render", "--model", "male", "-o", "/proc/b.png"],
    ["trend", "stature", "--model", "male", "-n", "2", "-o", "/proc/b.png"],
])
def test_unwritable_outputs_are_one_line(argv, req, capsys):
    argv = [str(req) if a == "REQ" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "cannot write /proc/" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, target", [
    (["corpus", "--n-male", "1", "--n-female", "0", "-o", "/proc/c"], "/proc/c"),
    # Refused before the minutes of reading, building or evaluating.
    (["model", "CORPUS", "-o", "/proc/m.npz"], "/proc/m.npz"),
    (["default-models", "-o", "/proc/models"], "/proc/models/all.npz"),
    (["evaluate", "MODEL", "CORPUS", "-o", "/proc/report"], "/proc/report"),
])
def test_builder_unwritable_outputs_are_one_line(tmp_path, capsys, argv, target):
    argv = [str(tmp_path) if a == "CORPUS" else str(tmp_path / "m.npz") if a == "MODEL" else a
            for a in argv]
    assert build_main(argv) == 2
    err = capsys.readouterr().err
    assert f"cannot write {target}" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, req, capsys, monkeypatch):
    def full(self, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    out = tmp_path / "crowd"
    assert batch(req, out) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["req.csv"]


def test_output_dot_is_a_clear_error(tmp_path, req, capsys, monkeypatch):
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    for extra in ([], ["--force"]):
        assert batch(req, ".", *extra) == 2
        err = capsys.readouterr().err
        assert "current folder" in err and "empty name" not in err
    assert list(here.iterdir()) == [] and hidden(tmp_path) == []


def test_render_size_and_trend_count_are_bounded(tmp_path, capsys):
    png = tmp_path / "b.png"
    assert main(["render", "--model", "male", "--size", "100000x100000", "-o", str(png)]) == 2
    assert "8192" in capsys.readouterr().err
    assert main(["trend", "stature", "--model", "male", "-n", "100000", "-o", str(png)]) == 2
    assert "-n must be from 2 to" in capsys.readouterr().err
    assert not png.exists()


def test_batch_streams_from_any_iterable(tmp_path, male):
    """Requests may be a generator (no length): bodies are written as they come."""
    def rows():
        for i in range(3):
            yield f"b{i}", {"stature": 1.6 + 0.1 * i}

    result = synthesize_batch(male, rows(), tmp_path / "out")
    assert result.n_bodies == 3
    for i in range(3):
        v = read_body(tmp_path / "out" / f"b{i}.ply")
        assert v.shape == (male.n_vertices, 3)
    lines = (tmp_path / "out" / "achieved.csv").read_text().splitlines()
    assert len(lines) == 4 and lines[0].startswith("id,")


# ---------------------------------------------------------------------------
# Builder writers that produce several files


@pytest.fixture(scope="module")
def body_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("body") / "body.ply"
    write_mesh(path, load_template().vertices, load_template().faces)
    return path


def test_simulate_scan_leaves_nothing_when_an_output_is_unwritable(tmp_path, body_ply, capsys):
    scan = tmp_path / "scan.ply"
    assert build_main(["simulate-scan", str(body_ply), "-o", str(scan),
                       "--markers", "/proc/m.csv"]) == 2
    err = capsys.readouterr().err
    assert "cannot write /proc/m.csv" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []   # no truth file, no scan


def test_simulate_scan_failure_midway_leaves_nothing(tmp_path, body_ply, monkeypatch):
    import model_builder.fitting.simulate as scans

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(scans, "write_point_cloud", broken)
    with pytest.raises(BodyShapeError, match="No space left"):
        scans.simulate_scan_files(body_ply, tmp_path / "scan.ply")
    assert list(tmp_path.iterdir()) == []


def test_fit_refuses_an_unwritable_report_before_fitting(tmp_path, body_ply, monkeypatch):
    import bodyshape_app.fitting.files as fitting
    from model_builder.fitting.simulate import simulate_scan_files

    scan = tmp_path / "scan.ply"
    simulate_scan_files(body_ply, scan)
    monkeypatch.setattr(fitting, "fit_scan",
                        lambda *a, **k: pytest.fail("fitted before checking the outputs"))
    with pytest.raises(OutputError, match="cannot write /proc/r.json"):
        fitting.fit_files(scan, tmp_path / "scan_markers.csv", tmp_path / "fit.ply",
                          report="/proc/r.json")
    assert not (tmp_path / "fit.ply").exists()
    assert hidden(tmp_path) == []


def test_stale_partial_of_a_live_process_is_kept(tmp_path):
    """Only a dead writer's staging folder is removed."""
    out = tmp_path / "crowd"
    live = tmp_path / f".crowd.partial-{os.getpid()}-alive"
    live.mkdir()
    import socket

    (live / output_dir.PARTIAL_MARKER).write_text(
        json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    with atomic_dir(out) as tmp:
        (tmp / "x").write_text("x")
    assert live.is_dir()
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "x"])


@pytest.mark.slow
def test_a_batch_streams_in_flat_memory(tmp_path):
    # README: rows are read and bodies written one at a time, so a batch's
    # memory stays flat. Peak RSS of a fresh process per batch: 1,000 rows
    # against 100 (a kept body is ~0.3 MB: keeping them all would add ~300 MB).
    import resource  # noqa: F401  (the child's)
    import subprocess
    import sys

    child = ("import resource, sys\n"
             "from bodyshape_app.model.shape_model import ShapeModel\n"
             "from bodyshape_app.model.batch import read_requests, synthesize_batch\n"
             "model = ShapeModel.load('male')\n"
             "synthesize_batch(model, read_requests(sys.argv[1], model), sys.argv[2])\n"
             "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n")
    peaks = {}
    for rows in (100, 1000):
        csv_path = tmp_path / f"req{rows}.csv"
        csv_path.write_text("id,stature,weight\n" + "".join(
            f"b{i:05d},{1.60 + 0.3 * (i % 97) / 96:.4f},{60 + 40 * (i % 89) / 88:.2f}\n"
            for i in range(rows)))
        out = subprocess.run([sys.executable, "-c", child, str(csv_path), str(tmp_path / f"o{rows}")],
                             capture_output=True, text=True, check=True, cwd=tmp_path)
        peaks[rows] = int(out.stdout.split()[-1]) / 1024
        assert len(list((tmp_path / f"o{rows}").glob("*.ply"))) == rows
    assert peaks[1000] - peaks[100] < 20, peaks     # MiB
