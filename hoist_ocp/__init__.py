"""hoist_ocp: coupled longitudinal-torsional dynamics and profile planning of cable-guided hoists."""

from .analysis import (ConvergenceWarning, check_convergence, natural_frequencies, quasi_static_u1,
                       rayleigh_damping, resonance_time)
from .codegen import export_c
from .model import MULTIPLIERS, PHYSICAL_PARAMETERS, build_model, model_for
from .ocp import OcpError, optimize_profile, profile_metrics
from .params import HoistParams, ParameterError, describe, load_model
from .profiles import Profile, ProfileError, profile_from_csv, scurve_profile, trapezoid_profile
from .results import SimResult
from .simulate import SimulationError, simulate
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
