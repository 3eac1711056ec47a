"""Where the shipped data lives.

``assets/`` sits at the top of the repository (the design card's layout);
``pyproject.toml`` installs it as the package data ``bodyshape_app.assets``.
``BODYSHAPE_ASSETS`` overrides both (for a user's own asset folder).
"""

from __future__ import annotations

import os
from pathlib import Path


def assets_dir() -> Path:
    """The folder holding the template, landmarks, population and models."""
    env = os.environ.get("BODYSHAPE_ASSETS")
    if env:
        return Path(env)
    package = Path(__file__).resolve().parent.parent  # bodyshape_app/
    checkout = package.parent / "assets"
    if checkout.is_dir():
        return checkout
    return package / "assets"


def asset_path(*parts: str) -> Path:
    """Path of a file under :func:`assets_dir`."""
    return assets_dir().joinpath(*parts)
