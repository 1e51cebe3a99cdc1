"""hoist_ocp: coupled longitudinal-torsional dynamics and profile planning of cable-guided hoists.

The package follows the pipeline, each layer importing only those below it:

* ``params``, ``profiles``, ``outputs`` — the model's parameters, hoisting profiles, the output-file rule;
* ``model`` — trial functions, Lagrange's equations, the hoist and the rigid-rail model, modal analysis;
* ``simulation`` — the three integration paths behind :func:`simulate`, the compiled paths, results;
* ``planning`` — the optimizer of the hoisting profile;
* ``export`` — the C export;
* on top: ``cli``, ``sweeps``, ``plots``, ``reproduce`` and ``analysis`` (the analysis functions in one place).
"""

from .analysis import (ConvergenceWarning, check_convergence, natural_frequencies, quasi_static_u1,
                       rayleigh_damping, resonance_time)
from .export import export_c
from .model import MULTIPLIERS, PHYSICAL_PARAMETERS, build_model, model_for
from .params import HoistParams, ParameterError, describe, load_model
from .planning import OcpError, optimize_profile, profile_metrics
from .profiles import Profile, ProfileError, profile_from_csv, scurve_profile, trapezoid_profile
from .simulation import SimResult, SimulationError, simulate
from .sweeps import SweepSpec, sweep

__all__ = [
    "HoistParams", "ParameterError", "describe", "load_model",
    "Profile", "ProfileError", "profile_from_csv", "scurve_profile", "trapezoid_profile",
    "SimResult", "SimulationError", "simulate",
    "MULTIPLIERS", "PHYSICAL_PARAMETERS", "build_model", "model_for",
    "ConvergenceWarning", "check_convergence", "natural_frequencies", "quasi_static_u1", "rayleigh_damping",
    "resonance_time", "export_c", "OcpError", "optimize_profile", "profile_metrics",
    "SweepSpec", "sweep",
]
