"""BodyShape: synthesize 3D human bodies from anthropometric measurements.

The package's core (everything outside :mod:`bodyshape_app.qt`) is Qt-free.
"""

__version__ = "0.1.0"
