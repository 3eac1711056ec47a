"""The one exception type users see: a clear message and a non-zero exit."""


class BodyShapeError(Exception):
    """Bad input or a failed operation, with a message meant for the user.

    The command-line entry points print the message (no traceback) and exit
    with status 2.
    """
