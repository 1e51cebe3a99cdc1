"""The simulation layer: :func:`simulate` (:mod:`.core`) dispatching to one module per method —
:mod:`.idas` (the DAE), :mod:`.nullspace` (the reduced ODE, CVODES), :mod:`.radau` (the fixed-step
path) — their shared helpers in :mod:`.common`, the C step and the compiled paths (:mod:`.cstep`,
:mod:`.compiled`), results (:mod:`.results`) and the analysis of runs (:mod:`.analysis`)."""

from .common import MAX_STEPS, RTOL, AccuracyWarning, SimulationError, TimeGrid
from .core import METHODS, simulate
from .results import SimResult

__all__ = ["MAX_STEPS", "RTOL", "AccuracyWarning", "SimulationError", "TimeGrid", "METHODS", "simulate", "SimResult"]
