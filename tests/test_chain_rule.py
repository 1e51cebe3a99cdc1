"""Chain-rule NLP derivatives (hoist_ocp.planning.chain_rule) against CasADi's AD of the whole NLP."""

import casadi as ca
import numpy as np
import pytest

from hoist_ocp.planning.chain_rule import chain_rule_derivatives, product_map, scipy_matrix
from hoist_ocp.planning.condensing import Assembled, Lookup, triplets


def _toy(nonaffine_inputs=False, nonlinear_in_outputs=False):
    """A mapped nonlinear point function R(u) = (u0 u1 sin u2, u1^2 + cos u0) on M = 7 points whose
    inputs are affine in w, constraints affine in (w, R), objective nonlinear in w."""
    rng = np.random.default_rng(3)
    n, M, n_in = 12, 7, 3
    w, p = ca.MX.sym("w", n), ca.MX.sym("p", 0, 1)
    u = ca.MX.sym("u", n_in)
    R = ca.vertcat(u[0] * u[1] * ca.sin(u[2]), u[1] ** 2 + ca.cos(u[0]))
    point = ca.Function("point", [u], [R[0], R[1]])
    jac = ca.Function("point_jac", [u], [ca.jacobian(R, u)])
    mu = ca.MX.sym("mu", 2)
    hess = ca.Function("point_hess", [u, mu], [ca.hessian(ca.dot(mu, R), u)[0]])
    Pm = ca.DM(rng.standard_normal((n_in * M, n)) * (rng.random((n_in * M, n)) < 0.3))
    U = ca.reshape(ca.mtimes(Pm, w) + 0.1, n_in, M)
    if nonaffine_inputs:
        U = U * w[0]
    r0, r1 = point.map(M)(U)
    B = ca.DM(rng.standard_normal((5, M)))
    g = ca.vertcat(r0.T + 2 * w[:M], ca.mtimes(B, r1.T) - w[M:M + 5], ca.sum1(w))
    if nonlinear_in_outputs:
        g = ca.vertcat(g, ca.sum2(r0 ** 2))
    # objective: a rest in w plus a mapped point term phi(u_m, c_m)
    c = ca.MX.sym("c", 2)
    phi_expr = c[0] * u[0] ** 2 * u[1] + c[1] * ca.sin(u[2]) * u[0]
    phi = ca.Function("phi", [u, c], [phi_expr])
    phi_hess = ca.Function("phi_hess", [u, c], [ca.hessian(phi_expr, u)[0]])
    coeffs = ca.DM(rng.standard_normal((2, M)))
    f_rest = ca.sumsqr(w) ** 2 + ca.exp(w[0] * w[1])
    f = f_rest + ca.sum2(phi.map(M)(U, coeffs))
    return w, p, f, g, U, [r0, r1], jac, hess, (f_rest, phi_hess, coeffs)


@pytest.mark.parametrize("split_objective", [False, True])
def test_chain_rule_equals_ad_on_a_toy_nlp(split_objective):
    w, p, f, g, U, outs, jac, hess, objective_points = _toy()
    cr = chain_rule_derivatives(w, p, f, g, U, outs, jac, hess,
                                objective_points=objective_points if split_objective else None)
    ad = ca.nlpsol("toy", "ipopt", {"x": w, "p": p, "f": f, "g": g}, {"print_time": False})
    rng = np.random.default_rng(4)
    for _ in range(3):
        x, lam = rng.standard_normal(w.shape[0]), rng.standard_normal(g.shape[0])
        g_ad, J_ad = ad.get_function("nlp_jac_g")(x, [])
        g_cr, J_cr = cr["jac_g"](x, [])
        assert np.allclose(np.asarray(g_cr), np.asarray(g_ad), rtol=0, atol=1e-13)
        assert np.allclose(J_cr.full(), J_ad.full(), rtol=1e-12, atol=1e-13)
        H_ad = ad.get_function("nlp_hess_l")(x, [], 0.3, lam)
        H_cr = cr["hess_lag"](x, [], 0.3, lam)
        assert H_cr.sparsity().is_triu()
        assert np.allclose(H_cr.full(), H_ad.full(), rtol=1e-12, atol=1e-12)
        # the same two assembled in scipy from their parts (what the condensed solve evaluates)
        for name, args, ref in (("jac_g", (x, []), J_cr), ("hess_lag", (x, [], 0.3, lam), H_cr)):
            products = cr["products"][name]
            nz = Assembled(products)(*[np.asarray(a, dtype=float).ravel() for a in args])[-1]
            assert (products.base is not None) == (name == "jac_g")  # (the Jacobian's A is constant)
            assert products.sparsity == ref.sparsity()
            assert np.allclose(nz, np.asarray(ref.nonzeros()), rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("upper", [False, True])
def test_product_map_is_the_sparse_product(upper):
    """nz(L X R) = T nz(X) for random sparse L, R and X of a random pattern (its upper triangle with
    ``upper``), including repeated products landing on one entry."""
    rng = np.random.default_rng(5)
    L = ca.sparsify(ca.DM(rng.standard_normal((9, 6)) * (rng.random((9, 6)) < 0.4)))
    R = ca.sparsify(ca.DM(rng.standard_normal((5, 9)) * (rng.random((5, 9)) < 0.4)))
    pattern = ca.sparsify(ca.DM((rng.random((6, 5)) < 0.5).astype(float))).sparsity()
    X = ca.DM(pattern, rng.standard_normal(pattern.nnz()))
    product = ca.mtimes([L, X, R])
    product = ca.triu(product) if upper else product
    index = Lookup(*triplets(product.sparsity()))
    T = product_map(scipy_matrix(L), pattern, scipy_matrix(R), index, upper).tocsr()
    assert np.allclose(T @ np.asarray(X.nonzeros()), np.asarray(product.nonzeros()), rtol=1e-13, atol=1e-14)
    with pytest.raises(ValueError, match="misses entries"):
        product_map(scipy_matrix(L), pattern, scipy_matrix(R), Lookup(*triplets(ca.Sparsity(9, 9))), upper)


@pytest.mark.parametrize("flag", ["nonaffine_inputs", "nonlinear_in_outputs"])
def test_chain_rule_refuses_what_it_cannot_differentiate(flag):
    args = _toy(**{flag: True})[:-1]
    with pytest.raises(ValueError, match="not affine"):
        chain_rule_derivatives(*args)
