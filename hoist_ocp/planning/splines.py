"""A cubic B-spline table of one argument with its exact derivative splines.

The collocation point's matrices are tabulated in l (:func:`.transcription.interpolated_dynamics`);
its Jacobian and Hessian read the table's local Taylor coefficients c(l), c'(l), c''(l) at every
point. The interpolating cubic (not-a-knot, on the table's grid) has the derivative splines of
degree 2 and 1 on its inner knots,

    c(l) = sum_i a_i B_i,3(l),    c'(l) = sum_i 3 (a_{i+1} - a_i) / (t_{i+4} - t_{i+1}) B_i,2(l),  ...

(SciPy's ``BSpline.derivative``), each evaluated as a B-spline of its own: for a table of several
hundred outputs that is two to three times cheaper than CasADi's derivative of the cubic's node.
The argument is clamped to the table's span (CasADi's B-spline is zero outside its knots), so the
derivatives carry the clamp's derivative (zero outside the span), as CasADi's AD of the clamped
table would.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import make_interp_spline


def bspline_function(name: str, spline, outputs: int) -> ca.Function:
    """A SciPy ``BSpline`` of ``outputs`` values per point as CasADi's B-spline Function l -> (outputs,)."""
    k = int(spline.k)
    count = len(spline.t) - k - 1  # (SciPy's derivative keeps padding rows beyond the coefficients)
    coefficients = np.asarray(spline.c, dtype=float)[:count].reshape(count, outputs)
    return ca.Function.bspline(name, [list(map(float, spline.t))], coefficients.ravel(order="C").tolist(), [k], outputs)


@dataclass(frozen=True)
class TaylorTable:
    """``value``: l -> c(l) (clamped to the span); ``first``: l -> (c, c'); ``second``: l -> (c, c', c'')."""

    value: ca.Function
    first: ca.Function
    second: ca.Function


def taylor_table(name: str, grid: np.ndarray, values: np.ndarray, lower: float, upper: float) -> TaylorTable:
    """The interpolating cubic of ``values`` (n_grid, outputs) on ``grid`` and its derivatives, the
    argument clamped to [lower, upper] (see the module docstring)."""
    values = np.asarray(values, dtype=float)
    outputs = values.shape[1]
    cubic = make_interp_spline(np.asarray(grid, dtype=float), values, k=3)
    splines = [bspline_function(f"{name}_d{k}", cubic.derivative(k) if k else cubic, outputs) for k in range(3)]
    x = ca.MX.sym("l")
    at = ca.fmin(ca.fmax(x, lower), upper)
    slope = ca.jacobian(at, x)  # 1 inside the span, 0 outside
    c0, c1, c2 = splines[0](at), splines[1](at) * slope, splines[2](at) * slope**2
    return TaylorTable(value=ca.Function(name, [x], [c0]),
                       first=ca.Function(f"{name}_first_order", [x], [c0, c1]),
                       second=ca.Function(f"{name}_taylor", [x], [c0, c1, c2]))


def taylor_derivatives(R: ca.SX, u: ca.SX, e: ca.SX, l_index: int, mu: ca.SX) -> tuple:
    """The exact Jacobian dR/du and Lagrangian Hessian d2 (mu^T R) / du2 of an SX expression R(u, e)
    that reads a :class:`TaylorTable` c(l) through its local Taylor polynomial c0 + c1 e + c2 e^2 / 2
    in the offset e = l - l0 from the point's own length l0 = u[l_index], e a symbol of its own.

    The total derivative in l is the partial one (R may read l directly) plus the one in e,

        J = dR/d(u, e) T,     H = T^T ∇²_(u,e) (mu^T R) T,     T = [I; e_l^T],

    then e = 0 is substituted symbolically, so the graph keeps only the Taylor terms that survive (c0
    in the values, c1 in the l column, c2 in the l-l entry), with their structural nonzeros only."""
    n_in = u.shape[0]
    T = ca.vertcat(ca.SX.eye(n_in), ca.SX(ca.DM.triplet([0], [l_index], [1.0], 1, n_in)))  # d(u, e)/du along l
    ue = ca.vertcat(u, e)
    jac = ca.substitute(ca.mtimes(ca.jacobian(R, ue), T), e, 0)
    hess = ca.substitute(ca.mtimes([T.T, ca.hessian(ca.dot(mu, R), ue)[0], T]), e, 0)
    return jac, hess
