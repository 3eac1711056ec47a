"""How both command-line tools run a command: one line of error and exit 2, quiet on a closed pipe."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import warnings

from .errors import BodyShapeError, one_line, printable

log = logging.getLogger(__name__)


class _PrintableStream:
    """A text stream that writes through :func:`printable` to another.

    Not an ``io.TextIOBase``: its defaults (``isatty`` false, no
    ``fileno``) would hide the real stream's; everything but writing is
    the wrapped stream's own.
    """

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> int:
        self._stream.write(printable(text))
        return len(text)

    def flush(self) -> None:
        self._stream.flush()

    def __getattr__(self, name):  # fileno, isatty, encoding, buffer ...
        return getattr(self._stream, name)


def _show_warning(prog: str):
    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, RuntimeWarning):
            # numpy's floating-point notices (overflow, invalid value): the
            # result's own checks report what matters; -v shows them.
            log.debug("%s:%s: %s: %s", filename, lineno, category.__name__, message)
        else:
            print(f"{prog}: warning: {one_line(message)}", file=sys.stderr)
    return show


def run_command(prog: str, func, args) -> int:
    """Run a command function the way both command-line tools do.

    A :class:`BodyShapeError` becomes one line on stderr and exit status 2;
    a closed pipe (``| head``) ends quietly; Ctrl+C exits 130.  Whatever the
    command prints goes through :func:`printable`, and warnings are one
    line each (numerical RuntimeWarnings go to the debug log).
    """
    out, err = sys.stdout, sys.stderr
    try:
        with warnings.catch_warnings(), \
                contextlib.redirect_stdout(_PrintableStream(out)), \
                contextlib.redirect_stderr(_PrintableStream(err)):
            warnings.showwarning = _show_warning(prog)
            return int(func(args) or 0)
    except BodyShapeError as exc:
        print(f"{prog}: error: {one_line(exc)}", file=err)
        return 2
    except BrokenPipeError:
        # The reader went away: not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), out.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=err)
        return 130
