"""Safe reading of user files: one home for size caps, decoding and parsing.

Every reader of a file a user can hand us (CSV tables, JSON documents, the
model file's pieces) goes through these helpers, so that whatever the bytes
are, the caller gets its data or one :class:`BodyShapeError` line:

- :func:`read_bytes_capped` refuses folders, devices and pipes (``/dev/zero``
  would otherwise be read forever) and files over a cap, and never reads
  more than the cap plus one byte, even if the file grows meanwhile;
- :func:`read_text` decodes UTF-8 (a byte-order mark allowed) with an error
  that names the offset;
- :func:`read_csv_rows` parses a CSV with a strict header and row width and
  a per-field size cap;
- :func:`loads_json` / :func:`load_json` refuse documents nested deeper than
  any of ours before the parser's recursion can overflow.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import BodyShapeError, short_repr  # noqa: F401 (re-exported: readers.short_repr)

KiB = 1 << 10
MiB = 1 << 20

#: Default cap for a CSV table.  The largest we read, an ANSUR II table of
#: ~4,000 subjects x 108 columns, is under 2 MiB.
CSV_LIMIT = 64 * MiB

#: Default cap for one CSV field: a number, an id or a short note.
FIELD_LIMIT = 64 * KiB

#: Default cap for a JSON document (sessions, population statistics).
JSON_LIMIT = 64 * MiB

#: No document of ours nests deeper than about 5 levels; 64 leaves room for
#: other writers and stays far below Python's recursion limit.
JSON_DEPTH = 64

#: An id that is safe as a file name on every system: no path separators, no
#: leading dot (``..``, hidden files), at most 128 characters.
SAFE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")



def _size(n: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", MiB), ("KiB", KiB)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


def read_bytes_capped(path: str | Path, limit: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes.

    Parameters
    ----------
    path : path-like
    limit : int
        Largest size accepted, in bytes.
    what : str
        What the file is, for the messages (``"batch CSV"``).

    Raises
    ------
    BodyShapeError
        The path is missing, a folder, not a regular file (a device such as
        ``/dev/zero``, a pipe, a socket), unreadable, or larger than ``limit``.
    """
    with open_regular(path, limit, what) as fh:
        try:
            data = _read_at_most(fh, limit + 1)
        except MemoryError:
            raise out_of_memory(path, what, os.fstat(fh.fileno()).st_size) from None
        except OSError as exc:
            raise BodyShapeError(f"{path}: cannot read the {what} "
                                 f"({exc.strerror or exc})") from None
    if len(data) > limit:
        raise BodyShapeError(f"{path}: the {what} is larger than {_size(limit)}")
    return data


def out_of_memory(where, what: str, size: int) -> BodyShapeError:
    """The error for a reader that ran out of memory on a ``size``-byte input.

    A MemoryError is no traceback's business: the window's Open and the
    command lines catch only BodyShapeError.
    """
    return BodyShapeError(f"{where}: not enough memory to read the {what} ({_size(size)})")


def _read_at_most(fh, n: int) -> bytes:
    # read(n) would allocate n bytes up front; read what the file has (its
    # stat size first, then in chunks: /proc files report 0) up to n.
    size = os.fstat(fh.fileno()).st_size
    chunks = [fh.read(min(size + 1, n))]
    total = len(chunks[0])
    while chunks[-1] and total < n:
        chunks.append(fh.read(min(n - total, MiB)))
        total += len(chunks[-1])
    return b"".join(chunks)


def open_regular(path: str | Path, limit: int, what: str = "file") -> io.BufferedReader:
    """Open a regular file of at most ``limit`` bytes for binary reading.

    The caller still bounds what it reads (the file may grow after the
    check); :func:`read_bytes_capped` does.

    Raises
    ------
    BodyShapeError
        As :func:`read_bytes_capped`.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise BodyShapeError(f"{path}: {what} not found (no such file)") from None
    except (OSError, ValueError) as exc:
        raise BodyShapeError(f"{path}: cannot read the {what} "
                             f"({getattr(exc, 'strerror', None) or exc})") from None
    _check_regular(path, st, limit, what)
    try:
        # O_NONBLOCK: if the path was swapped for a pipe after the stat, the
        # open does not hang waiting for a writer (fstat below refuses it).
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise BodyShapeError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    try:
        _check_regular(path, os.fstat(fd), limit, what)
    except BaseException:
        os.close(fd)
        raise
    return os.fdopen(fd, "rb")


def _check_regular(path: Path, st: os.stat_result, limit: int, what: str) -> None:
    if stat.S_ISDIR(st.st_mode):
        raise BodyShapeError(f"{path}: is a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise BodyShapeError(f"{path}: not a regular file (a device or a pipe?), not a {what}")
    if st.st_size > limit:
        raise BodyShapeError(f"{path}: the {what} is {_size(st.st_size)}, larger than the "
                             f"{_size(limit)} accepted")


def decode_text(data: bytes, where: str, what: str = "file") -> str:
    """UTF-8 text of ``data`` (a leading byte-order mark dropped)."""
    try:
        return data.decode("utf-8-sig")
    except MemoryError:
        raise out_of_memory(where, what, len(data)) from None
    except UnicodeDecodeError as exc:
        raise BodyShapeError(f"{where}: the {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} "
                             f"at offset {exc.start})") from None


def read_text(path: str | Path, limit: int, what: str = "file") -> str:
    """UTF-8 text of a regular file of at most ``limit`` bytes.

    Raises
    ------
    BodyShapeError
        As :func:`read_bytes_capped`, or the bytes are not UTF-8.
    """
    return decode_text(read_bytes_capped(path, limit, what), str(path), what)


# --------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------

@dataclass
class CsvTable:
    """A parsed CSV table.

    Attributes
    ----------
    header : list of str
        Column names, stripped.
    rows : list of (int, list of str)
        Each data row's line number (1-based, as an editor shows it) and its
        cells, stripped; exactly one cell per column.
    path : Path
    """

    header: list
    rows: list
    path: Path

    def column(self, name: str) -> int:
        return self.header.index(name)


@contextlib.contextmanager
def _field_limit(limit: int) -> Iterator[None]:
    # The csv module's limit is process-wide; set ours only while parsing.
    old = csv.field_size_limit(limit)
    try:
        yield
    finally:
        csv.field_size_limit(old)


def parse_csv(text: str, path: str | Path, what: str = "CSV file", *,
              field_limit: int = FIELD_LIMIT, header: bool = True,
              comments: bool = False) -> CsvTable:
    """Parse CSV text strictly.

    Parameters
    ----------
    text : str
    path : path-like
        For the messages.
    what : str
        What the file is, for the messages.
    field_limit : int
        Longest field accepted, in characters.
    header : bool
        The first non-blank row names the columns: names must be non-empty
        and distinct, and every row must have exactly that many cells.
        Without, rows keep their own widths.
    comments : bool
        Skip rows whose first cell starts with ``#``.

    Raises
    ------
    BodyShapeError
        Malformed quoting, a NUL byte, a field over the cap, a bad header or
        a row of the wrong width (line named).
    """
    names: list[str] = []
    rows = []
    for line, cells in iter_csv(text, path, what, field_limit=field_limit, header=header,
                                comments=comments):
        if line == 0:
            names = cells
        else:
            rows.append((line, cells))
    return CsvTable(names, rows, Path(path))


def iter_csv(text: str, path: str | Path, what: str = "CSV file", *,
             field_limit: int = FIELD_LIMIT, header: bool = True,
             comments: bool = False) -> Iterator[tuple[int, list[str]]]:
    """:func:`parse_csv` one row at a time: ``(0, header)`` first, then ``(line, cells)``.

    Checks and raises as :func:`parse_csv` does, each row as it is reached,
    so a caller that streams (a batch of bodies) holds one row at a time.
    """
    path = Path(path)
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    names: list[str] | None = None
    line = 1
    try:
        while True:
            # The csv module's limit is process-wide: ours only while parsing,
            # not while the caller works on a row between two of them.
            with _field_limit(field_limit):
                cells = next(reader, None)
            if cells is None:
                break
            cells = [c.strip() for c in cells]
            start, line = line, reader.line_num + 1
            if not any(cells) or (comments and cells[0].startswith("#")):
                continue
            if header and names is None:
                names = cells
                if any(not c for c in names):
                    raise BodyShapeError(f"{path}: line {start}: the header has an empty "
                                         "column name")
                dup = sorted({c for c in names if names.count(c) > 1})
                if dup:
                    raise BodyShapeError(f"{path}: line {start}: column(s) "
                                         f"{', '.join(dup)} appear twice in the header")
                yield 0, names
                continue
            if names is not None and len(cells) != len(names):
                raise BodyShapeError(f"{path}: line {start}: {len(cells)} cells; the header "
                                     f"has {len(names)} columns")
            yield start, cells
    except csv.Error as exc:
        raise BodyShapeError(f"{path}: line {line}: malformed {what} ({exc})") from None
    except MemoryError:
        raise out_of_memory(path, what, len(text)) from None
    if header and names is None:
        raise BodyShapeError(f"{path}: empty {what} (no header row)")


def read_csv_rows(path: str | Path, what: str = "CSV file", *, limit: int = CSV_LIMIT,
                  field_limit: int = FIELD_LIMIT, header: bool = True,
                  comments: bool = False) -> CsvTable:
    """Read and parse a UTF-8 CSV file (see :func:`parse_csv`) of at most ``limit`` bytes."""
    return parse_csv(read_text(path, limit, what), path, what, field_limit=field_limit,
                     header=header, comments=comments)


def parse_number(cell: str, where: str, *, positive: bool = False) -> float:
    """A finite float from a CSV cell (``positive``: also > 0).

    Raises
    ------
    BodyShapeError
        ``where: not a number: '...'``, non-finite, or not positive.
    """
    try:
        x = float(cell)
    except (TypeError, ValueError):
        raise BodyShapeError(f"{where}: not a number: {_short(cell)!r}") from None
    if not math.isfinite(x):
        raise BodyShapeError(f"{where}: value must be finite, got {_short(cell)!r}")
    if positive and x <= 0:
        raise BodyShapeError(f"{where}: must be positive, got {_short(cell)!r}")
    return x


def _short(s, n: int = 40):
    s = str(s)
    return s if len(s) <= n else s[:n] + "..."


def is_number(x) -> bool:
    """A JSON number (int or float, not bool) that is finite (an integer too
    large for a float, such as JSON's 1e400 written out, is not)."""
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


# --------------------------------------------------------------------------
# JSON
# --------------------------------------------------------------------------

def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


#: Bytes scanned at a time by :func:`json_depth` (its working memory is a
#: few times this, whatever the document's size).
_DEPTH_CHUNK = 1 << 20


def _byte_chunks(data: bytes | str) -> Iterator[np.ndarray]:
    """``data`` as successive (n,) uint8 arrays of at most :data:`_DEPTH_CHUNK` bytes.

    A str is encoded one slice at a time (never the whole text at once); a
    multi-byte character never looks like ASCII punctuation, so the slices'
    boundaries do not matter.
    """
    for start in range(0, len(data), _DEPTH_CHUNK):
        piece = data[start:start + _DEPTH_CHUNK]
        if isinstance(piece, str):
            piece = piece.encode("utf-8", "surrogatepass")
        yield np.frombuffer(piece, np.uint8)


def json_depth(data: bytes | str) -> int:
    """Deepest nesting of ``[`` and ``{`` in a JSON text, strings skipped.

    One linear pass in fixed-size chunks, vectorised: a quote preceded by an
    odd run of backslashes is escaped, the others open and close strings,
    and brackets outside strings step the depth.  Working memory is a few
    times :data:`_DEPTH_CHUNK`, whatever the text (a regex over strings
    costs ~125 bytes per character of a long one).
    """
    depth = deepest = 0
    inside = False      # within a string at the end of the previous chunk
    run = 0             # backslashes ending the previous chunk
    for a in _byte_chunks(data):
        n = len(a)
        # last[i]: the last index <= i that is not a backslash (-1 if none).
        last = np.maximum.accumulate(np.where(a == ord("\\"), -1, np.arange(n)))
        q = np.flatnonzero(a == ord('"'))
        before = last[q - 1]
        backslashes = (np.where(q > 0, q - 1 - before, 0)
                       + np.where((q == 0) | (before < 0), run, 0))
        real = q[(backslashes & 1) == 0]
        run = int(n - 1 - last[-1]) + (run if last[-1] < 0 else 0)
        toggles = np.zeros(n, np.int8)
        toggles[real] = 1
        in_string = (np.cumsum(toggles, dtype=np.int64) & 1).astype(bool) ^ inside
        inside ^= bool(len(real) & 1)
        step = np.zeros(n, np.int8)
        step[(a == ord("[")) | (a == ord("{"))] = 1
        step[(a == ord("]")) | (a == ord("}"))] = -1
        step[in_string] = 0
        level = np.cumsum(step, dtype=np.int64)
        deepest = max(deepest, depth + int(level.max()))
        depth += int(level[-1])
    return deepest


def loads_json(text: str | bytes, where: str, what: str = "JSON document", *,
               max_depth: int = JSON_DEPTH):
    """Parse JSON text that is at most ``max_depth`` deep; NaN and Infinity refused.

    Raises
    ------
    BodyShapeError
        Too deep, or not valid JSON (the parser's message kept).
    """
    try:
        if json_depth(text) > max_depth:
            raise BodyShapeError(f"{where}: the {what} is nested deeper than {max_depth} levels")
        return json.loads(text, parse_constant=_refuse_constant)
    except MemoryError:
        raise out_of_memory(where, what, len(text)) from None
    except (ValueError, RecursionError, TypeError) as exc:
        # ValueError covers JSONDecodeError, bad UTF-8 in bytes and integers
        # longer than Python's digit limit.
        raise BodyShapeError(f"{where}: the {what} is not valid JSON ({_short(exc, 120)})") from None


def load_json(path: str | Path, limit: int = JSON_LIMIT, what: str = "JSON document", *,
              max_depth: int = JSON_DEPTH):
    """Read and parse a UTF-8 JSON file of at most ``limit`` bytes (see :func:`loads_json`)."""
    return loads_json(read_text(path, limit, what), str(path), what, max_depth=max_depth)


