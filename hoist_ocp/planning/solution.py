"""The planner's result: the optimized profile with the internal model's predictions, its table and
CSV file, and the metrics it predicts."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..outputs import atomic_write
from ..params import HoistParams
from ..profiles import Profile
from .problem import OcpOptions


@dataclass
class OcpSolution:
    """Result of :func:`optimize_profile` (and of every plan, :func:`hoist_ocp.planning.planner.plan`).

    ``profile`` is usable by :func:`hoist_ocp.simulate`; ``predicted`` holds the internal model's
    time series at the interval boundaries (t, l, v, a, jerk, u1, theta1, theta_end, u1_qs);
    ``stats`` the solver's status, iterations and wall time. A robust solution
    (:func:`hoist_ocp.planning.robust.optimize_robust`) has ``predicted`` for its first scenario and
    ``scenarios`` {name: predicted} for all; ``params`` is then the model the scenarios modify.
    """

    profile: Profile
    predicted: dict
    stats: dict
    options: OcpOptions
    params: HoistParams = field(repr=False)
    scenarios: dict | None = None
    #: the NLP's solution as a warm start takes it (``values`` the first scenario's, unscaled;
    #: ``scenario_values`` every scenario's; ``lam_g`` the multipliers)
    iterate: dict | None = field(default=None, repr=False)


def profile_table(profile: Profile, dt: float = 0.01) -> np.ndarray:
    """Samples (t, l, v, a, jerk) of a profile every ``dt`` seconds and at every breakpoint."""
    t = np.union1d(np.arange(0.0, profile.arrival, dt), profile.breaks)
    t = t[np.concatenate([[True], np.diff(t) > 1e-9])]  # a breakpoint on a sample time up to round-off
    l, v, a, jerk = profile.evaluate(t)  # the jerk of the piece each sample starts ...
    jerk[t >= profile.arrival] = 0.0      # ... and at arrival, at rest
    return np.column_stack([t, l, v, a, jerk])


def profile_csv_writer(profile: Profile, dt: float = 0.01):
    """A writer of :func:`write_profile_csv`'s table to an open text file."""
    table = profile_table(profile, dt)
    return lambda fh: np.savetxt(fh, table, delimiter=",", header="t,l,v,a,jerk", comments="", fmt="%.12g")


def write_profile_csv(path, profile: Profile, dt: float = 0.01):
    """CSV with columns t, l, v, a, jerk (s, m, m/s, m/s^2, m/s^3); ``hoist-ocp simulate --profile`` reads it."""
    atomic_write(path, profile_csv_writer(profile, dt), mode="w")


def predicted_metrics(solution: OcpSolution) -> dict:
    """The metrics the optimizer's internal model predicts (over [0, T], at the interval nodes).

    Residuals: the values at arrival, or the maxima over the hold when the NLP has one
    (``hold`` > 0), which still ends before the metrics' 7 s. The guide force is not predicted.
    """
    pr = solution.predicted
    dyn = np.abs(pr["u1"] - pr["u1_qs"])
    hold = pr.get("hold")
    res_u = np.abs(hold["u1"] - hold["u1_qs"]).max() if hold else 0.0
    res_th = np.abs(hold["theta1"]).max() if hold else 0.0
    return {"peak_theta1": float(np.abs(pr["theta1"]).max()), "peak_theta_end": float(np.abs(pr["theta_end"]).max()),
            "peak_u1_dyn": float(dyn.max()), "residual_u1": float(max(dyn[-1], res_u)),
            "residual_theta1": float(max(abs(pr["theta1"][-1]), res_th)), "peak_guide_force": float("nan"),
            "transit_time": float(pr["t"][-1])}
