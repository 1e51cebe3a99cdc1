"""The planning layer: the problem (:mod:`.problem`), its transcription by direct collocation
(:mod:`.transcription`, with the chain-rule derivatives of :mod:`.chain_rule`), the solution
(:mod:`.solution`) and the metrics and verification (:mod:`.metrics`); :mod:`.ocp` gathers the API."""

from .ocp import (METRICS, SOLVERS, OcpError, OcpOptions, OcpSolution, minimum_duration, optimize_profile,
                  profile_metrics, verify, write_profile_csv)

__all__ = ["METRICS", "SOLVERS", "OcpError", "OcpOptions", "OcpSolution", "minimum_duration", "optimize_profile",
           "profile_metrics", "verify", "write_profile_csv"]
