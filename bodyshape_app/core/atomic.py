"""Write files so that a failure never leaves a half-written one: staged, then renamed.

Single files (:func:`atomic_path`, :func:`write_text`) are written to a
temporary sibling and renamed onto the destination. Several files that
belong together (a scan, its markers and its truth; a fit and its report)
are staged together and renamed in one go at the end (:func:`staged_files`).
Output folders follow their own rules (:mod:`bodyshape_app.io.output_folder`).
Any ``OSError`` (an unwritable, read-only or full target) becomes one
:class:`OutputError` line naming the destination.

Only a regular file (or nothing) is ever replaced: a device node, a FIFO,
a socket or a link at the destination is refused, so ``-o /dev/null`` or a
planted link can never make a run replace something that is not a file.
A temporary file carries its writer's pid in its name
(``.NAME.bodyshape-PID-XXXXXXXX.ext``); the next write to the same
destination removes those of writers that are no longer alive (a run
killed mid-write), and only those.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import BodyShapeError


class OutputError(BodyShapeError, OSError):
    """An output could not be written (one line for the user).

    Also an ``OSError`` (with the cause's ``errno`` and ``strerror``), so
    code that handles failed writes still does.

    Parameters
    ----------
    message : str
        The whole line, e.g. ``"cannot write /proc/b: No such file or directory"``.
    errno, reason : optional
        The ``OSError`` behind it, if any.
    """

    def __init__(self, message: str, errno: int | None = None, reason: str | None = None):
        super().__init__(errno, reason or message)
        self.message = message

    def __str__(self) -> str:
        return self.message


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def output_error(path, exc: OSError) -> OutputError:
    """The one-line :class:`OutputError` for an ``OSError`` writing ``path``."""
    return OutputError(f"cannot write {path}: {_reason(exc)}", exc.errno, _reason(exc))


def current_umask() -> int:
    """The process's umask (reading it means setting it: set it straight back)."""
    umask = os.umask(0)
    os.umask(umask)
    return umask


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this machine (someone else's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True   # someone else's live process
    except (OverflowError, ValueError):
        return False
    return True


# ---------------------------------------------------------------------------
# Single files

#: The middle of every temporary file's name; what marks it as ours.
TEMP_TAG = "bodyshape"


def _sweep_stale(path: Path) -> None:
    """Remove temporaries of ``path`` left by writers that died (see the module docstring)."""
    pattern = re.compile(rf"\.{re.escape(path.name)}\.{TEMP_TAG}-(\d{{1,10}})-"
                         r"[a-z0-9_]{8}[.A-Za-z0-9_-]{0,16}")
    with contextlib.suppress(OSError):
        for entry in os.scandir(path.parent):
            match = pattern.fullmatch(entry.name)
            if not match or int(match.group(1)) == os.getpid() or pid_alive(int(match.group(1))):
                continue
            st = entry.stat(follow_symlinks=False)
            if stat.S_ISREG(st.st_mode) and st.st_uid == os.getuid():
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def _stage_file(path: Path, suffix: str | None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    _sweep_stale(path)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.{TEMP_TAG}-{os.getpid()}-",
        suffix=path.suffix if suffix is None else suffix, dir=path.parent)
    os.close(fd)
    # mkstemp creates 0600; give the result the permissions a plain open() would.
    os.chmod(tmp, 0o666 & ~current_umask())
    return Path(tmp)


def check_replaceable(path: str | os.PathLike, folder_ok: bool = False) -> None:
    """Refuse a destination that exists and is not a regular file (or, if ``folder_ok``, a folder).

    Raises
    ------
    OutputError
        For a device node, FIFO, socket or link at ``path``.
    """
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as exc:
        raise output_error(path, exc) from None
    if stat.S_ISREG(st.st_mode) or (folder_ok and stat.S_ISDIR(st.st_mode)):
        return
    kind = ("a link" if stat.S_ISLNK(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
            else "a socket" if stat.S_ISSOCK(st.st_mode)
            else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
            else "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file")
    raise OutputError(f"{path} is {kind}; only a regular file is ever replaced: name a file "
                      "to write")


def _check_file_target(path: Path) -> None:
    if not path.name or path.name in (".", ".."):
        raise OutputError(f"{path}: name a file to write, not a folder")
    if path.is_dir() and not path.is_symlink():
        raise OutputError(f"{path} is a folder; name a file to write")
    check_replaceable(path)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched,
    so an existing file is never lost or half-overwritten.

    Parameters
    ----------
    path : path-like
        Final destination.
    suffix : str, optional
        Suffix of the temporary file (some writers pick the format from it);
        defaults to the destination's own suffix.

    Raises
    ------
    OutputError
        If the temporary file cannot be made, written or renamed (any
        ``OSError`` inside the block, too).
    """
    path = Path(path)
    _check_file_target(path)
    try:
        tmp_path = _stage_file(path, suffix)
    except OSError as exc:
        raise output_error(path, exc) from None
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException as exc:
        tmp_path.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, BodyShapeError):
            raise output_error(path, exc) from None
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """Atomically write ``text`` (UTF-8) to ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


class StagedFiles:
    """Temporary siblings of several destinations, renamed into place together.

    Made by :func:`staged_files`; :meth:`add` creates each temporary file at
    once, so an unwritable destination fails before any work is done.
    """

    def __init__(self) -> None:
        self._items: list[tuple[Path, Path]] = []   # (temporary, destination)

    def add(self, path: str | os.PathLike, suffix: str | None = None) -> Path:
        """Stage ``path``; returns the temporary file to write instead."""
        path = Path(path)
        _check_file_target(path)
        if any(dest.absolute() == path.absolute() for _, dest in self._items):
            raise OutputError(f"{path} is given for two outputs")
        try:
            tmp = _stage_file(path, suffix)
        except OSError as exc:
            raise output_error(path, exc) from None
        self._items.append((tmp, path))
        return tmp

    def drop(self, tmp: Path) -> None:
        """Do not commit ``tmp`` (its destination stays as it was)."""
        for i, (t, _) in enumerate(self._items):
            if t == tmp:
                t.unlink(missing_ok=True)
                del self._items[i]
                return

    def _commit(self) -> None:
        for tmp, dest in self._items:
            try:
                os.replace(tmp, dest)
            except OSError as exc:
                raise output_error(dest, exc) from None
        self._items.clear()

    def _discard(self) -> None:
        for tmp, _ in self._items:
            tmp.unlink(missing_ok=True)
        self._items.clear()


@contextlib.contextmanager
def staged_files() -> Iterator[StagedFiles]:
    """Write several files that belong together: all of them or none.

    Yields a :class:`StagedFiles`; on success every staged file is renamed
    onto its destination (renames in one folder cannot run out of space,
    so after the last write nothing can fail half-way but the filesystem
    itself); on an exception all are removed and no destination changes.
    """
    staged = StagedFiles()
    try:
        yield staged
        staged._commit()
    except BaseException as exc:
        staged._discard()
        if isinstance(exc, OSError) and not isinstance(exc, BodyShapeError):
            raise OutputError(f"cannot write the outputs: {_reason(exc)}", exc.errno,
                              _reason(exc)) from None
        raise


def check_writable(path: str | os.PathLike) -> None:
    """Fail now, not after minutes of work, if ``path`` could not be written.

    Makes and removes a temporary file in the nearest existing folder on the
    way to ``path``; creates nothing that stays.

    Raises
    ------
    OutputError
    """
    check_replaceable(path, folder_ok=True)
    path = Path(os.path.abspath(os.fspath(path)))
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        if not folder.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, "not a folder")
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.probe-", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise output_error(path, exc) from None
