"""One profile for several scenarios of the hoist: robust planning by direct collocation.

The planner of :mod:`.planner` over several scenarios (:mod:`hoist_ocp.scenarios`): the profile is
shared, every scenario s has its own internal model, cable states, dynamics, start, torsion bound and
hold, and its objective J_s normalised by its own warm start. ``robust = "worst"`` (the default)
minimises the largest J_s (the epigraph form: t subject to J_s <= t), ``"mean"`` their mean.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..params import HoistParams, check_type
from ..profiles import Profile
from ..scenarios import ScenarioError, check_against, check_scenarios
from .planner import plan
from .problem import OcpError, OcpOptions, options_for
from .solution import OcpSolution
from .transcription import LOGGER

#: Fields shared by every scenario of one robust problem: the winder's limits bound the one profile.
SHARED_FIELDS = ("v_max", "a_max")
#: The named starts of :func:`optimize_robust`: the first scenario's own optimum, planned first, or the
#: S-curve (every scenario's internal model simulated along it; the default).
STARTS = ("nominal", "scurve")


def optimize_robust(p: HoistParams, scenarios: list, duration: float = 45.0, *, warm_start=None, pinned=None,
                    **options) -> OcpSolution:
    """Plan one profile for every scenario (each a set of model-field overrides of ``p``).

    ``options`` are those of :class:`OcpOptions`; ``robust`` chooses the worst case or the mean.
    IPOPT only (FATROP's stage structure has no variable shared by all stages). Returns an
    :class:`OcpSolution` whose ``predicted`` is the first scenario's and ``scenarios`` every
    scenario's prediction; ``stats["scenario_objectives"]`` the J_s at the optimum.

    ``warm_start``: where the robust NLP starts (:data:`STARTS`, or a plan):

    * ``None`` or ``"scurve"`` (the default): the S-curve;
    * ``"nominal"``: the first scenario's own optimum, planned first with the same options (a
      homotopy). It can save iterations, but the robust NLP has several local optima and from there it
      may reach another one (docs/planner.md measures both);
    * an :class:`OcpSolution` of the same problem's size (its primal-dual point), or any other plan's
      profile, which every scenario starts from (see :func:`.planner.optimize_profile`).

    ``stats["start"]`` names the start; after a nominal start ``stats["start_plan"]`` holds its
    iterations, objective, build and solve times (s), which ``solve_time`` does not include.

    ``pinned``: a profile on the problem's grid (``intervals`` pieces of duration / intervals,
    constant jerk on each, as the planner returns): its jerk is imposed on all but the last three
    intervals, whose jerks the end conditions then determine, so the NLP evaluates that profile
    (see :func:`scenario_objectives`).
    """
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    scenarios = check_scenarios(scenarios)
    opt = OcpOptions(duration=duration, **options)
    if opt.solver != "ipopt":
        raise ValueError(f"solver = {opt.solver!r}: robust planning over scenarios needs solver = 'ipopt'")
    for s in scenarios:
        for name, _ in s.overrides:
            if name in SHARED_FIELDS:
                raise ScenarioError(f"scenario {s.name!r}: {name} cannot vary in a robust problem (the winder's "
                                    "limits bound the one profile every scenario shares)")
    if opt.robust is None:
        opt = dataclasses.replace(opt, robust="worst")
    models = check_against(p, scenarios)
    opt = options_for(opt, models)
    jerk = _pinned_jerk(pinned, opt, duration)
    start, record = robust_start(models, scenarios, opt, warm_start)
    first, predictions = plan(p, models, scenarios, opt, opt.robust, warm_start=start, pinned=jerk)
    return dataclasses.replace(first, scenarios=predictions, stats={**first.stats, **record})


def robust_start(models: list, scenarios: list, opt: OcpOptions, warm_start) -> tuple:
    """(the plan the robust NLP starts from, or None for the S-curve; the stats naming it) for
    ``warm_start`` as :func:`optimize_robust` takes it. The nominal start plans the first scenario
    alone (its OcpError, logged, falls back to the S-curve)."""
    if warm_start is None:
        warm_start = "scurve"
    if isinstance(warm_start, (OcpSolution, Profile)):
        return warm_start, {"start": "given plan"}
    if not isinstance(warm_start, str) or warm_start not in STARTS:
        raise ValueError(f"warm_start = {warm_start!r}: allowed values are {', '.join(map(repr, STARTS))}, None, "
                         "an OcpSolution or a Profile")
    if warm_start == "scurve" or len(models) == 1:
        return None, {"start": "scurve"}
    LOGGER.info("robust plan: the nominal start (scenario %r alone)", scenarios[0].name)
    try:
        nominal, _ = plan(models[0], models[:1], scenarios[:1], dataclasses.replace(opt, robust=None))
    except OcpError as err:
        LOGGER.warning("robust plan: the nominal start failed (%s); starting from the S-curve", err)
        return None, {"start": "scurve", "start_plan": {"error": str(err)}}
    st = nominal.stats
    return nominal.profile, {"start": "nominal", "start_plan": {k: st[k] for k in ("iterations", "objective",
                                                                                   "build_time", "solve_time")}}


def scenario_objectives(p: HoistParams, scenarios: list, profile, **options) -> dict:
    """{scenario name: J_s} of a given profile on the NLP's own discretisation (its jerk pinned, see
    :func:`optimize_robust`): what the robust problem's objective says of any profile on its grid."""
    options = dict(options, verbose=options.get("verbose", False))
    sol = optimize_robust(p, scenarios, float(profile.arrival), pinned=profile, **options)
    return dict(zip(sol.stats["scenarios"], sol.stats["scenario_objectives"]))


def _pinned_jerk(profile, opt, duration):
    """The jerk of ``profile`` on the problem's intervals (None for none); ValueError if it is not a
    profile of constant jerk on that grid."""
    if profile is None:
        return None
    if opt.intervals < 4:
        raise ValueError(f"intervals = {opt.intervals}: a pinned profile needs at least 4 (the last three stay free)")
    if abs(float(profile.arrival) - duration) > 1e-9 * duration:
        raise ValueError(f"pinned profile arrives at {float(profile.arrival):g} s: the problem's duration is {duration:g} s")
    t = duration * np.arange(opt.intervals + 1) / opt.intervals
    a = profile.evaluate(t)[2]
    jerk = np.diff(a) / (duration / opt.intervals)
    mid = profile.evaluate(0.5 * (t[1:] + t[:-1]))[2]
    if np.abs(mid - 0.5 * (a[1:] + a[:-1])).max() > 1e-6 * max(1.0, np.abs(a).max()):
        raise ValueError(f"pinned profile: not of constant jerk on the problem's {opt.intervals} intervals")
    return jerk
