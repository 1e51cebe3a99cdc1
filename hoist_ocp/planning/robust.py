"""One profile for several scenarios of the hoist: robust planning by direct collocation.

The transcription of :mod:`.transcription`, repeated per scenario (:mod:`hoist_ocp.scenarios`):
the profile (l, v, a at the nodes, the jerk) is shared; every scenario s has its own internal model
(its bucket mass, swivel, excitation), its own cable-state trajectory and collocated dynamics, its
start in static equilibrium, its torsion bound and hold. The blocks are coupled only through the
profile, which the KKT system keeps visible (one sparse block per scenario).

Each scenario's objective J_s is that of :func:`.transcription.optimize_profile` normalised by its
own warm start (so a scenario with larger vibrations does not dominate by its units):

    J_s = w_theta int theta_s^2 / ref + w_u int (u1_s - u1_qs,s)^2 / ref + w_energy E_s / ref,

and the problem is (``robust = "worst"``, the epigraph form)

    minimise t + w_jerk int j^2 / ref   subject to  J_s <= t  for every s,

or (``"mean"``) minimise the mean of t_s subject to J_s <= t_s. Every J_s enters the constraints
linearly through mapped point functions (the integrands, the arrival energy), so the exact
Jacobian and Hessian come from the chain rule (:func:`.chain_rule.chain_rule_groups`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..params import HoistParams, check_type
from ..scenarios import Scenario, ScenarioError, check_against, check_scenarios
from .chain_rule import PointGroup, chain_rule_groups, plugin_options
from .problem import OcpOptions, check_problem, compiles_points, options_for
from .solution import OcpSolution
from .transcription import (LOGGER, arrival_energy, check_duration, collocate_dynamics, condensed_setup,
                            constraint_builders, dynamics_rows,
                            declare_variables, extract_solution, initial_guess, collocation_point,
                            objective_integrands, quadrature_weights, scaling, set_initial_values, setup_problem,
                            sheave_force_bounds, solve_nlp, solver_options)

#: Fields shared by every scenario of one robust problem: the winder's limits bound the one profile.
SHARED_FIELDS = ("v_max", "a_max")


@dataclass
class ScenarioBlock:
    """One scenario's part of the NLP: its problem data, warm start, scales, variables and dynamics."""

    scenario: Scenario
    pb: object
    guess: dict
    sc: dict
    var: object
    dy: object
    groups: list = dataclasses.field(default_factory=list)  # chain-rule groups of its force bounds


def optimize_robust(p: HoistParams, scenarios: list, duration: float = 45.0, *, pinned=None,
                    **options) -> OcpSolution:
    """Plan one profile for every scenario (each a set of model-field overrides of ``p``).

    ``options`` are those of :class:`OcpOptions`; ``robust`` chooses the worst case or the mean.
    IPOPT only (FATROP's stage structure has no variable shared by all stages). Returns an
    :class:`OcpSolution` whose ``predicted`` is the first scenario's and ``scenarios`` every
    scenario's prediction; ``stats["scenario_objectives"]`` the J_s at the optimum.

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
    t_min = check_duration(p, opt)
    check_problem(p, opt, models)
    started = time.perf_counter()
    blocks = _blocks(p, scenarios, opt, duration, t_min)
    eliminated = _constrain(blocks, _pinned_jerk(pinned, opt, duration))
    ob = _robust_objective(blocks)
    for b in blocks:
        set_initial_values(b.pb, b.guess, b.sc, b.var)
    ob["initial"](blocks[0].var.opti)
    _configure(blocks, ob, eliminated)
    built = time.perf_counter() - started
    error = max(b.dy.point.error for b in blocks)
    sol, info = solve_nlp(blocks[0].pb, blocks[0].var, ob, built, started, error)
    values = [float(sol.value(J)) for J in ob["J"]]
    info.update(robust=opt.robust, scenarios=[s.name for s in scenarios], scenario_objectives=values)
    first = extract_solution(blocks[0].pb, blocks[0].sc, blocks[0].var, sol, info)
    predictions = {b.scenario.name: extract_solution(b.pb, b.sc, b.var, sol, info).predicted for b in blocks}
    return dataclasses.replace(first, params=p, scenarios=predictions)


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


def _blocks(p, scenarios, opt, duration, t_min) -> list:
    """Every scenario's problem data, warm start, scales, variables (sharing the first one's profile
    variables) and collocated dynamics (one spline table per distinct internal model)."""
    blocks, points = [], {}
    for k, s in enumerate(scenarios):
        pb = setup_problem(s.apply(p), opt, duration, t_min)
        guess = initial_guess(pb)
        sc = scaling(pb, guess)
        if k == 0:
            var = declare_variables(pb, sc)
        else:
            var = _scenario_variables(blocks[0].var, pb, sc)
        # the fixed excitation is not in the point (its drive carries it), a turning sheave's is
        key = pb.p_int.replace(e_amp=0.0, e_omega=0.0) if pb.p_int.excitation == "fixed" else pb.p_int
        if key not in points:
            points[key] = collocation_point(pb.p_int, pb.model, pb.phys, pb.lo, pb.hi, compiles_points(opt))
        dy = collocate_dynamics(pb, sc, var, points[key])
        blocks.append(ScenarioBlock(s, pb, guess, sc, var, dy))
    return blocks


def _scenario_variables(shared, pb, sc):
    """A scenario's own cable states (X, XC, XH, XCH), the profile variables those of ``shared``."""
    opti, nx, Ni, N, Nh, d = shared.opti, pb.nx, pb.Ni, pb.N, pb.Nh, pb.d
    X = opti.variable(nx, N + 1)
    XC = [opti.variable(Ni, N) for _ in range(d)]
    XH = opti.variable(nx, Nh)
    XCH = [opti.variable(Ni, Nh) for _ in range(d)]
    xs = ca.DM(sc["x"])
    return dataclasses.replace(shared, X=X, XC=XC, XH=XH, XCH=XCH, xs=xs, Xp=ca.diag(xs) @ X,
                               q_scale=ca.diag(xs[:Ni]))


def _constrain(blocks, pinned=None):
    """The profile's constraints once (the first block's), every scenario's own constraints per block;
    ``pinned``: the jerk imposed on all intervals but the last three.  Returns what a condensed solve
    eliminates (every scenario's collocation coordinates and their dynamics rows)."""
    first = blocks[0]
    opti, N, Nh = first.var.opti, first.pb.N, first.pb.Nh
    stage, speed, _, start, final, timing = constraint_builders(first.pb, first.sc, first.var, first.dy)
    for c in timing + [start[0]] + final + stage(slice(1, N)):
        opti.subject_to(c)
    opti.subject_to(first.var.S[:, 1:] == first.dy.S_next)
    for c in speed(slice(0, N)):
        opti.subject_to(c)
    free = slice(0, N) if pinned is None else slice(N - 3, N)
    if pinned is not None:  # (no bound on a pinned jerk: an equality on a bound is degenerate)
        opti.subject_to(first.var.Jk[0, :N - 3] == ca.DM(pinned[:N - 3]).T / first.var.j_scale)
    if first.pb.opt.jerk_max:
        opti.subject_to(opti.bounded(-1, first.var.Jk[0, free], 1))
    eliminated = []
    for b in blocks:
        _, _, torsion, start, _, _ = constraint_builders(b.pb, b.sc, b.var, b.dy)
        opti.subject_to(start[1])
        opti.subject_to(b.var.X[:, 1:] == b.dy.X_next)
        if Nh:
            opti.subject_to(b.var.XH == b.dy.XH_next)
        eliminated += dynamics_rows(b.var, b.dy)
        for c in torsion(slice(0, N), slice(0, Nh)):
            opti.subject_to(c)
        b.groups = sheave_force_bounds(b.pb, b.var, b.dy)
    return eliminated


def _integrand_functions(b):
    """The objective integrands (torsion^2, bounce^2) at one point, with their Jacobian and Hessian."""
    n_in = b.dy.Xall.shape[0] + b.dy.XDall.shape[0] + b.dy.Dall.shape[0]
    u, mu = ca.MX.sym("u", n_in), ca.MX.sym("mu", 2)
    phi = ca.vertcat(*objective_integrands(b.pb, b.sc, u))
    fn = ca.Function("objective_integrands", [u], [phi])
    jac = ca.Function("objective_integrands_jacobian", [u], [ca.jacobian(phi, u)])
    hess = ca.Function("objective_integrands_hessian", [u, mu], [ca.hessian(ca.dot(mu, phi), u)[0]])
    return fn, jac, hess


def _energy_functions(b):
    """The arrival energy of one scenario as a Function of its arrival state, its Jacobian and Hessian."""
    x, mu = ca.SX.sym("x", b.pb.nx), ca.SX.sym("mu", 1)
    energy = arrival_energy(b.pb, b.sc, x)
    fn = ca.Function("arrival_energy", [x], [energy])
    jac = ca.Function("arrival_energy_jacobian", [x], [ca.jacobian(energy, x)])
    hess = ca.Function("arrival_energy_hessian", [x, mu], [ca.hessian(mu * energy, x)[0]])
    return fn, jac, hess


def _robust_objective(blocks) -> dict:
    """Every scenario's normalised objective J_s, the epigraph (or mean) bound and the objective;
    the chain-rule groups (per scenario: dynamics, integrands, arrival energy)."""
    first = blocks[0]
    opt, opti, var = first.pb.opt, first.var.opti, first.var
    weights = quadrature_weights(first.pb, var)
    J, groups, sums = [], [], []
    for b in blocks:
        U = ca.vertcat(b.dy.Xall, b.dy.XDall, b.dy.Dall)
        phi_fn, phi_jac, phi_hess = _integrand_functions(b)
        phi = phi_fn.map(U.shape[1])(U)
        xe = b.var.Xp[:, first.pb.N]
        e_fn, e_jac, e_hess = _energy_functions(b)
        energy = e_fn(xe)
        # the integrals interval by interval into their own variables: each row then touches one
        # interval's points, where a row of the whole sum would be dense in the KKT system (fill)
        weighted = opt.w_theta / b.sc["theta"] * weights * phi[0, :] + opt.w_u / b.sc["u"] * weights * phi[1, :]
        stages = first.pb.N + first.pb.Nh
        per_interval = ca.sum2(ca.reshape(weighted, stages, first.pb.d))  # columns are j (N + Nh) + k
        Z = opti.variable(stages)
        opti.subject_to(Z / stages == per_interval)
        sums.append((Z, stages * per_interval))
        J.append(ca.sum1(Z) / stages + opt.w_energy * energy / b.sc["energy"])
        groups += [PointGroup(U, (b.dy.force_raw,), b.dy.point.jacobian, b.dy.point.hessian),
                   PointGroup(U, (phi,), phi_jac, phi_hess), PointGroup(xe, (energy,), e_jac, e_hess), *b.groups]
    worst = opt.robust == "worst"
    bound = opti.variable() if worst else opti.variable(len(blocks))
    # every J_s is a sum of squares: the bound below by 0 keeps the first steps from driving it far
    # negative (and the iterate far from feasible)
    opti.subject_to(bound >= 0)
    for k, Js in enumerate(J):
        opti.subject_to(Js - (bound if worst else bound[k]) <= 0)
    rest = opt.w_jerk * ca.sum2(var.Jp**2) * var.h / first.sc["jerk"]
    objective = (bound if worst else ca.sum1(bound) / len(blocks)) + rest
    if opt.free_time:
        objective = objective + opt.time_weight * var.T / first.pb.duration
    opti.minimize(objective)

    def initial(o):
        """The interval sums and the bound at the warm start (after the states' initial values)."""
        for Z, value in sums:
            o.set_initial(Z, np.asarray(o.value(value, o.initial())).ravel())
        values = np.array([float(o.value(Js, o.initial())) for Js in J])
        o.set_initial(bound, 1.01 * values.max() if worst else 1.01 * values)

    return {"objective": objective, "J": J, "bound": bound, "initial": initial, "groups": groups}


def _configure(blocks, ob, eliminated):
    """IPOPT with the chain-rule derivatives over every scenario's groups (condensed: ``eliminated``
    out, with ``opt.condensed``); a progress line per iteration."""
    first = blocks[0]
    opt, opti = first.pb.opt, first.var.opti
    # (solver_options orders by AMD: the scenario blocks share only the profile, which minimum degree
    # orders last; METIS's nested dissection cuts through every block at once, several times the fill)
    plugin_opts, solver_opts = solver_options(opt)
    if opt.derivatives == "chain_rule":
        derivatives = chain_rule_groups(opti.x, opti.p, opti.f, opti.g, ob["groups"])
        if opt.condensed:
            worst = ca.Function("worst", [opti.x], [ca.mmax(ca.vertcat(*ob["J"]))])  # (the NLP has no parameters)
            first.var.condensed = condensed_setup(opti, opt, derivatives, eliminated, None,
                                                  lambda x: f", worst scenario {float(worst(x)):.4g}")
            return
        plugin_opts = dict(plugin_opts, **plugin_options(derivatives))
    opti.solver(opt.solver, plugin_opts, solver_opts)
    if opt.verbose:
        violation = ca.vertcat(ca.fmax(opti.lbg - opti.g, 0), ca.fmax(opti.g - opti.ubg, 0))
        worst = ca.mmax(ca.vertcat(*ob["J"]))

        def report(i):
            LOGGER.info(f"ipopt iteration {i:4d}: objective {float(opti.debug.value(ob['objective'])):.6g}, worst "
                        f"scenario {float(opti.debug.value(worst)):.4g}, infeasibility "
                        f"{float(np.max(opti.debug.value(violation))):.3g}")
        opti.callback(report)
