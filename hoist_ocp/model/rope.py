"""The hoisting rope's constitutive law: axial force and torque from the strains, linear or tension-only.

With x measured down from the head sheave, xi = x / l and the strains u_xi = du/dxi, theta_xi =
dtheta/dxi (u and theta measured from the static state, so T0 is the static tension) ::

    N = T0 + (Q1 u_xi + Q23 theta_xi) / l,   T0 = [m + rho1 l (1 - xi)] g,
    M = (Q23 u_xi + Q4 theta_xi) / l.

**Tension-only rope** (:data:`ROPE_LAWS` ``"tension_only"``). The linear rope's strain energy per unit
length is ``N^2 / (2 Q1) + R(theta_x)`` up to terms linear in the strains that gravity balances, R the
part of the torsion energy not coupled to N. A rope that cannot push has the energy
``max(0, N)^2 / (2 Q1) + R``, i.e. the linear energy plus ::

    V_s = -int_0^l min(0, N)^2 / (2 Q1) dx,

so its axial force is ``max(0, N)`` and, where slack, its torque is the torque at zero tension,
``M - (Q23 / Q1) N``; where taut everywhere it is the linear rope exactly. The generalised force
of V_s, added to the linear model's, is (dx = l dxi, dN/dq = (Q1 / l) [phi', (Q23 / Q1) phi']) ::

    f_s = int_0^1 s(xi) [phi'(xi) in the u rows, (Q23 / Q1) phi'(xi) in the theta rows] dxi,
    s = N + beta dN/dt where N < 0, else 0,

the ``beta`` term removing the slack part of the Rayleigh damping beta K_V qd (the damping of the
rope's stretch acts only while it is taut).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..params import ROPES as ROPE_LAWS  # the model field ``rope``'s values: "linear", "tension_only"


def axial_force(m, rho1, g, Q1, Q23, l, u_xi, theta_xi, xi):
    """N(xi) = [m + rho1 l (1 - xi)] g + (Q1 u_xi + Q23 theta_xi) / l (N) of the linear rope, the strains
    u_xi = du/dxi and theta_xi = dtheta/dxi: numbers, broadcasting arrays or CasADi expressions alike (the
    one home of the formula: the force fields, the tension-only correction, the planner's sheave-force
    bound, the C export's ``hoist_signals``). With g = 1 and the quasi-static state of a unit acceleration
    it is -c, the static correction (:mod:`hoist_ocp.model.forces`)."""
    return (m + rho1 * l * (1.0 - xi)) * g + (Q1 * u_xi + Q23 * theta_xi) / l


def rope_torque(Q23, Q4, l, u_xi, theta_xi):
    """M = (Q23 u_xi + Q4 theta_xi) / l (N*m) of the linear rope, as :func:`axial_force`."""
    return (Q23 * u_xi + Q4 * theta_xi) / l


def tension_only(N, M, Q1, Q23, lib):
    """(N, M) of the tension-only rope from the linear rope's ``N``, ``M`` (module docstring): ``max(0, N)``
    and, where slack, the torque at zero tension ``M - (Q23 / Q1) N``; ``lib`` numpy or casadi."""
    slack = ca.fmin(N, 0.0) if lib is ca else np.minimum(N, 0.0)  # np.fmin would hide a NaN
    return N - slack, M - (Q23 / Q1) * slack


def check_rope(rope) -> str:
    """``rope`` validated against :data:`ROPE_LAWS`."""
    if rope not in ROPE_LAWS:
        raise ValueError(f"rope = {rope!r}: allowed values are {', '.join(map(repr, ROPE_LAWS))}")
    return rope
