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
from functools import cached_property

import casadi as ca
import numpy as np


def gauss_legendre(npoints: int):
    """Gauss-Legendre nodes and weights on [0, 1].

    Exact for polynomials of degree ``2*npoints - 1``.
    """
    x, w = np.polynomial.legendre.leggauss(npoints)
    return 0.5 * (x + 1.0), 0.5 * w


def composite_gauss(elements: int, points: int):
    """``points`` Gauss-Legendre nodes on each of ``elements`` equal sub-intervals of [0, 1]."""
    x, w = gauss_legendre(points)
    left = np.arange(elements)[:, None] / elements
    return (left + x[None, :] / elements).ravel(), np.tile(w / elements, elements)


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
        ``"quarter_sine+linear"``: the static shape x of a bar under a tip load (which gives the
        strain at x = 1 the quarter sines lack), orthonormalised against the sines, followed by
        the n quarter sines;
        ``"sine"``: sqrt(2) sin(i pi x), i = 1..n (Eq. 12, guiding cables, fixed at both ends);
        ``"hat"``: finite elements, the n piecewise-linear hat functions of the nodes x_j = j / n,
        j = 1..n (fixed at x = 0, free at x = 1): a strain constant on each element, so a slack
        segment of a tension-only rope is represented element by element.
    n : int
        Number of sines (of elements for ``"hat"``).
    """

    kind: str
    n: int

    KINDS = ("quarter_sine", "quarter_sine+linear", "sine", "hat")
    #: Gauss-Legendre points per element of the ``"hat"`` quadratures: the energies' densities are
    #: polynomials of degree <= 5 on each element (exact); the tension-only correction is kinked
    #: where the rope goes slack inside an element.
    POINTS_PER_ELEMENT = 3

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
        """The largest wavenumber of a sine basis; for ``"hat"``, pi n (the mesh's shortest wave)."""
        return math.pi * self.n if self.kind == "hat" else float(self._wavenumbers()[-1])

    def quadrature(self):
        """(nodes, weights) on [0, 1] integrating products of two trial functions or their slopes, times a
        polynomial of degree <= 4, to machine precision: global Gauss-Legendre for the sines
        (:func:`quadrature_points_for`), per element for ``"hat"``."""
        if self.kind == "hat":
            return composite_gauss(self.n, self.POINTS_PER_ELEMENT)
        return gauss_legendre(quadrature_points_for(self.max_wavenumber))

    def slack_quadrature(self):
        """(nodes, weights) on [0, 1] for the tension-only rope's correction, whose integrand min(0, N)
        has a kink where the rope goes slack: per element for ``"hat"``, and for the sines
        :data:`POINTS_PER_ELEMENT` points on each of 3 size sub-intervals (a kink costs O(h^2))."""
        return composite_gauss(self.n if self.kind == "hat" else 3 * self.size, self.POINTS_PER_ELEMENT)

    @cached_property
    def _static_shape(self):
        """The static shape x made orthonormal to the quarter sines: (coefficients c_k, norm).

        ``r(x) = (x - sum_k c_k phi_k(x)) / norm`` with ``c_k = int x phi_k = sqrt(2) (-1)^(k+1) / beta_k^2``.
        It spans the same space as {x, phi_k} but keeps the mass matrix well conditioned (x alone
        is within ~1e-3 of the sines' span at n = 10, which made the saddle-point systems of the
        DAE and the implicit steps lose five digits).
        """
        k = self._wavenumbers()
        signs = (-1.0) ** np.arange(self.n)
        c = math.sqrt(2.0) * signs / k**2
        # norm^2 = 1/3 - sum_{k<=n} c_k^2 = sum_{k>n} 2 / beta_k^4 (Parseval), summed directly: the
        # difference would cancel to a few digits at large n.  Terms beyond 10^6 add < 1e-19 relative.
        beyond = (2.0 * np.arange(self.n + 1, self.n + 1_000_001) - 1.0) * (np.pi / 2)
        return c, math.sqrt(float(np.sum(2.0 / beyond[::-1] ** 4)))

    def values(self, x) -> np.ndarray:
        """Trial functions at points ``x``: array (len(x), size)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if self.kind == "hat":
            return np.clip(1.0 - np.abs(self.n * x[:, None] - np.arange(1, self.n + 1)[None, :]), 0.0, None)
        s = math.sqrt(2.0) * np.sin(np.outer(x, self._wavenumbers()))
        if self.kind == "quarter_sine+linear":
            c, norm = self._static_shape
            s = np.hstack([((x - s @ c) / norm)[:, None], s])
        return s

    def slopes(self, x) -> np.ndarray:
        """First derivatives d/dx of the trial functions at ``x``: array (len(x), size)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if self.kind == "hat":
            return self._hat_slopes(x)
        k = self._wavenumbers()
        d = math.sqrt(2.0) * k * np.cos(np.outer(x, k))
        if self.kind == "quarter_sine+linear":
            c, norm = self._static_shape
            d = np.hstack([((1.0 - d @ c) / norm)[:, None], d])
        return d

    def _hat_slopes(self, x):
        """Slopes of the hats: on element e (x in [e / n, (e + 1) / n), the last one closed), -n for
        node e and +n for node e + 1 (node 0 is the fixed end)."""
        n = self.n
        element = np.clip(np.floor(n * x).astype(int), 0, n - 1)
        d = np.zeros((x.size, n))
        rows = np.arange(x.size)
        d[rows, element] = n  # node e + 1 is column e
        left = element >= 1
        d[rows[left], element[left] - 1] = -n
        return d

    def symbolic_values(self, x):
        """Trial functions at a CasADi scalar ``x`` (a row vector), for moving points like l/L.

        The wavenumbers step by pi, so the sines follow from one sine and one cosine by the
        Chebyshev recurrence ``sin(w_{k+1} x) = 2 cos(pi x) sin(w_k x) - sin(w_{k-1} x)``, with
        ``sin(w_0 x)`` = 0 (sine) or ``-sin(pi x / 2)`` (quarter sine). The model evaluates the guide
        modes at every sleeve quadrature node, where one trigonometric call per mode was ~10 % of a
        step's time in C; the recurrence's rounding grows like k^2 eps (6e-15 at n = 10, 2e-14 at 30).
        """
        if self.kind == "hat":
            raise ValueError("symbolic_values: the moving-point evaluation is for sine bases (the guides)")
        k = self._wavenumbers()
        first, cos_pi = ca.sin(float(k[0]) * x), ca.cos(math.pi * x)
        prev = 0.0 if self.kind == "sine" else -first
        two_cos, sines = 2 * cos_pi, [first]
        for _ in range(1, self.n):
            prev, cur = sines[-1], two_cos * sines[-1] - prev
            sines.append(cur)
        terms = [math.sqrt(2.0) * s for s in sines]
        if self.kind == "quarter_sine+linear":
            c, norm = self._static_shape
            terms = [(x - sum(float(ci) * t for ci, t in zip(c, terms))) / norm] + terms
        return ca.horzcat(*terms)


class SleeveShape:
    """Static deflection of a guiding cable under a point load at the sleeve (a moving tent).

    A string of length L fixed at both ends, with the tension of Eq. (8) growing linearly
    upwards, T(eta) = Tb + r (1 - eta) with r = rho2 g L, loaded by a lateral point force at
    eta_s = l/L, deflects as ``(T y_eta / L)_eta = 0`` away from the load.  With the
    flexibility integral ::

        F(eta) = int_0^eta L / T(e) de = (L / r) ln[(Tb + r) / (Tb + r (1 - eta))]   (m/N)

    the deflection normalised to 1 at the sleeve is the tent ::

        s(eta; eta_s) = F(eta) / F(eta_s)                    for eta <= eta_s,
                        (F(1) - F(eta)) / (F(1) - F(eta_s))   for eta >= eta_s,

    and its static stiffness at the sleeve (the point force per unit sleeve deflection) is ::

        kappa = int_0^1 (T / L) s_eta^2 deta = 1 / F(eta_s) + 1 / (F(1) - F(eta_s))   (N/m),

    with ``int (T / L) s_eta W_eta deta = kappa W(eta_s)`` for every W vanishing at both ends.
    Sine modes alone give this compliance only as an O(1/n) series; adding the tent makes it
    exact for every n.  All functions take ``lib`` = numpy or casadi, so the same formulas
    serve the symbolic model and the numeric post-processing.
    """

    @staticmethod
    def flexibility(eta, Tb, r, L, lib=np):
        """F(eta) (m/N), written with log1p so that it stays accurate as r / Tb -> 0."""
        return (L / r) * lib.log1p(r * eta / (Tb + r * (1 - eta)))

    @classmethod
    def values(cls, eta, eta_s, Tb, r, L, lib=np):
        """s(eta; eta_s), broadcasting ``eta`` against ``eta_s`` (numpy) or at scalars (casadi)."""
        F, Fs, F1 = (cls.flexibility(x, Tb, r, L, lib) for x in (eta, eta_s, 1.0))
        left, right = F / Fs, (F1 - F) / (F1 - Fs)
        if lib is np:
            return np.where(eta <= eta_s, left, right)
        return ca.if_else(eta <= eta_s, left, right)

    @classmethod
    def at_sleeve(cls, eta_s, Tb, r, L):
        """(F(eta_s), F(1), F'(eta_s), F''(eta_s)) with F' = dF/deta = L / T(eta): the sleeve's part
        of :meth:`side`, computed once for all quadrature nodes (symbolic)."""
        tension = Tb + r * (1 - eta_s)
        return (cls.flexibility(eta_s, Tb, r, L, ca), cls.flexibility(1.0, Tb, r, L, ca),
                L / tension, L * r / tension**2)

    @classmethod
    def side(cls, eta, sleeve, Tb, r, L, left):
        """(s, ds/deta_s, d2s/deta_s2) at eta on the left (eta < eta_s) or right side (symbolic),
        ``sleeve`` from :meth:`at_sleeve`.

        ``ds/deta_s`` is the rate at which the tent changes as the sleeve moves: the lateral
        velocity of the string is ``s dc/dt + c (ds/deta_s) v / L`` for a tent of amplitude c.
        With Fs = F(eta_s), F' and F'' there, and D = F(1) - Fs ::

            left:  s = F / Fs,   s' = -F F' / Fs^2,   s'' = F (2 F'^2 / Fs^3 - F'' / Fs^2)
            right: s = G / D,    s' = G F' / D^2,     s'' = G (F'' / D^2 + 2 F'^2 / D^3),  G = F(1) - F
        """
        Fs, F1, dFs, ddFs = sleeve
        F = cls.flexibility(eta, Tb, r, L, ca)
        if left:
            return F / Fs, -F * dFs / Fs**2, F * (2 * dFs**2 / Fs**3 - ddFs / Fs**2)
        G, D = F1 - F, F1 - Fs
        return G / D, G * dFs / D**2, G * (ddFs / D**2 + 2 * dFs**2 / D**3)

    @classmethod
    def stiffness(cls, eta_s, Tb, r, L, lib=np):
        """kappa (N/m), the static stiffness of the string at the sleeve."""
        Fs, F1 = cls.flexibility(eta_s, Tb, r, L, lib), cls.flexibility(1.0, Tb, r, L, lib)
        return 1 / Fs + 1 / (F1 - Fs)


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

    quad_terms, lin_terms = [], []
    const = 0
    nf = f.shape[0]
    for a in range(nf):
        for b in range(nf):
            h_ab = hess[a, b]
            if h_ab.is_zero():
                continue
            for p, c in enumerate(_taylor_coefficients(h_ab, x)):
                if not c.is_zero():
                    quad_terms.append((c, (B[a] * moments(p)[:, None]).T @ B[b]))
        g_a = grad0[a]
        if not g_a.is_zero():
            for p, c in enumerate(_taylor_coefficients(g_a, x)):
                if not c.is_zero():
                    lin_terms.append((c, (B[a].T @ moments(p))[:, None]))
    for p, c in enumerate(_taylor_coefficients(const0, x)):
        const += c / (p + 1)
    quad = ca.SX(nz, nz)
    for c, gram in combine_proportional(quad_terms):
        quad += c * clean(gram)
    lin = ca.SX(nz, 1)
    for c, vec in combine_proportional(lin_terms):
        lin += c * clean(vec)
    return 0.5 * ca.mtimes([z.T, quad, z]) + ca.dot(lin, z) + const


def combine_proportional(terms, probes=3, rtol=1e-12):
    """Combine the terms of ``sum_t c_t A_t`` whose symbolic coefficients are constant multiples
    of each other: ``[(c_t, A_t)]`` -> ``[(c_g, sum_{t in g} (c_t / c_g) A_t)]``.

    The density's polynomial coefficients mostly share a symbolic factor (the transport term's
    (v / l)^2 (1 - xi)^2 gives v^2 / l times 1, -2, 1), so their numeric moment matrices can be
    summed once instead of each being multiplied into the expression graph: the paper basis'
    ``matrices`` 11.5k -> 6.4k operations (n = 10). Proportionality is read off the coefficients' values at
    ``probes`` pseudo-random points of their symbols (the same ratio at every point, to ``rtol``,
    and no zero value); the ratio is that of the first point.
    """
    if not terms:
        return []
    coeffs = ca.vertcat(*[c for c, _ in terms])
    symbols = ca.symvar(coeffs)
    rng = np.random.default_rng(20261216)  # fixed: the build stays deterministic
    fn = ca.Function("coefficients", symbols, [coeffs])
    values = np.column_stack([np.asarray(fn(*rng.uniform(0.5, 1.5, len(symbols)))).ravel()
                              for _ in range(probes)])  # (terms, probes)
    groups = []  # [coefficient, its values, summed matrix]
    for (c, mat), vals in zip(terms, values):
        for group in groups:
            if np.all(vals != 0) and np.all(group[1] != 0):
                ratio = vals / group[1]
                if np.all(np.abs(ratio - ratio[0]) <= rtol * abs(ratio[0])):
                    group[2] = group[2] + ratio[0] * mat
                    break
        else:
            groups.append([c, vals, np.array(mat, dtype=float)])
    return [(c, mat) for c, _, mat in groups]


def _sparse_dm(mat: np.ndarray) -> ca.DM:
    """A CasADi DM holding only the nonzero entries of ``mat`` (structural zeros elsewhere)."""
    mat = np.atleast_2d(mat)
    rows, cols = np.nonzero(mat)
    return ca.DM.triplet(rows.tolist(), cols.tolist(), mat[rows, cols].tolist(), *mat.shape)
