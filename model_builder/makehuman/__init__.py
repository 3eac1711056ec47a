"""The CC0 MakeHuman body: the one-off importer and the blender the corpus uses."""

from model_builder.makehuman.importer import (
    MACRO_DEFAULTS, N_BODY_VERTICES, ImportReport, MakeHumanBody, default_asset_path,
    import_makehuman, macro_weight, token_weight,
)

__all__ = ["MACRO_DEFAULTS", "N_BODY_VERTICES", "ImportReport", "MakeHumanBody",
           "default_asset_path", "import_makehuman", "macro_weight", "token_weight"]
