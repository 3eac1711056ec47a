"""Output folders written whole: staged, locked, listed in a manifest, recovered after a crash.

Output folders (:func:`atomic_dir`: a batch of bodies, a corpus, a report)
follow these rules:

* **Stage.** Everything is written into ``.NAME.partial-PID-XXXX`` beside
  the destination, which carries a marker file with the writer's pid and
  host; the folder is renamed into place only when complete.
* **Lock.** ``.NAME.lock`` beside the destination is ``flock``-ed for the
  whole run: a second run into the same folder is refused at once with a
  clear error, and the lock vanishes with its process (even after kill -9).
* **Never delete what we did not write.** A finished folder carries
  :data:`MANIFEST`, the list of entries BodyShape wrote. An existing
  non-empty destination is refused, or, with ``force``, replaced only if
  its manifest covers everything in it. The check is repeated at commit
  time, so a file dropped into the destination during a run survives (and
  the run fails, saying so).
* **Recover.** The swap of an earlier output is two renames (old ->
  ``.NAME.old-PID``, new -> NAME). The next run into the same destination
  (holding the lock, so no writer is alive) puts a left-behind old folder
  back if NAME is missing, finishes discarding it otherwise, and removes
  the partial folders of dead processes.
* **One error.** Any ``OSError`` (an unwritable, read-only or full target)
  becomes one :class:`OutputError` line naming the destination.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import re
import shutil
import socket
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

from .atomic import OutputError, current_umask, output_error
from .errors import BodyShapeError, some_names

log = logging.getLogger(__name__)

#: Inside every output folder BodyShape finished: what it wrote there.
MANIFEST = ".bodyshape-output.json"
#: Inside every staging folder while it is written: who writes it.
PARTIAL_MARKER = ".bodyshape-partial.json"



def _destination(path: str | os.PathLike) -> Path:
    """``path`` made absolute (``-o .`` has a name), refusing what cannot be swapped."""
    dest = Path(os.path.abspath(os.fspath(path)))
    if not dest.name:
        raise OutputError(f"{path}: cannot write an output folder at the filesystem root")
    cwd = Path(os.path.abspath(os.getcwd()))
    if dest == cwd or dest in cwd.parents:
        raise OutputError(f"-o {path}: the output folder is written beside and swapped into "
                          "place as a whole, so it cannot be the current folder or hold it; "
                          "name a folder, e.g. -o bodies")
    return dest


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True   # someone else's live process
    except (OverflowError, ValueError):
        return False
    return True


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _manifest_entries(folder: Path) -> set[str] | None:
    """Names BodyShape wrote in ``folder``, or None if it has no (valid) manifest."""
    doc = _read_json(folder / MANIFEST)
    if not isinstance(doc, dict) or not isinstance(doc.get("entries"), list):
        return None
    return {str(e) for e in doc["entries"]}


def _foreign(folder: Path, known: frozenset = frozenset()) -> list[str] | None:
    """Entries of ``folder`` BodyShape did not write (None: it has no manifest).

    ``known`` names the files this kind of output always has, for folders
    written before manifests existed.
    """
    ours = _manifest_entries(folder)
    names = sorted(os.listdir(folder))
    if ours is None:
        if not known or not set(names) & known:
            return None
        ours = known
    return [n for n in names if n != MANIFEST and n not in ours]


def _check_destination(dest: Path, force: bool, during: bool = False,
                       known: frozenset = frozenset()) -> None:
    """Refuse a destination that holds anything we may not replace."""
    if not os.path.lexists(dest):
        return
    if not dest.is_dir() or dest.is_symlink():
        raise OutputError(f"{dest} exists and is not a folder; choose another -o")
    names = os.listdir(dest)
    if not names:
        return
    when = " (they appeared during the run; nothing was replaced)" if during else ""
    if not force:
        raise OutputError(f"{dest} exists and is not empty{when}; choose another -o or pass "
                          "--force")
    foreign = _foreign(dest, known)
    if foreign is None:
        raise OutputError(f"{dest} was not written by BodyShape (it has no {MANIFEST}); "
                          "only earlier BodyShape output is ever replaced: move its files or "
                          "choose another -o")
    if foreign:
        raise OutputError(f"{dest} holds files BodyShape did not write ({some_names(foreign, 3)})"
                          f"{when}; only BodyShape's own files are ever replaced: move them or "
                          "choose another -o")


def _discard_old(old: Path, dest: Path, known: frozenset = frozenset()) -> None:
    """Remove what BodyShape wrote in ``old``; anything else goes into ``dest``."""
    ours = _manifest_entries(old)
    if ours is None:
        ours = known
    for name in ours:
        p = old / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        elif os.path.lexists(p):
            p.unlink()
    (old / MANIFEST).unlink(missing_ok=True)
    left = os.listdir(old)
    for name in left:
        # Dropped in during the instant of the swap: keep it where it was put.
        if not os.path.lexists(dest / name):
            os.rename(old / name, dest / name)
    try:
        old.rmdir()
    except OSError:
        log.warning("kept %s: it holds files BodyShape did not write (%s)", old,
                    some_names(sorted(os.listdir(old)), 3))


def _recover(dest: Path) -> None:
    """Undo what a killed run into ``dest`` left behind (called holding the lock)."""
    parent = dest.parent
    host = socket.gethostname()
    # Exact names only: ".a.old-12" is a's, ".a.old-x.old-12" is "a.old-x"'s.
    old_name = re.compile(rf"\.{re.escape(dest.name)}\.old-(\d+)")
    partial_name = re.compile(rf"\.{re.escape(dest.name)}\.partial-(\d+)-[A-Za-z0-9_]+")
    for p in sorted(parent.glob(f".{dest.name}.old-*")):
        match = old_name.fullmatch(p.name)
        if not match or not p.is_dir() or _pid_alive(int(match.group(1))):
            continue
        if not os.path.lexists(dest):
            # Killed between the two renames: the previous output goes back.
            os.rename(p, dest)
            log.warning("restored %s from %s (an earlier run was interrupted)", dest, p.name)
        elif _manifest_entries(dest) is not None:
            _discard_old(p, dest)      # killed after the swap, before the clean-up
    for p in parent.glob(f".{dest.name}.partial-*"):
        match = partial_name.fullmatch(p.name)
        if not match or not p.is_dir() or p.is_symlink():
            continue
        mark = _read_json(p / PARTIAL_MARKER)
        if mark is None and (p / MANIFEST).is_file():
            # Finished but not yet renamed: the pid is in the folder's name.
            mark = {"host": host, "pid": int(match.group(1))}
        if mark is None:
            with contextlib.suppress(OSError):
                p.rmdir()    # killed before the marker was written: empty
            continue
        if not isinstance(mark, dict) or mark.get("host") != host:
            continue         # another machine's (a shared disk): not ours to judge
        pid = mark.get("pid")
        if isinstance(pid, int) and pid > 0 and not _pid_alive(pid):
            shutil.rmtree(p, ignore_errors=True)
            log.info("removed %s, left by an interrupted run", p.name)


try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None


@contextlib.contextmanager
def _locked(dest: Path) -> Iterator[None]:
    """Hold ``.NAME.lock`` beside ``dest``; refuse if another process holds it."""
    lock = dest.with_name(f".{dest.name}.lock")
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
            holder = os.read(fd, 64).decode("ascii", "replace").strip() or "?"
            os.close(fd)
            raise OutputError(f"{dest}: another BodyShape run (pid {holder}) is writing it; "
                              "wait for it to finish or choose another -o") from None
        # The previous holder unlinks the file when done; if that happened
        # between our open and flock, we hold a lock nobody else can see.
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(fd)


def _commit_dir(tmp: Path, dest: Path, force: bool, known: frozenset) -> None:
    _check_destination(dest, force, during=True, known=known)
    if not os.path.lexists(dest) or not os.listdir(dest):
        try:
            os.rename(tmp, dest)      # the kernel refuses a folder that is not empty
        except OSError as exc:
            if exc.errno in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                _check_destination(dest, force, during=True, known=known)
            raise
        return
    old = dest.with_name(f".{dest.name}.old-{os.getpid()}")
    os.rename(dest, old)
    # A crash here leaves ``old`` for _recover to put back.
    try:
        os.rename(tmp, dest)
    except BaseException:
        os.rename(old, dest)
        raise
    _discard_old(old, dest, known)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, force: bool = False,
               known: Iterable[str] = ()) -> Iterator[Path]:
    """Yield a staging folder beside ``path``; move it onto ``path`` on success.

    See the module docstring for the rules. ``path`` must not exist or be
    empty, or, with ``force``, hold only what an earlier BodyShape run wrote
    there; an existing folder is swapped out only once the new one is
    complete, so a failure or an interruption leaves it as it was.

    Parameters
    ----------
    path : path-like
        The output folder.
    force : bool
        Replace an earlier BodyShape output folder.
    known : iterable of str
        File names this kind of output writes: with ``force``, a folder
        without a manifest (written by an older BodyShape) that holds only
        such names is replaceable too.

    Raises
    ------
    OutputError
        If ``path`` may not be replaced (checked before anything is written
        and again at commit time), another run is writing it, or the target
        is unwritable (any ``OSError`` inside the block too).
    """
    dest = _destination(path)
    known = frozenset(known)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        lock = _locked(dest)
        lock.__enter__()
    except OSError as exc:
        raise output_error(path, exc) from None
    try:
        _recover(dest)
        _check_destination(dest, force, known=known)
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.partial-{os.getpid()}-",
                                    dir=dest.parent))
        try:
            (tmp / PARTIAL_MARKER).write_text(
                json.dumps({"pid": os.getpid(), "host": socket.gethostname()}) + "\n",
                encoding="utf-8")
            yield tmp
            entries = sorted(n for n in os.listdir(tmp) if n != PARTIAL_MARKER)
            (tmp / MANIFEST).write_text(
                json.dumps({"written_by": "bodyshape", "entries": entries}, indent=1) + "\n",
                encoding="utf-8")
            (tmp / PARTIAL_MARKER).unlink()   # after the manifest: one of them marks it
            # mkdtemp makes 0700; the result is an ordinary folder.
            os.chmod(tmp, 0o777 & ~current_umask())
            _commit_dir(tmp, dest, force, known)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    except OSError as exc:
        if isinstance(exc, BodyShapeError):
            raise
        raise output_error(path, exc) from None
    finally:
        lock.__exit__(None, None, None)
