"""Exact NLP derivatives by the chain rule through mapped point functions.

The collocation NLP of :mod:`hoist_ocp.planning.ocp` has all its nonlinearity in one mapped call
r_m = R(u_m), m = 1..M (the dynamics at the collocation points), whose inputs are affine in the
decision vector w (fixed duration) and whose outputs enter the constraints linearly::

    u = P w + b,          g(w) = A w + B r + g0,

so that

    J_g(w)  = A + B · blkdiag_m(dR/du (u_m)) · P,
    H(w)    = lam_f ∇²f(w) + P^T · blkdiag_m(∇²_u (mu_m^T R)(u_m)) · P,     mu = B^T lam_g.

CasADi's own AD reaches the same numbers by sweeping the whole NLP graph once per colour of the
Jacobian (several hundred here); these products cost one small Jacobian (or Hessian) per point
and two sparse matrix products.  :func:`chain_rule_derivatives` checks both affinities (it
raises ``ValueError`` otherwise), so it cannot silently return a wrong derivative.

Several mapped calls (:class:`PointGroup`, e.g. one per scenario of a robust problem, and the
objective integrands when they enter constraints) add their terms: J_g = A + sum_k B_k · blkdiag_k · P_k,
and likewise for the Hessian (:func:`chain_rule_groups`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


def _block_diagonal(block: ca.Sparsity, count: int) -> ca.Sparsity:
    """``count`` copies of ``block`` on the diagonal.  Its column-major nonzeros are those of
    ``count`` horizontally concatenated copies in the same order (block by block), which is how a
    mapped Function returns them, so :func:`casadi.sparsity_cast` turns one into the other."""
    rows, cols = (np.asarray(v, dtype=np.int64) for v in block.get_triplet())
    n_r, n_c = block.shape
    offsets = np.arange(count, dtype=np.int64)[:, None]
    return ca.Sparsity.triplet(n_r * count, n_c * count, (rows[None, :] + n_r * offsets).ravel().tolist(),
                               (cols[None, :] + n_c * offsets).ravel().tolist())


def _constant_jacobian(expr: ca.MX, wrt: ca.MX, symbols: list, what: str) -> ca.DM:
    """d expr / d wrt, required to be constant (expr affine in wrt); ValueError names ``what``."""
    jac = ca.jacobian(expr, wrt)
    if ca.depends_on(jac, ca.veccat(*symbols)):
        raise ValueError(f"{what} is not affine in the decision variables: no chain-rule derivatives")
    fn = ca.Function("constant_jacobian", symbols, [jac])
    return ca.sparsify(fn(*[ca.DM.zeros(s.sparsity()) for s in symbols]))


@dataclass(frozen=True)
class PointGroup:
    """One mapped call r_m = R(u_m), m = 1..M, of an NLP: ``inputs`` (n_in, M), affine in the decision
    vector; ``outputs`` the call's outputs as they occur in g (each (n_k, M); stacked per column, r_m);
    ``jacobian``: u -> dR/du (n_r x n_in); ``hessian``: (u, mu) -> d2 (mu^T R) / du2."""

    inputs: ca.MX
    outputs: tuple
    jacobian: ca.Function
    hessian: ca.Function


def chain_rule_derivatives(x: ca.MX, p: ca.MX, f: ca.MX, g: ca.MX, inputs: ca.MX, outputs: list,
                           point_jacobian: ca.Function, point_hessian: ca.Function,
                           objective_points: tuple | None = None) -> dict:
    """IPOPT's ``jac_g`` and ``hess_lag`` Functions for an NLP whose nonlinearity is one mapped call.

    Parameters
    ----------
    x, p : MX
        The NLP's decision vector and parameter vector (purely symbolic, e.g. ``opti.x``, ``opti.p``).
    f, g : MX
        Objective and constraint vector in x (``opti.f``, ``opti.g``).
    inputs : MX
        (n_in, M): column m is the input u_m of the mapped call; must be affine in x.
    outputs : list of MX
        The mapped call's outputs as they occur in g, each (n_k, M); stacked per column they are
        r_m = R(u_m) (n_r = sum n_k rows).  g must be affine in x and in these outputs.
    point_jacobian : Function
        u (n_in) -> dR/du (n_r x n_in).
    point_hessian : Function
        (u, mu) -> d2 (mu^T R) / du2 (n_in x n_in), mu (n_r).
    objective_points : (MX, Function, DM), optional
        ``(f_rest, phi_hessian, c)`` when the objective is f = f_rest(x) + sum_m phi(u_m, c_m) (the
        caller builds f that way, from a mapped phi): then ∇²f = ∇²f_rest + P^T blkdiag(∇²phi) P,
        with ``phi_hessian``: (u, c_m) -> d2 phi / du2 and ``c`` (n_c, M) constant; otherwise
        CasADi differentiates f as a whole.

    Returns
    -------
    dict
        ``{"jac_g": (x, p) -> (g, jac_g_x), "hess_lag": (x, p, lam_f, lam_g) -> triu_hess_gamma_x_x}``,
        the signatures CasADi's IPOPT interface calls.
    """
    group = PointGroup(inputs, tuple(outputs), point_jacobian, point_hessian)
    return chain_rule_groups(x, p, f, g, [group], objective_points)


def chain_rule_groups(x: ca.MX, p: ca.MX, f: ca.MX, g: ca.MX, groups: list,
                      objective_points: tuple | None = None) -> dict:
    """:func:`chain_rule_derivatives` for several mapped calls (:class:`PointGroup`): g affine in x
    and in all their outputs; ``objective_points`` refers to the first group's inputs."""
    symbols = [x, p]
    rs, targets, pieces = [], [], []
    for group in groups:
        r = ca.MX.sym("r", sum(o.shape[0] for o in group.outputs), group.inputs.shape[1])
        row = 0
        for o in group.outputs:
            targets.append(o)
            pieces.append(r[row:row + o.shape[0], :])
            row += o.shape[0]
        rs.append(r)
    g_lin = ca.graph_substitute(g, targets, pieces)
    f_lin = ca.graph_substitute(f, targets, pieces)
    if ca.depends_on(f_lin, ca.veccat(*[ca.vec(r) for r in rs])):
        raise ValueError("the objective depends on the mapped call's outputs: not supported by the chain rule")
    A = _constant_jacobian(g_lin, x, symbols + rs, "the constraints")
    xs, ps = ca.MX.sym("x", x.sparsity()), ca.MX.sym("p", p.sparsity())
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
    jac, hess_points = A, 0
    for k, (group, r) in enumerate(zip(groups, rs)):
        n_in, M = group.inputs.shape
        P = _constant_jacobian(ca.vec(group.inputs), x, symbols, "the point inputs")
        b = ca.Function("point_inputs", symbols, [ca.vec(group.inputs)])(ca.DM.zeros(x.sparsity()),
                                                                          ca.DM.zeros(p.sparsity()))
        B = _constant_jacobian(g_lin, ca.vec(r), symbols + rs, "the constraints (in the mapped outputs)")
        U = ca.reshape(ca.mtimes(P, xs) + b, n_in, M)
        jac_blocks = ca.sparsity_cast(group.jacobian.map(M)(U), _block_diagonal(group.jacobian.sparsity_out(0), M))
        jac = jac + ca.mtimes(B, ca.mtimes(jac_blocks, P))
        mu = ca.reshape(ca.mtimes(B.T, lam_g), r.shape[0], M)
        hess_blocks = ca.sparsity_cast(group.hessian.map(M)(U, mu), _block_diagonal(group.hessian.sparsity_out(0), M))
        if k == 0 and objective_points is not None:
            # the point part of the objective joins the first group's blocks: one product with P
            _, phi_hessian, coeffs = objective_points
            hess_blocks = hess_blocks + lam_f * ca.sparsity_cast(
                phi_hessian.map(M)(U, ca.DM(coeffs)), _block_diagonal(phi_hessian.sparsity_out(0), M))
        hess_points = hess_points + ca.mtimes([P.T, hess_blocks, P])
    g_fn = ca.Function("nlp_constraints", symbols, [g])
    jac_g = ca.Function("nlp_jac_g", [xs, ps], [g_fn(xs, ps), jac], ["x", "p"], ["g", "jac_g_x"])
    f_rest = f if objective_points is None else objective_points[0]
    hess_rest = ca.Function("objective_hessian", symbols, [ca.hessian(f_rest, x)[0]])(xs, ps)
    hess = lam_f * hess_rest + hess_points
    hess_lag = ca.Function("nlp_hess_l", [xs, ps, lam_f, lam_g], [ca.triu(hess)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    return {"jac_g": jac_g, "hess_lag": hess_lag}


def fatrop_cache(functions: dict, x: ca.MX, p: ca.MX, f: ca.MX) -> dict:
    """The chain-rule derivatives (:func:`chain_rule_groups`) in the signatures CasADi's FATROP plugin
    creates for itself — ``nlp_grad_f`` (x, p) -> grad f, ``nlp_jac_g`` (x, p) -> (g, jac_g), ``nlp_hess_l``
    (x, p, lam_f, lam_g) -> (grad of the Lagrangian, its full symmetric Hessian) — for ``nlpsol``'s
    option ``cache``: the plugin takes a Function of that name from the cache instead of
    differentiating the NLP (it has no option like IPOPT's ``jac_g`` / ``hess_lag``)."""
    xs, ps = ca.MX.sym("x", x.sparsity()), ca.MX.sym("p", p.sparsity())
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", functions["jac_g"].sparsity_out(0).shape[0])
    g, jac = functions["jac_g"](xs, ps)
    objective = ca.Function("objective", [x, p], [f])
    grad_f = ca.Function("nlp_grad_f", [xs, ps], [ca.gradient(objective(xs, ps), xs)], ["x", "p"], ["grad_f_x"])
    upper = functions["hess_lag"](xs, ps, lam_f, lam_g)
    hess = upper + upper.T - ca.diag(ca.diag(upper))
    hess_l = ca.Function("nlp_hess_l", [xs, ps, lam_f, lam_g], [lam_f * grad_f(xs, ps) + ca.mtimes(jac.T, lam_g), hess],
                         ["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"])
    jac_g = ca.Function("nlp_jac_g", [xs, ps], [g, jac], ["x", "p"], ["g", "jac_g_x"])
    return {"nlp_grad_f": grad_f, "nlp_jac_g": jac_g, "nlp_hess_l": hess_l}
