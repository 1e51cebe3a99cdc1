"""The index-1 DAE with Lagrange multipliers, integrated by IDAS.

Differential states x = (q, qd); algebraic states z = (qdd, mu); residual

    q' = qd,   qd' = qdd,
    0  = M qdd - f - G^T mu,
    0  = G qdd - gamma + 2 alpha gdot + alpha^2 g          (Baumgarte drift stabilisation)

which is index 1 because the saddle-point matrix [[M, -G^T], [G, 0]] is nonsingular.
The profile enters as piecewise-constant controls u = (piece start, polynomial coefficients)
on the integration grid, so IDAS never steps across a breakpoint.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from ..profiles import DEGREE
from ..excitation import VECTOR_SIZE, excitation_vector, symbolic_terms
from .common import (MAX_STEPS, RTOL, Method, check_compiled, check_tolerances, drive_polynomial, is_int, positive,
                     run_capturing_solver_messages)
from .compiled import CompileWarning, compiled_dae

#: Baumgarte rate (1/s): constraint drift decays like exp(-alpha t), critically damped.
BAUMGARTE_ALPHA = 20.0

#: IDAS's linear solver for its Newton matrix: CSparse's sparse LU, faster here than CasADi's
#: default sparse QR for the same Newton systems (docs/performance.md).
IDAS_LINEAR_SOLVER = "csparse"


def build_dae(model, alpha=BAUMGARTE_ALPHA, excitation="fixed", rope="linear"):
    """The DAE dictionary for ``casadi.integrator`` (built once per model, excitation model and rope law
    and cached on the model); its parameters p = (phys, :func:`hoist_ocp.excitation.excitation_vector`)."""
    return model.cached(("idas_dae", alpha, excitation, rope), lambda: _dae(model, alpha, excitation, rope))


def _dae(model, alpha, excitation, rope):
    N = model.n_q
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 2 * N)
    z = ca.SX.sym("z", N + 4)
    phys = ca.SX.sym("phys", model.kkt.size1_in("phys"))
    exc = ca.SX.sym("exc", VECTOR_SIZE[excitation])  # excitation_vector: (e_amp, e_omega) or (e_amp, D, phi0, l0)
    u = ca.SX.sym("u", DEGREE + 2)   # piece start time, then its polynomial coefficients
    l, v, acc = drive_polynomial(t, u)
    _, ed, edd = symbolic_terms(excitation, exc, t, l, v, acc)
    ode, alg = model.index1_dae([l, v, acc, ed, edd], x, z, phys, alpha, rope)
    dae = {"t": t, "x": x, "z": z, "p": ca.vertcat(phys, exc), "u": u,
           "ode": ode, "alg": alg}
    # alg is linear in z: its Jacobian and value at z = 0 give the consistent z0 in one solve.
    kkt_fn = ca.Function("kkt_init", [t, x, dae["p"], u],
                         [ca.jacobian(alg, z), ca.substitute(alg, z, ca.DM.zeros(z.shape))])
    return dae, kkt_fn


def dae_function(model, alpha=BAUMGARTE_ALPHA, excitation="fixed", rope="linear") -> ca.Function:
    """The DAE of :func:`build_dae` as a Function with CasADi's DAE signature (``ca.dyn_in()`` ->
    ``ca.dyn_out()``), the form an integrator takes compiled (:func:`hoist_ocp.simulation.compiled.compiled_dae`)."""
    dae, _ = build_dae(model, alpha, excitation, rope)
    empty = ca.SX(0, 1)
    return ca.Function("hoist_dae", [dae[k] for k in ca.dyn_in()], [dae["ode"], dae["alg"], empty, empty],
                       ca.dyn_in(), ca.dyn_out())


def state_jacobian(fn: ca.Function) -> ca.Function:
    """The Jacobian Function of the DAE Function ``fn`` (:func:`dae_function`) in CasADi's layout
    (``fn.jacobian()``'s name, inputs and outputs) with only the blocks IDAS's Newton matrix uses,
    d(ode, alg)/d(x, z); the blocks in t, p and u are left structurally zero.

    For the compiled forward simulation only (:func:`hoist_ocp.simulation.compiled.compiled_dae`, no
    parametric sensitivities): the full Jacobian's p and u blocks are most of its instructions and
    of its compile time.
    """
    ins = fn.sx_in()
    outs = fn.call(ins)
    full = fn.jacobian()
    blocks = [ca.jacobian(o, i) if fn.name_in(k) in ("x", "z") else ca.SX(o.numel(), i.numel())
              for o in outs for k, i in enumerate(ins)]
    placeholders = [ca.SX.sym(f"out_{fn.name_out(k)}", fn.sparsity_out(k)) for k in range(fn.n_out())]
    return ca.Function(full.name(), ins + placeholders, blocks, full.name_in(), full.name_out())


def consistent_z0(kkt_fn, x0, p_vec, u0, t0):
    """Accelerations and multipliers at t0 that satisfy the algebraic equations (one linear solve)."""
    J, r0 = kkt_fn(t0, x0, p_vec, u0)
    return -np.linalg.solve(np.asarray(J), np.asarray(r0).ravel())


def integrate_idas(model, p, phys, grid, q0, qd0, rtol, atol, max_steps, progress=None, max_order=5,
                   atol_velocity=None, compiled_dae=None):
    """Integrate the DAE on ``grid``; returns q, qd, mu at the output times and statistics.

    ``compiled_dae``: the DAE Function of :func:`dae_function` compiled to C with its Jacobian
    (:func:`hoist_ocp.simulation.compiled.compiled_dae`), given to IDAS in place of the symbolic DAE: the
    same steps and numbers (bit for bit), each residual and Jacobian evaluation in C.
    """
    dae, kkt_fn = build_dae(model, excitation=p.excitation, rope=p.rope)
    N = model.n_q
    p_vec = np.concatenate([phys, excitation_vector(p)])
    controls = np.column_stack([grid.seg_start, grid.seg_coeffs]).T  # (DEGREE + 2, K)
    x0 = np.concatenate([q0, qd0])
    z0 = consistent_z0(kkt_fn, x0, p_vec, controls[:, 0], grid.t[0])
    # Absolute tolerances per component: displacements (m, rad) and velocities are error-tested;
    # the algebraic accelerations and forces are not (suppress_algebraic: they follow from x),
    # but their weights still set the Newton convergence test, so the multipliers get a scale
    # of the static axial force m g: below rtol * m g the residual is round-off.
    atol_v = atol if atol_velocity is None else atol_velocity
    force = max(rtol, atol) * p.m * p.g
    # The accelerations come from a saddle-point solve (condition number ~1e9-1e10: torsion of a
    # 2e-5 kg m cable against a 2000 kg bucket); their Newton test must not ask for less than its
    # round-off, or IDAS fails near t0 for rtol < 1e-10.
    accel = max(atol_v, 1e-8 * max(1.0, float(np.abs(z0[:N]).max())))
    abstolv = [atol] * N + [atol_v] * N + [accel] * N + [force] * 4
    # IDAS needs consistent (x, x', z) at t0: x' = (qd0, qdd0) from the same linear solve.
    xdot0 = np.concatenate([qd0, z0[:N]])
    opts = {"abstolv": abstolv, "reltol": rtol, "max_num_steps": max_steps, "calc_ic": False,
            "init_xdot": xdot0.tolist(),
            "suppress_algebraic": True, "max_order": max_order, "print_stats": False,
            "linear_solver": IDAS_LINEAR_SOLVER}
    intg = ca.integrator("idas_hoist", "idas", dae if compiled_dae is None else compiled_dae, float(grid.t[0]),
                         grid.t[1:].tolist(), opts)
    res = run_capturing_solver_messages(intg, x0=x0, z0=z0, p=p_vec, u=controls)
    xf = np.column_stack([x0, np.asarray(res["xf"])]).T      # (K + 1, 2N)
    zf = np.column_stack([z0, np.asarray(res["zf"])]).T
    stats = intg.stats()
    out = grid.output
    if progress is not None:
        progress(float(grid.t[-1]), float(grid.t[-1]))
    keep = {k: stats[k] for k in ("nsteps", "nfevals", "nlinsetups", "netfails", "nniters", "nncfails")
            if k in stats}
    keep["atol_velocity"] = float(atol_v)
    return xf[out, :N], xf[out, N:], zf[out, N:], keep


#: rayleigh_beta (s) from which the ``idas`` path defaults to BDF order 3 instead of 5: undamped, the
#: rope modes sit on the imaginary axis, where BDF of order >= 3 is unstable and order 5 takes the
#: fewest steps; stiffness-proportional damping moves them off the axis, where order 3 needs fewer
#: Newton iterations. 1.5e-5 s (0.1 % damping in the paper case) is where the two tie.
IDAS_ORDER3_BETA = 1.5e-5


def compiled_dae_of(model, excitation="fixed", rope="linear"):
    """The DAE of ``model``, the excitation model and the rope law compiled to C (:func:`.compiled.compiled_dae`),
    or None."""
    def functions():
        fn = dae_function(model, excitation=excitation, rope=rope)
        return fn, state_jacobian(fn)
    return compiled_dae(model, functions, kind=f"dae:{excitation}" + ("" if rope == "linear" else f":{rope}"))


class IdasMethod(Method):
    """``method="idas"``: the index-1 DAE with the multipliers as algebraic states, IDAS.

    Options: ``rtol``, ``atol``, ``max_steps`` (:func:`.common.check_tolerances`), ``max_order``
    (1-5; default 3 when ``rayleigh_beta`` >= :data:`IDAS_ORDER3_BETA`, else 5), ``atol_velocity``
    (m/s, rad/s; default ``atol``), ``compiled`` (the residual and its Jacobian in C)."""

    name = "idas"
    OPTIONS = ("rtol", "atol", "max_steps", "max_order", "atol_velocity", "compiled")

    def __init__(self, p, rtol=RTOL, atol=None, max_steps=MAX_STEPS, max_order=None, atol_velocity=None,
                 compiled=None):
        self.rtol, self.atol = check_tolerances(rtol, atol, max_steps)
        self.max_steps = max_steps
        if max_order is not None and not is_int(max_order, 1, 5):
            raise ValueError(f"max_order = {max_order!r}: must be an integer in [1, 5]")
        self.max_order = max_order if max_order is not None else 3 if p.rayleigh_beta >= IDAS_ORDER3_BETA else 5
        self.atol_velocity = None if atol_velocity is None else positive("atol_velocity", atol_velocity, "m/s, rad/s")
        self.compiled = check_compiled(compiled, p)
        self.model = self.dae = None

    def prepare(self, p, profile, grid, dt_out, symbolic):
        self.model = symbolic
        if self.compiled is not False:
            with warnings.catch_warnings():
                if self.compiled is None:  # automatic: fall back silently
                    warnings.simplefilter("ignore", CompileWarning)
                self.dae = compiled_dae_of(symbolic, p.excitation, p.rope)
        return symbolic

    def integrate(self, p, phys, grid, q0, qd0, progress):
        q, qd, mu, stats = integrate_idas(self.model, p, phys, grid, q0, qd0, rtol=self.rtol, atol=self.atol,
                                          max_steps=self.max_steps, progress=progress, max_order=self.max_order,
                                          atol_velocity=self.atol_velocity, compiled_dae=self.dae)
        stats["max_order"] = int(self.max_order)
        if self.compiled is not False:
            stats["compiled"] = self.dae is not None
        return q, qd, mu, stats
