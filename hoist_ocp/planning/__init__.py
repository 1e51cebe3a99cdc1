"""The planning layer: the optimizer of the hoisting profile by direct collocation (:mod:`.ocp`) and
the chain-rule derivatives of its NLP (:mod:`.chain_rule`)."""

from .ocp import (METRICS, SOLVERS, OcpError, OcpOptions, OcpSolution, minimum_duration, optimize_profile,
                  profile_metrics, verify, write_profile_csv)

__all__ = ["METRICS", "SOLVERS", "OcpError", "OcpOptions", "OcpSolution", "minimum_duration", "optimize_profile",
           "profile_metrics", "verify", "write_profile_csv"]
