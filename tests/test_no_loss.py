"""No command deletes or replaces anything it did not create: planted manifests,
lock files, staging leftovers, links, devices and FIFOs."""

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from bodyshape_app.core.atomic import TEMP_TAG, atomic_path, write_text
from bodyshape_app.cli.commands import main
from bodyshape_app.io.output_folder import MANIFEST, PARTIAL_MARKER, atomic_dir
from bodyshape_app.io.output_manifest import read_manifest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def req(tmp_path):
    path = tmp_path / "req.csv"
    path.write_text("id,stature\na,1.70\nb,1.80\n")
    return path


def batch(req, out, *extra):
    return main(["synth", "--model", "male", "--batch", str(req), "-o", str(out), *extra])


def snapshot(folder: Path) -> dict[str, tuple]:
    """Every path under ``folder`` (links not followed) with its type, size and content."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root, name)
            st = os.lstat(p)
            data = p.read_bytes() if stat.S_ISREG(st.st_mode) else None
            out[str(p.relative_to(folder))] = (stat.S_IFMT(st.st_mode), st.st_size, data)
    return out


@pytest.fixture()
def victims(tmp_path):
    """A folder and a file of the user's, outside any output, and their snapshot."""
    home = tmp_path / "home"
    (home / "victimdir").mkdir(parents=True)
    (home / "victimdir" / "thesis.txt").write_text("years of work")
    (home / "victim2.txt").write_text("more work")
    return home, snapshot(home)


def plant_manifest(folder: Path, entries) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / MANIFEST).write_text(json.dumps({"written_by": "bodyshape", "entries": entries}))


@pytest.mark.parametrize("entries", [
    ["../home/victimdir", "../home/victim2.txt"],
    ["ABS_DIR", "ABS_FILE"],
    [".", ".."],
    ["a.ply", "../home/victim2.txt"],      # one bad entry voids the whole manifest
])
def test_force_never_follows_a_planted_manifest_out_of_its_folder(tmp_path, req, victims,
                                                                  capsys, entries):
    home, before = victims
    out = tmp_path / "out"
    entries = [str(home / "victimdir") if e == "ABS_DIR" else str(home / "victim2.txt")
               if e == "ABS_FILE" else e for e in entries]
    plant_manifest(out, entries)
    (out / "a.ply").write_text("planted")
    code = batch(req, out, "--force")
    err = capsys.readouterr().err
    # Whatever the run decides, the user's files outside -o are untouched.
    assert snapshot(home) == before
    assert code == 2 and "not written by BodyShape" in err and len(err.splitlines()) == 1


def test_force_keeps_what_changed_since_bodyshape_wrote_it(tmp_path, req, capsys):
    out = tmp_path / "crowd"
    assert batch(req, out) == 0
    claims = read_manifest(out)
    assert claims["a.ply"]["size"] == (out / "a.ply").stat().st_size
    # The user replaced a body with their own file of the same name.
    (out / "a.ply").write_text("my own edit")
    assert batch(req, out, "--force") == 2
    err = capsys.readouterr().err
    assert "a.ply" in err and "did not write" in err
    assert (out / "a.ply").read_text() == "my own edit"


@pytest.mark.parametrize("kind", ["link", "fifo", "folder"])
def test_force_never_takes_a_link_fifo_or_folder_for_a_listed_file(tmp_path, req, victims,
                                                                   capsys, kind):
    home, before = victims
    out = tmp_path / "crowd"
    assert batch(req, out) == 0
    (out / "b.ply").unlink()
    if kind == "link":
        (out / "b.ply").symlink_to(home / "victimdir")
    elif kind == "fifo":
        os.mkfifo(out / "b.ply")
    else:
        (out / "b.ply").mkdir()
        (out / "b.ply" / "notes.txt").write_text("mine")
    assert batch(req, out, "--force") == 2
    assert "b.ply" in capsys.readouterr().err
    assert snapshot(home) == before
    assert os.path.lexists(out / "b.ply")
    if kind == "folder":
        assert (out / "b.ply" / "notes.txt").read_text() == "mine"


def test_a_planted_old_folder_is_not_recovered(tmp_path, req, victims):
    """A leftover-looking folder the lock's journal does not name is left alone."""
    home, before = victims
    out = tmp_path / "out"
    assert batch(req, out) == 0
    planted = tmp_path / ".out.old-999999"
    plant_manifest(planted, ["../home/victimdir", str(home / "victim2.txt"), "keep.txt"])
    (planted / "keep.txt").write_text("not BodyShape's")
    partial = tmp_path / ".out.partial-999999-abcd"
    partial.mkdir()
    (partial / PARTIAL_MARKER).write_text(json.dumps({"pid": 999999,
                                                      "host": socket.gethostname()}))
    (partial / "mine.txt").write_text("not BodyShape's either")
    assert batch(req, out, "--force") == 0
    assert snapshot(home) == before
    assert (planted / "keep.txt").read_text() == "not BodyShape's"
    assert (partial / "mine.txt").is_file()


def test_a_planted_journal_names_only_folders_it_can_prove(tmp_path, req, victims):
    """A lock file planted with a dead pid's journal cannot point recovery elsewhere."""
    home, before = victims
    out = tmp_path / "out"
    (tmp_path / ".out.lock").write_text(json.dumps({
        "pid": 999999, "host": socket.gethostname(), "old": "../home/victimdir",
        "partial": "../home"}))
    assert batch(req, out) == 0
    assert snapshot(home) == before
    assert (out / "a.ply").is_file()


@pytest.mark.parametrize("kind", ["link", "fifo"])
def test_a_planted_lock_file_is_never_written_through(tmp_path, req, victims, capsys, kind):
    home, before = victims
    out = tmp_path / "out"
    lock = tmp_path / ".out.lock"
    if kind == "link":
        lock.symlink_to(home / "victim2.txt")
    else:
        os.mkfifo(lock)
    assert batch(req, out) == 2
    err = capsys.readouterr().err
    assert ".out.lock" in err and len(err.splitlines()) == 1
    assert snapshot(home) == before
    assert not out.exists()


def special_files(folder: Path, victims_home: Path, ext: str) -> dict[str, Path]:
    """A FIFO, a link and, where allowed, a character device, each named like an output."""
    made = {}
    os.mkfifo(folder / f"fifo{ext}")
    made["fifo"] = folder / f"fifo{ext}"
    (folder / f"link{ext}").symlink_to(victims_home / "victim2.txt")
    made["link"] = folder / f"link{ext}"
    try:
        os.mknod(folder / f"fakenull{ext}", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        made["device"] = folder / f"fakenull{ext}"
    except PermissionError:
        pass
    return made


@pytest.mark.parametrize("command", [
    ["synth", "--model", "male", "--set", "stature=1.8", "--format", "ply", "-o", "TARGET"],
    ["render", "--model", "male", "--size", "200x300", "-o", "TARGET"],
])
def test_o_never_replaces_a_device_fifo_or_link(tmp_path, victims, capsys, command):
    home, before = victims
    targets = special_files(tmp_path, home, ".png" if command[0] == "render" else ".ply")
    for kind, target in targets.items():
        mode = os.lstat(target).st_mode
        code = main([str(target) if a == "TARGET" else a for a in command])
        err = capsys.readouterr().err
        assert code == 2, (kind, err)
        assert f"is a {'device' if kind == 'device' else 'FIFO' if kind == 'fifo' else 'link'}" \
            in err and len(err.strip().splitlines()) == 1
        assert os.lstat(target).st_mode == mode     # still the device, FIFO or link
    assert snapshot(home) == before
    assert not [p for p in tmp_path.iterdir() if TEMP_TAG in p.name]


def test_a_killed_single_file_write_is_cleaned_by_the_next(tmp_path):
    target = tmp_path / "x.ply"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        from bodyshape_app.core.atomic import atomic_path
        with atomic_path({str(target)!r}) as tmp:
            tmp.write_bytes(b"half" * 1000)
            print("ready", flush=True)
            input()
    """)], env=env, stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "ready"
    child.send_signal(signal.SIGKILL)
    child.wait()
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].startswith(f".x.ply.{TEMP_TAG}-{child.pid}-")
    # Lookalikes that are not a dead writer's temporary are kept.
    keep = [tmp_path / f".x.ply.{TEMP_TAG}-{os.getpid()}-abcdefgh.ply",   # a live pid
            tmp_path / ".x.ply.backup.ply", tmp_path / "x.ply.bak"]
    for p in keep:
        p.write_text("keep")
    os.mkfifo(tmp_path / f".x.ply.{TEMP_TAG}-999999-abcdefgh.ply")       # not a file
    write_text(target, "whole")
    assert target.read_text() == "whole"
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted([p.name for p in keep] + [
        "x.ply", f".x.ply.{TEMP_TAG}-999999-abcdefgh.ply"])


def test_a_killed_run_into_a_folder_is_cleaned_by_the_next(tmp_path, req):
    """The journal in the lock file names the dead run's staging folder."""
    out = tmp_path / "crowd"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        from bodyshape_app.io.output_folder import atomic_dir
        with atomic_dir({str(out)!r}) as tmp:
            (tmp / "big.ply").write_bytes(b"x" * 1000)
            print("ready", flush=True)
            input()
    """)], env=env, stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "ready"
    child.send_signal(signal.SIGKILL)
    child.wait()
    journal = json.loads((tmp_path / ".crowd.lock").read_text())
    assert journal["pid"] == child.pid and journal["partial"].startswith(".crowd.partial-")
    assert batch(req, out) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["crowd", "req.csv"]


def test_atomic_path_refuses_a_link_even_to_a_regular_file(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("mine")
    (tmp_path / "link.txt").symlink_to(real)
    from bodyshape_app.core.atomic import OutputError
    with pytest.raises(OutputError, match="is a link"):
        with atomic_path(tmp_path / "link.txt"):
            pass
    assert real.read_text() == "mine" and (tmp_path / "link.txt").is_symlink()


def test_a_nested_folder_entry_is_removed_only_file_by_checked_file(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as tmp:
        (tmp / "sub").mkdir()
        (tmp / "sub" / "a.txt").write_text("a")
    claims = read_manifest(out)
    assert claims["sub"]["files"] == {"sub/a.txt": 1}
    (out / "sub" / "later.txt").write_text("added by the user")
    from bodyshape_app.core.atomic import OutputError
    with pytest.raises(OutputError, match="did not write"):
        with atomic_dir(out, force=True) as tmp:
            (tmp / "x").write_text("x")
    assert (out / "sub" / "later.txt").is_file()
    (out / "sub" / "later.txt").unlink()
    with atomic_dir(out, force=True) as tmp:
        (tmp / "x").write_text("x")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "x"]


@pytest.mark.parametrize("command", [
    ["family", "--model", "female", "--dims", "stature,weight", "--force", "-o", "OUT"],
    ["accommodate", "--model", "female", "--limit", "stature<=1.75", "--force", "-o", "OUT"],
])
def test_every_folder_writer_refuses_a_planted_manifest(tmp_path, victims, capsys, command):
    """The family and accommodation folders go through the same checks as a batch."""
    home, before = victims
    out = tmp_path / "out"
    plant_manifest(out, ["../home/victimdir", str(home / "victim2.txt")])
    code = main([str(out) if a == "OUT" else a for a in command])
    err = capsys.readouterr().err
    assert code == 2 and "not written by BodyShape" in err
    assert snapshot(home) == before


def test_builder_corpus_refuses_a_planted_manifest(tmp_path, victims, capsys):
    from model_builder.cli import main as build_main

    home, before = victims
    out = tmp_path / "corpus"
    plant_manifest(out, ["../home/victimdir"])
    assert build_main(["corpus", "--n-male", "1", "--n-female", "0", "--jobs", "1", "--force",
                       "-o", str(out)]) == 2
    assert "not written by BodyShape" in capsys.readouterr().err
    assert snapshot(home) == before
