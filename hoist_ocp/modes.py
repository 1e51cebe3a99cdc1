"""Trial functions, Gauss-Legendre quadrature, and the spatial integral of a quadratic density.

The assumed-modes method writes each displacement field as a sum of trial
functions times generalized coordinates (Eq. 11).  Energies are integrals over
the unit interval of densities that are quadratic in the local field values
(u, u_xi, u_t, ...) with coefficients polynomial in the coordinate xi.
:func:`integrate_quadratic_density` turns such a density into a quadratic form
in the generalized coordinates whose coefficient matrices are evaluated
numerically once; only the scalar physical factors stay symbolic.  This keeps
the CasADi expressions of M, C, K small (O(n^2), not O(n^2 x quadrature)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np


def gauss_legendre(npoints: int):
    """Gauss-Legendre nodes and weights on [0, 1].

    Exact for polynomials of degree ``2*npoints - 1``.
    """
    x, w = np.polynomial.legendre.leggauss(npoints)
    return 0.5 * (x + 1.0), 0.5 * w


def quadrature_points_for(max_wavenumber: float) -> int:
    """Number of Gauss-Legendre points that integrates products of trial functions,
    times a polynomial of degree <= 4, to machine precision.

    A product of two sines of wavenumbers k1, k2 <= K oscillates with at most 2K, and
    Gauss-Legendre with N nodes integrates exp(i w x) on [0, 1] super-exponentially well
    once N exceeds about e*w/4 (a Bessel-function bound), i.e. 1.36 K; 1.4 K plus a margin
    of 30 is used, and the test suite checks that doubling it changes nothing.
    """
    return int(math.ceil(1.4 * max_wavenumber)) + 30


@dataclass(frozen=True)
class Basis:
    """A set of trial functions on [0, 1].

    Parameters
    ----------
    kind : str
        ``"quarter_sine"``: sqrt(2) sin((2i-1) pi x / 2), i = 1..n (Eq. 12, hoisting cable,
        fixed at x = 0 and free at x = 1);
        ``"quarter_sine+linear"``: the function x followed by the n quarter sines (the static
        shape of a bar under a tip load, which gives the strain at x = 1 the quarter sines lack);
        ``"sine"``: sqrt(2) sin(i pi x), i = 1..n (Eq. 12, guiding cables, fixed at both ends).
    n : int
        Number of sines.
    """

    kind: str
    n: int

    KINDS = ("quarter_sine", "quarter_sine+linear", "sine")

    def __post_init__(self):
        if self.kind not in self.KINDS:
            raise ValueError(f"basis kind {self.kind!r}: allowed values are {self.KINDS}")
        if self.n < 1:
            raise ValueError(f"basis size n = {self.n}: must be >= 1")

    @property
    def size(self) -> int:
        return self.n + (1 if self.kind == "quarter_sine+linear" else 0)

    def _wavenumbers(self):
        i = np.arange(1, self.n + 1)
        return (2 * i - 1) * np.pi / 2 if self.kind.startswith("quarter_sine") else i * np.pi

    @property
    def max_wavenumber(self) -> float:
        return float(self._wavenumbers()[-1])

    def values(self, x) -> np.ndarray:
        """Trial functions at points ``x``: array (len(x), size)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        s = math.sqrt(2.0) * np.sin(np.outer(x, self._wavenumbers()))
        if self.kind == "quarter_sine+linear":
            s = np.hstack([x[:, None], s])
        return s

    def slopes(self, x) -> np.ndarray:
        """First derivatives d/dx of the trial functions at ``x``: array (len(x), size)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        k = self._wavenumbers()
        d = math.sqrt(2.0) * k * np.cos(np.outer(x, k))
        if self.kind == "quarter_sine+linear":
            d = np.hstack([np.ones((x.size, 1)), d])
        return d

    def symbolic_values(self, x):
        """Trial functions at a CasADi scalar ``x`` (a row vector), for moving points like l/L."""
        k = self._wavenumbers()
        terms = [math.sqrt(2.0) * ca.sin(float(ki) * x) for ki in k]
        if self.kind == "quarter_sine+linear":
            terms = [x] + terms
        return ca.horzcat(*terms)


def _taylor_coefficients(expr, x, max_degree=8):
    """Coefficients c_p of a polynomial ``expr = sum_p c_p x**p`` (symbolic in everything else).

    Raises ValueError when ``expr`` is not a polynomial in ``x`` of degree <= ``max_degree``.
    """
    coeffs = []
    d = expr
    for p in range(max_degree + 1):
        coeffs.append(ca.substitute(d, x, 0) / math.factorial(p))
        d = ca.jacobian(d, x)
        if d.nnz() == 0 or ca.simplify(d).is_zero():
            return coeffs
    raise ValueError(f"density coefficient is not a polynomial of degree <= {max_degree} in {x}")


def integrate_quadratic_density(density, x, fields, z, nodes, weights, drop_tol=1e-13):
    """Integrate a density quadratic in local field values over x in [0, 1].

    Implements, for ``f(x) = B(x) z`` (each local field value a numeric linear map of the
    generalized-coordinate vector z),

        int_0^1 l(x, f(x)) dx = 1/2 z^T [int B^T H(x) B dx] z + [int B^T g(x) dx]^T z + int c(x) dx

    with ``H = d^2 l / df^2``, ``g = dl/df at f = 0`` and ``c = l at f = 0``, each a polynomial
    in x whose symbolic coefficients (physical parameters, drive quantities) multiply numeric
    moment matrices ``int x^p B_a^T B_b dx`` computed by Gauss-Legendre quadrature.

    Parameters
    ----------
    density : casadi.SX
        Scalar density, quadratic in the field symbols, polynomial in ``x``.
    x : casadi.SX
        The spatial coordinate symbol (xi or eta).
    fields : list of (casadi.SX, callable)
        Each local field symbol with a function mapping node coordinates (array) to its
        rows of B: an array (len(nodes), len(z)).
    z : casadi.SX
        The generalized-coordinate vector the result is expressed in.
    nodes, weights : array
        Quadrature rule on [0, 1].
    drop_tol : float
        Moment-matrix entries below ``drop_tol`` times the matrix's largest entry are set
        to structural zero (orthogonality of the trial functions holds to round-off).
    """
    f = ca.vertcat(*[s for s, _ in fields])
    hess = ca.hessian(density, f)[0]
    if ca.jacobian(ca.vec(hess), f).nnz() and not ca.simplify(ca.jacobian(ca.vec(hess), f)).is_zero():
        raise ValueError("density is not quadratic in the field values")
    zero_f = ca.DM.zeros(f.shape)
    grad0 = ca.substitute(ca.gradient(density, f), f, zero_f)
    const0 = ca.substitute(density, f, zero_f)

    B = [np.asarray(rows(nodes), dtype=float) for _, rows in fields]  # each (nq, nz)
    nz = z.shape[0]

    def moments(p):
        return weights * nodes**p

    def clean(mat):
        scale = np.max(np.abs(mat)) if mat.size else 0.0
        mat = np.where(np.abs(mat) <= drop_tol * scale, 0.0, mat)
        return _sparse_dm(mat)

    quad = ca.SX(nz, nz)
    lin = ca.SX(nz, 1)
    const = 0
    nf = f.shape[0]
    for a in range(nf):
        for b in range(nf):
            h_ab = hess[a, b]
            if h_ab.is_zero():
                continue
            for p, c in enumerate(_taylor_coefficients(h_ab, x)):
                if c.is_zero():
                    continue
                gram = (B[a] * moments(p)[:, None]).T @ B[b]
                quad += c * clean(gram)
        g_a = grad0[a]
        if not g_a.is_zero():
            for p, c in enumerate(_taylor_coefficients(g_a, x)):
                if c.is_zero():
                    continue
                lin += c * clean((B[a].T @ moments(p))[:, None])
    for p, c in enumerate(_taylor_coefficients(const0, x)):
        const += c / (p + 1)
    return 0.5 * ca.mtimes([z.T, quad, z]) + ca.dot(lin, z) + const


def _sparse_dm(mat: np.ndarray) -> ca.DM:
    """A CasADi DM holding only the nonzero entries of ``mat`` (structural zeros elsewhere)."""
    mat = np.atleast_2d(mat)
    rows, cols = np.nonzero(mat)
    return ca.DM.triplet(rows.tolist(), cols.tolist(), mat[rows, cols].tolist(), *mat.shape)
