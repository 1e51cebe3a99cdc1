"""The planning problem: its options (:class:`OcpOptions`, validated), its errors, the shortest
feasible trip, and the internal model the transcription collocates."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass


from ..model.forces import static_sheave_force
from ..model.hoist import discretisation_for
from ..params import MAX_MODES, HoistParams
from ..simulation.common import MAX_SAMPLES, automatic_compilation
from ..simulation.compiled import compiler_found
from ..profiles import scurve_profile, trapezoid_profile

SCHEMES = ("radau", "legendre")
MU_STRATEGIES = ("adaptive", "monotone")
#: IPOPT's globalisation (``line_search_method``): its filter, or the Chen-Goldfarb penalty function.
LINE_SEARCHES = ("filter", "cg-penalty")
# FATROP's structure detection needs the NLP declared stage by stage: with solver "fatrop" the
# variables are created per interval (state, then its collocation points and jerk) and every
# interval's constraints are added in order, the gap-closing one first.
SOLVERS = ("ipopt", "fatrop")
#: The fewest collocation intervals: the end conditions l, v, a = l_end, 0, 0 take three of the
#: intervals' jerks, so with fewer the NLP has no degree of freedom left.
MIN_INTERVALS = 3
#: The largest objective weight (w_theta, w_u, w_energy, w_jerk, w_hold, time_weight): the terms are
#: each divided by their S-curve value, so the weights are ratios, and beyond 1e6 one term leaves the
#: others no say; a weight of 1e300 made the solve fail after it had run.
MAX_WEIGHT = 1e6
#: The largest jerk bound (m/s^3), far above any winder's: the jerk variables are scaled by it, so a
#: bound of 1e20 leaves them at 1e-20 and the solve fails after it ran (None: no bound).
MAX_JERK = 1e6
#: The collocation points (trip and hold) from which the point functions are compiled when ``compiled``
#: is None: compiling takes some seconds once (then cached), and saves about 40 ms an iteration at 1,200.
COMPILED_POINTS = 1000
#: The output step (s) of the warm start: the internal model simulated along the initial profile.
WARM_START_DT = 0.005
#: The most NLP variables the planner builds (about 36 times the default problem's): memory and the
#: build and solve times grow with them.
MAX_VARIABLES = 1_000_000
STAGEWISE_SOLVERS = ("fatrop",)  # solvers that need the stage-by-stage declaration
#: How the NLP is declared: variables and constraints as whole blocks, or stage by stage (what
#: FATROP's structure detection reads; the same NLP in another order).
DECLARATIONS = ("blocks", "stages")
DERIVATIVES = ("chain_rule", "ad")
#: How a robust problem combines its scenarios' objectives: the worst case (epigraph: minimise t
#: subject to every scenario's normalised objective <= t) or their mean.
ROBUST_MODES = ("worst", "mean")


class OcpError(RuntimeError):
    """The NLP solver failed; ``stats`` holds its status, iterations and timings."""

    def __init__(self, message, stats):
        super().__init__(message)
        self.stats = stats


@dataclass(frozen=True)
class OcpOptions:
    """Options of :func:`optimize_profile` (validated; errors name the option and allowed values)."""

    duration: float = 45.0          # s, trip time (the initial guess when free_time)
    free_time: bool = False
    time_weight: float | None = None  # -, weight of T / T_ref, free time only (None: 1.0 there)
    jerk_max: float | None = 20.0   # m/s^3, None: unlimited
    ocp_modes: int = 3              # trial functions per cable field of the internal model
    ocp_guide_modes: int = 4        # sine modes per guiding cable of the internal model
    intervals: int = 225
    # 3 s of hold weighted 10x: the residual vibration in the objective, not only the energy at
    # arrival (docs/planner.md: without it residual_u1 doubles)
    hold: float = 3.0               # s, time after arrival kept in the NLP (l held at l_end, the
                                    # excitation continuing), so the objective sees the residual vibration;
                                    # rounded to whole intervals of T / intervals; 0: none
    w_hold: float = 10.0            # -, factor on the torsion and bounce integrands over the hold
    # Degree 5: degree 3 on 225 intervals of 0.2 s under-resolves the 0.5-2.7 Hz guide/torsion
    # modes of the internal model (collocation_check shows it).
    degree: int = 5
    scheme: str = "radau"
    solver: str = "ipopt"
    # "chain_rule": the solver gets the exact Jacobian and Hessian assembled from the collocation points'
    # own derivatives (fixed duration only); "ad": CasADi differentiates the whole NLP (free time, and
    # as the reference the chain rule is tested against)
    derivatives: str | None = None   # None: "chain_rule" where it applies, else "ad"
    # the solver on the condensed NLP: the collocation coordinates eliminated interval by interval
    # (planning.condensing), so the KKT system IPOPT factorises has a third of the rows, and FATROP's
    # stages shrink to the interval's states and profile; the same optimum. Needs the chain-rule
    # derivatives. None: where they apply
    condensed: bool | None = None
    # trip intervals per block of the condensed solve (IPOPT): the interval-start states inside a block
    # eliminated with its collocation coordinates, so the KKT system keeps the states of every span-th
    # stage; the same optimum. None: 1 for one scenario, planner.SCENARIO_SPAN for several
    span: int | None = None
    # the collocation point's residual, Jacobian and Hessian compiled to C (planning.compiled_points,
    # cached on disk; the condensed solve only, which never differentiates them). None: where it pays,
    # from COMPILED_POINTS collocation points on, if a C compiler is found and HOIST_OCP_COMPILED is not 0
    compiled: bool | None = None
    max_iter: int = 500
    # the iterations a warm-started solve may take: one that fails or needs more did not start near the
    # new optimum, and the plan is solved again from the S-curve (a cold solve of these problems takes
    # 35-70). None: no second solve (the warm start's failure is raised)
    warm_max_iter: int | None = 50
    tol: float = 1e-6
    mu_strategy: str | None = None  # IPOPT's barrier update (None: "adaptive", which solves the default
                                    # problem; monotone the turning sheave's more directly); IPOPT only
    # IPOPT's line search (LINE_SEARCHES); None: "cg-penalty" where a turning sheave excites the hoist,
    # else "filter" (filled in for the hoist by options_for). Under a turning sheave the excitation's
    # phase follows the rope travel, the constraints swing with the profile, and the filter cuts the steps
    # to a few per cent for a hundred iterations (docs/planner.md); IPOPT only
    line_search: str | None = None
    w_theta: float = 1.0
    w_u: float = 2.5                # -, the bounce term's weight (docs/planner.md: lam = 0.5's targets)
    w_energy: float = 1.0
    w_jerk: float = 1e-3
    # rad, bound on the torsion the objective penalises (|theta1|, or |theta(l)| for the
    # free-spinning swivel) at every collocation point of the trip and the hold; None: unbounded.
    # The objective is an integral; a bound caps the peak (docs/planner.md, lam = 0)
    theta_max: float | None = None
    robust: str | None = None       # several scenarios only: "worst" (None) or "mean" (ROBUST_MODES)
    # N, bounds on the internal model's axial force at the head sheave at every collocation point of
    # the trip and the hold (None: unbounded); force_min > 0 keeps the rope from going slack there
    force_max: float | None = None
    force_min: float | None = None
    verbose: bool = True
    declaration: str | None = None  # DECLARATIONS; None: "stages" for FATROP, else "blocks"

    def __post_init__(self):
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme = {self.scheme!r}: allowed values are {', '.join(map(repr, SCHEMES))}")
        if self.robust is not None and self.robust not in ROBUST_MODES:
            raise ValueError(f"robust = {self.robust!r}: allowed values are {', '.join(map(repr, ROBUST_MODES))}")
        if self.derivatives is None:
            chain = not self.free_time
            object.__setattr__(self, "derivatives", "chain_rule" if chain else "ad")
        if self.derivatives not in DERIVATIVES:
            raise ValueError(f"derivatives = {self.derivatives!r}: allowed values are "
                             f"{', '.join(map(repr, DERIVATIVES))}")
        if self.derivatives == "chain_rule" and self.free_time:
            raise ValueError("derivatives = 'chain_rule': only with a fixed duration (free_time = False); use "
                             "derivatives = 'ad'")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver = {self.solver!r}: allowed values are {', '.join(map(repr, SOLVERS))}")
        self._defaults_that_apply()
        if self.declaration is None:
            object.__setattr__(self, "declaration", "stages" if self.solver in STAGEWISE_SOLVERS else "blocks")
        if self.declaration not in DECLARATIONS:
            raise ValueError(f"declaration = {self.declaration!r}: allowed values are "
                             f"{', '.join(map(repr, DECLARATIONS))}")
        if self.solver in STAGEWISE_SOLVERS and self.declaration != "stages":
            raise ValueError(f"declaration = {self.declaration!r}: solver = {self.solver!r} needs declaration = 'stages'")
        self._condensed_where_it_applies()
        if self.solver == "fatrop" and self.free_time:
            raise ValueError("free_time = True: not with solver = 'fatrop' (its stage structure has no variable "
                             "shared by all stages); use solver = 'ipopt'")
        for name, lo in (("ocp_modes", 1), ("ocp_guide_modes", 1), ("intervals", MIN_INTERVALS), ("degree", 1),
                         ("max_iter", 1), ("warm_max_iter", 1)):
            value = getattr(self, name)
            if name == "warm_max_iter" and value is None:
                continue
            if not isinstance(value, int) or isinstance(value, bool) or value < lo:
                none = " (or None)" if name == "warm_max_iter" else ""
                raise ValueError(f"{name} = {value!r}: must be an integer >= {lo}{none}")
        for name in ("duration", "time_weight", "hold", "w_hold", "w_theta", "w_u", "w_energy", "w_jerk", "tol",
                     "jerk_max", "theta_max", "force_max", "force_min"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value)):
                raise ValueError(f"{name} = {value!r}: must be a finite number")
        if self.ocp_modes > MAX_MODES or self.ocp_guide_modes > MAX_MODES:
            raise ValueError(f"ocp_modes = {self.ocp_modes!r}, ocp_guide_modes = {self.ocp_guide_modes!r}: "
                             f"must be at most {MAX_MODES}")
        if not self.duration > 0:
            raise ValueError(f"duration = {self.duration!r} s: must be > 0")
        if not self.hold >= 0:
            raise ValueError(f"hold = {self.hold!r} s: must be >= 0")
        if self.hold > 0 and hold_intervals(self) == 0:
            raise ValueError(f"hold = {self.hold!r} s: shorter than half an interval (duration / intervals = "
                             f"{self.duration / self.intervals:.4g} s), so no interval of it would be kept; give 0 for "
                             "none, or more")
        if not self.tol > 0:
            raise ValueError(f"tol = {self.tol!r}: the solver's convergence tolerance, must be > 0")
        if self.jerk_max is not None and not 0 < self.jerk_max <= MAX_JERK:
            raise ValueError(f"jerk_max = {self.jerk_max!r} m/s^3: must be > 0 and at most {MAX_JERK:g} (or None "
                             "for no limit)")
        if self.theta_max is not None and not self.theta_max > 0:
            raise ValueError(f"theta_max = {self.theta_max!r} rad: must be > 0 (or None for no bound)")
        if self.force_max is not None and not self.force_max > 0:
            raise ValueError(f"force_max = {self.force_max!r} N: must be > 0 (or None for no bound)")
        if self.force_max is not None and self.force_min is not None and not self.force_min < self.force_max:
            raise ValueError(f"force_min = {self.force_min!r} N: must be below force_max = {self.force_max!r} N")
        if self.solver != "ipopt" and (self.force_max is not None or self.force_min is not None):
            raise ValueError(f"force_max, force_min: only with solver = 'ipopt' (not {self.solver!r})")
        for name in ("w_theta", "w_u", "w_energy", "w_jerk", "time_weight", "w_hold"):
            if getattr(self, name) is not None and not 0 <= getattr(self, name) <= MAX_WEIGHT:
                raise ValueError(f"{name} = {getattr(self, name)!r}: must be between 0 and {MAX_WEIGHT:g}")

    def _condensed_where_it_applies(self):
        """``condensed``: None becomes True with the chain rule and IPOPT (the block declaration) or
        FATROP (the stage declaration, which the condensed NLP keeps)."""
        declared = "stages" if self.solver in STAGEWISE_SOLVERS else "blocks"
        applies = self.derivatives == "chain_rule" and self.declaration == declared
        if self.condensed is None:
            object.__setattr__(self, "condensed", applies)
        if not isinstance(self.condensed, bool):
            raise ValueError(f"condensed = {self.condensed!r}: must be True, False or None (where it applies)")
        if self.condensed and not applies:
            raise ValueError(f"condensed = True: needs derivatives = 'chain_rule' and declaration = {declared!r} with "
                             f"solver = {self.solver!r} (not {self.derivatives!r}, {self.declaration!r})")
        if self.compiled is not None and not isinstance(self.compiled, bool):
            raise ValueError(f"compiled = {self.compiled!r}: must be True, False or None (where it pays)")
        if self.span is not None and (isinstance(self.span, bool) or not isinstance(self.span, numbers.Integral)
                                      or not 1 <= self.span <= self.intervals):
            raise ValueError(f"span = {self.span!r}: must be an integer from 1 to intervals = {self.intervals}, or None")
        if self.span not in (None, 1) and not (self.condensed and self.declaration == "blocks"):
            raise ValueError(f"span = {self.span}: only with the condensed solve of the block declaration "
                             "(condensed = True, solver = 'ipopt')")
        if self.compiled and not self.condensed:
            raise ValueError("compiled = True: only with the condensed solve (condensed = True), which never "
                             "differentiates the compiled point functions")

    def _defaults_that_apply(self):
        """An option that does nothing in the combination given is refused, never ignored; the
        defaults of the others filled in (time_weight with free time, mu_strategy for IPOPT)."""
        if self.time_weight is not None and not self.free_time:
            raise ValueError(f"time_weight = {self.time_weight!r}: weighs the trip time, so only with free_time = True")
        if self.free_time and self.time_weight is None:
            object.__setattr__(self, "time_weight", 1.0)
        if self.mu_strategy is not None and self.solver != "ipopt":
            raise ValueError(f"mu_strategy = {self.mu_strategy!r}: IPOPT's barrier update, not with solver = "
                             f"{self.solver!r}")
        if self.solver == "ipopt" and self.mu_strategy is None:
            object.__setattr__(self, "mu_strategy", "adaptive")
        if self.mu_strategy is not None and self.mu_strategy not in MU_STRATEGIES:
            raise ValueError(f"mu_strategy = {self.mu_strategy!r}: allowed values are "
                             f"{', '.join(map(repr, MU_STRATEGIES))}")
        if self.line_search is not None and self.solver != "ipopt":
            raise ValueError(f"line_search = {self.line_search!r}: IPOPT's globalisation, not with solver = "
                             f"{self.solver!r}")
        if self.line_search is not None and self.line_search not in LINE_SEARCHES:
            raise ValueError(f"line_search = {self.line_search!r}: allowed values are "
                             f"{', '.join(map(repr, LINE_SEARCHES))}")


def options_for(options: OcpOptions, models: list) -> OcpOptions:
    """``options`` with the defaults that depend on the hoist filled in, for a problem over ``models``
    (its scenarios' HoistParams): ``line_search`` (IPOPT) "cg-penalty" if any is excited by a turning
    sheave, else "filter"."""
    if options.solver != "ipopt" or options.line_search is not None:
        return options
    sheave = any(m.excitation == "sheave" for m in models)
    return dataclasses.replace(options, line_search="cg-penalty" if sheave else "filter")


def compiles_points(options: OcpOptions) -> bool:
    """Whether the collocation point's functions are compiled (``options.compiled``; None: the condensed
    solve of at least :data:`COMPILED_POINTS` points, a C compiler found, ``HOIST_OCP_COMPILED`` not 0)."""
    if options.compiled is not None:
        return options.compiled
    points = (options.intervals + hold_intervals(options)) * options.degree
    return (bool(options.condensed) and points >= COMPILED_POINTS and automatic_compilation()
            and compiler_found() is not None)


def minimum_duration(p: HoistParams, jerk_max: float | None, l0=None, l_end=None) -> float:
    """Shortest trip for the limits v_max, a_max (and jerk_max): trapezoid or S-curve."""
    if jerk_max is None:
        return float(trapezoid_profile(p, l0, l_end).arrival)
    return float(scurve_profile(p, jerk_max, l0=l0, l_end=l_end).arrival)


def internal_model_params(p: HoistParams, options: OcpOptions) -> HoistParams:
    """The optimizer's small model: enriched basis (static shapes in cable and guides)."""
    return p.replace(n=options.ocp_modes, n_guide=options.ocp_guide_modes, basis="enriched", guide_basis="auto",
                     rope="linear")


def hold_intervals(opt: OcpOptions) -> int:
    """The hold after arrival in whole intervals of the trip's length duration / intervals."""
    return int(round(opt.hold / (opt.duration / opt.intervals)))


def nlp_size(p: HoistParams, opt: OcpOptions, scenarios: int = 1) -> int:
    """The NLP's variable count, estimated before anything is built: per scenario the internal model's
    n_r reduced coordinates at (degree + 2) points of each interval of the trip and the hold (the
    node's positions and velocities, the collocation points' accelerations), and the shared profile's
    l, v, a and jerk per interval of the trip."""
    n_r = discretisation_for(internal_model_params(p, opt))[2].size - 4  # less the four constraints
    per_scenario = (opt.intervals + hold_intervals(opt)) * n_r * (opt.degree + 2) + 2 * n_r  # and the last node
    return scenarios * per_scenario + 4 * opt.intervals + 3


def check_problem(p: HoistParams, opt: OcpOptions, models=None):
    """Refuse before anything is built: an NLP larger than :data:`MAX_VARIABLES` (with the estimate),
    and sheave-force bounds that the start and the end at rest already break in any of ``models``
    (default ``[p]``; the scenarios' models of a robust problem): there the rope carries its static
    force (m + rho1 l) g whatever the profile."""
    models = [p] if models is None else list(models)
    size = nlp_size(p, opt, len(models))
    if size > MAX_VARIABLES:
        raise ValueError(f"the NLP would have about {size:,} variables ({len(models)} scenario(s) x "
                         f"{opt.intervals + hold_intervals(opt)} intervals of trip and hold x degree {opt.degree}), "
                         f"more than the {MAX_VARIABLES:,} allowed: use fewer intervals, a lower degree, a shorter "
                         "hold or fewer scenarios")
    samples = (opt.duration + opt.hold) / WARM_START_DT
    if samples + 1 > MAX_SAMPLES:
        raise ValueError(f"duration = {opt.duration!r} s, hold = {opt.hold!r} s: the warm start samples the internal "
                         f"model every {WARM_START_DT:g} s, {samples:.3g} samples, more than the {MAX_SAMPLES} a "
                         "simulation allows")
    for q in models:
        rest = static_sheave_force(q, [q.l0, q.l_end])
        if opt.force_max is not None and rest.max() > opt.force_max:
            raise ValueError(f"force_max = {opt.force_max!r} N: at rest the rope already carries {rest.max():.6g} N "
                             f"at the sheave (m = {q.m:g} kg, l = {max(q.l0, q.l_end):g} m), so no profile keeps it")
        if opt.force_min is not None and rest.min() < opt.force_min:
            raise ValueError(f"force_min = {opt.force_min!r} N: at rest the rope carries only {rest.min():.6g} N at "
                             f"the sheave (m = {q.m:g} kg, l = {min(q.l0, q.l_end):g} m), so no profile keeps it")
