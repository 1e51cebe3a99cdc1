"""The export layer: the dynamics as self-contained C99 sources (:mod:`.codegen`) and as an FMI 2.0
Co-Simulation FMU around them (:mod:`.fmu`)."""

from .codegen import EXPORT_FILES, ExportError, export_c
from .fmu import FmuError, FmuExport, export_fmu

__all__ = ["EXPORT_FILES", "ExportError", "FmuError", "FmuExport", "export_c", "export_fmu"]
