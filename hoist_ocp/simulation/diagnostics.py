"""Analysis of simulated time series: when a resonance passage peaks, and whether a run is
converged in the number of trial functions."""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..model.forces import BucketEndWarning, static_sheave_force
from ..params import MAX_MODES, HoistParams, check_type
from .core import simulate
from .results import SimResult


def resonance_time(t, y, frequency_hz: float, window: float | None = None) -> float:
    """Time at which the ``frequency_hz`` component of ``y(t)`` peaks.

    Complex demodulation: ``y`` is multiplied by exp(-2 pi i f t) and averaged over a window of
    whole periods (default two), which removes the slowly varying quasi-static part exactly;
    the time of the largest envelope is returned.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if frequency_hz <= 0:
        raise ValueError(f"frequency_hz = {frequency_hz!r}: must be > 0")
    dt = float(np.median(np.diff(t)))
    window = 2.0 / frequency_hz if window is None else window
    k = max(1, int(round(window / dt)))
    z = (y - y.mean()) * np.exp(-2j * np.pi * frequency_hz * t)
    env = np.abs(np.convolve(z, np.ones(k) / k, mode="same"))
    half = k // 2
    env[:half] = 0
    env[len(env) - half:] = 0
    return float(t[int(np.argmax(env))])


class ConvergenceWarning(UserWarning):
    """A peak moved by more than the tolerance when the number of modes was raised."""


#: Peaks compared by :func:`check_convergence`: name -> (label, unit).
CONVERGENCE_OUTPUTS = {"u1": ("max|u1|", "m"), "theta1": ("max|theta1|", "rad"),
                       "theta_end": ("max|theta(l,t)|", "rad")}


def check_convergence(p: HoistParams, profile, factors=(1.5, 2.0), tol: float = 0.02, method: str = "fixed",
                      base=None, warn: bool = True, **simulate_options):
    """Rerun with more modes and report how much each peak moved.

    The model is simulated with n, ceil(1.5 n) and 2 n trial functions (guide modes scaled alike
    when set separately; both capped at :data:`hoist_ocp.params.MAX_MODES`). For each output of :data:`CONVERGENCE_OUTPUTS` the relative change of its
    peak from n to the largest n is reported; when it exceeds ``tol`` a :class:`ConvergenceWarning`
    names the output and the n at which it settles (the smallest n whose peak is within ``tol`` of
    the next one's), or says that it had not settled by 2 n.

    Parameters
    ----------
    base : SimResult, optional
        The run at n, if already computed.

    Returns
    -------
    dict with ``"n"`` (the mode counts), ``"peaks"`` {output: [peak per n]}, ``"change"``
    {output: relative change from n to the largest n}, ``"warnings"`` (list of str).
    """
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    if base is not None:
        check_type(base, SimResult, "base", "the SimResult of the run at n, or None")
    counts = [p.n] + [int(math.ceil(f * p.n)) for f in factors]
    peaks = {name: [] for name in CONVERGENCE_OUTPUTS}
    for k, n in enumerate(counts):
        if k == 0 and base is not None:
            res = base
        else:
            guides = min(int(math.ceil(p.n_guide * n / p.n)), MAX_MODES) if p.n_guide else 0
            q = p.replace(n=min(n, MAX_MODES), n_guide=guides)
            res = simulate(q, profile, method=method, **simulate_options)
        for name in CONVERGENCE_OUTPUTS:
            peaks[name].append(float(np.max(np.abs(getattr(res, name)))))
    change, messages = {}, []
    for name, values in peaks.items():
        ref = values[-1]
        if ref == 0:
            change[name] = 0.0
            continue
        change[name] = abs(values[0] - ref) / abs(ref)
        if change[name] > tol:
            settled = next((counts[i] for i in range(len(values) - 1)
                            if abs(values[i] - values[i + 1]) <= tol * abs(values[i + 1])), None)
            label, unit = CONVERGENCE_OUTPUTS[name]
            hint = (f"it settles at about n = {settled}" if settled is not None and settled != p.n
                    else f"it has not settled by n = {counts[-1]}; raise n further")
            messages.append(f"{label} moved by {100 * change[name]:.1f} % from n = {p.n} ({values[0]:.4g} {unit}) "
                            f"to n = {counts[-1]} ({ref:.4g} {unit}); {hint}"
                            + ("; the 'enriched' basis converges faster" if p.basis == "paper"
                               else "; guide_basis = 'sine+static' makes the sleeve compliance exact"
                               if name == "theta1" and not p.guide_static else ""))
    if warn:
        for msg in messages:
            warnings.warn(msg, ConvergenceWarning, stacklevel=2)
    return {"n": counts, "peaks": peaks, "change": change, "warnings": messages}


class SlackRopeWarning(UserWarning):
    """The rope force went below zero somewhere: a real rope would go slack there, and the linear
    model is no longer valid from that moment on."""


#: The rope's design quantities of :func:`rope_design`: (unit, meaning).
ROPE_QUANTITIES = {
    "peak_sheave_force": ("N", "largest axial force at the head sheave, max_t N(0, t)"),
    "dynamic_load_factor": ("-", "max_t N(0, t) / [(m + rho1 l(t)) g]: the peak over the static sheave force "
                                 "at the same length"),
    "min_sheave_force": ("N", "smallest axial force at the head sheave, min_t N(0, t)"),
    "dynamic_load_range": ("N", "max_t N(0, t) - min_t N(0, t): the range of the head-sheave force"),
    "peak_rope_force": ("N", "largest axial force anywhere on the rope"),
    "min_rope_force": ("N", "smallest axial force anywhere on the rope (the slack-rope margin)"),
    "min_rope_force_t": ("s", "when it occurs"),
    "min_rope_force_x": ("m", "where, measured down from the head sheave"),
    "slack_time": ("s", "how long some point of the rope is slack (N <= 0; for the linear rope: N < 0, where "
                        "the linear answer is not valid)"),
    "max_slack_length": ("m", "the longest slack length of rope at one time (to 1 / (points - 1) of l)"),
    "snap_force": ("N", "largest rope force after a slack interval, until the next (0: never slack)"),
    "snap_force_t": ("s", "when it occurs (NaN: never slack)"),
    "peak_rope_torque": ("N*m", "largest |torque| anywhere on the rope"),
    "peak_guide_force": ("N", "largest guide-sleeve force |mu_3|, |mu_4|"),
    "safety_factor": ("-", "rope_breaking_force / peak_rope_force (NaN when the model gives no breaking force)"),
}


def rope_design(res, points: int = 41, warn: bool = True) -> dict:
    """The quantities a hoist engineer sizes and inspects a rope by (:data:`ROPE_QUANTITIES`), from a
    simulation result: the force and torque fields sampled at ``points`` equally spaced xi in
    [0, 1] at every output time, and under ``"slack_intervals"`` the list of :func:`slack_intervals`.
    A negative smallest force of the linear rope gives a :class:`SlackRopeWarning` (with ``warn``):
    that rope cannot go slack, so the answer is outside its validity from then on; a tension-only
    rope (``rope = "tension_only"``) goes slack instead, and its snap force is the answer.
    """
    check_type(res, SimResult, "res", "a SimResult (hoist_ocp.simulate, SimResult.load)")
    p = res.params
    xi = np.linspace(0.0, 1.0, points)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BucketEndWarning)  # the paper basis's bucket end: m g, not an error
        N, M = res.field("axial_force", xi), res.field("torque", xi)
    k, j = np.unravel_index(int(np.argmin(N)), N.shape)
    sheave = N[:, 0]
    intervals = slack_intervals(res.t, res.l, N, p.rope == "tension_only")
    snap = max(intervals, key=lambda r: r["snap_force"], default=None)
    out = {"peak_sheave_force": float(sheave.max()), "min_sheave_force": float(sheave.min()),
           "dynamic_load_factor": float(np.max(sheave / static_sheave_force(p, res.l))),
           "dynamic_load_range": float(sheave.max() - sheave.min()), "peak_rope_force": float(N.max()),
           "min_rope_force": float(N[k, j]), "min_rope_force_t": float(res.t[k]),
           "min_rope_force_x": float(xi[j] * res.l[k]),
           "slack_time": float(sum(r["duration"] for r in intervals)),
           "max_slack_length": float(max((r["max_slack_length"] for r in intervals), default=0.0)),
           "snap_force": snap["snap_force"] if snap else 0.0, "snap_force_t": snap["snap_force_t"] if snap else math.nan,
           "peak_rope_torque": float(np.abs(M).max()),
           "peak_guide_force": float(np.abs(res.multipliers[:, 2:]).max()),
           "safety_factor": p.rope_breaking_force / float(N.max()) if p.rope_breaking_force > 0 else math.nan,
           "slack_intervals": intervals}
    if warn and p.rope == "linear" and out["min_rope_force"] < 0:
        warnings.warn(slack_message(out), SlackRopeWarning, stacklevel=2)
    return out


def slack_intervals(t, l, N, tension_only: bool) -> list:
    """The intervals in which some point of the rope is slack, from the axial force ``N`` (len(t), points)
    sampled at equally spaced xi: each a dict with ``start``, ``end`` (the first and last slack sample,
    s), ``duration`` (their span plus one sample spacing, s), ``max_slack_length`` (m, the rope the slack points
    stand for at the worst sample, each l / (points - 1), half at the ends), ``x_top`` and ``x_bottom`` (m below the sheave, the highest and the
    lowest slack point at that sample), ``snap_force`` and ``snap_force_t`` (the largest force anywhere
    from the end of the interval until the next one starts, and when). Slack is N <= 0 for the
    tension-only rope (its force is max(0, N)), N < 0 for the linear one (where it pushes)."""
    t, l = np.asarray(t, dtype=float), np.asarray(l, dtype=float)
    slack = N <= 0 if tension_only else N < 0
    cell = np.ones(N.shape[1])  # each point stands for the rope around it: l / (points - 1), half at the ends
    cell[[0, -1]] = 0.5
    length = (slack * cell).sum(axis=1) / max(1, N.shape[1] - 1) * l
    rows = np.flatnonzero(slack.any(axis=1))
    if rows.size == 0:
        return []
    spacing = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    cuts = np.flatnonzero(np.diff(rows) > 1)
    starts, ends = rows[np.r_[0, cuts + 1]], rows[np.r_[cuts, rows.size - 1]]
    peak = N.max(axis=1)
    xi = np.linspace(0.0, 1.0, N.shape[1])
    out = []
    for i, (a, b) in enumerate(zip(starts, ends)):
        stop = starts[i + 1] if i + 1 < starts.size else t.size
        after = b + int(np.argmax(peak[b:stop]))
        worst = a + int(np.argmax(length[a:b + 1]))
        where = xi[slack[worst]] * l[worst]
        out.append({"start": float(t[a]), "end": float(t[b]), "duration": float(t[b] - t[a] + spacing),
                    "max_slack_length": float(length[worst]), "x_top": float(where.min()),
                    "x_bottom": float(where.max()), "snap_force": float(peak[after]), "snap_force_t": float(t[after])})
    return out


def slack_message(quantities: dict) -> str:
    """The slack-rope warning, saying where and when."""
    return (f"the rope force falls to {quantities['min_rope_force']:.4g} N at t = {quantities['min_rope_force_t']:.3f} s, "
            f"x = {quantities['min_rope_force_x']:.1f} m below the sheave: a real rope goes slack there; the answer is "
            "outside the model's validity from then on")
