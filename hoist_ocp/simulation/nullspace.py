"""The null-space ODE of Eq. (19), integrated by CVODES (BDF, Newton).

State y = (q_i, qd_i) of the 4n - 2 independent coordinates (the constraints hold exactly,
for every lam in [0, 1], by the partition of :class:`hoist_ocp.model.CoordinateLayout`):

    q_i' = qd_i,    qd_i' = MG^{-1} (FG - CG qd_i - KG q_i).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..profiles import DEGREE
from ..excitation import VECTOR_SIZE, excitation_vector, symbolic_terms
from .common import (MAX_STEPS, RTOL, Method, check_compiled, check_tolerances, drive_polynomial, reduced_to_full,
                     run_capturing_solver_messages)


def build_ode(model, excitation="fixed"):
    """The ODE dictionary for ``casadi.integrator`` (built once per model and excitation model and
    cached on the model); its parameters p = (phys, :func:`hoist_ocp.excitation.excitation_vector`)."""
    return model.cached(("nullspace_ode", excitation), lambda: _ode(model, excitation))


def _ode(model, excitation):
    Ni = model.n_reduced
    t = ca.MX.sym("t")
    x = ca.MX.sym("x", 2 * Ni)
    phys = ca.MX.sym("phys", model.nullspace.size1_in("phys"))
    exc = ca.MX.sym("exc", VECTOR_SIZE[excitation])
    u = ca.MX.sym("u", DEGREE + 2)
    l, v, acc = drive_polynomial(t, u)
    _, ed, edd = symbolic_terms(excitation, exc, t, l, v, acc)
    ode = {"t": t, "x": x, "p": ca.vertcat(phys, exc), "u": u, "ode": model.reduced_ode([l, v, acc, ed, edd], x, phys)}
    return ode


def integrate_nullspace(model, p, phys, grid, qi0, qid0, rtol, atol, max_steps, progress=None):
    """Integrate the reduced ODE on ``grid``; returns q_i, qd_i at the output times and statistics."""
    ode = build_ode(model, p.excitation)
    Ni = model.n_reduced
    p_vec = np.concatenate([phys, excitation_vector(p)])
    controls = np.column_stack([grid.seg_start, grid.seg_coeffs]).T
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": max_steps, "print_stats": False}
    intg = ca.integrator("cvodes_hoist", "cvodes", ode, float(grid.t[0]), grid.t[1:].tolist(), opts)
    x0 = np.concatenate([qi0, qid0])
    res = run_capturing_solver_messages(intg, x0=x0, p=p_vec, u=controls)
    xf = np.column_stack([x0, np.asarray(res["xf"])]).T
    if progress is not None:
        progress(float(grid.t[-1]), float(grid.t[-1]))
    stats = intg.stats()
    keep = {k: stats[k] for k in ("nsteps", "nfevals", "nlinsetups", "netfails", "nniters", "nncfails")
            if k in stats}
    out = grid.output
    return xf[out, :Ni], xf[out, Ni:], keep


class NullspaceMethod(Method):
    """``method="nullspace"``: the reduced ODE of Eq. (19), CVODES. Options: ``rtol``, ``atol``,
    ``max_steps`` (:func:`.common.check_tolerances`); ``compiled`` must not be True (CVODES
    differentiates the symbolic ODE)."""

    name = "nullspace"
    OPTIONS = ("rtol", "atol", "max_steps", "compiled")

    def __init__(self, p, rtol=RTOL, atol=None, max_steps=MAX_STEPS, compiled=None):
        if p.rope != "linear":
            raise ValueError(f"method = 'nullspace' integrates the linear rope only (rope = {p.rope!r}): use method "
                             "'fixed' (Radau IIA with an active-set Newton iteration) or 'idas' for a tension-only rope")
        self.rtol, self.atol = check_tolerances(rtol, atol, max_steps)
        self.max_steps = max_steps
        check_compiled(compiled, p, can_compile=False, method=self.name)
        self.model = None

    def prepare(self, p, profile, grid, dt_out, symbolic):
        self.model = symbolic
        return symbolic

    def integrate(self, p, phys, grid, q0, qd0, progress):
        ind = list(self.model.layout.independent)
        qi, qid, stats = integrate_nullspace(self.model, p, phys, grid, q0[ind], qd0[ind], rtol=self.rtol,
                                             atol=self.atol, max_steps=self.max_steps, progress=progress)
        return (*reduced_to_full(self.model, p, phys, grid, qi, qid), stats)
