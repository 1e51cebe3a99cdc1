"""The analysis functions in one place: frozen-length modal analysis and quasi-static response
(:mod:`hoist_ocp.model.modal`), resonance times and the convergence check of simulated runs
(:mod:`hoist_ocp.simulation.diagnostics`)."""

from .model.modal import (FAMILIES, excitation_crossings, family_frequencies, modal_analysis, natural_frequencies,
                          quasi_static_state, quasi_static_u1, rayleigh_damping)
from .simulation.diagnostics import (CONVERGENCE_OUTPUTS, ROPE_QUANTITIES, ConvergenceWarning, SlackRopeWarning,
                                  check_convergence, resonance_time, rope_design)

__all__ = ["FAMILIES", "excitation_crossings", "family_frequencies", "modal_analysis", "natural_frequencies", "quasi_static_state", "quasi_static_u1", "rayleigh_damping",
           "CONVERGENCE_OUTPUTS", "ConvergenceWarning", "check_convergence", "resonance_time", "ROPE_QUANTITIES",
           "SlackRopeWarning", "rope_design"]
