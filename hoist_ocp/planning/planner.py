"""One planner, the scenario as its unit: the collocation NLP of :mod:`.transcription` built per
scenario, combined, and solved.

A plan is made for a list of scenarios (:mod:`hoist_ocp.scenarios`: model-field overrides of the
hoist); the nominal plan is the one-scenario case. Every scenario is a :class:`ScenarioBlock`: its
internal model (bucket mass, swivel, excitation), its cable-state trajectory and collocated
dynamics, its start in static equilibrium, its torsion and sheave-force bounds. The profile (l, v, a
at the nodes, the jerk) is shared by the blocks, which are coupled only through it.

Each scenario's objective is normalised by its own warm start (:func:`.transcription.scaling`, so a
scenario with larger vibrations does not dominate by its units):

    J_s = sum_k c_k int phi_k dt + w_energy E / E_ref,

the integrands phi_k and their factors c_k = w_k / ref_k those of
:func:`.transcription.objective_integrands` (the one place an objective term is defined), E the
vibration energy at arrival. The scenarios combine (``combine``) as

* ``None`` or ``"mean"``: minimise mean_s J_s + w_jerk int j^2 dt / ref (+ the trip time when free);
  the integrals enter the objective as mapped point functions whose Hessian the chain rule assembles;
* ``"worst"`` (the epigraph): minimise t + w_jerk ... subject to J_s <= t for every s; the integrals
  are summed interval by interval into variables, so each constraint row touches one interval's
  points (a row of the whole sum would be dense in the KKT system).

The exact Jacobian and Hessian come from the chain rule over every block's point functions
(:func:`.chain_rule.chain_rule_groups`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..params import HoistParams, check_type
from ..scenarios import Scenario
from .block_kernels import block_kernels
from .chain_rule import PointGroup, chain_rule_groups, fatrop_cache, plugin_options
from .condensing import OptiCondensed, initial_values
from .heap import kept_heap
from .problem import OcpError, OcpOptions, check_problem, compiles_points, options_for
from .solution import OcpSolution
from .transcription import (LOGGER, ProblemData, Dynamics, Scales, Variables, arrival_energy, check_duration,
                            check_warm_profile, collocate_dynamics, collocation_point, constraint_builders,
                            declare_variables, dynamics_rows, extract_solution, initial_guess, ObjectivePoint,
                            objective_point_functions,
                            profile_start, quadrature_weights, same_shape, scaling, set_initial_values, setup_problem,
                            sheave_force_bounds, solve_nlp, solver_options)

#: The nominal plan's one scenario: the hoist as given.
NOMINAL = Scenario("nominal")
#: How the scenarios' objectives combine (``None``: the nominal plan's plain objective, as "mean").
COMBINATIONS = (None, "mean", "worst")
#: Trip intervals per block of the condensed solve with several scenarios (``OcpOptions.span`` None):
#: the shared profile couples all scenarios' states in every stage the KKT system keeps, and its
#: factorisation dominates; three intervals a block keep a third of the stages (docs/planner.md)
SCENARIO_SPAN = 3


@dataclass
class ScenarioBlock:
    """One scenario's part of the NLP: its problem data, warm start and scales, variables (the
    profile's shared with the first block), collocated dynamics and the chain-rule groups of its
    sheave-force bounds."""

    scenario: Scenario
    problem: ProblemData
    guess: dict
    scales: Scales
    variables: Variables
    dynamics: Dynamics
    force_groups: list = dataclasses.field(default_factory=list)


@dataclass
class Objective:
    """The NLP's objective: its expression, every scenario's J_s, the part the chain rule leaves to
    CasADi (``rest``: without the point parts, None when there are none), the point groups of the
    objective's terms, and the initial values of its own variables (``initial(opti)``)."""

    objective: ca.MX
    J: list
    rest: ca.MX | None
    groups: list
    initial: object


def optimize_profile(p: HoistParams, duration: float = 45.0, *, warm_start=None, **options) -> OcpSolution:
    """Plan l(t) from l0 to l_end minimising torsion, dynamic bounce and residual vibration: the
    one-scenario plan (:func:`plan`) of the problem of :mod:`.transcription`.

    Parameters
    ----------
    p : HoistParams
        The hoist (its l0, l_end, v_max, a_max, excitation and swivel).
    duration : float
        Trip time T (s); the initial guess with ``free_time=True``.
    warm_start : OcpSolution or Profile, optional
        Start from this plan instead of the S-curve (re-planning for another payload, swivel or
        excitation): a Profile of the same trip time (a saved optimum read back with
        :func:`hoist_ocp.profile_from_csv`) gives the primal start, the internal model simulated along
        it; an :class:`OcpSolution` of a problem of the same size also its constraint multipliers, and
        IPOPT then starts from that primal-dual point (``warm_start_init_point``). The objective's
        normalisation and the scales stay the problem's own, so the optimum is the cold solve's.
    **options
        Fields of :class:`OcpOptions`.

    Raises
    ------
    ProfileError
        ``duration`` below the minimum feasible one for the limits (the message gives it).
    OcpError
        The solver failed (the message gives its status; ``.stats`` its statistics).
    """
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    opt = options_for(OcpOptions(duration=duration, **options), [p])
    if opt.robust is not None:
        raise ValueError(f"robust = {opt.robust!r}: combines several scenarios' objectives; plan over scenarios "
                         "with optimize_robust")
    solution, _ = plan(p, [p], [NOMINAL], opt, warm_start=warm_start)
    return solution


def plan(p, models: list, scenarios: list, opt: OcpOptions, combine: str | None = None, *, warm_start=None,
         pinned=None) -> tuple:
    """Build and solve one profile's NLP for ``scenarios`` (their models ``models``, each the scenario
    applied to ``p``); ``combine`` as in the module's doc; ``warm_start`` (see
    :func:`optimize_profile`); ``pinned``: the jerk imposed on all intervals but the
    last three (None: free). Returns (the first scenario's :class:`OcpSolution`, {scenario name: its
    prediction}); ``stats`` has the scenarios' names and their J_s at the optimum.

    A warm-started solve gets at most ``opt.warm_max_iter`` iterations: one that fails or has not
    converged by then did not start near the new optimum, and the problem is solved again from the
    S-curve (logged as a warning; ``stats["warm_start"]`` then records the abandoned attempt's status,
    iterations and times, which ``solve_time`` and ``build_time`` do not include). ``warm_max_iter =
    None``: no second solve, the warm start's failure is raised.

    The builds and solves keep the C heap (:func:`.heap.kept_heap`)."""
    with kept_heap():
        return plan_once_or_twice(p, models, scenarios, opt, combine, warm_start=warm_start, pinned=pinned)


def plan_once_or_twice(p, models: list, scenarios: list, opt: OcpOptions, combine: str | None, *, warm_start,
                       pinned) -> tuple:
    """:func:`plan`'s solves: the warm start's, capped, and the S-curve's after it if that one fails."""
    if warm_start is None or opt.warm_max_iter is None:
        solution, predictions = solve_plan(p, models, scenarios, opt, combine, warm_start=warm_start, pinned=pinned)
        solution.stats["warm_start"] = None if warm_start is None else "converged"
        return solution, predictions
    warm_opt = dataclasses.replace(opt, max_iter=min(opt.max_iter, opt.warm_max_iter))
    try:
        solution, predictions = solve_plan(p, models, scenarios, warm_opt, combine, warm_start=warm_start, pinned=pinned)
    except OcpError as err:
        LOGGER.warning("the warm-started solve failed (%s); solving again from the S-curve", err)
        record = {k: err.stats.get(k) for k in ("status", "iterations", "solve_time", "build_time")}
        solution, predictions = solve_plan(p, models, scenarios, opt, combine, pinned=pinned)
        solution.stats["warm_start"] = dict(record, outcome="abandoned")
        return solution, predictions
    solution.stats["warm_start"] = "converged"
    return solution, predictions


def solve_plan(p, models: list, scenarios: list, opt: OcpOptions, combine: str | None = None, *, warm_start=None,
               pinned=None) -> tuple:
    """:func:`plan`'s one solve, from ``warm_start`` as given (no second solve)."""
    if combine not in COMBINATIONS:
        raise ValueError(f"combine = {combine!r}: allowed values are {', '.join(map(repr, COMBINATIONS))}")
    if opt.declaration == "stages" and (len(scenarios) > 1 or combine == "worst" or pinned is not None):
        raise ValueError(f"declaration = 'stages' (solver = {opt.solver!r}): one scenario, its plain objective and no "
                         "pinned jerk only; use solver = 'ipopt'")
    t_min = check_duration(p, opt)
    check_problem(p, opt, models)
    started = time.perf_counter()
    blocks = scenario_blocks(models, scenarios, opt, t_min)
    if blocks[0].variables.stagewise:
        eliminated, links = constrain_stages(blocks[0]), []
    else:
        eliminated, links = constrain(blocks, pinned, condensed_span(opt, len(blocks)))
    ob = (worst_objective if combine == "worst" else mean_objective)(blocks)
    starts, duals = block_starts(blocks, warm_start)
    for b, start in zip(blocks, starts):
        set_initial_values(b.problem, start, b.scales, b.variables)
    ob.initial(blocks[0].variables.opti)
    configure(blocks, ob, eliminated, links, duals)
    built = time.perf_counter() - started
    first = blocks[0]
    error = max(b.dynamics.point.error for b in blocks)
    sol, info = solve_nlp(first.problem, first.variables, ob.objective, built, started, error)
    info.update(robust=combine, scenarios=[s.name for s in scenarios],
                scenario_objectives=[float(sol.value(J)) for J in ob.J])
    solutions = [extract_solution(b.problem, b.scales, b.variables, sol, info) for b in blocks]
    iterate = dict(solutions[0].iterate, scenario_values=[s.iterate["values"] for s in solutions])
    predictions = {b.scenario.name: s.predicted for b, s in zip(blocks, solutions)}
    return dataclasses.replace(solutions[0], params=p, iterate=iterate), predictions


def scenario_blocks(models, scenarios, opt, t_min) -> list:
    """Every scenario's problem data, warm start (the S-curve), scales, variables (the first block's
    profile variables shared) and collocated dynamics (one point Function per distinct internal model)."""
    blocks, points = [], {}
    for k, (model, s) in enumerate(zip(models, scenarios)):
        pb = setup_problem(model, opt, opt.duration, t_min)
        guess = initial_guess(pb)
        sc = scaling(pb, guess)
        var = declare_variables(pb, sc) if k == 0 else scenario_variables(blocks[0].variables, pb, sc)
        # the fixed excitation is not in the point (its drive carries it), a turning sheave's is
        key = pb.p_int.replace(e_amp=0.0, e_omega=0.0) if pb.p_int.excitation == "fixed" else pb.p_int
        if key not in points:
            points[key] = collocation_point(pb.p_int, pb.model, pb.phys, pb.lo, pb.hi, compiles_points(opt))
        blocks.append(ScenarioBlock(s, pb, guess, sc, var, collocate_dynamics(pb, sc, var, points[key])))
    return blocks


def scenario_variables(shared: Variables, pb: ProblemData, sc: Scales) -> Variables:
    """A scenario's own cable states (X, XC, XH, XCH), the profile variables those of ``shared``."""
    opti, nx, Ni, N, Nh, d = shared.opti, pb.nx, pb.Ni, pb.N, pb.Nh, pb.d
    X = opti.variable(nx, N + 1)
    XC = [opti.variable(Ni, N) for _ in range(d)]
    XH = opti.variable(nx, Nh)
    XCH = [opti.variable(Ni, Nh) for _ in range(d)]
    xs = ca.DM(sc.x)
    return dataclasses.replace(shared, X=X, XC=XC, XH=XH, XCH=XCH, xs=xs, Xp=ca.diag(xs) @ X,
                               q_scale=ca.diag(xs[:Ni]), condensed=None)


def condensed_span(opt: OcpOptions, scenarios: int) -> int:
    """Intervals per block of the condensed solve: ``opt.span``, or where None 1 for one scenario and
    :data:`SCENARIO_SPAN` for several."""
    if opt.span is not None:
        return opt.span
    return 1 if scenarios == 1 else SCENARIO_SPAN


def constrain(blocks: list, pinned=None, span: int = 1) -> tuple:
    """All constraints as whole blocks (IPOPT): the profile's once, every scenario's per block;
    ``pinned``: the jerk imposed on all intervals but the last three. Returns ([(the collocation
    coordinates, the rows of the dynamics that fix them)] of every block: what a condensed solve
    eliminates (:mod:`.condensing`), [(the interval-start states inside blocks of ``span`` trip
    intervals, their continuity rows)]: what it eliminates with them)."""
    first = blocks[0]
    opti, N, Nh = first.variables.opti, first.problem.N, first.problem.Nh
    builders = [constraint_builders(b.problem, b.scales, b.variables, b.dynamics) for b in blocks]
    stage, speed, _, start, final, timing = builders[0]
    for c in timing + [start[0]] + [b[3][1] for b in builders] + final + stage(slice(1, N)):
        opti.subject_to(c)
    opti.subject_to(first.variables.S[:, 1:] == first.dynamics.S_next)
    eliminated, links = [], []
    for b in blocks:
        first_row, X = opti.ng, b.variables.X
        opti.subject_to(X[:, 1:] == b.dynamics.X_next)
        inside = [k for k in range(1, N) if k % span]  # (the continuity rows: column k - 1, state by state)
        if inside:
            links.append(([X[:, k] for k in inside], [first_row + (k - 1) * X.shape[0] + i for k in inside
                                                       for i in range(X.shape[0])]))
        if Nh:
            opti.subject_to(b.variables.XH == b.dynamics.XH_next)
        eliminated += dynamics_rows(b.variables, b.dynamics)
    for c in speed(slice(0, N)) + [c for b in builders for c in b[2](slice(0, N), slice(0, Nh))]:
        opti.subject_to(c)
    jerk = first.variables.Jk
    if pinned is not None:  # (no bound on a pinned jerk: an equality on a bound is degenerate)
        opti.subject_to(jerk[0, :N - 3] == ca.DM(pinned[:N - 3]).T / first.variables.j_scale)
        jerk = jerk[0, N - 3:]
    if first.problem.opt.jerk_max:
        opti.subject_to(opti.bounded(-1, jerk, 1))
    for b in blocks:
        b.force_groups = sheave_force_bounds(b.problem, b.variables, b.dynamics)
    return eliminated, links


class RowCounter:
    """Adds constraints to an Opti and counts their rows: ``Opti.ng`` passes over every constraint, so
    reading it per stage would make a stage-wise declaration quadratic in the stages."""

    def __init__(self, opti):
        self.opti, self.count = opti, opti.ng

    def add(self, constraint) -> range:
        """Add ``constraint``; the range of its rows in g."""
        self.opti.subject_to(constraint)
        first, self.count = self.count, self.count + constraint.numel()
        return range(first, self.count)

    def check(self):
        if self.count != self.opti.ng:
            raise RuntimeError(f"{self.count} constraint rows counted, the NLP has {self.opti.ng}")


def constrain_stages(block: ScenarioBlock) -> list:
    """One scenario's constraints stage by stage (FATROP's structure detection reads the order):
    stage k's gap-closing constraint (the next state alone on the left), then its own constraints;
    the columns of the mapped dynamics of stage k are j (N + Nh) + k. Returns [(the collocation
    coordinates, their dynamics rows in g)], what a condensed solve eliminates (as :func:`constrain`)."""
    pb, var, dy = block.problem, block.variables, block.dynamics
    stage, speed, torsion, start, final, timing = constraint_builders(pb, block.scales, var, dy)
    N, Nh, d, stages = pb.N, pb.Nh, pb.d, var.stage_vars[0]
    g, rows = RowCounter(var.opti), []
    for c in timing:  # (FATROP has no free time: empty)
        g.add(c)
    for k in range(N + Nh):
        nxt = ca.vertcat(dy.X_next[:, k], dy.S_next[:, k]) if k < N else dy.XH_next[:, k - N]
        g.add(stages[k + 1] == nxt)
        own = start if k == 0 else stage(slice(k, k + 1)) if k < N else final if k == N else []
        for c in own:
            g.add(c)
        cols = [j * (N + Nh) + k for j in range(d)]
        rows.extend(g.add(ca.vec(dy.force[:, cols]) == 0))
        if k < N:
            for c in speed(slice(k, k + 1)) + torsion(slice(k, k + 1), slice(0, 0)):
                g.add(c)
        elif pb.opt.theta_max is not None:
            for c in torsion(slice(0, 0), slice(k - N, k - N + 1)):
                g.add(c)
        if k < N and pb.opt.jerk_max:
            g.add(var.opti.bounded(-1, var.Jk[k], 1))
    if not Nh:
        for c in final:
            g.add(c)
    g.check()
    block.force_groups = sheave_force_bounds(pb, var, dy)
    return [(var.XC + var.XCH, rows)]


@dataclass
class ScenarioTerms:
    """One scenario's objective terms: the points' inputs U (n_in, M); the integrands at one point and
    their derivatives (``functions``, a :class:`.transcription.ObjectivePoint`); the coefficients c
    (n_terms, M), quadrature weight x factor; and the weighted energy at arrival."""

    inputs: ca.MX
    functions: ObjectivePoint
    coeffs: ca.DM
    energy: ca.MX


def scenario_terms(block: ScenarioBlock, weights) -> ScenarioTerms:
    """The terms of J_s for one block (``weights``: the quadrature weights of its points)."""
    pb, sc, dy, var = block.problem, block.scales, block.dynamics, block.variables
    functions = objective_point_functions(pb, sc)
    return ScenarioTerms(inputs=ca.vertcat(dy.Xall, dy.XDall, dy.Dall), functions=functions,
                         coeffs=ca.vertcat(*[factor * weights for factor in functions.factors]),
                         energy=pb.opt.w_energy * arrival_energy(pb, sc, var.Xp[:, pb.N]) / sc.energy)


def common_terms(first: ScenarioBlock) -> ca.MX:
    """The objective's terms of the profile alone: w_jerk int j^2 dt / ref (and the trip time when free)."""
    opt, var = first.problem.opt, first.variables
    jerk = ca.sum2(var.Jp**2) * var.h
    common = opt.w_jerk * jerk / first.scales.jerk
    return common + opt.time_weight * var.T / first.problem.duration if opt.free_time else common


def mean_objective(blocks: list) -> Objective:
    """minimise mean_s J_s + the profile's terms, the integrals as mapped point functions in f (their
    Hessian joins each scenario's dynamics group)."""
    first, count = blocks[0], len(blocks)
    weights = quadrature_weights(first.problem, first.variables)
    groups, J, integrals, energies = [], [], [], []
    for b in blocks:
        t = scenario_terms(b, weights)
        integral = ca.sum2(t.functions.weighted.map(t.inputs.shape[1])(t.inputs, t.coeffs))
        J.append(integral + t.energy)
        # (one scenario: its J as it stands, no division by 1 in the graph)
        integrals.append(integral / count if count > 1 else integral)
        energies.append(t.energy / count if count > 1 else t.energy)
        groups += [dynamics_group(b, t.inputs, (t.functions.hessian, t.coeffs / count if count > 1 else t.coeffs)),
                   *b.force_groups]
    rest = sum(energies[1:], energies[0]) + common_terms(first)
    objective = sum(integrals[1:], integrals[0]) + rest
    first.variables.opti.minimize(objective)
    return Objective(objective=objective, J=J, rest=rest, groups=groups, initial=lambda opti: None)


def dynamics_group(block: ScenarioBlock, inputs: ca.MX, objective=None) -> PointGroup:
    """The chain-rule group of a block's collocated dynamics at its points' ``inputs`` (those of its
    :class:`ScenarioTerms`: one affine map for both), with the objective's point part if given."""
    dy = block.dynamics
    return PointGroup(inputs, (dy.force_raw,), dy.point.jacobian, dy.point.hessian, objective)


def worst_objective(blocks: list) -> Objective:
    """minimise t + the profile's terms subject to J_s <= t (the epigraph), the integrals summed
    interval by interval into variables Z_s; every J_s enters the constraints linearly through mapped
    point functions (the integrands, the arrival energy), whose derivatives the chain rule assembles."""
    first = blocks[0]
    opti, pb = first.variables.opti, first.problem
    weights = quadrature_weights(pb, first.variables)
    J, groups, sums = [], [], []
    for b in blocks:
        t = scenario_terms(b, weights)
        phi = t.functions.integrands.map(t.inputs.shape[1])(t.inputs)
        xe = b.variables.Xp[:, pb.N]
        e_fn, e_jac, e_hess = energy_functions(b)
        energy = e_fn(xe)
        weighted = ca.sum1(ca.DM(t.coeffs) * phi)
        stages = pb.N + pb.Nh
        per_interval = ca.sum2(ca.reshape(weighted, stages, pb.d))  # columns are j (N + Nh) + k
        Z = opti.variable(stages)
        opti.subject_to(Z / stages == per_interval)
        sums.append((Z, stages * per_interval))
        J.append(ca.sum1(Z) / stages + pb.opt.w_energy * energy / b.scales.energy)
        groups += [dynamics_group(b, t.inputs), PointGroup(t.inputs, (phi,), t.functions.jacobian, t.functions.hessian),
                   PointGroup(xe, (energy,), e_jac, e_hess), *b.force_groups]
    bound = opti.variable()
    # every J_s is a sum of squares: the bound below by 0 keeps the first steps from driving it far
    # negative (and the iterate far from feasible)
    opti.subject_to(bound >= 0)
    for Js in J:
        opti.subject_to(Js - bound <= 0)
    objective = bound + common_terms(first)
    opti.minimize(objective)

    def initial(o):
        """The interval sums and the bound at the warm start (after the states' initial values)."""
        for Z, value in sums:
            o.set_initial(Z, np.asarray(o.value(value, initial_values(o))).ravel())
        o.set_initial(bound, 1.01 * max(float(o.value(Js, initial_values(o))) for Js in J))

    return Objective(objective=objective, J=J, rest=None, groups=groups, initial=initial)


def energy_functions(block: ScenarioBlock) -> tuple:
    """The arrival energy of one scenario as a Function of its arrival state, its Jacobian and Hessian."""
    pb = block.problem
    x, mu = ca.SX.sym("x", pb.nx), ca.SX.sym("mu", 1)
    energy = arrival_energy(pb, block.scales, x)
    return (ca.Function("arrival_energy", [x], [energy]),
            ca.Function("arrival_energy_jacobian", [x], [ca.jacobian(energy, x)]),
            ca.Function("arrival_energy_hessian", [x, mu], [ca.hessian(mu * energy, x)[0]]))


def block_starts(blocks: list, warm_start) -> tuple:
    """([every block's initial values], constraint multipliers or None): the S-curve's without a warm
    start; an :class:`OcpSolution` of a problem of the same size gives its primal-dual point, another
    one its profile, which (like a Profile) every block starts from (the internal model simulated
    along it, :func:`.transcription.profile_start`)."""
    if isinstance(warm_start, OcpSolution):
        check_warm_profile(blocks[0].problem, warm_start.profile)
        it = warm_start.iterate or {}
        values = it.get("scenario_values") or ([it["values"]] if it.get("values") is not None else [])
        if len(values) == len(blocks) and all(same_shape(v, b.guess) for v, b in zip(values, blocks)):
            return values, it.get("lam_g")
        warm_start = warm_start.profile
    return [profile_start(b.problem, warm_start, b.guess) for b in blocks], None


def configure(blocks: list, ob: Objective, eliminated: list, links: list, duals=None):
    """The solver and its options; the exact derivatives by the chain rule over every block's point
    groups (``opt.derivatives``; condensed: ``eliminated`` and ``links`` out, with ``opt.condensed``); a progress
    record per iteration when verbose (logger ``hoist_ocp.planning``, level INFO). ``duals``: the
    constraint multipliers to start from (dropped when they are not this NLP's: another size)."""
    first = blocks[0]
    opt, opti, var = first.problem.opt, first.variables.opti, first.variables
    if duals is not None and np.size(duals) != opti.ng:
        duals = None
    plugin_opts, solver_opts = solver_options(opt, duals is not None)
    worst = ca.mmax(ca.vertcat(*ob.J)) if len(blocks) > 1 else None
    if opt.derivatives == "chain_rule":
        derivatives = chain_rule_groups(opti.x, opti.p, opti.f, opti.g, ob.groups, ob.rest)
        if opt.condensed:
            var.condensed = condensed_setup(opti, opt, derivatives, eliminated, links, duals, worst)
            return
        if opt.solver == "fatrop":
            plugin_opts = dict(plugin_opts, cache=fatrop_cache(derivatives, opti.x, opti.p, opti.f))
        else:
            plugin_opts = dict(plugin_opts, **plugin_options(derivatives))
    if var.stagewise and opt.verbose:
        solver_opts = dict(solver_opts, print_level=5)  # FATROP calls no Opti callback: its own log
    if duals is not None:
        opti.set_initial(opti.lam_g, duals)
    opti.solver(opt.solver, plugin_opts, solver_opts)
    if opt.verbose and not var.stagewise:
        violation = ca.vertcat(ca.fmax(opti.lbg - opti.g, 0), ca.fmax(opti.g - opti.ubg, 0))

        def report(i):
            more = "" if worst is None else f", worst scenario {float(opti.debug.value(worst)):.4g}"
            LOGGER.info(f"{opt.solver} iteration {i:4d}: objective {float(opti.debug.value(ob.objective)):.6g}{more}, "
                        f"infeasibility {float(np.max(opti.debug.value(violation))):.3g}")
        opti.callback(report)


def condensed_setup(opti, opt, derivatives, eliminated, links, duals, worst=None) -> OptiCondensed:
    """The condensed solve (:class:`.condensing.OptiCondensed`) with the solver's options of ``opt``; when
    verbose a progress record per iteration, with the worst scenario's J_s (``worst``, MX in x) if given
    (FATROP: its own log instead, which calls no callback). The blocks' factorisations run in C on
    both cores where the point functions are compiled (:mod:`.block_kernels`)."""
    _, solver_opts = solver_options(opt, duals is not None)
    kernels = block_kernels() if compiles_points(opt) else None
    if opt.solver == "fatrop":
        return OptiCondensed(opti, derivatives, eliminated, dict(solver_opts, print_level=5 if opt.verbose else 0),
                             duals, None, "fatrop", kernels, links)
    worst_fn = None if worst is None else ca.Function("worst", [opti.x], [worst])  # (the NLP has no parameters)

    def report(i, f, x, infeasibility):
        more = "" if worst_fn is None else f", worst scenario {float(worst_fn(x)):.4g}"
        LOGGER.info(f"ipopt iteration {i:4d}: objective {f:.6g}{more}, infeasibility {infeasibility:.3g}")
    return OptiCondensed(opti, derivatives, eliminated, solver_opts, duals, report if opt.verbose else None,
                         kernels=kernels, links=links)
