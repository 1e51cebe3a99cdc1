"""The export layer: the dynamics as self-contained C99 sources (:mod:`.codegen`)."""

from .codegen import EXPORT_FILES, ExportError, export_c

__all__ = ["EXPORT_FILES", "ExportError", "export_c"]
