"""The CC0 MakeHuman body: the one-off importer, and the blender the corpus uses.

``importer`` turns the ``anny`` wheel's MakeHuman data (read by ``source``)
into ``assets/makehuman/hm08_body.npz`` once; ``landmarks`` picks the
landmarks on it; ``blend`` is the body the corpus blends at run time; both
sides name and weight targets by the rules in ``tokens``.
"""

from model_builder.makehuman.blend import MakeHumanBody, default_asset_path
from model_builder.makehuman.importer import QUANTUM, ImportReport, import_makehuman
from model_builder.makehuman.source import MH_UNIT, N_BODY_VERTICES, parse_base_obj, parse_target
from model_builder.makehuman.tokens import (
    MACRO_DEFAULTS, MACRO_VARIABLES, RACES, macro_weight, token_weight,
)

__all__ = [
    "MACRO_DEFAULTS", "MACRO_VARIABLES", "MH_UNIT", "N_BODY_VERTICES", "QUANTUM", "RACES",
    "ImportReport", "MakeHumanBody", "default_asset_path", "import_makehuman",
    "macro_weight", "parse_base_obj", "parse_target", "token_weight",
]
