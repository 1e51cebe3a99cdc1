"""The generic Lagrange machinery against closed-form mechanics."""

import casadi as ca
import numpy as np
import pytest

from hoist_ocp.model.lagrange import LagrangianSystem, derive_equations


def pendulum(mass=2.0, length=1.5, g=9.81):
    """Planar pendulum in Cartesian coordinates (y up), constraint x^2 + y^2 = length^2."""
    q, qd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2)
    s = ca.SX.sym("s", 0)
    sys = LagrangianSystem(q=q, qd=qd, s=s, sd=ca.SX.sym("sd", 0), sdd=ca.SX.sym("sdd", 0),
                           kinetic=0.5 * mass * ca.sumsqr(qd), potential=mass * g * q[1],
                           constraints=ca.sumsqr(q) - length**2)
    eom = derive_equations(sys)
    fn = ca.Function("kkt", [q, qd], [eom.M, eom.f, eom.G, eom.gamma, eom.g, eom.gdot])
    return eom, fn


def solve_kkt(fn, q, qd):
    M, f, G, gamma, _, _ = (np.asarray(x) for x in fn(q, qd))
    n, m = M.shape[0], G.shape[0]
    K = np.block([[M, -G.T], [G, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate([f.ravel(), gamma.ravel()]))
    return sol[:n], sol[n:]


@pytest.mark.parametrize("phi, omega", [(0.3, 0.0), (1.1, 0.7), (-2.0, 1.9)])
def test_pendulum_multiplier_is_rod_tension(phi, omega):
    mass, length, g = 2.0, 1.5, 9.81
    _, fn = pendulum(mass, length, g)
    # angle phi from the downward vertical, angular rate omega
    q = length * np.array([np.sin(phi), -np.cos(phi)])
    qd = length * omega * np.array([np.cos(phi), np.sin(phi)])
    qdd, mu = solve_kkt(fn, q, qd)
    tension = mass * (length * omega**2 + g * np.cos(phi))     # closed form
    # G^T mu = 2 mu (x, y) is the rod force, -tension along the unit radius
    assert mu[0] == pytest.approx(-tension / (2 * length), rel=1e-12)
    phidd = -g / length * np.sin(phi)                            # exact angular acceleration
    expected = length * (phidd * np.array([np.cos(phi), np.sin(phi)])
                         + omega**2 * np.array([-np.sin(phi), np.cos(phi)]))
    np.testing.assert_allclose(qdd, expected, rtol=1e-12, atol=1e-12)


def test_pendulum_mass_matrix_and_constraint_jacobian():
    eom, fn = pendulum()
    M, f, G, gamma, g, gdot = (np.asarray(x) for x in fn([0.3, -1.2], [0.4, 0.1]))
    np.testing.assert_allclose(M, 2.0 * np.eye(2))
    np.testing.assert_allclose(G, [[0.6, -2.4]])
    np.testing.assert_allclose(gdot, [[2 * (0.3 * 0.4 - 1.2 * 0.1)]])
    np.testing.assert_allclose(gamma, [[-2 * (0.4**2 + 0.1**2)]])


def test_rheonomic_drive_terms():
    """Mass on a spring in a cabin moving with prescribed speed w(t): m q'' = -k q + m g - m w'."""
    m, k, g = 3.0, 50.0, 9.81
    q, qd = ca.SX.sym("q"), ca.SX.sym("qd")
    w, wd, wdd = ca.SX.sym("w"), ca.SX.sym("wd"), ca.SX.sym("wdd")
    sys = LagrangianSystem(q=q, qd=qd, s=w, sd=wd, sdd=wdd,
                           kinetic=0.5 * m * (w + qd) ** 2, potential=0.5 * k * q**2 - m * g * q,
                           constraints=ca.SX(0, 1))
    eom = derive_equations(sys)
    f = ca.Function("f", [q, qd, w, wd], [eom.M, eom.f])
    M, fv = f(0.2, -0.3, 1.7, 0.9)
    assert float(M) == pytest.approx(m)
    assert float(fv) == pytest.approx(-k * 0.2 + m * g - m * 0.9)


def test_pendulum_period_with_index1_dae():
    """Small oscillations integrated through the index-1 system have period 2 pi sqrt(l/g)."""
    mass, length, g = 1.0, 2.0, 9.81
    eom, _ = pendulum(mass, length, g)
    sysq, sysqd = eom.system.q, eom.system.qd
    qdd, mu = ca.SX.sym("qdd", 2), ca.SX.sym("mu", 1)
    dyn, cons = eom.kkt_residual(qdd, mu, alpha=10.0)
    dae = {"x": ca.vertcat(sysq, sysqd), "z": ca.vertcat(qdd, mu), "ode": ca.vertcat(sysqd, qdd),
           "alg": ca.vertcat(dyn, cons)}
    period = 2 * np.pi * np.sqrt(length / g)
    phi0 = 1e-3
    x0 = [length * np.sin(phi0), -length * np.cos(phi0), 0.0, 0.0]
    intg = ca.integrator("pend", "idas", dae, 0.0, [period], {"abstol": 1e-12, "reltol": 1e-11})
    z0 = [0.0, 0.0, -mass * g / (2 * length)]
    xf = np.asarray(intg(x0=x0, z0=z0)["xf"]).ravel()
    # after one small-amplitude period the pendulum is back (amplitude correction O(phi0^2))
    assert xf[0] == pytest.approx(x0[0], rel=1e-5)
    assert xf[0] ** 2 + xf[1] ** 2 == pytest.approx(length**2, rel=1e-10)
