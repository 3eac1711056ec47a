"""The one exception type users see: a clear message and a non-zero exit."""

import re

# Characters a terminal acts on instead of showing: C0 controls but tab,
# newline and carriage return (a progress bar's), DEL, the C1 controls, and
# the bidirectional overrides that reorder what is shown.
_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]")


class BodyShapeError(Exception):
    """Bad input or a failed operation, with a message meant for the user.

    The command-line entry points print the message (no traceback) and exit
    with status 2.
    """


#: :func:`some_names`'s ``hint`` for a model's attributes.
LISTED_BY_INFO = " (`bodyshape info` lists a model's attributes)"


def some_names(names, shown: int = 8, hint: str = "") -> str:
    """The first ``shown`` names and how many more (then ``hint``, where the
    whole list is): a message naming a model's 58 attributes, or dozens of
    files or columns, would run past a screen and past any log's kept tail."""
    names = list(names)
    if len(names) <= shown:
        return ", ".join(names)
    return ", ".join(names[:shown]) + f" and {len(names) - shown} more{hint}"


def short_repr(x, n: int = 40) -> str:
    """``repr(x)``, cut to about ``n`` characters, for a message about a value
    a caller or a file gave (it may be huge).

    Never raises for size: an integer beyond Python's 4300-digit ``repr``
    limit (or a list holding one), whose ``repr`` is a ``ValueError``, is
    named by its type.
    """
    try:
        s = repr(x)
    except ValueError:
        return f"a value of type {type(x).__name__}, too long to show"
    return s if len(s) <= n else s[:n] + "..."


def printable(text: str) -> str:
    """``text`` with terminal control characters written as escapes (``\\x1b``).

    A model name, a file name or a CSV cell can hold escape sequences that
    would recolour, clear or rewrite the terminal; shown escaped, they are
    harmless and still visible.
    """
    return _CONTROL.sub(lambda m: ascii(m.group())[1:-1], str(text))


def one_line(text: str) -> str:
    """A message as one printable line: line breaks and runs of blanks (as
    in numpy's multi-line errors) become single spaces."""
    return " ".join(printable(text).split())


def missing_extra(exc: ModuleNotFoundError, extra: str, what: str) -> BodyShapeError:
    """The one-line error for an optional dependency that is not installed.

    The runtime installs without the window's and the builder's stacks
    (``pip install bodyshape``); ``pip install 'bodyshape[window]'`` (or
    ``[render]``, ``[builder]``) adds them.  Used where the import is
    deferred, so the import stays visible to the import contracts::

        try:
            import pyvista as pv
        except ModuleNotFoundError as exc:
            raise missing_extra(exc, "render", "drawing a body") from None
    """
    missing = (exc.name or "a module").split(".")[0]
    return BodyShapeError(f"{what} needs {missing}, which is not installed: "
                          f"pip install 'bodyshape[{extra}]'")
