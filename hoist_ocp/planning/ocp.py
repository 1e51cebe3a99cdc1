"""The planner's API in one place, as rockit keeps stage, method and solution apart: the problem
(:mod:`.problem`: options, errors, the shortest trip), its transcription by direct collocation
(:mod:`.transcription`), the planner that builds and solves it per scenario (:mod:`.planner`:
:func:`optimize_profile`), the solution (:mod:`.solution`) and the metrics and verification
(:mod:`.metrics`). See :mod:`.transcription` for the problem solved."""

from .metrics import (AFTER_ARRIVAL, METRICS, collocation_check, force_bound_check, grid_check, profile_metrics,
                      report_markdown, verify, warm_start_line)
from .problem import (DECLARATIONS, DERIVATIVES, MIN_INTERVALS, MU_STRATEGIES, SCHEMES, SOLVERS, STAGEWISE_SOLVERS, OcpError,
                      OcpOptions, internal_model_params, minimum_duration)
from .solution import (OcpSolution, predicted_metrics, profile_csv_writer, profile_table, read_solution, solution_writer,
                       write_profile_csv, write_solution)
from .planner import optimize_profile
from .transcription import (CollocationPoint, collocation, matrix_polynomial, interpolated_dynamics,
                            output_rows, quasi_static_coefficients, quasi_static_table, table_span)

__all__ = ["AFTER_ARRIVAL", "DECLARATIONS", "METRICS", "collocation_check", "force_bound_check", "grid_check", "profile_metrics", "report_markdown", "verify", "warm_start_line", "DERIVATIVES",
           "MIN_INTERVALS", "MU_STRATEGIES", "SCHEMES", "SOLVERS", "STAGEWISE_SOLVERS", "OcpError", "OcpOptions",
           "internal_model_params", "minimum_duration", "OcpSolution", "predicted_metrics", "profile_csv_writer",
           "profile_table", "write_profile_csv", "read_solution", "solution_writer", "write_solution", "CollocationPoint", "collocation", "matrix_polynomial",
           "interpolated_dynamics", "optimize_profile", "output_rows", "quasi_static_coefficients", "quasi_static_table", "table_span"]
