"""The one exception type users see: a clear message and a non-zero exit."""


class BodyShapeError(Exception):
    """Bad input or a failed operation, with a message meant for the user.

    The command-line entry points print the message (no traceback) and exit
    with status 2.
    """


def run_command(prog: str, func, args) -> int:
    """Run a command function the way both command-line tools do.

    A :class:`BodyShapeError` becomes one line on stderr and exit status 2;
    a closed pipe (``| head``) ends quietly; Ctrl+C exits 130.
    """
    import os
    import sys

    try:
        return int(func(args) or 0)
    except BodyShapeError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away: not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
