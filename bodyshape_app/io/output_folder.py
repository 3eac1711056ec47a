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
  :data:`MANIFEST`, the record of what BodyShape wrote there (checked as a
  claim, never trusted as a list of paths: :mod:`.output_manifest`). An
  existing non-empty destination is refused, or, with ``force``, replaced
  only if every entry in it is still what its manifest records. The check
  is repeated at commit time, so a file dropped into the destination
  during a run survives (and the run fails, saying so).
* **Recover.** The swap of an earlier output is two renames (old ->
  ``.NAME.old-PID``, new -> NAME). While it runs, the lock file holds a
  journal of the staging and old folders it made. The next run into the
  same destination (holding the lock, so no writer is alive) reads the
  dead holder's journal and touches only the folders it names: it puts a
  left-behind old folder back if NAME is missing, finishes discarding it
  otherwise, and removes the dead writer's staging folder if its marker
  agrees. Folders that merely look like ours are left alone.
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
import secrets
import socket
import stat
from pathlib import Path
from typing import Iterable, Iterator

from ..core.atomic import OutputError, current_umask, output_error, pid_alive
from ..core.errors import BodyShapeError, some_names
from .output_manifest import (MANIFEST, is_ours, plain_name, read_json_capped, read_manifest,
                              remove_checked, write_manifest)

log = logging.getLogger(__name__)

__all__ = ["MANIFEST", "PARTIAL_MARKER", "atomic_dir"]

#: Inside every staging folder while it is written: who writes it.
PARTIAL_MARKER = ".bodyshape-partial.json"
#: Read no more of a lock file's journal than this.
JOURNAL_LIMIT = 4096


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


def _foreign(folder: Path, known: frozenset = frozenset()) -> list[str] | None:
    """Entries of ``folder`` BodyShape did not write (None: it has no valid manifest).

    ``known`` names the files this kind of output always has, for folders
    written before manifests existed (recognised as regular files only).
    """
    claims = read_manifest(folder)
    names = sorted(os.listdir(folder))
    if claims is None:
        if not known or not set(names) & known:
            return None
        claims = {n: None for n in known if plain_name(n)}
    return [n for n in names if n != MANIFEST and not is_ours(folder, n, claims)]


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
    """Remove what BodyShape wrote in ``old`` (checked entry by entry); the rest goes into ``dest``."""
    claims = read_manifest(old)
    if claims is None:
        claims = {n: None for n in known if plain_name(n)}
    for name in os.listdir(old):
        if name != MANIFEST:
            remove_checked(old, name, claims)
    manifest = old / MANIFEST
    if os.path.lexists(manifest) and not manifest.is_symlink() and manifest.is_file():
        manifest.unlink()
    for name in os.listdir(old):
        # Dropped in during the instant of the swap, or not ours: kept, where it was put.
        if not os.path.lexists(dest / name):
            os.rename(old / name, dest / name)
    try:
        old.rmdir()
    except OSError:
        log.warning("kept %s: it holds files BodyShape did not write (%s)", old,
                    some_names(sorted(os.listdir(old)), 3))


def _recover(dest: Path, journal) -> None:
    """Undo what a killed run into ``dest`` left behind (called holding the lock).

    ``journal`` is what the dead holder of the lock wrote into it: its pid,
    host and the folders it made. Only those folders are touched, and only
    if their names carry that pid: a folder that merely looks like a
    BodyShape leftover (``.NAME.old-999999``, planted or another tool's) is
    left alone.
    """
    if not isinstance(journal, dict) or journal.get("host") != socket.gethostname():
        return           # nothing left behind, or another machine's (a shared disk)
    pid = journal.get("pid")
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0 or pid == os.getpid() \
            or pid_alive(pid):
        return
    old_name, partial_name = journal.get("old"), journal.get("partial")
    if old_name == f".{dest.name}.old-{pid}":
        old = dest.with_name(old_name)
        if old.is_dir() and not old.is_symlink():
            if not os.path.lexists(dest):
                # Killed between the two renames: the previous output goes back.
                os.rename(old, dest)
                log.warning("restored %s from %s (an earlier run was interrupted)", dest,
                            old.name)
            elif read_manifest(dest) is not None:
                _discard_old(old, dest)      # killed after the swap, before the clean-up
    if not (plain_name(partial_name) and re.fullmatch(
            rf"\.{re.escape(dest.name)}\.partial-{pid}-[A-Za-z0-9_]+", partial_name)):
        return
    partial = dest.with_name(partial_name)
    if not partial.is_dir() or partial.is_symlink():
        return
    mark = read_json_capped(partial / PARTIAL_MARKER, JOURNAL_LIMIT)
    finished = read_manifest(partial) is not None    # finished, not yet renamed
    if finished or (isinstance(mark, dict) and mark.get("pid") == pid
                    and mark.get("host") == journal["host"]):
        # A staging folder is mkdtemp's (mode 0700): only its writer put
        # anything in it, so the whole of it is the dead run's.
        shutil.rmtree(partial, ignore_errors=True)
        log.info("removed %s, left by an interrupted run", partial.name)
    else:
        with contextlib.suppress(OSError):
            partial.rmdir()    # killed before the marker was written: empty


try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None


class _Journal:
    """The lock file's content: who holds it and which folders it made.

    Parameters
    ----------
    fd : int
        The open, locked lock file.
    """

    def __init__(self, fd: int):
        self._fd = fd
        self._doc = {"pid": os.getpid(), "host": socket.gethostname()}
        self.write()

    def write(self, **folders: str) -> None:
        """Record ``folders`` (``partial=``, ``old=``: names beside the destination)."""
        self._doc.update(folders)
        data = json.dumps(self._doc).encode()
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, data + b"\n", 0)


def _read_journal(fd: int):
    """The JSON left in a lock file by its last holder (None if empty or not JSON)."""
    data = os.pread(fd, JOURNAL_LIMIT, 0)
    try:
        doc = json.loads(data.decode("utf-8"))
    except ValueError:
        return None
    return doc if isinstance(doc, dict) else None


def _holder(fd: int) -> str:
    """The pid of a lock file's live holder, for the refusal."""
    doc = _read_journal(fd)
    if doc is not None and isinstance(doc.get("pid"), int):
        return str(doc["pid"])
    first = os.pread(fd, 64, 0).decode("ascii", "replace").strip().split("\n")[0]
    return first if first.isdigit() else "?"


@contextlib.contextmanager
def _locked(dest: Path) -> Iterator[tuple[object, _Journal]]:
    """Hold ``.NAME.lock`` beside ``dest``; refuse if another process holds it.

    Yields the journal the previous holder left (a run killed before it
    could remove the lock file) and this run's own :class:`_Journal`.
    """
    lock = dest.with_name(f".{dest.name}.lock")
    # Never follow a link or open a device or FIFO planted under the lock's
    # name: the lock file is truncated and written.
    flags = os.O_RDWR | os.O_CREAT | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0)
    while True:
        try:
            fd = os.open(lock, flags, 0o666)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise OutputError(f"{lock} is a link; BodyShape's lock file must be a plain "
                                  "file: remove it or choose another -o") from None
            raise
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise OutputError(f"{lock} is not a plain file; BodyShape's lock file must be "
                              "one: remove it or choose another -o")
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
            holder = _holder(fd)
            os.close(fd)
            raise OutputError(f"{dest}: another BodyShape run (pid {holder}) is writing it; "
                              "wait for it to finish or choose another -o") from None
        # The previous holder unlinks the file when done; if that happened
        # between our open and flock, we hold a lock nobody else can see.
        try:
            same = os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        previous = _read_journal(fd)
        yield previous, _Journal(fd)
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(fd)


def _commit_dir(tmp: Path, dest: Path, force: bool, known: frozenset,
                journal: _Journal) -> None:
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
    journal.write(old=old.name)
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
        previous, journal = lock.__enter__()
    except OSError as exc:
        if isinstance(exc, BodyShapeError):
            raise
        raise output_error(path, exc) from None
    try:
        _recover(dest, previous)
        _check_destination(dest, force, known=known)
        # Named and journalled before it exists, so that a run killed at any
        # instant leaves nothing the journal does not name.
        tmp = dest.with_name(f".{dest.name}.partial-{os.getpid()}-{secrets.token_hex(4)}")
        journal.write(partial=tmp.name)
        os.mkdir(tmp, 0o700)
        try:
            (tmp / PARTIAL_MARKER).write_text(
                json.dumps({"pid": os.getpid(), "host": socket.gethostname()}) + "\n",
                encoding="utf-8")
            yield tmp
            write_manifest(tmp, [n for n in os.listdir(tmp) if n != PARTIAL_MARKER])
            (tmp / PARTIAL_MARKER).unlink()   # after the manifest: one of them marks it
            # mkdtemp makes 0700; the result is an ordinary folder.
            os.chmod(tmp, 0o777 & ~current_umask())
            _commit_dir(tmp, dest, force, known, journal)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    except OSError as exc:
        if isinstance(exc, BodyShapeError):
            raise
        raise output_error(path, exc) from None
    finally:
        lock.__exit__(None, None, None)
