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
and two sparse matrix products.  The products are linear in the blocks' nonzeros,
nz(J_g) = nz(A) + T · nz(blkdiag) with a constant T (:func:`product_map`), which a caller that
evaluates in numpy applies in one scipy product (:class:`LinearProducts`).
:func:`chain_rule_derivatives` checks both affinities (it raises ``ValueError`` otherwise), so it
cannot silently return a wrong derivative.

Several mapped calls (:class:`PointGroup`, e.g. one per scenario of a robust problem, and the
objective integrands when they enter constraints) add their terms: J_g = A + sum_k B_k · blkdiag_k · P_k,
and likewise for the Hessian (:func:`chain_rule_groups`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.sparse import coo_matrix, csc_matrix, csr_matrix, hstack

from .condensing import Lookup, triplets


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
    ``jacobian``: u -> dR/du (n_r x n_in); ``hessian``: (u, mu) -> d2 (mu^T R) / du2. ``objective``:
    ``(phi_hessian, c)`` when the objective has a point part on these inputs, sum_m phi(u_m, c_m)
    (see :func:`chain_rule_groups`): ``phi_hessian``: (u, c_m) -> d2 phi / du2, ``c`` (n_c, M) constant."""

    inputs: ca.MX
    outputs: tuple
    jacobian: ca.Function
    hessian: ca.Function
    objective: tuple | None = None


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
        the signatures CasADi's IPOPT interface calls (:func:`plugin_options`), and ``"products"``: the
        same two as :class:`LinearProducts`, for callers that evaluate them in numpy (:mod:`.condensing`).
    """
    objective = None if objective_points is None else tuple(objective_points[1:])
    group = PointGroup(inputs, tuple(outputs), point_jacobian, point_hessian, objective)
    return chain_rule_groups(x, p, f, g, [group], None if objective_points is None else objective_points[0])


def scipy_matrix(m: ca.DM) -> csc_matrix:
    """A sparse DM as a scipy CSC matrix (its structural nonzeros kept)."""
    colind, row = m.sparsity().get_ccs()
    return csc_matrix((np.asarray(m.nonzeros(), dtype=float), np.asarray(row), np.asarray(colind)), shape=m.shape)


def product_map(left: csc_matrix, blocks: ca.Sparsity, right: csr_matrix, target: Lookup,
                upper: bool = False) -> coo_matrix:
    """The constant T with nz(left · X · right) = T · nz(X) for every X of sparsity ``blocks`` (left and
    right constant, scipy), read on the nonzeros of the target pattern ``target`` (its
    :class:`.condensing.Lookup`; it must hold the product's pattern; ``upper``: its upper triangle only,
    the rest dropped as by ``triu``). Each nonzero X_rc adds X_rc left[:, r] right[c, :]."""
    L, R = left.tocsc(), right.tocsr()
    rk, ck = triplets(blocks)
    n_left, n_right = np.diff(L.indptr)[rk], np.diff(R.indptr)[ck]
    counts = n_left * n_right
    k = np.repeat(np.arange(len(rk)), counts)
    local = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    li, ri = L.indptr[rk[k]] + local // n_right[k], R.indptr[ck[k]] + local % n_right[k]
    rows, cols, coef = L.indices[li], R.indices[ri], L.data[li] * R.data[ri]
    if upper:
        keep = rows <= cols
        rows, cols, coef, k = rows[keep], cols[keep], coef[keep], k[keep]
    pos = target(rows, cols)
    if np.any(pos < 0):
        raise ValueError("the target pattern misses entries of the product")
    return coo_matrix((coef, (pos, k)), shape=(target.count, blocks.nnz()))  # (duplicates add up)


def nonzeros(expr: ca.MX) -> ca.MX:
    """The structural nonzeros of ``expr`` as a column (no copy: a reinterpretation)."""
    return ca.sparsity_cast(expr, ca.Sparsity.dense(expr.nnz(), 1))


def mapped_blocks(fn: ca.Function, *args) -> ca.MX:
    """``fn`` mapped over the columns of ``args``, its outputs as the blocks of a block diagonal."""
    count = args[0].shape[1]
    return ca.sparsity_cast(fn.map(count)(*args), _block_diagonal(fn.sparsity_out(0), count))


@dataclass(frozen=True)
class LinearProducts:
    """A matrix of the form base + sum_k left_k · X_k · right_k evaluated as nz = base + T · blocks:
    ``parts`` maps the matrix Function's inputs to its leading outputs, then (nz(base) on
    ``sparsity``, [nz(X_1); nz(X_2); ...]); T (:func:`product_map`) is applied in scipy, several times
    faster than CasADi's sparse product of the same matrices.  ``base``: nz(base) when it is constant
    (the Jacobian's A), evaluated once; ``parts`` then leaves it out (a million nonzeros a call)."""

    parts: ca.Function
    T: csr_matrix
    sparsity: ca.Sparsity
    base: np.ndarray | None = None

    def assemble(self, base: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        return base + self.T @ blocks


def linear_products(constant: ca.MX, terms: list, upper: bool = False) -> tuple:
    """(the MX constant + sum_k left_k · X_k · right_k, its upper triangle with ``upper``, for terms
    (left_k, X_k, right_k, left_k as scipy, right_k as scipy), left and right constant DM; (nz(constant)
    on its pattern, the stacked nz(X_k)); the constant T of :func:`product_map` over all terms, scipy CSR)."""
    total = constant
    for left, X, right, _, _ in terms:
        total = total + ca.mtimes([left, X, right])
    if upper:
        total, constant = ca.triu(total), ca.triu(constant)
    index = Lookup(*triplets(total.sparsity()))
    T = hstack([product_map(L, X.sparsity(), R, index, upper) for _, X, _, L, R in terms], format="csr")
    T.sum_duplicates()
    parts = (nonzeros(ca.project(constant, total.sparsity())), ca.vertcat(*[nonzeros(X) for _, X, _, _, _ in terms]))
    return total, parts, T


def products_of(name: str, inputs: list, leading: list, parts: tuple, T: csr_matrix,
                sparsity: ca.Sparsity) -> LinearProducts:
    """The :class:`LinearProducts` of :func:`linear_products`'s ``parts`` (nz(base), the stacked blocks) as
    a Function of ``inputs`` with the ``leading`` outputs first, nz(base) left out when it is constant."""
    base, blocks = parts
    if ca.depends_on(base, ca.veccat(*inputs)):
        return LinearProducts(ca.Function(name, inputs, [*leading, base, blocks]), T, sparsity)
    return LinearProducts(ca.Function(name, inputs, [*leading, blocks]), T, sparsity,
                          np.asarray(ca.evalf(base), dtype=float).ravel())


def chain_rule_groups(x: ca.MX, p: ca.MX, f: ca.MX, g: ca.MX, groups: list, f_rest: ca.MX | None = None) -> dict:
    """:func:`chain_rule_derivatives` for several mapped calls (:class:`PointGroup`): g affine in x
    and in all their outputs. ``f_rest``: when the objective is f = f_rest(x) + the point parts of
    the groups that carry one (their ``objective``), ∇²f = ∇²f_rest + sum P^T blkdiag(∇²phi) P;
    None: CasADi differentiates f as a whole (then no group may carry an objective part)."""
    if f_rest is None and any(group.objective is not None for group in groups):
        raise ValueError("a PointGroup carries an objective part: give f_rest, the objective without the point parts")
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
    jac_terms, hess_terms, affine = [], [], {}
    for group, r in zip(groups, rs):
        n_in, M = group.inputs.shape
        if group.inputs not in affine:  # (groups of one scenario share their inputs)
            P = _constant_jacobian(ca.vec(group.inputs), x, symbols, "the point inputs")
            b = ca.Function("point_inputs", symbols, [ca.vec(group.inputs)])(ca.DM.zeros(x.sparsity()),
                                                                              ca.DM.zeros(p.sparsity()))
            affine[group.inputs] = P, scipy_matrix(P), ca.reshape(ca.mtimes(P, xs) + b, n_in, M)
        P, P_s, U = affine[group.inputs]
        B = _constant_jacobian(g_lin, ca.vec(r), symbols + rs, "the constraints (in the mapped outputs)")
        jac_terms.append((B, mapped_blocks(group.jacobian, U), P, scipy_matrix(B), P_s))
        mu = ca.reshape(ca.mtimes(B.T, lam_g), r.shape[0], M)
        hess_blocks = mapped_blocks(group.hessian, U, mu)
        if group.objective is not None:
            # the point part of the objective joins the group's blocks: one product with P
            phi_hessian, coeffs = group.objective
            hess_blocks = hess_blocks + lam_f * mapped_blocks(phi_hessian, U, ca.DM(coeffs))
        hess_terms.append((P.T, hess_blocks, P, P_s.T, P_s))
    g_fn = ca.Function("nlp_constraints", symbols, [g])
    jac, jac_parts, jac_T = linear_products(ca.MX(A), jac_terms)
    jac_g = ca.Function("nlp_jac_g", [xs, ps], [g_fn(xs, ps), jac], ["x", "p"], ["g", "jac_g_x"])
    f_rest = f if f_rest is None else f_rest
    hess_rest = ca.Function("objective_hessian", symbols, [ca.hessian(f_rest, x)[0]])(xs, ps)
    hess, hess_parts, hess_T = linear_products(lam_f * hess_rest, hess_terms, upper=True)
    hess_lag = ca.Function("nlp_hess_l", [xs, ps, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"],
                           ["triu_hess_gamma_x_x"])
    products = {"jac_g": products_of("nlp_jac_g_parts", [xs, ps], [g_fn(xs, ps)], jac_parts, jac_T, jac.sparsity()),
                "hess_lag": products_of("nlp_hess_l_parts", [xs, ps, lam_f, lam_g], [], hess_parts, hess_T,
                                        hess.sparsity())}
    return {"jac_g": jac_g, "hess_lag": hess_lag, "products": products}


def plugin_options(derivatives: dict) -> dict:
    """The options of CasADi's IPOPT interface among :func:`chain_rule_groups`'s derivatives."""
    return {name: derivatives[name] for name in ("jac_g", "hess_lag")}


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
