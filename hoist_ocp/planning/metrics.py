"""The metrics of a profile (one function for every profile: trapezoid, S-curve, optimized), the
verification by re-simulation on the converged model, the collocation check of the internal model,
and the report."""

from __future__ import annotations


import numpy as np

from ..model.modal import quasi_static_quadratic, quasi_static_value
from ..params import HoistParams, check_type
from ..simulation.results import SimResult
from ..simulation.core import simulate
from ..simulation.diagnostics import ROPE_QUANTITIES, rope_design
from .problem import internal_model_params
from .solution import OcpSolution


#: The time simulated after arrival when a profile is verified (s): the window of the residual metrics.
AFTER_ARRIVAL = 7.0
#: The rope's design quantities among the metrics (:func:`hoist_ocp.analysis.rope_design`).
ROPE_METRICS = ("peak_sheave_force", "min_sheave_force", "dynamic_load_factor", "min_rope_force", "peak_rope_torque",
                "peak_rope_force", "dynamic_load_range", "slack_time", "max_slack_length", "snap_force")
METRICS = {
    "peak_theta1": ("rad", "max |theta1| (bucket torsion)"),
    "peak_theta_end": ("rad", "max |theta(l, t)| (cable torsion at the bucket)"),
    "peak_u1_dyn": ("m", "max |u1 - u1_qs(l, a)| (dynamic bucket bounce)"),
    "residual_u1": ("m", "max |u1 - u1_qs| over [T, T + after]"),
    "residual_theta1": ("rad", "max |theta1| over [T, T + after]"),
    **{name: ROPE_QUANTITIES[name] for name in ("peak_guide_force",) + ROPE_METRICS},
    "transit_time": ("s", "trip time T"),
}


def profile_metrics(p: HoistParams, result, arrival: float) -> dict:
    """The metrics of :data:`METRICS` for a simulation ``result`` of a trip arriving at ``arrival``.

    One function for every profile, so comparisons are fair: the quasi-static bounce u1_qs(l, a)
    is the model's own (:func:`hoist_ocp.quasi_static_u1`) along the simulated l(t), a(t).
    """
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    check_type(result, SimResult, "result", "a SimResult (hoist_ocp.simulate)")
    check_type(arrival, (int, float, np.floating), "arrival", "the arrival time in s (a number)")
    u1_qs = _quasi_static_along(p, result.l, result.a)
    dyn = np.abs(result.u1 - u1_qs)
    after = result.t >= arrival - 1e-9
    rope = rope_design(result, warn=False)
    return {"peak_theta1": float(np.abs(result.theta1).max()),
            "peak_theta_end": float(np.abs(result.theta_end).max()),
            "peak_u1_dyn": float(dyn.max()),
            "residual_u1": float(dyn[after].max()),
            "residual_theta1": float(np.abs(result.theta1[after]).max()),
            **{name: rope[name] for name in ("peak_guide_force",) + ROPE_METRICS},
            "transit_time": float(arrival)}


def _quasi_static_along(p, l, a):
    """u1_qs at many (l, a): its coefficients in a (:func:`~hoist_ocp.model.modal.quasi_static_quadratic`)
    exact on a table in l, interpolated linearly."""
    lo, hi = float(np.min(l)), float(np.max(l))
    grid = np.linspace(lo, hi, 121) if hi > lo else np.array([lo])
    table = quasi_static_quadratic(p, grid, p.a_max)  # (len(grid), 3)
    at = np.stack([np.interp(l, grid, table[:, k]) for k in range(3)])  # (3, len(l))
    return quasi_static_value(at, np.asarray(a, dtype=float))


def verify(p: HoistParams, profiles: dict, after: float = AFTER_ARRIVAL, method: str = "fixed", progress=None,
           compiled=None) -> dict:
    """Re-simulate each profile with the model ``p`` (converged by default) and compute its metrics:
    the one verification of a plan (a scenario's evaluation, :mod:`.evaluation`, is this on the
    scenario's model).

    ``profiles`` maps a label to a :class:`Profile`; each runs to its arrival + ``after`` seconds,
    the excitation continuing.  ``fixed`` is the default path: it agrees with IDAS to < 1e-4 of
    the u1 and theta1 peaks on the paper case (README, speed table) at a fraction of the time.
    ``progress`` and ``compiled`` as for :func:`hoist_ocp.simulate`. Returns {label: {"metrics":
    :func:`profile_metrics`, "result": the SimResult}}.
    """
    out = {}
    for name, prof in profiles.items():
        T = float(prof.arrival)
        res = simulate(p, prof, t_end=T + after, method=method, progress=progress, compiled=compiled)
        out[name] = {"metrics": profile_metrics(p, res, T), "result": res}
    return out



def collocation_check(solution: OcpSolution, dt: float = 0.0025) -> dict:
    """The optimizer's own internal model re-simulated along the optimum (``fixed``, step ``dt``).

    The NLP's prediction differs from this only by the collocation error of the grid, so the two
    side by side say whether ``intervals`` and ``degree`` resolve the dynamics (a grid too coarse
    for the internal model's guide and torsion modes under-predicts the torsion).  Returns the
    metrics of :data:`METRICS` over [0, T].
    """
    p_int = internal_model_params(solution.params, solution.options)
    T = float(solution.profile.arrival)
    res = simulate(p_int, solution.profile, t_end=T, method="fixed", dt=dt)
    return profile_metrics(p_int, res, T)


def report_markdown(verified: dict, predicted: dict, stats: dict, internal: dict | None = None) -> str:
    """The metrics table: trapezoid, S-curve, optimized (predicted and verified), % of the trapezoid."""
    trap = verified["trapezoid"]["metrics"]
    extra = " optimized, internal model re-simulated |" if internal is not None else ""
    lines = ["| metric | unit | trapezoid | S-curve | optimized, predicted |" + extra
             + " optimized, verified | verified / trapezoid |",
             "|---|---|---|---|---|" + ("---|" if internal is not None else "") + "---|---|"]
    for name, (unit, _) in METRICS.items():
        s, o = verified["scurve"]["metrics"][name], verified["optimized"]["metrics"][name]
        pr = predicted.get(name, float("nan"))
        ratio = f"{100 * o / trap[name]:.1f} %" if trap[name] else "—"
        mid = f" {internal[name]:.4g} |" if internal is not None else ""
        lines.append(f"| {name} | {unit} | {trap[name]:.4g} | {s:.4g} | {pr:.4g} |{mid} {o:.4g} | {ratio} |")
    lines += ["", f"Solver {stats['solver']}: {stats['status']}, {stats['iterations']} iterations, "
              f"{stats['solve_time']:.1f} s (+ {stats['build_time']:.1f} s to build); {stats['variables']} variables, "
              f"{stats['constraints']} constraints. "
              + (f"Predicted residuals are the maxima over the NLP's {stats['hold']:g} s hold after arrival."
                 if stats.get("hold") else "Predicted residuals are the values at arrival (the NLP ends at T).")
              + warm_start_line(stats)]
    if internal is not None:
        lines += ["", "Re-simulated: the optimizer's internal model along the optimum over [0, T] (fixed step "
                  "0.0025 s); its difference from the prediction is the collocation error of the grid."]
    taut = taut_line(verified)
    return "\n".join(lines + ([taut] if taut else [])) + "\n"


def taut_line(verified: dict) -> str:
    """For a verification on the tension-only rope, whether each plan stays taut (the internal model is
    linear: its force bound is what keeps a plan taut); '' for the linear rope."""
    results = {name: v["result"] for name, v in verified.items() if "result" in v}
    if not results or next(iter(results.values())).params.rope != "tension_only":
        return ""
    said = []
    for name, v in verified.items():
        m = v["metrics"]
        said.append(f"{name} stays taut" if m["slack_time"] == 0 else
                    f"{name} goes slack for {m['slack_time']:.2f} s (up to {m['max_slack_length']:.1f} m, snap force "
                    f"{m['snap_force']:.5g} N)")
    return "\nVerified on the tension-only rope: " + "; ".join(said) + "."


def warm_start_line(stats: dict) -> str:
    """The report's sentence on a warm start the planner abandoned for a solve from the S-curve
    (``stats["warm_start"]``, :func:`.planner.plan`); empty otherwise."""
    record = stats.get("warm_start")
    if not isinstance(record, dict):
        return ""
    return (f" The warm start was abandoned ({record.get('status')} after {record.get('iterations')} iterations, "
            f"{record.get('solve_time') or 0.0:.1f} s + {record.get('build_time') or 0.0:.1f} s to build) and the "
            "plan solved from the S-curve.")


def force_bound_check(force_min, force_max, ranges: dict) -> tuple:
    """The sheave-force bounds (N, None for none) imposed on the internal model against the verified
    runs: ``ranges`` maps a run's name (a scenario's, or "optimized") to its (smallest, largest)
    sheave force. Returns (a line for the report, [a warning per run that leaves a bound])."""
    if force_min is None and force_max is None:
        return "", []
    shown = (f"{force_min if force_min is not None else '-inf'} to {force_max if force_max is not None else 'inf'} N")
    lines, warnings_ = [], []
    for name, (lo, hi) in ranges.items():
        lines.append(f"{name}: {lo:.5g} to {hi:.5g} N")
        if (force_max is not None and hi > force_max) or (force_min is not None and lo < force_min):
            warnings_.append(f"the verified sheave force of {name!r} leaves the bounds the optimizer's internal model "
                             f"kept ({lo:.5g} to {hi:.5g} N, bounds {shown}): tighten the bounds by the difference "
                             "or raise ocp_modes")
    line = (f"\nSheave force on the verified run{'s' if len(ranges) > 1 else ''} (bounds: {shown}, imposed on the "
            f"internal model): {'; '.join(lines)}.\n")
    return line, warnings_


def grid_check(predicted: dict, internal: dict, lam: float, name: str = "") -> str | None:
    """A warning when the NLP's prediction of the torsion (theta1, theta(l) for the free-spinning
    swivel) is more than 25 % off the internal model re-simulated along the optimum
    (:func:`collocation_check`): the collocation grid under-resolves the dynamics. None otherwise."""
    key = "peak_theta1" if lam > 0 else "peak_theta_end"
    if abs(predicted[key] - internal[key]) <= 0.25 * internal[key]:
        return None
    where = f" in scenario {name!r}" if name else ""
    return (f"the collocation grid under-resolves the dynamics{where}: {key} predicted {predicted[key]:.4g}, "
            f"{internal[key]:.4g} when the same internal model is re-simulated; raise intervals")
