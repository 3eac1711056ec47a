"""``python -m bodyshape_app.cli``: the ``bodyshape`` command."""

import sys

from .commands import main

if __name__ == "__main__":
    sys.exit(main())
