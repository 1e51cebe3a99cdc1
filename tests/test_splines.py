"""The planner's spline tables (hoist_ocp.planning.splines): exact on cubics, clamped outside the span,
the same table as CasADi's B-spline interpolant."""

import casadi as ca
import numpy as np
import pytest

from hoist_ocp.planning.splines import taylor_table

GRID = 3.0 + 247.0 * 0.5 * (1 - np.cos(np.pi * np.arange(41) / 40))  # Chebyshev-Lobatto, as the planner's


def cubic(x, k):
    """A cubic per output k, and its first and second derivatives."""
    a, b, c, d = 1.0 + k, -0.3 * k, 2e-3 * (k + 1), -4e-6 * (k - 1)
    return (a + b * x + c * x**2 + d * x**3, b + 2 * c * x + 3 * d * x**2, 2 * c + 6 * d * x)


def evaluate(fn, xs):
    out = fn.map(len(xs))(np.asarray(xs, dtype=float)[None, :])
    return [np.asarray(v) for v in (out if isinstance(out, (tuple, list)) else [out])]


def test_a_cubic_is_reproduced_with_its_derivatives():
    values = np.stack([cubic(GRID, k)[0] for k in range(3)], axis=1)
    table = taylor_table("t", GRID, values, GRID[0], GRID[-1])
    xs = np.linspace(GRID[0] + 1e-9, GRID[-1] - 1e-9, 57)
    c0, c1, c2 = evaluate(table.second, xs)
    for k in range(3):
        exact = cubic(xs, k)
        for got, want in zip((c0[k], c1[k], c2[k]), exact):
            assert np.allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    first = evaluate(table.first, xs)
    assert np.array_equal(first[0], c0) and np.array_equal(first[1], c1)
    assert np.array_equal(evaluate(table.value, xs)[0], c0)


def test_outside_the_span_the_value_is_held_and_the_derivatives_vanish():
    values = np.stack([cubic(GRID, k)[0] for k in range(2)], axis=1)
    lo, hi = 10.0, 200.0
    table = taylor_table("t", GRID, values, lo, hi)
    c0, c1, c2 = evaluate(table.second, [lo - 5.0, hi + 5.0, 0.5 * (lo + hi)])
    at_lo, at_hi = evaluate(table.value, [lo, hi])[0].T
    assert np.allclose(c0[:, 0], at_lo, rtol=1e-14) and np.allclose(c0[:, 1], at_hi, rtol=1e-14)
    assert np.all(c1[:, :2] == 0) and np.all(c2[:, :2] == 0)
    assert np.all(c1[:, 2] != 0)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_table_is_casadis_interpolant(seed):
    """The not-a-knot cubic on the grid is the one CasADi's "bspline" interpolant builds, and its
    derivative splines are the interpolant's derivatives (to rounding)."""
    rng = np.random.default_rng(seed)
    values = np.sin(GRID[:, None] / rng.uniform(5, 40, 6)) / GRID[:, None]
    table = taylor_table("t", GRID, values, GRID[0], GRID[-1])
    reference = ca.interpolant("r", "bspline", [GRID], values.ravel(order="C"))
    x = ca.MX.sym("x")
    c = reference(x)
    ref = ca.Function("ref", [x], [c, ca.jacobian(c, x), ca.jacobian(ca.jacobian(c, x), x)])
    xs = rng.uniform(GRID[0], GRID[-1], 40)
    for got, want in zip(evaluate(table.second, xs), evaluate(ref, xs)):
        assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()
