"""The planning layer: the problem (:mod:`.problem`), its transcription by direct collocation
(:mod:`.transcription`, with the chain-rule derivatives of :mod:`.chain_rule`), the solution
(:mod:`.solution`) and the metrics and verification (:mod:`.metrics`); :mod:`.ocp` gathers the API.
Robustness: a profile evaluated over scenarios (:mod:`.evaluation`) and planned for several at once
(:mod:`.robust`)."""

from .evaluation import Evaluation, check_evaluation, evaluate_profile, read_evaluation, reference_profiles
from .ocp import (AFTER_ARRIVAL, METRICS, SOLVERS, OcpError, OcpOptions, OcpSolution, minimum_duration, optimize_profile,
                  profile_metrics, read_solution, solution_writer, verify, write_profile_csv, write_solution)
from .problem import LINE_SEARCHES, MU_STRATEGIES, ROBUST_MODES
from .robust import STARTS as ROBUST_STARTS, optimize_robust

__all__ = ["AFTER_ARRIVAL", "METRICS", "SOLVERS", "OcpError", "OcpOptions", "OcpSolution", "minimum_duration", "optimize_profile",
           "profile_metrics", "verify", "write_profile_csv", "read_solution", "solution_writer", "write_solution", "Evaluation", "check_evaluation", "evaluate_profile", "reference_profiles", "read_evaluation",
           "LINE_SEARCHES", "MU_STRATEGIES", "ROBUST_MODES", "ROBUST_STARTS",
           "optimize_robust"]
