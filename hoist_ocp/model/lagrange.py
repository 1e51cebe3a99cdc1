"""Lagrange's equations of the first kind, derived by automatic differentiation.

Generic: nothing here knows about hoists.  A mechanical system is given by its
kinetic energy T(q, qd, s), potential energy V(q, s) and holonomic constraints
g(q, s) = 0, where s(t) is a vector of prescribed ("drive") quantities whose
time derivatives sd, sdd are known.  Then

    d/dt dL/dqd - dL/dq = Q + G^T mu,      L = T - V,   G = dg/dq,

expands, with p = dL/dqd, into the augmented (saddle-point) system

    M qdd = f + G^T mu,     M = d^2 L / dqd^2,
    f     = dL/dq - (dp/dq) qd - (dp/ds) sd + Q,

    G qdd = gamma,          gamma = -[d(G qd + g_s sd)/dq] qd - [d(G qd + g_s sd)/ds] sd - g_s sdd,

the second being the constraint differentiated twice in time (index 1 in (qdd, mu)).
The vocabulary follows sympy's ``LagrangesMethod``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class LagrangianSystem:
    """Symbolic description of a constrained, possibly rheonomic mechanical system.

    Attributes
    ----------
    q, qd : casadi.SX
        Generalized coordinates and velocities (column vectors of equal length).
    s, sd, sdd : casadi.SX
        Drive quantities prescribed in time and their first and second time derivatives.
    kinetic, potential : casadi.SX
        Scalars T(q, qd, s) and V(q, s).
    constraints : casadi.SX
        Holonomic constraints g(q, s) (column vector, possibly empty).
    forces : casadi.SX or None
        Non-conservative generalized forces Q(q, qd, s) (e.g. damping), or None.
    """

    q: ca.SX
    qd: ca.SX
    s: ca.SX
    sd: ca.SX
    sdd: ca.SX
    kinetic: ca.SX
    potential: ca.SX
    constraints: ca.SX
    forces: ca.SX | None = None


@dataclass(frozen=True)
class EquationsOfMotion:
    """The augmented system ``M qdd = f + G^T mu``, ``G qdd = gamma`` as SX expressions.

    Also the position- and velocity-level constraints ``g`` and ``gdot`` (for drift
    stabilisation) and the energies.
    """

    system: LagrangianSystem
    M: ca.SX
    f: ca.SX
    G: ca.SX
    gamma: ca.SX
    g: ca.SX
    gdot: ca.SX

    @property
    def n_coordinates(self) -> int:
        return self.system.q.shape[0]

    @property
    def n_constraints(self) -> int:
        return self.g.shape[0]

    def kkt_residual(self, qdd, mu, alpha=0.0):
        """Residual of the index-1 system with Baumgarte stabilisation.

        ``[M qdd - f - G^T mu ;  G qdd - gamma + 2 alpha gdot + alpha^2 g]``: the constraint
        then obeys gddot + 2 alpha gdot + alpha^2 g = 0, so drift decays instead of growing.
        """
        return index1_residual(self.M, self.f, self.G, self.gamma, self.g, self.gdot, qdd, mu, alpha)


def index1_residual(M, f, G, gamma, g, gdot, qdd, mu, alpha):
    """The index-1 system with Baumgarte stabilisation, as (dynamics, constraint rows):

        M qdd - f - G^T mu = 0,    G qdd - gamma + 2 alpha gdot + alpha^2 g = 0,

    so that the constraint obeys gddot + 2 alpha gdot + alpha^2 g = 0 and drift decays. The one
    source of this residual (the IDAS path and the C export use it too)."""
    dyn = ca.mtimes(M, qdd) - f - ca.mtimes(G.T, mu)
    cons = ca.mtimes(G, qdd) - gamma + 2 * alpha * gdot + alpha**2 * g
    return dyn, cons


def derive_equations(system: LagrangianSystem) -> EquationsOfMotion:
    """Derive the equations of motion of ``system`` by automatic differentiation.

    See the module docstring for the equations implemented.
    """
    q, qd, s, sd, sdd = system.q, system.qd, system.s, system.sd, system.sdd
    if q.shape != qd.shape:
        raise ValueError(f"q and qd must have the same shape, got {q.shape} and {qd.shape}")
    if not (s.shape == sd.shape == sdd.shape):
        raise ValueError("s, sd and sdd must have the same shape")
    lag = system.kinetic - system.potential
    p = ca.gradient(lag, qd)
    M = ca.jacobian(p, qd)
    f = ca.gradient(lag, q) - ca.mtimes(ca.jacobian(p, q), qd) - ca.mtimes(ca.jacobian(p, s), sd)
    if system.forces is not None:
        f = f + system.forces
    g = system.constraints
    G = ca.jacobian(g, q)
    gdot = ca.mtimes(G, qd) + ca.mtimes(ca.jacobian(g, s), sd)
    # gddot = G qdd - gamma: differentiate gdot along (q, s) and add the explicit sd-dependence.
    gamma = -(ca.mtimes(ca.jacobian(gdot, q), qd) + ca.mtimes(ca.jacobian(gdot, s), sd)
              + ca.mtimes(ca.jacobian(gdot, sd), sdd))
    return EquationsOfMotion(system=system, M=M, f=f, G=G, gamma=gamma, g=g, gdot=gdot)
