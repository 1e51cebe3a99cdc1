"""The model layer: trial functions (:mod:`.modes`), Lagrange's equations of the first kind
(:mod:`.lagrange`), the cable-guided hoist (:mod:`.hoist`), the rigid-rail model (:mod:`.rigid`) and
frozen-length modal analysis (:mod:`.modal`)."""

from .hoist import (DRIVE, MULTIPLIERS, PHYSICAL_PARAMETERS, CoordinateLayout, HoistModel, build_model,
                    discretisation_for, model_for, physical_vector)

__all__ = ["DRIVE", "MULTIPLIERS", "PHYSICAL_PARAMETERS", "CoordinateLayout", "HoistModel", "build_model",
           "discretisation_for", "model_for", "physical_vector"]
