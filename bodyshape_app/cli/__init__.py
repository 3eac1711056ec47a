"""The ``bodyshape`` command: argument parsing and the subcommands, thin over the library.

``bodyshape = "bodyshape_app.cli:main"`` and ``python -m bodyshape_app.cli``
both start :func:`main`.
"""

from .commands import main

__all__ = ["main"]
