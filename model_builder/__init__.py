"""Offline builder: MakeHuman import, population statistics, corpus, model."""

from bodyshape_app import __version__

__all__ = ["__version__"]
