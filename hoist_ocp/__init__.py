"""hoist_ocp: coupled longitudinal-torsional dynamics and profile planning of cable-guided hoists.

The package follows the pipeline, each layer importing only those below it:

* ``params``, ``profiles``, ``scenarios``, ``outputs``, ``parallel`` — the model's parameters, hoisting
  profiles, scenarios (model-field overrides), the output-file rule, running tasks in parallel;
* ``model`` — trial functions, Lagrange's equations, the hoist and the rigid-rail model, modal analysis;
* ``simulation`` — the three integration paths behind :func:`simulate`, the compiled paths, results;
* ``planning`` — the optimizer of the hoisting profile, nominal and robust, and its evaluation over scenarios;
* ``export`` — the C export;
* on top: ``cli``, ``sweeps``, ``plots``, ``reproduce`` and ``analysis`` (the analysis functions in one place).
"""

from .analysis import (ConvergenceWarning, check_convergence, natural_frequencies, quasi_static_u1,
                       rayleigh_damping, resonance_time)
from .export import export_c, export_fmu
from .model import MULTIPLIERS, PHYSICAL_PARAMETERS, build_model, model_for
from .params import HoistParams, ParameterError, describe, load_model
from .planning import (Evaluation, OcpError, OcpSolution, evaluate_profile, optimize_profile, optimize_robust,
                       profile_metrics)
from .profiles import Profile, ProfileError, profile_from_csv, scurve_profile, trapezoid_profile
from .scenarios import Scenario, ScenarioError, load_scenarios, parse_scenario
from .simulation import SimResult, SimulationError, simulate
from .sweeps import SweepResult, SweepSpec, sweep

__all__ = [
    "HoistParams", "ParameterError", "describe", "load_model",
    "Profile", "ProfileError", "profile_from_csv", "scurve_profile", "trapezoid_profile",
    "SimResult", "SimulationError", "simulate",
    "MULTIPLIERS", "PHYSICAL_PARAMETERS", "build_model", "model_for",
    "ConvergenceWarning", "check_convergence", "natural_frequencies", "quasi_static_u1", "rayleigh_damping",
    "resonance_time", "export_c", "export_fmu", "OcpError", "OcpSolution", "optimize_profile", "profile_metrics",
    "Evaluation", "evaluate_profile", "optimize_robust", "Scenario", "ScenarioError", "load_scenarios", "parse_scenario",
    "SweepResult", "SweepSpec", "sweep",
]
