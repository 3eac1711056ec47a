"""How good is a shape model? (being split into metrics, plots and report)."""

from model_builder.evaluate.metrics import *  # noqa: F401,F403
from model_builder.evaluate.metrics import _json_default, _plot_pc1  # noqa: F401
