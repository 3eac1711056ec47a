"""Template -> scan fitting (Allen, Curless & Popovic 2003) and the scanner simulation."""

from model_builder.fitting.register import *  # noqa: F401,F403  (split into stages next)
from model_builder.fitting.register import fit_files, fit_scan  # noqa: F401
