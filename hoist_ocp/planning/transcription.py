"""Optimal hoisting profile by direct collocation.

One scenario's problem (solved by :mod:`.planner`, one or several at once), on N intervals of h = T / N:

* profile states l, v, a (m, m/s, m/s^2) at the interval starts and the jerk j (m/s^3) as a
  piecewise-constant control, so l is an exact cubic on each interval (the profile the
  simulators then follow, breakpoints at the interval boundaries);
* cable/bucket states xi = (q_i, qd_i) of the null-space ODE (Eq. 19) of a small internal model
  (enriched basis, ``ocp_modes`` cable modes, ``ocp_guide_modes`` guide modes plus the sleeve
  shape), collocated at the ``degree`` Radau or Legendre points of each interval.  The dynamics
  are imposed implicitly, ``MG xdot_p + CG qd_i + KG q_i - FG = 0`` at every collocation point,
  with the collocation derivative xdot: no matrix is inverted, so the NLP stays sparse.  Only the
  coordinates q_i are variables at the collocation points; their velocities are the collocation
  polynomial's derivative (the kinematic equations, linear, eliminated exactly), which takes a
  third of the rows and columns out of the KKT system.  The null-space ODE rather than the
  index-1 DAE: half the collocation variables (no q_dd, no multipliers), and its partition is
  regular for every swivel;
* the head-sheave excitation as the function it is: of time (fixed), of l, v, a (a turning sheave).

Constraints: l(0) = l0, l(T) = l_end, v = a = 0 at both ends, rest in static equilibrium at the
start, 0 <= v <= v_max lowering (<= 0 raising; at the nodes and interior collocation points),
|a| <= a_max, |j| <= jerk_max (optional), l between l0 and l_end.

With IPOPT and a fixed duration the NLP's Jacobian and Hessian are assembled by the chain rule
from the collocation points' own derivatives (:mod:`hoist_ocp.planning.chain_rule`; option
``derivatives``), not by CasADi's AD of the whole NLP graph: the same numbers (tested to 1e-12),
far cheaper per evaluation (docs/planner.md).

Objective (each term divided by its value along the warm-start S-curve, so the weights are
dimensionless relative importances; defaults in :class:`OcpOptions`):

* ``w_theta``: int theta1^2 dt (rad^2 s); for the free-spinning swivel int theta(l)^2 dt;
* ``w_u``: int (u1 - u1_qs(l, a))^2 dt (m^2 s), the dynamic part of the bucket bounce;
* ``w_energy``: the vibration energy left at arrival, 1/2 qd_i^T MG qd_i + 1/2 q_i^T KG q_i (J);
* ``w_jerk``: int j^2 dt (m^2/s^5);
* ``time_weight`` (free time only): T (s), in units of the S-curve's duration.

With ``hold`` > 0 the NLP continues that long past arrival (l = l_end, v = a = 0, the excitation
continuing, the cable states collocated on intervals of the same length); the torsion and bounce
integrals run over it too, their integrands multiplied by ``w_hold``.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model.rope import axial_force
from ..model.hoist import model_for, physical_vector
from ..model.modal import quasi_static_quadratic, quasi_static_value
from ..params import HoistParams
from ..profiles import Profile, ProfileError, from_jerk_segments, scurve_profile, shortest_time_text
from ..excitation import excitation_vector, fixed_terms, peak_angular_frequency, sheave_terms
from ..simulation.core import simulate
from .compiled_points import compiled_functions
from .splines import TaylorTable, taylor_derivatives, taylor_table
from .chain_rule import PointGroup
from .problem import (WARM_START_DT, OcpError, OcpOptions, hold_intervals, internal_model_params, compiles_points,
                      minimum_duration)
from .solution import OcpSolution


#: Where the planner reports its progress (one INFO record per iteration, with ``verbose``): the
#: library prints nothing itself; the command line shows these records on stderr.
LOGGER = logging.getLogger("hoist_ocp.planning")

def collocation(degree: int, scheme: str):
    """Collocation points tau (with tau_0 = 0), derivative matrix C, continuity D, quadrature B.

    For the Lagrange basis L_r on tau_0..tau_d: ``C[r, j] = L_r'(tau_j)`` (j = 1..d),
    ``D[r] = L_r(1)``, ``B[j] = int_0^1 L_j``.  Radau IIA includes tau_d = 1 (stiffly accurate,
    L-stable, order 2d - 1); Legendre (Gauss) has order 2d.
    """
    tau = np.append(0.0, ca.collocation_points(degree, scheme))
    d = degree
    C = np.zeros((d + 1, d + 1))
    D = np.zeros(d + 1)
    B = np.zeros(d + 1)
    for r in range(d + 1):
        poly = np.poly1d([1.0])
        for s in range(d + 1):
            if s != r:
                poly *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
        D[r] = poly(1.0)
        dpoly = np.polyder(poly)
        for j in range(d + 1):
            C[r, j] = dpoly(tau[j])
        B[r] = np.polyint(poly)(1.0)
    return tau, C[:, 1:], D, B[1:]



def output_rows(model, lam: float) -> np.ndarray:
    """Rows mapping xi = (q_i, qd_i) to (u1, theta1, theta(l)): u1 = u(1), theta1 = lam theta(1)."""
    u_end, theta_end = model.bucket_end_rows()
    return np.vstack([u_end, lam * theta_end, theta_end])


def table_span(lo: float, hi: float) -> tuple[float, float]:
    """The span of a spline table in l for the range [lo, hi]: widened by 1 % of the range (below by
    at most a quarter of lo, keeping l > 0), so that the NLP's iterates, which meet the bounds and the
    end conditions only up to round-off, stay inside the table."""
    margin = 0.01 * (hi - lo)
    return lo - min(margin, 0.25 * lo), hi + margin


def quasi_static_coefficients(p: HoistParams, lo: float, hi: float, a_max: float) -> TaylorTable:
    """The quasi-static bounce u1_qs(l, a) = A(l) + B(l) a + C(l) a^2 of the internal model as the
    :class:`.splines.TaylorTable` l -> (A, B, C) over the :func:`table_span` of [lo, hi] (49 points;
    the coefficients of :func:`hoist_ocp.model.modal.quasi_static_quadratic` through a = 0 and
    +-1.01 a_max, a span that holds the iterates, which meet the bound up to round-off)."""
    span = table_span(lo, hi)
    ls = np.linspace(*span, 49)
    return taylor_table("u1_qs_coefficients", ls, quasi_static_quadratic(p, ls, 1.01 * a_max), *span)


def quasi_static_table(p: HoistParams, lo: float, hi: float, a_max: float) -> ca.Function:
    """u1_qs(l, a) of the internal model as a Function [l; a] -> u1 (m) from
    :func:`quasi_static_coefficients`, l clamped to the table's span (:func:`table_span`)."""
    return quasi_static_function(quasi_static_coefficients(p, lo, hi, a_max))


def quasi_static_function(table: TaylorTable) -> ca.Function:
    """u1_qs as a Function [l; a] -> u1 (m) of its coefficients' table (:func:`quasi_static_coefficients`)."""
    la = ca.MX.sym("la", 2)
    return ca.Function("u1_qs", [la], [quasi_static_value(table.value(la[0]), la[1])])


def _warm_start(p_int, profile, t_end):
    """The internal model simulated along ``profile`` to ``t_end`` (output every 5 ms)."""
    return simulate(p_int, profile, t_end=float(t_end) + 1e-9, dt_out=WARM_START_DT, method="fixed")


def matrix_polynomial(model, phys, degree: int = 2):
    """MG, CG, KG, FG as polynomials in (v, a, ed, edd) with coefficients depending on l only.

    Returns (monomial exponents, coefficient Function l -> [c_alpha]), and checks at random
    points that the polynomial is exact (it is, of degree 2: 1, v, v^2, a, edd, v ed).
    """
    import itertools

    l, z = ca.SX.sym("l"), ca.SX.sym("z", 4)
    MG, CG, KG = model.reduced(l, z[0], z[1], z[2], z[3], phys)
    FG = model.forcing(l, z[0], z[1], z[2], z[3], phys)
    F = ca.vertcat(ca.vec(MG), ca.vec(CG), ca.vec(KG), FG)
    alphas, coeffs = [], []
    for alpha in itertools.product(range(degree + 1), repeat=4):
        if sum(alpha) > degree:
            continue
        d = F
        for i, k in enumerate(alpha):
            for _ in range(k):
                d = ca.jacobian(d, z[i])
        c = ca.substitute(d, z, ca.DM.zeros(4)) / float(np.prod([math.factorial(k) for k in alpha]))
        if c.nnz() and not ca.simplify(c).is_zero():
            alphas.append(alpha)
            coeffs.append(c)
    coeff_fn = ca.Function("drive_coefficients", [l], [ca.horzcat(*coeffs)])
    exact = ca.Function("drive_exact", [l, z], [F])
    rng = np.random.default_rng(0)
    for _ in range(4):
        lv, zv = rng.uniform(5.0, 240.0), rng.uniform(-1, 1, 4) * np.array([6.0, 2.0, 0.05, 0.6])
        ref = np.asarray(exact(lv, zv)).ravel()
        mono = np.array([np.prod(zv ** np.array(a)) for a in alphas])
        rec = np.asarray(coeff_fn(lv)) @ mono
        if np.abs(rec - ref).max() > 1e-9 * np.abs(ref).max():
            raise ValueError(f"the reduced matrices are not polynomials of degree {degree} in (v, a, ed, edd)")
    return alphas, coeff_fn


def interpolated_dynamics(model, phys, lo: float, hi: float, typical_drive, n_grid: int = 241, sheave=None,
                          compiled: bool = False):
    """The collocation residual with the l-dependence of MG, CG, KG, FG tabulated as cubic B-splines.

    The reduced matrices are exact polynomials in (v, a, ed, edd) (:func:`matrix_polynomial`); their
    coefficients depend on l alone and are smooth, so they are sampled once on Chebyshev-Lobatto
    points of [lo, hi] widened by :func:`table_span` (dense near the ends, where the stiffness ~ 1/l
    varies fastest), the lookup's argument clamped to that span (:func:`.splines.taylor_table`).  Each
    collocation point then costs a spline lookup instead of the full symbolic model: the NLP's
    derivatives are cheap to build and to evaluate.  Returns a :class:`CollocationPoint`: the
    residual Function (x, xd, drive) -> MG xd_p + CG qd + KG q - FG, its exact Jacobian and
    Lagrangian Hessian, and the worst interpolation error at the midpoints of the table relative to the
    largest term of the same matrix at the ``typical_drive`` magnitudes (v, a, ed, edd).

    ``sheave`` = (e_amp, D, phi0, l0) of a turning sheave (:func:`hoist_ocp.excitation.sheave_terms`):
    the point adds the sheave's (ed, edd) of its own (l, v, a) to the drive's (then zero), so that the
    mapped inputs stay affine in the decision variables (:mod:`.chain_rule`) and the derivatives
    include the excitation's dependence on the profile.

    ``compiled``: the residual's and its derivatives' SX Functions compiled to C
    (:mod:`.compiled_points`); the result then evaluates faster but cannot be differentiated by CasADi.
    """
    alphas, coeff_fn = matrix_polynomial(model, phys)
    Ni = model.n_reduced
    lo, hi = table_span(lo, hi)
    grid = lo + (hi - lo) * 0.5 * (1 - np.cos(np.pi * np.arange(n_grid) / (n_grid - 1)))
    table = np.stack([np.asarray(coeff_fn(x)) for x in grid])  # (n_grid, entries, monomials)
    # Size of each term at typical drive values, per matrix (MG, CG, KG, FG): entries below 1e-12
    # of their matrix's largest term are round-off (FG at rest, say) and are dropped.
    typical_z = np.asarray(typical_drive)
    weight = np.array([np.prod(typical_z ** np.array(a)) for a in alphas])
    block = np.minimum(np.arange(table.shape[1]) // (Ni * Ni), 3)
    size = np.abs(table).max(axis=0) * weight[None, :]  # (entries, monomials)
    block_scale = np.array([size[block == b].max() for b in range(4)])
    keep = size > 1e-12 * block_scale[block][:, None]
    rows, monos = np.nonzero(keep)
    values = table[:, rows, monos]  # (n_grid, n_kept)
    taylor = taylor_table("drive_coefficient_spline", grid, values, lo, hi)
    spline = taylor.value
    mids = 0.5 * (grid[1:] + grid[:-1])
    approx = np.asarray(spline.map(len(mids))(mids[None, :]))
    exact = np.stack([np.asarray(coeff_fn(x))[rows, monos] for x in mids], axis=1)
    rel = np.abs(approx - exact) * weight[monos][:, None] / block_scale[block[rows]][:, None]
    error = float(rel.max())
    # scatter matrices: F = sum_alpha z^alpha (P_alpha c)
    scatter = []
    for k in range(len(alphas)):
        sel = np.nonzero(monos == k)[0]
        scatter.append(ca.DM.triplet(rows[sel].tolist(), sel.tolist(), [1.0] * sel.size, keep.shape[0], len(rows)))
    # The residual is polynomial in (x, xd, z, c): SX; only the spline lookup c(l) is an MX call.
    x, xd = ca.SX.sym("x", 2 * Ni), ca.SX.sym("xd", 2 * Ni)
    z, c = ca.SX.sym("z", 4), ca.SX.sym("c", len(rows))
    F = 0
    for alpha, P in zip(alphas, scatter):
        mono = 1
        for i, k in enumerate(alpha):
            mono = mono * z[i] ** k if k else mono
        F = F + mono * ca.mtimes(P, c)
    n2 = Ni * Ni
    MG = ca.reshape(F[:n2], Ni, Ni)
    CG = ca.reshape(F[n2:2 * n2], Ni, Ni)
    KG = ca.reshape(F[2 * n2:3 * n2], Ni, Ni)
    FG = F[3 * n2:]
    force = ca.mtimes(MG, xd[Ni:]) + ca.mtimes(CG, x[Ni:]) + ca.mtimes(KG, x[:Ni]) - FG
    # (the kinematic part of xd - f(x) is no residual: the NLP makes the points' velocities the
    # collocation polynomial's derivative)
    residual = ca.Function("collocation_residual", [x, xd, z, c], [force])
    sx_functions = (residual, *point_derivative_functions(residual, Ni, len(rows), sheave is not None))
    residual, jac_sx, hess_sx = compiled_functions(sx_functions) if compiled else sx_functions
    xm, xdm, drive = ca.MX.sym("x", 2 * Ni), ca.MX.sym("xd", 2 * Ni), ca.MX.sym("drive", 5)
    fn = ca.Function("collocation_point", [xm, xdm, drive],
                     [residual(xm, xdm, drive_terms(drive, sheave), spline(drive[0]))], ["x", "xd", "drive"], ["force"])
    return CollocationPoint(fn, *_spline_derivatives(jac_sx, hess_sx, taylor, Ni, sheave), error)


@dataclass(frozen=True)
class CollocationPoint:
    """The collocation residual at one point and its exact derivatives (see :func:`interpolated_dynamics`).

    ``residual``: (x, xd, drive) -> force residual (Ni); ``jacobian``: u -> d force / du and
    ``hessian``: (u, mu) -> d2(mu^T force)/du2, with u = (x, xd, drive) stacked;
    ``error``: the spline tables' worst relative interpolation error.
    """

    residual: ca.Function
    jacobian: ca.Function
    hessian: ca.Function
    error: float


def drive_terms(drive, sheave=None):
    """(v, a, ed, edd) of the residual from a point's drive (l, v, a, ed, edd): as given, or with a
    turning sheave's excitation at (l, v, a) added (``sheave`` = (e_amp, D, phi0, l0))."""
    if sheave is None:
        return drive[1:]
    _, ed, edd = sheave_terms(*sheave, drive[0], drive[1], drive[2], sin=ca.sin, cos=ca.cos)
    return ca.vertcat(drive[1], drive[2], drive[3] + ed, drive[4] + edd)


def sheave_constants(p: HoistParams):
    """(e_amp, D, phi0, l0) of ``p``'s turning sheave (:func:`hoist_ocp.excitation.excitation_vector`), or
    None for the fixed excitation."""
    return tuple(float(x) for x in excitation_vector(p)) if p.excitation == "sheave" else None


def typical_drive(p: HoistParams):
    """The magnitudes (v, a, ed, edd) the spline table's error is weighed at (:func:`interpolated_dynamics`)."""
    w = peak_angular_frequency(p)
    return (p.v_max, p.a_max, p.e_amp * w, p.e_amp * w**2)


def collocation_point(p_int: HoistParams, model, phys, lo, hi, compiled: bool = False):
    """The :class:`CollocationPoint` of the internal model ``p_int`` over lengths [lo, hi] (``compiled``:
    see :func:`interpolated_dynamics`)."""
    return interpolated_dynamics(model, phys, lo, hi, typical_drive(p_int), sheave=sheave_constants(p_int),
                                 compiled=compiled)


def point_derivative_functions(residual, Ni, n_coeff, sheave: bool = False) -> tuple:
    """The residual's Jacobian and Lagrangian Hessian at one point as SX Functions of the point's
    inputs u, the spline's local Taylor coefficients and the turning sheave's constants s = (e_amp, D,
    phi0, l0) (``sheave``; else unread): (u, c0, c1, s) -> J and (u, c0, c1, c2, mu, s) -> H. No number
    of the hoist is in them, so one compiled copy serves every payload, phase and trip.

    The spline c(l) enters through its local Taylor polynomial in the offset e from the point's own
    length (:func:`.splines.taylor_derivatives`): exact first and second derivatives in l, with the
    structural nonzeros only (MG, CG, KG and the drive column).
    """
    n_in = 4 * Ni + 5
    u, e = ca.SX.sym("u", n_in), ca.SX.sym("e")
    c0, c1, c2 = (ca.SX.sym(name, n_coeff) for name in ("c0", "c1", "c2"))
    mu, s = ca.SX.sym("mu", Ni), ca.SX.sym("sheave", 4)
    constants = tuple(s[k] for k in range(4)) if sheave else None
    R = residual(u[:2 * Ni], u[2 * Ni:4 * Ni], drive_terms(u[4 * Ni:], constants), c0 + c1 * e + 0.5 * c2 * e**2)
    jac, hess = taylor_derivatives(R, u, e, 4 * Ni, mu)
    return (ca.Function("collocation_jacobian_sx", [u, c0, c1, s], [jac]),
            ca.Function("collocation_hessian_sx", [u, c0, c1, c2, mu, s], [hess]))


def _spline_derivatives(jac_sx, hess_sx, table, Ni, sheave=None) -> tuple:
    """The point Jacobian u -> J and Hessian (u, mu) -> H (:func:`point_derivative_functions`) with the
    spline's Taylor coefficients at the point's own l (``table``, a :class:`.splines.TaylorTable`) and
    the sheave's constants ``sheave`` (None: the fixed excitation); used by
    :mod:`hoist_ocp.planning.chain_rule`."""
    n_in = 4 * Ni + 5
    s = ca.DM(sheave if sheave is not None else (0.0,) * 4)
    um, mum = ca.MX.sym("u", n_in), ca.MX.sym("mu", Ni)
    # the Jacobian does not read c2: it is left out (its spline costs as much as c, c1)
    jacobian = ca.Function("collocation_point_jacobian", [um], [jac_sx(um, *table.first(um[4 * Ni]), s)], ["u"], ["jac"])
    hessian = ca.Function("collocation_point_hessian", [um, mum], [hess_sx(um, *table.second(um[4 * Ni]), mum, s)],
                          ["u", "mu"], ["hess"])
    return jacobian, hessian


def check_duration(p: HoistParams, opt: OcpOptions) -> float:
    """The shortest trip for the limits; ProfileError if ``opt.duration`` is below it."""
    t_min = minimum_duration(p, opt.jerk_max)
    if opt.duration < t_min * (1 - 1e-9):
        limit = f", jerk {opt.jerk_max:g} m/s^3" if opt.jerk_max else ""
        raise ProfileError(f"duration = {opt.duration!r} s: below the minimum {shortest_time_text(t_min)} s for "
                           f"v_max = {p.v_max:g} m/s, a_max = {p.a_max:g} m/s^2{limit}")
    return t_min


@dataclass
class ProblemData:
    """The problem's fixed data: the hoist, the options, the internal model and the collocation."""

    p: HoistParams
    opt: OcpOptions
    duration: float
    t_min: float
    p_int: HoistParams
    model: object
    phys: np.ndarray
    Ni: int
    nx: int
    N: int
    d: int
    tau: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    Bc: np.ndarray
    sgn: float
    lo: float
    hi: float
    h_g: float
    Nh: int


def setup_problem(p, opt, duration, t_min) -> ProblemData:
    p_int = internal_model_params(p, opt)
    model = model_for(p_int)
    tau, Cc, Dc, Bc = collocation(opt.degree, opt.scheme)
    h_g = duration / opt.intervals
    return ProblemData(p=p, opt=opt, duration=duration, t_min=t_min, p_int=p_int, model=model,
                    phys=physical_vector(p_int), Ni=model.n_reduced, nx=2 * model.n_reduced, N=opt.intervals,
                    d=opt.degree, tau=tau, Cc=Cc, Dc=Dc, Bc=Bc, sgn=1.0 if p.l_end > p.l0 else -1.0,
                    lo=min(p.l0, p.l_end), hi=max(p.l0, p.l_end), h_g=h_g,
                    Nh=hold_intervals(opt))  # hold intervals after arrival, of the same length h


def initial_guess(pb: ProblemData, guess_profile=None) -> dict:
    """The warm start: ``guess_profile`` (default: the S-curve of the same duration, jerk
    min(limit, 2 m/s^3), or the limit if that is too gentle for the duration) on the problem's
    grid, and the internal model simulated along it."""
    p, opt, duration, N, d, tau, h_g, Nh = pb.p, pb.opt, pb.duration, pb.N, pb.d, pb.tau, pb.h_g, pb.Nh
    jerk_guess = opt.jerk_max if opt.jerk_max else 1.0
    if guess_profile is None:
        try:
            guess_profile = scurve_profile(p, min(jerk_guess, 2.0), duration=duration)
        except ProfileError:
            guess_profile = scurve_profile(p, jerk_guess, duration=duration)
    t_nodes = duration * np.arange(N + 1) / N
    t_coll = h_g * (np.arange(N)[None, :] + tau[1:, None])  # (d, N)
    res = _warm_start(pb.p_int, guess_profile, duration + Nh * h_g)
    t_hold = duration + h_g * np.arange(1, Nh + 1)
    t_coll_hold = duration + h_g * (np.arange(Nh)[None, :] + tau[1:, None])  # (d, Nh)
    l_g, v_g, a_g = guess_profile.evaluate(t_nodes)[:3]
    return {"x_nodes": _warm_start_interp(res, pb.model, t_nodes),
            "x_coll": np.stack([_warm_start_interp(res, pb.model, t_coll[j]) for j in range(d)]),  # (d, nx, N)
            "x_hold": _warm_start_interp(res, pb.model, t_hold),
            "x_coll_hold": np.stack([_warm_start_interp(res, pb.model, t_coll_hold[j]) for j in range(d)]),
            "l": l_g, "v": v_g, "a": a_g, "j": np.diff(a_g) / (duration / N)}


def profile_start(pb: ProblemData, profile, guess: dict) -> dict:
    """Initial values in the form of :func:`initial_guess` from a warm start's profile (checked:
    :func:`check_warm_profile`), the internal model simulated along it; ``guess`` (the S-curve's) for
    None. (A solution's primal-dual point: :func:`.planner.block_starts`.)"""
    if profile is None:
        return guess
    check_warm_profile(pb, profile)
    return initial_guess(pb, profile)


def check_warm_profile(pb: ProblemData, profile):
    """A warm start's profile is of the problem's trip: TypeError if it is no Profile, ValueError if it
    arrives at another time (fixed duration) or runs between other lengths than l0 and l_end."""
    if not isinstance(profile, Profile):
        raise TypeError(f"warm_start: expected an OcpSolution or a Profile, got {type(profile).__name__}")
    if abs(profile.arrival - pb.duration) > 1e-6 * pb.duration and not pb.opt.free_time:
        raise ValueError(f"warm_start: the profile arrives at {profile.arrival:g} s, the problem's duration is "
                         f"{pb.duration:g} s")
    for name, want, got in (("l0", pb.p.l0, profile.l_start), ("l_end", pb.p.l_end, profile.l_final)):
        if abs(want - got) > 1e-6 * max(1.0, abs(want)):
            raise ValueError(f"warm_start: the profile's trip has {name} = {got:g} m, the model's {want:g} m")


def same_shape(values: dict, guess: dict) -> bool:
    """Whether initial values (the form of :func:`initial_guess`) fit the problem whose warm start is
    ``guess``: the same states, intervals, hold and collocation degree."""
    return (values["x_nodes"].shape == guess["x_nodes"].shape and values["x_hold"].shape == guess["x_hold"].shape
            and values["x_coll"].shape[::2] == guess["x_coll"].shape[::2])


@dataclass(frozen=True)
class Scales:
    """A scenario's scales and references, from its warm start: ``x`` the cable states' scales (their
    largest magnitudes); ``rows`` the output rows (u1, theta1, theta(l)) in the states, ``torsion_row``
    the penalised torsion's (theta1, or theta(l) for the free-spinning swivel), ``u1_qs`` the
    quasi-static bounce u1_qs(l, a) (m) as a Function [l; a] -> u1 and ``u1_qs_coefficients`` its
    coefficients' table (:func:`quasi_static_coefficients`); the objective terms' values along the warm start, their
    references: ``theta`` (rad^2 s), ``u`` (m^2 s), ``energy`` (J), ``jerk`` (m^2/s^5); ``MG_end``,
    ``KG_end`` the mass and stiffness matrices at l_end (the arrival energy's)."""

    x: np.ndarray
    rows: np.ndarray
    u1_qs: ca.Function
    u1_qs_coefficients: TaylorTable
    torsion_row: int
    theta: float
    u: float
    energy: float
    jerk: float
    MG_end: np.ndarray
    KG_end: np.ndarray


def scaling(pb: ProblemData, guess: dict) -> Scales:
    """Scales of the states from the warm start, and the objective terms' references along it."""
    p, model, Ni, h_g = pb.p, pb.model, pb.Ni, pb.h_g
    x_nodes = guess["x_nodes"]
    x_scale = np.maximum(np.abs(x_nodes).max(axis=1), 1e-6 * max(1.0, np.abs(x_nodes).max()))
    rows = output_rows(model, pb.p_int.lam)
    u1_qs_table = quasi_static_coefficients(pb.p_int, pb.lo, pb.hi, p.a_max)
    u1_qs_fn = quasi_static_function(u1_qs_table)
    out_g = rows @ x_nodes
    qs_g = np.asarray(u1_qs_fn(np.vstack([guess["l"], guess["a"]]))).ravel()
    torsion_row = 1 if p.lam > 0 else 2
    MG_end, _, KG_end = (np.asarray(m) for m in model.reduced(p.l_end, 0, 0, 0, 0, pb.phys))
    xe = x_nodes[:, -1]
    return Scales(x=x_scale, rows=rows, u1_qs=u1_qs_fn, u1_qs_coefficients=u1_qs_table, torsion_row=torsion_row,
                  theta=max(float(np.sum(out_g[torsion_row] ** 2) * h_g), 1e-12),
                  u=max(float(np.sum((out_g[0] - qs_g) ** 2) * h_g), 1e-12),
                  energy=max(0.5 * xe[Ni:] @ MG_end @ xe[Ni:] + 0.5 * xe[:Ni] @ KG_end @ xe[:Ni], 1e-12),
                  jerk=max(float(np.sum(guess["j"]**2) * h_g), 1e-12), MG_end=MG_end, KG_end=KG_end)


@dataclass
class Variables:
    """The NLP's variables and their unscaled forms. X: cable state (q_i, qd_i) at interval starts;
    XC[j]: the coordinates q_i alone at collocation point j of every interval (the velocities there
    are the collocation polynomial's derivative: the kinematic equations, linear, eliminated
    exactly); S: (l, v, a) at interval starts, scaled by (l range, v_max, a_max); Jk: the jerk per
    interval, scaled; XH, XCH[j]: the same for the hold intervals."""

    opti: object
    stagewise: bool
    X: object
    XC: list
    S: object
    Jk: object
    XH: object
    XCH: list
    stage_vars: object
    T: object
    h: object
    xs: object
    s_scale: object
    j_scale: float
    Xp: object
    q_scale: object
    Sp: object
    Jp: object
    condensed: object = None  # the condensed solve (OptiCondensed), when one is set up


def declare_variables(pb: ProblemData, sc: Scales) -> Variables:
    opt, p = pb.opt, pb.p
    opti = ca.Opti()
    stagewise = opt.declaration == "stages"
    X, XC, S, Jk, XH, XCH, stage_vars = _declare(opti, pb.nx, pb.Ni, pb.d, pb.N, pb.Nh, stagewise)
    T = opti.variable() if opt.free_time else pb.duration
    xs = ca.DM(sc.x)
    s_scale = ca.DM([max(pb.hi, 1.0), p.v_max, p.a_max])
    j_scale = opt.jerk_max if opt.jerk_max else 10.0
    return Variables(opti=opti, stagewise=stagewise, X=X, XC=XC, S=S, Jk=Jk, XH=XH, XCH=XCH, stage_vars=stage_vars,
                      T=T, h=T / pb.N, xs=xs, s_scale=s_scale, j_scale=j_scale, Xp=ca.diag(xs) @ X,
                      q_scale=ca.diag(xs[:pb.Ni]), Sp=ca.diag(s_scale) @ S, Jp=j_scale * Jk)


@dataclass
class Dynamics:
    """The profile's cubic per interval (S_next), the collocated dynamics (force, its unscaled
    force_raw, the mapped point Function), the collocation states, the continuity (X_next,
    XH_next), v at the interior collocation points (v_points), and the points' inputs."""

    S_next: object
    point: object
    force_raw: object
    force: object
    v_points: list
    XCp: list
    XCHp: list
    X_next: object
    XH_next: object
    Xall: object
    XDall: object
    Dall: object


def collocate_dynamics(pb: ProblemData, sc: Scales, var: Variables, point=None) -> Dynamics:
    """The collocated dynamics; ``point``: the :class:`CollocationPoint` of this internal model if
    already built (it depends on the model and a turning sheave, not on the fixed excitation)."""
    N, Nh, d, h = pb.N, pb.Nh, pb.d, var.h
    Sp, Jp, xs = var.Sp, var.Jp, var.xs
    l_k, v_k, a_k = Sp[0, :N], Sp[1, :N], Sp[2, :N]
    # profile: exact cubic per interval (scaled next state)
    S_next = ca.vertcat(l_k + v_k * h + a_k * h**2 / 2 + Jp * h**3 / 6, v_k + a_k * h + Jp * h**2 / 2,
                        a_k + Jp * h) / ca.repmat(var.s_scale, 1, N)
    # dynamics at the collocation points, vectorised over all intervals with one mapped Function
    point = point or collocation_point(pb.p_int, pb.model, pb.phys, pb.lo, pb.hi, compiles_points(pb.opt))
    MG0, _, KG0 = (np.asarray(m) for m in pb.model.reduced(0.5 * (pb.lo + pb.hi), 0, 0, 0, 0, pb.phys))
    # row scaling: each force equation in units of its inertial and elastic force at the scale, times
    # h, so that every residual is O(1)
    x_scale, Ni = sc.x, pb.Ni
    row_dyn = pb.h_g / (np.abs(np.diag(MG0)) * x_scale[Ni:] + np.abs(np.diag(KG0)) * x_scale[:Ni] * pb.h_g)
    XCp = _collocation_states(var.Xp[:, :N], [var.q_scale @ xc for xc in var.XC], pb.Cc, h)
    # hold after arrival: l = l_end, v = a = 0, the excitation continuing
    XHp = ca.diag(xs) @ var.XH
    ZH0 = ca.horzcat(var.Xp[:, N], XHp[:, :Nh - 1]) if Nh else None
    XCHp = _collocation_states(ZH0, [var.q_scale @ xc for xc in var.XCH], pb.Cc, h) if Nh else []
    cols_x, cols_xd, cols_drive, v_points = _collocation_columns(pb, var, (l_k, v_k, a_k), XCp, ZH0, XCHp)
    Xall, XDall, Dall = ca.horzcat(*cols_x), ca.horzcat(*cols_xd), ca.horzcat(*cols_drive)
    force_raw = point.residual.map((N + Nh) * d)(Xall, XDall, Dall)  # unscaled
    # continuity: the interval's polynomial at tau = 1, in scaled variables
    X_next = (float(pb.Dc[0]) * var.Xp[:, :N] + sum(float(pb.Dc[r]) * XCp[r - 1] for r in range(1, d + 1))) \
        / ca.repmat(xs, 1, N)
    ZH = [ZH0] + XCHp if Nh else []
    XH_next = sum(float(pb.Dc[r]) * ZH[r] for r in range(d + 1)) / ca.repmat(xs, 1, Nh) if Nh else None
    return Dynamics(S_next=S_next, point=point, force_raw=force_raw, force=ca.diag(ca.DM(row_dyn)) @ force_raw,
                     v_points=v_points, XCp=XCp, XCHp=XCHp, X_next=X_next, XH_next=XH_next, Xall=Xall, XDall=XDall,
                     Dall=Dall)


def _collocation_columns(pb, var, node_profile, XCp, ZH0, XCHp):
    """The inputs of the mapped dynamics, point by point: the collocation states, their
    derivatives and the drive (l, v, a, ed, edd), trip then hold for each collocation point j;
    and v (scaled by v_max) at the interior collocation points, where v is quadratic between
    nodes and its node bounds alone would let it overshoot. Radau's last point is the next node
    (bounded already; at arrival fixed by an equality, which a bound on the same value would make
    degenerate)."""
    p, N, Nh, d, h, tau, Cc = pb.p, pb.N, pb.Nh, pb.d, var.h, pb.tau, pb.Cc
    l_k, v_k, a_k = node_profile
    e_amp, w = p.e_amp, p.e_omega
    sheave = pb.p_int.excitation == "sheave"  # then the point adds the excitation (drive_terms)
    Z = [var.Xp[:, :N]] + XCp
    ZH = [ZH0] + XCHp if Nh else []
    cols_x, cols_xd, cols_drive, v_points = [], [], [], []
    for j in range(d):
        xdot = sum(float(Cc[r, j]) * Z[r] for r in range(d + 1)) / h
        th = tau[1 + j] * h
        lj = l_k + v_k * th + a_k * th**2 / 2 + var.Jp * th**3 / 6
        vj = v_k + a_k * th + var.Jp * th**2 / 2
        aj = a_k + var.Jp * th
        tj = (ca.DM(np.arange(N)).T + tau[1 + j]) * h
        _, ed, edd = (0, ca.DM.zeros(1, N), ca.DM.zeros(1, N)) if sheave else \
            fixed_terms(e_amp, w, ca.sin(w * tj), ca.cos(w * tj))
        cols_x.append(XCp[j])
        cols_xd.append(xdot)
        cols_drive.append(ca.vertcat(lj, vj, aj, ed, edd))
        if tau[1 + j] < 1 - 1e-12:
            v_points.append(vj / p.v_max)
        if Nh:
            th_hold = var.T + (ca.DM(np.arange(Nh)).T + tau[1 + j]) * h
            cols_x.append(XCHp[j])
            cols_xd.append(sum(float(Cc[r, j]) * ZH[r] for r in range(d + 1)) / h)
            _, ed_h, edd_h = (0, ca.DM.zeros(1, Nh), ca.DM.zeros(1, Nh)) if sheave else \
                fixed_terms(e_amp, w, ca.sin(w * th_hold), ca.cos(w * th_hold))
            cols_drive.append(ca.vertcat(p.l_end * ca.DM.ones(1, Nh), ca.DM.zeros(2, Nh), ed_h, edd_h))
    return cols_x, cols_xd, cols_drive, v_points


def constraint_builders(pb, sc, var, dy):
    """The constraint builders: the profile's bounds at the interior nodes (cols), v between the
    nodes, |torsion| <= theta_max at the collocation points, and the start and final conditions.
    Bounds are on the interior nodes only: the end values are fixed by equalities, and an equality
    holding a variable on its own bound makes the interior-point KKT system degenerate."""
    opti, S, p, opt = var.opti, var.S, pb.p, pb.opt
    v_lo, v_hi = (0, 1) if pb.sgn > 0 else (-1, 0)

    def stage(cols):
        return [opti.bounded(pb.lo / var.s_scale[0], S[0, cols], pb.hi / var.s_scale[0]),
                opti.bounded(v_lo, S[1, cols], v_hi), opti.bounded(-1, S[2, cols], 1)]

    def speed(cols):
        return [opti.bounded(v_lo, ca.horzcat(*[vp[:, cols] for vp in dy.v_points]), v_hi)] if dy.v_points else []

    def torsion(trip, held):
        if opt.theta_max is None:
            return []
        row = ca.sparsify(ca.DM(sc.rows[sc.torsion_row])).T / opt.theta_max  # scaled: the bound is +-1
        points = [row @ xc[:, trip] for xc in dy.XCp] + ([row @ xc[:, held] for xc in dy.XCHp] if pb.Nh else [])
        return [opti.bounded(-1, ca.horzcat(*points), 1)]

    start = [var.Sp[:, 0] == ca.DM([p.l0, 0.0, 0.0]), var.X[:, 0] == 0]  # at rest in static equilibrium (q = 0)
    final = [var.Sp[:, pb.N] == ca.DM([p.l_end, 0.0, 0.0])]
    timing = [opti.bounded(pb.t_min, var.T, 3 * pb.duration)] if opt.free_time else []
    return stage, speed, torsion, start, final, timing


def dynamics_rows(var, dy) -> list:
    """Add the collocated dynamics of one scenario; [(its collocation coordinates, their rows in g)]."""
    first = var.opti.ng
    var.opti.subject_to(dy.force == 0)
    return [(var.XC + var.XCH, range(first, var.opti.ng))]


def sheave_force_bounds(pb, var, dy) -> list:
    """force_min <= N(0) <= force_max at every collocation point of the trip and the hold, N(0) the
    internal model's axial force at the head sheave, (m + rho1 l) g + (Q1 u_xi(0) + Q23 theta_xi(0)) / l
    (:mod:`hoist_ocp.model.forces`); the constraints are added, the returned list holds their
    :class:`PointGroup` for the chain rule (empty without bounds)."""
    opt = pb.opt
    if opt.force_max is None and opt.force_min is None:
        return []
    p, nx = pb.p_int, pb.nx
    U = ca.vertcat(dy.Xall, dy.XDall, dy.Dall)
    u, mu = ca.SX.sym("u", U.shape[0]), ca.SX.sym("mu", 1)
    strain = ca.DM(pb.model.cable_slope_rows(0.0)) @ u[:nx]
    scale = (p.m + p.rho1 * pb.hi) * p.g  # the largest static sheave force: the constraints O(1)
    force = axial_force(p.m, p.rho1, p.g, p.Q1, p.Q23, u[2 * nx], strain[0], strain[1], 0.0) / scale
    fn = ca.Function("sheave_force", [u], [force])
    jac = ca.Function("sheave_force_jacobian", [u], [ca.jacobian(force, u)])
    hess = ca.Function("sheave_force_hessian", [u, mu], [ca.hessian(mu * force, u)[0]])
    out = fn.map(U.shape[1])(U)
    lo = -ca.inf if opt.force_min is None else opt.force_min / scale
    hi = ca.inf if opt.force_max is None else opt.force_max / scale
    var.opti.subject_to(var.opti.bounded(lo, out, hi))
    return [PointGroup(U, (out,), jac, hess)]


def quadrature_weights(pb, var):
    """(1, points): the collocation quadrature weight of every point of the mapped call (trip, then
    hold per collocation point, as :func:`_collocation_columns` orders them), times w_hold over the hold."""
    opt, N, Nh, d = pb.opt, pb.N, pb.Nh, pb.d
    return ca.horzcat(*[float(pb.Bc[j]) * factor * ca.DM.ones(1, n_cols) for j in range(d) for n_cols, factor in
                        (((N, 1.0), (Nh, opt.w_hold)) if Nh else ((N, 1.0),))]) * var.h


def objective_integrands(pb, sc, u_pt, qs) -> list:
    """The objective's integrated terms at one point u = (x, xd, drive), each as (integrand, factor):
    (theta row . x)^2 (the penalised torsion), factor w_theta / its reference; (u1 row . x -
    u1_qs(l, a))^2 (the dynamic bounce), factor w_u / its reference (the references: the integrals
    along the warm start, :func:`scaling`); ``qs`` the quasi-static coefficients (A, B, C) at the
    point's length (:func:`quasi_static_coefficients`). An objective term integrated over the trip
    and the hold is added here, and nowhere else (:mod:`.planner` builds every scenario's J_s from
    this list, :func:`objective_point_functions` its derivatives)."""
    nx, opt = pb.nx, pb.opt
    out_pt = ca.sparsify(ca.DM(sc.rows)) @ u_pt[:nx]  # sparse: the rows read coordinates only, no velocities
    bounce = out_pt[0] - quasi_static_value(qs, u_pt[2 * nx + 2])
    return [(out_pt[sc.torsion_row] ** 2, opt.w_theta / sc.theta), (bounce ** 2, opt.w_u / sc.u)]


@dataclass(frozen=True)
class ObjectivePoint:
    """The objective's integrands at one point u (:func:`objective_integrands`) as MX Functions:
    ``integrands`` u -> phi (n_terms), ``jacobian`` u -> dphi/du, ``weighted`` (u, c) -> c . phi,
    ``hessian`` (u, c) -> d2 (c . phi) / du2; ``factors`` the terms' factors."""

    integrands: ca.Function
    jacobian: ca.Function
    weighted: ca.Function
    hessian: ca.Function
    factors: tuple


def objective_point_functions(pb, sc) -> ObjectivePoint:
    """The :class:`ObjectivePoint` of a scenario: the integrands in SX, their exact derivatives through
    the quasi-static table's Taylor coefficients at the point's length (:func:`.splines.taylor_derivatives`,
    as for the collocation residual), the table looked up once per point."""
    n_in, l_index = 2 * pb.nx + 5, 2 * pb.nx
    u, e = ca.SX.sym("u", n_in), ca.SX.sym("e")
    c0, c1, c2 = (ca.SX.sym(name, 3) for name in ("c0", "c1", "c2"))
    terms = objective_integrands(pb, sc, u, c0 + c1 * e + 0.5 * c2 * e**2)
    phi = ca.vertcat(*[term for term, _ in terms])
    c = ca.SX.sym("c", phi.shape[0])
    jac, hess = taylor_derivatives(phi, u, e, l_index, c)
    phi_sx = ca.Function("objective_integrands_sx", [u, c0], [ca.substitute(phi, e, 0)])
    jac_sx = ca.Function("objective_integrands_jacobian_sx", [u, c0, c1], [jac])
    hess_sx = ca.Function("objective_point_hessian_sx", [u, c0, c1, c2, c], [hess])
    table = sc.u1_qs_coefficients
    um, cm = ca.MX.sym("u", n_in), ca.MX.sym("c", phi.shape[0])
    value = phi_sx(um, table.value(um[l_index]))
    return ObjectivePoint(
        integrands=ca.Function("objective_integrands", [um], [value]),
        jacobian=ca.Function("objective_integrands_jacobian", [um], [jac_sx(um, *table.first(um[l_index]))]),
        weighted=ca.Function("objective_point", [um, cm], [ca.dot(cm, value)]),
        hessian=ca.Function("objective_point_hessian", [um, cm], [hess_sx(um, *table.second(um[l_index]), cm)]),
        factors=tuple(factor for _, factor in terms))


def arrival_energy(pb, sc, xe):
    """The internal model's vibration energy 1/2 qd^T MG qd + 1/2 q^T KG q (J) in the state ``xe`` at l_end."""
    Ni = pb.Ni
    return 0.5 * ca.mtimes([xe[Ni:].T, sc.MG_end, xe[Ni:]]) + 0.5 * ca.mtimes([xe[:Ni].T, sc.KG_end, xe[:Ni]])


def set_initial_values(pb, guess, sc, var):
    """The warm start as the initial values (scaled)."""
    d, N, Nh, Ni, x_scale, opti = pb.d, pb.N, pb.Nh, pb.Ni, sc.x, var.opti
    X0 = guess["x_nodes"] / x_scale[:, None]
    XC0 = [guess["x_coll"][j][:Ni] / x_scale[:Ni, None] for j in range(d)]
    S0 = np.vstack([guess["l"], guess["v"], guess["a"]]) / np.asarray(var.s_scale)
    J0 = guess["j"] / var.j_scale
    XH0 = guess["x_hold"] / x_scale[:, None] if Nh else None
    XCH0 = [guess["x_coll_hold"][j][:Ni] / x_scale[:Ni, None] for j in range(d)] if Nh else None
    if not var.stagewise:
        opti.set_initial(var.X, X0)
        for j in range(d):
            opti.set_initial(var.XC[j], XC0[j])
        opti.set_initial(var.S, S0)
        opti.set_initial(var.Jk, J0)
        if Nh:
            opti.set_initial(var.XH, XH0)
            for j in range(d):
                opti.set_initial(var.XCH[j], XCH0[j])
    else:  # Opti sets initial values on variables, not on the blocks assembled from them
        states, controls = var.stage_vars
        for k in range(N + Nh + 1):
            opti.set_initial(states[k], np.concatenate([X0[:, k], S0[:, k]]) if k <= N else XH0[:, k - N - 1])
            if k < N:
                opti.set_initial(controls[k], np.concatenate([XC0[j][:, k] for j in range(d)] + [[J0[k]]]))
            elif k < N + Nh:
                opti.set_initial(controls[k], np.concatenate([XCH0[j][:, k - N] for j in range(d)]))
    if pb.opt.free_time:
        opti.set_initial(var.T, pb.duration)


def regularized_iterations(stats: dict) -> int | None:
    """IPOPT's iterations whose KKT matrix had the wrong inertia (a Hessian shift delta_x > 0 was
    added and the matrix factorised again, so each costs one or more extra factorisations); None
    where the solver reports no per-iteration record (FATROP)."""
    record = stats.get("iterations")
    sizes = record.get("regularization_size") if isinstance(record, dict) else None
    return None if sizes is None else int(np.count_nonzero(np.asarray(sizes, dtype=float) > 0))


def solve_nlp(pb, var, objective, built, started, interp_error):
    """Solve (the objective ``objective``); (the solution or the last iterate, the statistics). Raises
    OcpError on failure."""
    opt, opti = pb.opt, var.opti
    try:
        with _stdout_to_stderr() if var.stagewise and opt.verbose else contextlib.nullcontext(), \
                interrupt_noted() as interrupted:
            try:
                sol, stats = var.condensed.solve() if var.condensed is not None else (opti.solve(), None)
                if stats is not None and not stats.get("success", False):
                    raise CondensedFailure(sol, stats)
            finally:
                if interrupted:  # Ctrl-C reached CasADi, which ended the solve: it is an interrupt, not a failure
                    raise KeyboardInterrupt
        stats = stats if stats is not None else opti.stats()
        status, success = stats.get("return_status", "ok"), True
        if not isinstance(status, str):  # FATROP reports an integer code, 0 on success
            status = f"Solve_Succeeded (fatrop code {status})"
    except CondensedFailure as failure:
        sol, stats = failure.args
        objective_value = float(sol.value(objective))
        status, success = stats.get("return_status", "failed"), False
    except RuntimeError as exc:
        try:  # the solver ran and failed: its statistics exist
            stats = opti.stats()
            sol, objective_value = opti.debug, float(opti.debug.value(objective))
        except RuntimeError:  # it could not start (set-up error): no statistics
            stats, objective_value = {}, float("nan")
        status, success = stats.get("return_status", str(exc).strip().splitlines()[-1]), False
    if success:
        objective_value = float(sol.value(objective))
    info = {"solver": opt.solver, "derivatives": opt.derivatives, "condensed": opt.condensed,
            "line_search": opt.line_search, "status": status,
            "success": success,
            "iterations": int(stats.get("iter_count", -1)), "regularized_iterations": regularized_iterations(stats),
            "solve_time": time.perf_counter() - started - built,
            "build_time": built, "objective": objective_value,
            "variables": int(opti.nx), "constraints": int(opti.ng),
            "interpolation_error": interp_error, "hold": pb.Nh * pb.duration / pb.N,
            "timings": {k[7:]: float(val) for k, val in stats.items() if k.startswith("t_wall_")},
            "condensing": stats.get("condensing")}  # the condensed solve's evaluation counts and times
    if not success:
        raise OcpError(f"{opt.solver} failed: {status} after {info['iterations']} iterations", info)
    return sol, info


class CondensedFailure(Exception):
    """The condensed solve ended without success: (its last iterate's values, its statistics)."""


def extract_solution(pb, sc, var, sol, info) -> OcpSolution:
    """The optimal profile and the internal model's predictions at the interval ends."""
    p, N, Nh, nx, rows, u1_qs_fn = pb.p, pb.N, pb.Nh, pb.nx, sc.rows, sc.u1_qs
    Tval = float(sol.value(var.T)) if pb.opt.free_time else pb.duration
    Sv = np.asarray(sol.value(var.Sp))
    Jv = np.atleast_1d(np.asarray(sol.value(var.Jp))).ravel()
    Xv = np.asarray(sol.value(var.Xp))
    hv = Tval / N
    profile = from_jerk_segments(p.l0, [(hv, float(Sv[2, k]), float(Jv[k])) for k in range(N)], "optimized")
    out_v = rows @ Xv
    predicted = {"t": Tval * np.arange(N + 1) / N, "l": Sv[0], "v": Sv[1], "a": Sv[2], "jerk": np.append(Jv, 0.0),
                 "u1": out_v[0], "theta1": out_v[1], "theta_end": out_v[2],
                 "u1_qs": np.asarray(u1_qs_fn(np.vstack([Sv[0], Sv[2]]))).ravel()}
    if Nh:  # the hold after arrival, at its interval ends
        XHp = ca.diag(var.xs) @ var.XH
        out_h = rows @ np.atleast_2d(np.asarray(sol.value(XHp))).reshape(nx, Nh)
        predicted["hold"] = {"t": Tval + hv * np.arange(1, Nh + 1), "u1": out_h[0], "theta1": out_h[1],
                             "theta_end": out_h[2],
                             "u1_qs": np.asarray(u1_qs_fn(np.vstack([np.full(Nh, p.l_end), np.zeros(Nh)]))).ravel()}
    return OcpSolution(profile=profile, predicted=predicted, stats=info, options=pb.opt, params=p,
                       iterate=solution_values(pb, var, sol))


def solution_values(pb, var, sol) -> dict:
    """The solution in the form of :func:`initial_guess` (unscaled), and its constraint multipliers:
    what a warm start from it sets (:func:`.planner.block_starts`)."""
    N, Nh, d, nx = pb.N, pb.Nh, pb.d, pb.nx

    def value(expr, shape):
        return np.asarray(sol.value(expr), dtype=float).reshape(shape, order="F")

    values = {"x_nodes": value(var.Xp, (nx, N + 1)),
              "x_coll": np.stack([value(var.q_scale @ xc, (pb.Ni, N)) for xc in var.XC]),
              "x_hold": value(ca.diag(var.xs) @ var.XH, (nx, Nh)) if Nh else np.zeros((nx, 0)),
              "x_coll_hold": (np.stack([value(var.q_scale @ xc, (pb.Ni, Nh)) for xc in var.XCH]) if Nh
                              else np.zeros((d, pb.Ni, 0))),
              "l": value(var.Sp[0, :], (N + 1,)), "v": value(var.Sp[1, :], (N + 1,)), "a": value(var.Sp[2, :], (N + 1,)),
              "j": value(var.Jp, (N,))}
    return {"values": values, "lam_g": np.asarray(sol.value(var.opti.lam_g), dtype=float).ravel()}


def interrupt_noted():
    """A context in which a SIGINT (Ctrl-C) is noted in the list it yields (then raised as usual): the
    solver's C++ catches the KeyboardInterrupt and reports a failure, so the caller re-raises it from
    the note. The warning line CasADi writes for it is left out of stderr."""
    return _InterruptNote()


class _InterruptNote:
    def __enter__(self):
        self.seen, self.previous, self.stderr = [], None, sys.stderr
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._handler)
            sys.stderr = _WithoutInterruptWarning(self.stderr)
        return self.seen

    def _handler(self, signum, frame):
        self.seen.append(signum)
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
            if isinstance(sys.stderr, _WithoutInterruptWarning):
                sys.stderr.close_lines()
                sys.stderr = self.stderr
        return False


class _WithoutInterruptWarning:
    """A text stream passing every line on but CasADi's warning about the interrupt it caught (which
    CasADi writes in pieces: lines are kept until complete)."""

    def __init__(self, stream):
        self.stream, self.pending = stream, ""

    def write(self, text):
        *lines, self.pending = (self.pending + text).split("\n")
        for line in lines:
            if "KeyboardInterruptException" not in line:
                self.stream.write(line + "\n")
        return len(text)

    def close_lines(self):
        if self.pending and "KeyboardInterruptException" not in self.pending:
            self.stream.write(self.pending)
        self.pending = ""

    def __getattr__(self, name):
        return getattr(self.stream, name)


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send the C-level stdout (FATROP's iteration log) to stderr, where solver progress goes."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        libc.fflush(None)  # what the solver left in C's stdout buffer belongs to stderr too
        os.dup2(saved, 1)
        os.close(saved)


def _declare(opti, nx, nq, d, N, Nh, stagewise):
    """The NLP's variables (X, XC, S, Jk, XH, XCH) as blocks, and the per-stage states.

    X, XH: cable states (nx = 2 nq rows); XC[j], XCH[j]: coordinates at collocation point j (nq rows).

    Declared as whole matrices for IPOPT; stage by stage for FATROP (whose structure detection
    reads the declaration order): stage k < N has the state (X_k, S_k) and the controls (its d
    collocation states, its jerk); stage N the arrival state; the hold stages N + m their cable
    state and collocation states. Returns (per-stage states, per-stage controls) as the last item
    (None for the block declaration).
    """
    if not stagewise:
        return (opti.variable(nx, N + 1), [opti.variable(nq, N) for _ in range(d)], opti.variable(3, N + 1),
                opti.variable(1, N), opti.variable(nx, Nh), [opti.variable(nq, Nh) for _ in range(d)], None)
    states, controls = [], []
    for k in range(N + Nh + 1):
        states.append(opti.variable(nx + 3 if k <= N else nx))
        if k < N + Nh:
            controls.append(opti.variable(nq * d + (1 if k < N else 0)))
    X = ca.horzcat(*[states[k][:nx] for k in range(N + 1)])
    S = ca.horzcat(*[states[k][nx:] for k in range(N + 1)])
    XC = [ca.horzcat(*[controls[k][j * nq:(j + 1) * nq] for k in range(N)]) for j in range(d)]
    Jk = ca.horzcat(*[controls[k][nq * d] for k in range(N)])
    XH = ca.horzcat(*[states[k] for k in range(N + 1, N + Nh + 1)]) if Nh else ca.MX(nx, 0)
    XCH = [ca.horzcat(*[controls[k][j * nq:(j + 1) * nq] for k in range(N, N + Nh)]) if Nh else ca.MX(nq, 0)
           for j in range(d)]
    return X, XC, S, Jk, XH, XCH, (states, controls)


def _collocation_states(start, coords, C, h):
    """Full states (q, qd) at the collocation points from the interval-start states and the points'
    coordinates: qd_j = (C[0, j] q_start + sum_r C[r, j] q_r) / h, the collocation polynomial's
    derivative (what the kinematic equation qd = dq/dt at the points would impose)."""
    nq = coords[0].shape[0]
    zq = [start[:nq, :]] + coords
    return [ca.vertcat(coords[j], sum(float(C[r, j]) * zq[r] for r in range(len(zq))) / h) for j in range(len(coords))]


def _warm_start_interp(res, model, t):
    """xi = (q_i, qd_i) of a simulation result, linearly interpolated at the times ``t``: (n_x, len(t))."""
    ind = list(model.layout.independent)
    x = np.column_stack([res.q[:, ind], res.qd[:, ind]])
    return np.column_stack([np.interp(t, res.t, x[:, k]) for k in range(x.shape[1])]).T


#: MUMPS's ordering of the KKT matrix (ICNTL(7)): 0, AMD (approximate minimum degree) — on this banded
#: matrix with dense blocks the fastest of MUMPS's orderings, nominal and robust (docs/performance.md).
MUMPS_ORDERING = 0
#: IPOPT's options for a start from a primal-dual point near the optimum: the multipliers kept, the
#: iterate pushed off its bounds by little, the barrier parameter started near its final values.
WARM_START_OPTIONS = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                      "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                      "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-7}


def solver_options(opt: OcpOptions, warm: bool = False):
    """(plugin options, solver options) for ``Opti.solver``; progress is printed by a callback;
    ``warm``: IPOPT starts from the given multipliers (:data:`WARM_START_OPTIONS`)."""
    if opt.solver == "fatrop":
        # structure_detection "auto": FATROP finds the stages from the declaration order (see
        # _declare); expand=False as for IPOPT (the spline tables do not fit in SX)
        return ({"expand": False, "print_time": False, "structure_detection": "auto", "debug": False},
                {"max_iter": opt.max_iter, "tol": opt.tol, "print_level": 0})
    # expand=False: the mapped spline dynamics keep the derivative graphs small (expanding the NLP
    # to SX is slower to set up)
    return ({"expand": False, "print_time": False},
            # adaptive mu solves the default problem where monotone fails; "acceptable" stops it where
            # it would leave a near-optimal point and wander off. MUMPS's AMD ordering: the fastest
            # factorisations of this banded KKT matrix (docs/performance.md), 1.5-1.8 times faster per
            # iteration than AMF and MUMPS's automatic choice. MUMPS's own scalings off: with them the degree-5 KKT
            # matrix of the free-spinning swivel is reported singular at every regularisation
            # (INFO(1) = -10); without them it solves.
            {"max_iter": opt.max_iter, "tol": opt.tol, "print_level": 0, "sb": "yes", "mu_strategy": opt.mu_strategy,
             "acceptable_tol": 1e2 * opt.tol, "acceptable_iter": 5, "mumps_pivot_order": MUMPS_ORDERING,
             "mumps_permuting_scaling": 0, "mumps_scaling": 0,
             **({"line_search_method": opt.line_search} if opt.line_search else {}),  # (options_for fills it in)
             **(WARM_START_OPTIONS if warm else {})})
