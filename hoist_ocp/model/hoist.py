"""The cable-guided hoist: kinetic and potential energy, constraints, and derived Functions.

Coordinates (named slices of q, see :class:`CoordinateLayout`):

* ``u``      generalized coordinates of the longitudinal displacement u(xi, t) of the hoisting cable,
* ``theta``  those of its torsion theta(xi, t),
* ``y1, y2`` those of the lateral displacements of the guiding cables y_i(eta, t),
* ``u1``     the bucket's vertical displacement (m), ``theta1`` its rotation (rad).

Displacements are measured relative to the head sheave, which moves rigidly by the
excitation e(t); x runs down from the sheave, xi = x / l(t), eta = x / L.

Energies (Eqs. 1-2 with the material derivative D/Dt = d/dt + v d/dx kept for both
u and theta, and the sheave excitation as a rigid shift of the whole hoisting cable)::

    T = 1/2 int_0^l [rho1 (v + de/dt + Du/Dt)^2 + J1 (Dtheta/Dt)^2] dx
        + 1/2 sum_i int_0^L rho2 (dy_i/dt)^2 dx + J/2 theta1'^2 + m/2 (v + de/dt + u1')^2
    V = int_0^l {1/2 [Q1 u_x^2 + 2 Q23 u_x theta_x + Q4 theta_x^2] + T0 u_x - rho1 g u} dx
        + sum_i int_0^L T_i/2 (y_i,x)^2 dx - m g u1

with ``Du/Dt = u_t|_xi + (v/l)(1 - xi) u_xi`` after the xi-transform (Eq. 7), T0 and T_i of Eq. (3).
Constraints (Eq. 10): ``u(1) - u1 = 0``, ``lam theta(1) - theta1 = 0``,
``y1(l/L) - a theta1 = 0``, ``y2(l/L) + b theta1 = 0``.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from ..params import HoistParams, check_type
from .lagrange import EquationsOfMotion, LagrangianSystem, derive_equations, index1_residual
from .modes import Basis, SleeveShape, gauss_legendre, integrate_quadratic_density
from .rope import axial_force, check_rope

#: Physical parameters passed to every model Function as one runtime vector, in this order.
PHYSICAL_PARAMETERS = (
    "lam", "m", "J", "Q1", "Q23", "Q4", "rho1", "J1", "rho2", "Tb1", "Tb2", "a", "b", "L", "g",
    "rayleigh_alpha", "rayleigh_beta",
)

#: Constraint multipliers, in order, with their meaning and unit.
#: The drive of every model Function: cable length (m), hoisting speed (m/s) and acceleration
#: (m/s^2), the sheave excitation's velocity (m/s) and acceleration (m/s^2).
DRIVE = ("l", "v", "a", "ed", "edd")


def split_drive(d):
    """The entries of a symbolic drive vector ``d`` in the order of :data:`DRIVE`."""
    return [d[i] for i in range(len(DRIVE))]


MULTIPLIERS = (
    ("axial_force", "N", "axial force of the hoisting cable on the bucket (mg at rest)"),
    ("swivel_torque", "N*m", "torque transmitted through the swivel"),
    ("guide_force_1", "N", "lateral force between guide sleeve 1 and guiding cable 1"),
    ("guide_force_2", "N", "lateral force between guide sleeve 2 and guiding cable 2"),
)


def cached_on(model, key, build):
    """``build()`` once per ``key`` for a frozen model dataclass with a ``_maps`` dict."""
    if key not in model._maps:
        model._maps[key] = build()
    return model._maps[key]


def evaluate_batch(model, name, columns, chunk):
    """Function ``name`` of ``model`` at many points (:class:`BatchEvaluator`, built once per chunk size)."""
    return cached_on(model, (name, chunk), lambda: BatchEvaluator(getattr(model, name), chunk))(*columns)


class BatchEvaluator:
    """A CasADi Function mapped over ``chunk`` points, called through zero-copy buffers.

    Converting CasADi DM results to numpy element by element costs more than the evaluation
    itself for matrices of this size; the buffer interface writes the nonzeros straight into
    numpy arrays, which are then scattered into dense arrays with precomputed indices.
    The buffers are shared state: threads of one process (an in-process Dask worker, say) take
    turns on one evaluator.
    """

    def __init__(self, fn: ca.Function, chunk: int):
        self.lock = threading.Lock()
        self.fn = fn
        self.chunk = chunk
        self.mapped = fn.map(chunk)
        self.buffer, self.trigger = self.mapped.buffer()
        self.args = []
        for i in range(self.mapped.n_in()):
            if not self.mapped.sparsity_in(i).is_dense():
                raise ValueError(f"input {i} of {fn.name()} must be dense")
            arr = np.zeros(self.mapped.nnz_in(i))
            self.buffer.set_arg(i, memoryview(arr))
            self.args.append(arr)
        self.res, self.shapes, self.flat = [], [], []
        for i in range(self.mapped.n_out()):
            sp = self.mapped.sparsity_out(i)
            arr = np.zeros(sp.nnz())
            self.buffer.set_res(i, memoryview(arr))
            self.res.append(arr)
            nr, ncol = fn.size1_out(i), fn.size2_out(i)
            self.shapes.append((nr, ncol))
            # position of each nonzero in a C-ordered (chunk, nr, ncol) array
            rows, cols = (np.asarray(x) for x in sp.get_triplet())
            point, col = np.divmod(cols, ncol)
            self.flat.append(None if sp.is_dense() else (point * nr + rows) * ncol + col)

    def __call__(self, *columns):
        cols = [np.atleast_2d(np.asarray(c, dtype=float)) for c in columns]
        if len(cols) != len(self.args):
            raise ValueError(f"{self.fn.name()}: expected {len(self.args)} inputs, got {len(cols)}")
        with self.lock:
            return self._evaluate(cols)

    def _evaluate(self, cols):
        npts = max(c.shape[1] for c in cols)
        chunk = self.chunk
        outs = [np.zeros((npts, nr, nc)) for nr, nc in self.shapes]
        block_out = [np.zeros(chunk * nr * nc) for nr, nc in self.shapes]
        for start in range(0, npts, chunk):
            stop = min(start + chunk, npts)
            for arg, c in zip(self.args, cols):
                block = c if c.shape[1] == 1 else c[:, start:stop]
                if block.shape[1] == 1:
                    block = np.broadcast_to(block, (block.shape[0], chunk))
                elif block.shape[1] < chunk:
                    block = np.pad(block, ((0, 0), (0, chunk - block.shape[1])), mode="edge")
                arg[:] = block.ravel(order="F")
            self.trigger()
            for k, (res, (nr, nc), flat) in enumerate(zip(self.res, self.shapes, self.flat)):
                if flat is None:  # dense: nonzeros are column-major per point
                    mats = res.reshape(chunk, nc, nr).transpose(0, 2, 1)
                else:
                    buf = block_out[k]
                    buf[flat] = res
                    mats = buf.reshape(chunk, nr, nc)
                outs[k][start:stop] = mats[: stop - start]
        return outs


def physical_vector(p: HoistParams) -> np.ndarray:
    """The runtime parameter vector of :data:`PHYSICAL_PARAMETERS` for ``p``."""
    return np.array([float(getattr(p, name)) for name in PHYSICAL_PARAMETERS])


@dataclass(frozen=True)
class CoordinateLayout:
    """Named blocks of the generalized-coordinate vector q."""

    n_cable: int   # trial functions per hoisting-cable field
    n_guide: int   # sine modes per guiding cable
    n_static: int = 0  # static-correction (sleeve-load) shapes per guiding cable: 0 or 1

    @property
    def blocks(self) -> dict:
        sizes = (("u", self.n_cable), ("theta", self.n_cable), ("y1", self.n_guide),
                 ("y2", self.n_guide), ("s1", self.n_static), ("s2", self.n_static),
                 ("u1", 1), ("theta1", 1))
        out, start = {}, 0
        for name, size in sizes:
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def size(self) -> int:
        return 2 * self.n_cable + 2 * self.n_guide + 2 * self.n_static + 2

    def index(self, name: str) -> int:
        """Index of a single-coordinate block (``u1``, ``theta1``)."""
        sl = self.blocks[name]
        if sl.stop - sl.start != 1:
            raise ValueError(f"block {name!r} has {sl.stop - sl.start} coordinates, not one")
        return sl.start

    @property
    def dependent(self) -> tuple:
        """Coordinates eliminated by the null-space reduction, one per constraint.

        u1 and theta1 carry coefficient -1 in the first two constraints; in the sleeve
        constraints the static-correction amplitude carries exactly 1 (the tent is 1 at the
        sleeve) or, without it, the first guide mode carries W_1(l/L) = sqrt(2) sin(pi l/L) > 0
        for 0 < l < L.  So this partition G_d is nonsingular for every lam in [0, 1] (the
        paper's choice, the first modes of u and theta, is singular at lam = 0).
        """
        b = self.blocks
        guides = ("s1", "s2") if self.n_static else ("y1", "y2")
        return (b["u1"].start, b["theta1"].start) + tuple(b[g].start for g in guides)

    @property
    def independent(self) -> tuple:
        dep = set(self.dependent)
        return tuple(i for i in range(self.size) if i not in dep)


@dataclass(frozen=True)
class HoistModel:
    """The symbolic hoist model for one discretisation and its CasADi Functions.

    Built once per (n, basis, guide modes) by :func:`build_model`; the physical
    parameters are a runtime input, so one model serves every bucket and swivel.

    Functions (``phys`` is the vector of :data:`PHYSICAL_PARAMETERS`):

    * ``matrices(l, v, a, ed, edd, phys) -> (M, C, K, F, G)``: ``M qdd + C qd + K q = F + G^T mu``,
      ``G q = 0`` (ed, edd: sheave excitation velocity and acceleration);
    * ``kkt(l, v, a, ed, edd, q, qd, phys) -> (M, f, G, gamma, g, gdot)``;
    * ``multipliers(l, v, a, ed, edd, q, qd, phys) -> mu``: the multipliers of Eq. (11) at a state,
      from ``M qdd = f + G^T mu``, ``G qdd = gamma``; ``multipliers_tension_only`` the same with the
      ``slack`` force added to f;
    * ``nullspace(l, v, a, ed, edd, phys) -> (Phi, Phid, Phidd, MG, CG, KG, FG)``: Eqs. (17)-(20);
      ``reduced`` -> (MG, CG, KG) and ``forcing`` -> FG are its parts, for the fixed-step path;
    * ``lift(qi, qid, l, v, a, ed, edd, phys) -> (q, qd)``: q = Phi qi, qd = Phi qid + Phid qi;
    * ``outputs(q, l, phys) -> (u1, theta1, theta_end, g)``;
    * ``energy(q, qd, l, v, ed, phys) -> (T, V)``.
    """

    layout: CoordinateLayout
    cable_basis: Basis
    guide_basis: Basis
    eom: EquationsOfMotion = field(repr=False)
    matrices: ca.Function = field(repr=False)
    kkt: ca.Function = field(repr=False)
    multipliers: ca.Function = field(repr=False)
    multipliers_tension_only: ca.Function = field(repr=False)
    nullspace: ca.Function = field(repr=False)
    reduced: ca.Function = field(repr=False)
    forcing: ca.Function = field(repr=False)
    recover: ca.Function = field(repr=False)
    lift: ca.Function = field(repr=False)
    outputs: ca.Function = field(repr=False)
    energy: ca.Function = field(repr=False)
    slack: ca.Function = field(repr=False)
    _maps: dict = field(default_factory=dict, repr=False, compare=False)

    def evaluate(self, name: str, *columns, chunk: int = 256):
        """Evaluate Function ``name`` at many points at once; one column of each input a point.

        Inputs with one column are broadcast. Uses a ``map`` of fixed size ``chunk`` (built once
        and cached), padding the last chunk. Returns a list of arrays (npts, rows, cols).
        """
        return evaluate_batch(self, name, columns, chunk)

    def cached(self, key, build):
        """``build()`` once per ``key``, kept with the model (the integrators' symbolic systems)."""
        return cached_on(self, key, build)

    def bucket_end_rows(self) -> np.ndarray:
        """Rows (2, 2 n_i) giving u(1) and theta(1) from the independent state xi = (q_i, qd_i).

        u1 = u(1) and theta1 = lam theta(1) (the first two constraints, Eq. 10) involve the cable
        coordinates only, which are all independent: no null-space basis is needed.
        """
        return self.cable_rows(self.cable_basis.values([1.0])[0])

    def cable_slope_rows(self, xi: float) -> np.ndarray:
        """Rows (2, 2 n_i) giving du/dxi and dtheta/dxi at ``xi`` from the independent state xi = (q_i, qd_i)
        (the strains times l: du/dx = (1 / l) du/dxi)."""
        return self.cable_rows(self.cable_basis.slopes([float(xi)])[0])

    def cable_rows(self, weights) -> np.ndarray:
        """Rows (2, 2 n_i) applying ``weights`` (one per cable trial function) to the u and theta
        coordinates of the independent state (the cable's coordinates are all independent)."""
        ind = list(self.layout.independent)
        blk = self.layout.blocks
        rows = np.zeros((2, 2 * len(ind)))
        for r, block in enumerate(("u", "theta")):
            for k, i in enumerate(range(blk[block].start, blk[block].stop)):
                rows[r, ind.index(i)] = weights[k]
        return rows

    def index1_dae(self, drive, x, z, phys, alpha: float, rope: str = "linear"):
        """(ode, alg) of the index-1 DAE at ``drive`` = (l, v, a, ed, edd): x = (q, qd), z = (qdd, mu),
        ode = (qd, qdd) and alg the Baumgarte-stabilised :func:`.lagrange.index1_residual` (the IDAS
        path and the C export's ``hoist_dae_residual``); ``rope = "tension_only"`` adds the ``slack``
        force to f (:mod:`hoist_ocp.model.rope`; linear in z still, nonlinear in x)."""
        N = self.n_q
        q, qd, qdd, mu = x[:N], x[N:], z[:N], z[N:]
        M, f, G, gamma, g, gdot = self.kkt(*drive, q, qd, phys)
        if check_rope(rope) == "tension_only":
            f = f + self.slack(drive[0], q, qd, phys)[0]
        return ca.vertcat(qd, qdd), ca.vertcat(*index1_residual(M, f, G, gamma, g, gdot, qdd, mu, alpha))

    def reduced_ode(self, drive, xi, phys, linsol: str | None = None):
        """The null-space ODE (Eq. 19) at ``drive``: xi = (q_i, qd_i) -> (qd_i, MG^-1 (FG - CG qd_i -
        KG q_i)), ``linsol`` CasADi's linear solver of MG (None: ``casadi.solve``'s default); the
        ``nullspace`` path and the C export's ``hoist_ode``."""
        Ni = self.n_reduced
        MG, CG, KG = self.reduced(*drive, phys)
        FG = self.forcing(*drive, phys)
        qi, qid = xi[:Ni], xi[Ni:]
        rhs = FG - ca.mtimes(CG, qid) - ca.mtimes(KG, qi)
        return ca.vertcat(qid, ca.solve(MG, rhs) if linsol is None else ca.solve(MG, rhs, linsol))

    def slack_rows(self):
        """The tension-only correction's quadrature in the independent coordinates (numbers):
        (nodes, weights, Bu, Bth), Bu and Bth (nodes, n_reduced) giving u_xi and theta_xi at the
        cable basis' slack quadrature nodes from q_i (the fixed path's Newton iteration)."""
        nodes, weights = self.cable_basis.slack_quadrature()
        rows = [self.cable_rows(w)[:, :self.n_reduced] for w in self.cable_basis.slopes(nodes)]
        return nodes, weights, np.array([r[0] for r in rows]), np.array([r[1] for r in rows])

    @property
    def n_q(self) -> int:
        return self.layout.size

    @property
    def n_reduced(self) -> int:
        return self.layout.size - len(self.layout.dependent)


def hoisting_cable_energy(u_basis, th_basis, u_t_rows, u_rows, u_xi_rows, th_t_rows, th_xi_rows, z, P, l, v, w):
    """Kinetic and potential energy of the hoisting cable, Eqs. (1)-(3) with Eq. (7).

    Densities per unit xi (dx = l dxi), with Du/Dt = u_t + (v/l)(1 - xi) u_xi and likewise for theta::

        T = 1/2 l [rho1 (w + Du/Dt)^2 + J1 (Dtheta/Dt)^2],       w = v + de/dt
        V = l {1/2 [Q1 u_x^2 + 2 Q23 u_x theta_x + Q4 theta_x^2] + T0 u_x - rho1 g u},
        u_x = u_xi / l,  T0 = [m + rho1 l (1 - xi)] g.

    ``*_rows`` map quadrature nodes to the rows of B (field = B z) for each local field.
    """
    xi = ca.SX.sym("xi")
    u_, u_xi, u_t, th_xi, th_t = (ca.SX.sym(nm) for nm in ("u", "u_xi", "u_t", "th_xi", "th_t"))
    transport = (v / l) * (1 - xi)  # d/dt at fixed x = d/dt at fixed xi - (v xi / l) d/dxi, plus v d/dx
    Du = u_t + transport * u_xi
    Dth = th_t + transport * th_xi
    T0 = (P["m"] + P["rho1"] * l * (1 - xi)) * P["g"]
    ux, thx = u_xi / l, th_xi / l
    kin = 0.5 * l * (P["rho1"] * (w + Du) ** 2 + P["J1"] * Dth**2)
    pot = l * (0.5 * (P["Q1"] * ux**2 + 2 * P["Q23"] * ux * thx + P["Q4"] * thx**2)
               + T0 * ux - P["rho1"] * P["g"] * u_)
    # the finer of the two bases' rules (the rigid-rail model's torsion may have sines where u has quarter sines)
    xn, xw = max(u_basis.quadrature(), th_basis.quadrature(), key=lambda rule: rule[0].size)
    T = integrate_quadratic_density(kin, xi, [(u_t, u_t_rows), (u_xi, u_xi_rows), (th_t, th_t_rows),
                                              (th_xi, th_xi_rows)], z, xn, xw)
    V = integrate_quadratic_density(pot, xi, [(u_, u_rows), (u_xi, u_xi_rows), (th_xi, th_xi_rows)], z, xn, xw)
    return T, V


def sleeve_quadrature(guide, eta_s):
    """Gauss-Legendre nodes on each side of the sleeve at ``eta_s`` (symbolic), with the guide
    trial functions there: a list of (weight, eta, W(eta) row, on_left), shared by both cables.

    The integrands are a smooth tent side times sines of wavenumber <= k_max on a sub-interval,
    so ceil(k_max / 2) + 8 nodes a side give the moments to ~1e-13 (tests/test_model.py).
    """
    nodes, weights = gauss_legendre(int(math.ceil(0.5 * guide.max_wavenumber)) + 8)
    out = []
    for on_left, lo, width in ((True, 0, eta_s), (False, eta_s, 1 - eta_s)):
        for xk, wk in zip(nodes, weights):
            eta = lo + width * float(xk)
            out.append((float(wk) * width, eta, guide.symbolic_values(eta), on_left))
    return out


def sleeve_moments(guide, quadrature, l, v, Tb, P):
    """The moments of a guiding cable's tent (see :class:`SleeveShape`) and their rates of change.

    With ``s(eta; eta_s)`` the tent, ``s'`` and ``s''`` its first and second derivatives in the
    sleeve position eta_s = l/L at fixed eta, and W the guide's sine modes, the moments ::

        m_W = int s W,   n_W = int s' W,   m_ss = int s^2,   m_sd = int s s',   m_dd = int s'^2

    (over eta in [0, 1], by the quadrature of :func:`sleeve_quadrature` on each side of the kink)
    change at the rate (v / L) d/deta_s, by Leibniz' rule over the two sides, with the jumps of the
    integrands at the kink (s is continuous there, s' jumps by -F'(eta_s) kappa) ::

        d m_W  = n_W,                      d n_W  = int s'' W - F'(eta_s) kappa W(eta_s),
        d m_ss = 2 m_sd,                   d m_sd = m_dd + int s s'' - F'(eta_s) kappa,
        d m_dd = 2 int s' s'' + F'(eta_s)^2 [1 / F(eta_s)^2 - 1 / (F(1) - F(eta_s))^2].

    (Differentiating the quadrature instead, its nodes moving with l through every sine, costs
    more operations than the moments themselves.)
    Returns (values, rates), two column vectors in the order (m_W, n_W, m_ss, m_sd, m_dd).
    """
    L = P["L"]
    eta_s = l / L
    r = P["rho2"] * P["g"] * L
    sleeve = SleeveShape.at_sleeve(eta_s, Tb, r, L)
    Fs, F1, dFs, _ = sleeve
    D = F1 - Fs
    kappa = 1 / Fs + 1 / D
    m_w = n_w = p_w = 0
    m_ss = m_sd = m_dd = s_s2 = d_s2 = 0
    for weight, eta, W, on_left in quadrature:
        s0, s1, s2 = SleeveShape.side(eta, sleeve, Tb, r, L, on_left)
        m_w += weight * s0 * W
        n_w += weight * s1 * W
        p_w += weight * s2 * W
        m_ss += weight * s0**2
        m_sd += weight * s0 * s1
        m_dd += weight * s1**2
        s_s2 += weight * s0 * s2
        d_s2 += weight * s1 * s2
    W_s = guide.symbolic_values(eta_s)
    values = ca.vertcat(m_w.T, n_w.T, m_ss, m_sd, m_dd)
    d_eta = ca.vertcat(n_w.T, (p_w - dFs * kappa * W_s).T, 2 * m_sd, m_dd + s_s2 - dFs * kappa,
                       2 * d_s2 + dFs**2 * (1 / Fs**2 - 1 / D**2))
    return values, d_eta * (v / L)


def sleeve_correction_energy(guide, moments, y, yd, c, cd, l, v, Tb, P):
    """Energy terms of a guiding cable's static-correction shape (see :class:`SleeveShape`).

    With ``y(eta, t) = sum_k W_k(eta) y_k + c s(eta; l/L)``, the lateral velocity at fixed eta is
    ``sum_k W_k yd_k + s cd + c (ds/deta_s) v / L``.  Returns the terms of ::

        T = 1/2 rho2 L int_0^1 ydot^2 deta,     V = 1/2 int_0^1 (T_i / L) y_eta^2 deta

    that involve c (the sine-sine terms are the plain guide energies).  Kinetic: in the moments
    ``(m_W, n_W, m_ss, m_sd, m_dd)`` of :func:`sleeve_moments`, passed as ``moments`` (symbols,
    so that the equations of motion take their time derivatives from there); potential in closed
    form, ``kappa (c^2 / 2 + c W(l/L) . y)``.
    """
    n_g = guide.size
    m_w, n_w = moments[:n_g].T, moments[n_g:2 * n_g].T
    m_ss, m_sd, m_dd = moments[2 * n_g], moments[2 * n_g + 1], moments[2 * n_g + 2]
    eta_s = l / P["L"]
    r = P["rho2"] * P["g"] * P["L"]
    rate = c * v / P["L"]
    kinetic = 0.5 * P["rho2"] * P["L"] * (
        2 * cd * ca.mtimes(m_w, yd) + 2 * rate * ca.mtimes(n_w, yd)
        + m_ss * cd**2 + 2 * m_sd * cd * rate + m_dd * rate**2)
    kappa = SleeveShape.stiffness(eta_s, Tb, r, P["L"], ca)
    potential = kappa * (0.5 * c**2 + c * ca.mtimes(guide.symbolic_values(eta_s), y))
    return kinetic, potential


#: The hoisting cable's trial functions of each model ``basis``: the paper's quarter sines (Eq. 12), with
#: the static shape xi added, or finite elements (hats in xi, for a rope that can go slack).
CABLE_BASES = {"paper": "quarter_sine", "enriched": "quarter_sine+linear", "elements": "hat"}


@lru_cache(maxsize=64)
def discretisation(n: int, basis: str = "enriched", n_guide: int | None = None,
                   guide_static: bool | None = None):
    """Trial functions and coordinate layout of a model: (cable Basis, guide Basis, layout).

    Pure and cheap (no CasADi), so results can be post-processed without building the model;
    cached, so each Basis (and its orthonormalised static shape) is set up once.
    ``guide_static`` None follows ``basis`` (True for ``"enriched"``).
    """
    if basis not in CABLE_BASES:
        raise ValueError(f"basis = {basis!r}: allowed values are {', '.join(map(repr, CABLE_BASES))}")
    n_guide = n if not n_guide else n_guide
    if guide_static is None:
        guide_static = basis != "paper"
    cable = Basis(CABLE_BASES[basis], n)
    guide = Basis("sine", n_guide)
    return cable, guide, CoordinateLayout(cable.size, guide.size, 1 if guide_static else 0)


def discretisation_for(p: HoistParams):
    """:func:`discretisation` for the parameters ``p``."""
    return discretisation(p.n, p.basis, p.guide_modes, p.guide_static)


#: Threads sharing this process (an in-process Dask worker, say) build each model once, and never
#: two CasADi graphs at the same time.
_BUILD_LOCK = threading.Lock()


def model_for(p: HoistParams) -> HoistModel:
    """The (cached) model for the discretisation of ``p``; built once per process."""
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    with _BUILD_LOCK:
        return build_model(p.n, p.basis, p.guide_modes, p.guide_static)


@lru_cache(maxsize=16)
def build_model(n: int, basis: str = "enriched", n_guide: int | None = None,
                guide_static: bool | None = None) -> HoistModel:
    """Build the symbolic hoist model and its Functions.

    Parameters
    ----------
    n : int
        Quarter-sine trial functions per hoisting-cable field (u and theta).
    basis : {"paper", "enriched"}
        ``"paper"``: Eq. (12) as printed; ``"enriched"``: the static shape xi added to u and theta.
    n_guide : int, optional
        Sine modes per guiding cable (default: n).
    guide_static : bool, optional
        Add to each guiding cable its static deflection under the sleeve load
        (:class:`SleeveShape`), which makes the sleeve compliance exact for any mode count.
        Default: True for ``"enriched"``, False for ``"paper"``.
    """
    cable, guide, layout = discretisation(n, basis, n_guide, guide_static)
    sym = _symbols(layout.size)
    T_cable, V_cable = _cable_energy(cable, layout, sym)
    T_guides, V_guides, moments = _guide_energies(guide, layout, sym)
    q, qd, P, w = sym["q"], sym["qd"], sym["P"], sym["w"]
    i_u1, i_th1 = layout.index("u1"), layout.index("theta1")
    T_bucket = 0.5 * P["m"] * (w + qd[i_u1]) ** 2 + 0.5 * P["J"] * qd[i_th1] ** 2
    V_bucket = -P["m"] * P["g"] * q[i_u1]
    kinetic = T_cable + T_guides + T_bucket
    potential = V_cable + V_guides + V_bucket
    U1 = ca.DM(cable.values([1.0]))  # trial functions at the bucket end, xi = 1
    eom, drive = _equations(sym, layout, kinetic, potential, _constraints(guide, layout, sym, U1), moments)
    slack = slack_function(cable, layout, sym)
    full = _full_functions(sym, eom, drive, slack)
    reduced = _nullspace_functions(sym, layout, full)
    theta_end = ca.mtimes(U1, q[layout.blocks["theta"]])
    outputs = ca.Function("outputs", [q, sym["l"], sym["phys"]], [q[i_u1], q[i_th1], theta_end, full["g"]],
                          ["q", "l", "phys"], ["u1", "theta1", "theta_end", "g"])
    energy = ca.Function("energy", [q, qd, sym["l"], sym["v"], sym["ed"], sym["phys"]],
                         [drive(kinetic), drive(potential)],
                         ["q", "qd", "l", "v", "ed", "phys"], ["T", "V"])
    return HoistModel(layout=layout, cable_basis=cable, guide_basis=guide, eom=eom,
                      matrices=full["matrices"], kkt=full["kkt"], multipliers=full["multipliers"], outputs=outputs,
                      multipliers_tension_only=full["multipliers_tension_only"], energy=energy, slack=slack, **reduced)


def slack_function(cable, layout, sym) -> ca.Function:
    """``slack(l, q, qd, phys) -> (f, V, N_min)`` of the tension-only rope (:mod:`hoist_ocp.model.rope`)
    by the cable basis' slack quadrature: with N_k the linear force and s_k = N_k + beta dN_k/dt where
    N_k < 0 (else 0) at node xi_k of weight w_k, ``f = sum_k w_k s_k [phi'(xi_k), (Q23 / Q1) phi'(xi_k)]``
    in the u and theta rows, ``V = -l sum_k w_k min(0, N_k)^2 / (2 Q1)``; zero while the rope is taut."""
    q, qd, P, l, blk = sym["q"], sym["qd"], sym["P"], sym["l"], layout.blocks
    nodes, weights = cable.slack_quadrature()
    slopes = ca.DM(cable.slopes(nodes))
    strain = [ca.mtimes(slopes, x[blk[b]]) for x in (q, qd) for b in ("u", "theta")]
    force = axial_force(P["m"], P["rho1"], P["g"], P["Q1"], P["Q23"], l, strain[0], strain[1], ca.DM(nodes))
    rate = (P["Q1"] * strain[2] + P["Q23"] * strain[3]) / l
    slack = ca.fmin(force, 0)
    s = ca.if_else(force < 0, force + P["rayleigh_beta"] * rate, 0) * ca.DM(weights)
    f = ca.SX(layout.size, 1)
    f[blk["u"]] = ca.mtimes(slopes.T, s)
    f[blk["theta"]] = (P["Q23"] / P["Q1"]) * ca.mtimes(slopes.T, s)
    energy = -l * ca.dot(ca.DM(weights), slack**2) / (2 * P["Q1"])
    return ca.Function("slack", [l, q, qd, sym["phys"]], [f, energy, ca.mmin(force)],
                       ["l", "q", "qd", "phys"], ["f", "V", "N_min"])


def _symbols(N: int) -> dict:
    """The model's symbols: q, qd (and z = (q, qd)), phys and its entries P, and the drive:
    s = (l, v, w) with w = v + de/dt the rigid velocity of the cable at the sheave, sd and sdd
    their time derivatives (sd[0] = v, sdd[0] = a are substituted later), a, ed, edd."""
    q, qd = ca.SX.sym("q", N), ca.SX.sym("qd", N)
    phys = ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    l, v, w = (ca.SX.sym(name) for name in ("l", "v", "w"))
    sd = ca.SX.sym("sd", 3)
    sdd = ca.SX.sym("sdd", 3)
    out = {"N": N, "q": q, "qd": qd, "z": ca.vertcat(q, qd), "phys": phys,
           "P": {name: phys[i] for i, name in enumerate(PHYSICAL_PARAMETERS)}, "l": l, "v": v, "w": w,
           "sd": sd, "sdd": sdd, "s": ca.vertcat(l, v, w), "a": ca.SX.sym("a")}
    out["ed"], out["edd"] = ca.SX.sym("ed"), ca.SX.sym("edd")
    return out


def _rows(layout, block, shape_fn, velocity=False):
    """A function nodes -> rows (len(nodes), 2 N) placing ``shape_fn(nodes)`` in the columns of
    ``block`` of z = (q, qd) (of qd with ``velocity``)."""
    N = layout.size
    offset = N if velocity else 0
    sl = layout.blocks[block]

    def fn(nodes):
        out = np.zeros((len(nodes), 2 * N))
        out[:, offset + sl.start: offset + sl.stop] = shape_fn(nodes)
        return out
    return fn


def _cable_energy(cable, layout, sym):
    return hoisting_cable_energy(cable, cable, _rows(layout, "u", cable.values, True), _rows(layout, "u", cable.values),
                                 _rows(layout, "u", cable.slopes), _rows(layout, "theta", cable.values, True),
                                 _rows(layout, "theta", cable.slopes), sym["z"], sym["P"], sym["l"], sym["v"],
                                 sym["w"])


def _guide_energies(guide, layout, sym):
    """Kinetic and potential energy of the guiding cables: density per unit eta (dx = L deta),
    tension T_i(eta) of Eq. (8), and with the static sleeve shapes their correction terms. The
    tents' moments enter the energies as symbols, driven like l: (symbols, rate symbols,
    acceleration symbols, values, rates), substituted after the equations of motion are derived
    (:func:`sleeve_moments`)."""
    P, z, q, qd, l, v, blk = sym["P"], sym["z"], sym["q"], sym["qd"], sym["l"], sym["v"], layout.blocks
    guide_static = layout.n_static > 0
    eta = ca.SX.sym("eta")
    y_eta, y_t = ca.SX.sym("y_eta"), ca.SX.sym("y_t")
    en, ew = guide.quadrature()
    T_guides, V_guides = 0, 0
    sleeve_nodes = sleeve_quadrature(guide, l / P["L"]) if guide_static else None
    moments = ([], [], [], [], [])
    for name, static, Tb in (("y1", "s1", P["Tb1"]), ("y2", "s2", P["Tb2"])):
        tension = Tb + P["rho2"] * P["g"] * P["L"] * (1 - eta)
        T_guides += integrate_quadratic_density(0.5 * P["rho2"] * P["L"] * y_t**2, eta,
                                                [(y_t, _rows(layout, name, guide.values, True))], z, en, ew)
        V_guides += integrate_quadratic_density(0.5 * tension * (y_eta / P["L"]) ** 2 * P["L"], eta,
                                                [(y_eta, _rows(layout, name, guide.slopes))], z, en, ew)
        if guide_static:
            i_c = blk[static].start
            values, rates = sleeve_moments(guide, sleeve_nodes, l, v, Tb, P)
            for group, tag in zip(moments[:3], ("", "d", "dd")):
                group.append(ca.SX.sym(f"moments{tag}_{name}", values.shape[0]))
            moments[3].append(values)
            moments[4].append(rates)
            T_c, V_c = sleeve_correction_energy(guide, moments[0][-1], q[blk[name]], qd[blk[name]], q[i_c],
                                                qd[i_c], l, v, Tb, P)
            T_guides += T_c
            V_guides += V_c
    return T_guides, V_guides, moments


def _constraints(guide, layout, sym, U1):
    """The constraints of Eq. (10): u(1) = u1, lam theta(1) = theta1, y1(l/L) = a theta1,
    y2(l/L) = -b theta1 (the sleeve value includes the tent, which is 1 at its kink)."""
    q, P, blk = sym["q"], sym["P"], layout.blocks
    i_u1, i_th1 = layout.index("u1"), layout.index("theta1")
    W_sleeve = guide.symbolic_values(sym["l"] / P["L"])  # guide trial functions at the sleeve, eta = l/L

    def sleeve(name, static):
        value = ca.mtimes(W_sleeve, q[blk[name]])
        return value + q[blk[static].start] if layout.n_static > 0 else value

    return ca.vertcat(ca.mtimes(U1, q[blk["u"]]) - q[i_u1], P["lam"] * ca.mtimes(U1, q[blk["theta"]]) - q[i_th1],
                      sleeve("y1", "s1") - P["a"] * q[i_th1], sleeve("y2", "s2") + P["b"] * q[i_th1])


def _equations(sym, layout, kinetic, potential, constraints, moment_groups):
    """Lagrange's equations with Rayleigh damping Q = -(alpha M + beta K_V) qd (M and K_V from the
    energies), and the substitution tying the drive's derivatives to the profile: sd = (v, a,
    a + edd), sdd = (a, ., .), the moments their values and rates. Returns (eom, drive), drive(expr)
    applying that substitution; the constraints depend on l only, so the jerk never appears."""
    q, qd, P, v, acc, ed, edd = sym["q"], sym["qd"], sym["P"], sym["v"], sym["a"], sym["ed"], sym["edd"]
    mass = ca.hessian(kinetic, qd)[0]
    stiff = ca.hessian(potential, q)[0]
    damping_force = -ca.mtimes(P["rayleigh_alpha"] * mass + P["rayleigh_beta"] * stiff, qd)
    moments, moments_d, moments_dd = (ca.vertcat(*group) for group in moment_groups[:3])
    system = LagrangianSystem(q=q, qd=qd, s=ca.vertcat(sym["s"], moments), sd=ca.vertcat(sym["sd"], moments_d),
                              sdd=ca.vertcat(sym["sdd"], moments_dd), kinetic=kinetic,
                              potential=potential, constraints=constraints, forces=damping_force)
    eom = derive_equations(system)
    subs_from = [sym["w"], sym["sd"], sym["sdd"], moments, moments_d, moments_dd]
    subs_to = [v + ed, ca.vertcat(v, acc, acc + edd), ca.vertcat(acc, 0, 0), ca.vertcat(*moment_groups[3]),
               ca.vertcat(*moment_groups[4]), ca.DM.zeros(moments_dd.shape)]
    if ca.depends_on(eom.gamma, ca.vertcat(sym["sdd"][1:], moments_dd)):  # structural guard for the substitution
        raise ValueError("constraint acceleration depends on the jerk: the constraints must depend on l only")

    def drive(expr):
        return ca.substitute([expr], subs_from, subs_to)[0]
    return eom, drive


def _full_functions(sym, eom, drive, slack) -> dict:
    """``matrices`` and ``kkt`` of the full model, and ``multipliers`` of a state from the
    saddle-point system's Schur complement: with X = M^-1 [f, G^T], (G X_G) mu = gamma - G X_f (M
    is nearly diagonal: the trial functions are orthogonal, so CasADi's sparse symbolic solve is
    cheap and replaces a dense solve per point)."""
    q, qd, z, phys, N = sym["q"], sym["qd"], sym["z"], sym["phys"], sym["N"]
    Mx, fx, Gx = drive(eom.M), drive(eom.f), drive(eom.G)
    gamma, gx, gdotx = drive(eom.gamma), drive(eom.g), drive(eom.gdot)
    Cx = -ca.jacobian(fx, qd)
    Kx = -ca.jacobian(fx, q)
    Fx = ca.substitute(fx, z, ca.DM.zeros(2 * N))
    drive_in = [sym["l"], sym["v"], sym["a"], sym["ed"], sym["edd"]]
    names = list(DRIVE)
    matrices = ca.Function("matrices", drive_in + [phys], [Mx, Cx, Kx, Fx, Gx],
                           names + ["phys"], ["M", "C", "K", "F", "G"])
    kkt = ca.Function("kkt", drive_in + [q, qd, phys], [Mx, fx, Gx, gamma, gx, gdotx],
                      names + ["q", "qd", "phys"], ["M", "f", "G", "gamma", "g", "gdot"])
    out = {"M": Mx, "C": Cx, "K": Kx, "F": Fx, "G": Gx, "g": gx, "drive_in": drive_in, "matrices": matrices,
           "kkt": kkt}
    for name, force in (("multipliers", fx), ("multipliers_tension_only", fx + slack(sym["l"], q, qd, phys)[0])):
        X = ca.solve(Mx, ca.horzcat(force, Gx.T))
        mu_state = ca.solve(ca.mtimes(Gx, X[:, 1:]), gamma - ca.mtimes(Gx, X[:, 0]))
        out[name] = ca.Function(name, drive_in + [q, qd, phys], [mu_state], names + ["q", "qd", "phys"], ["mu"])
    return out


def _nullspace_functions(sym, layout, full) -> dict:
    """The null-space reduction, Eqs. (16)-(20), with the partition of :class:`CoordinateLayout`:
    Phi and its rates, MG, CG, KG, FG (Phi^T applied once to each sum), and the full state and
    multipliers from the reduced one: q = Phi qi, qd = Phi qid + Phid qi, qdd = Phi qidd +
    2 Phid qid + Phidd qi, G_d^T mu = (M qdd - f)_d from the rows of the dependent coordinates."""
    Mx, Cx, Kx, Fx, Gx, drive_in = full["M"], full["C"], full["K"], full["F"], full["G"], full["drive_in"]
    N, phys, l, v, acc, names = sym["N"], sym["phys"], sym["l"], sym["v"], sym["a"], list(DRIVE)
    dep, ind = list(layout.dependent), list(layout.independent)
    G_d, G_i = Gx[:, dep], Gx[:, ind]
    E_d = ca.DM(np.eye(N)[:, dep])
    E_i = ca.DM(np.eye(N)[:, ind])
    Phi = E_i - ca.mtimes(E_d, ca.solve(G_d, G_i))
    dPhi = ca.reshape(ca.jacobian(ca.vec(Phi), l), Phi.shape)
    ddPhi = ca.reshape(ca.jacobian(ca.vec(dPhi), l), Phi.shape)
    Phid = dPhi * v
    Phidd = ddPhi * v**2 + dPhi * acc
    MG = ca.mtimes(Phi.T, ca.mtimes(Mx, Phi))
    CG = ca.mtimes(Phi.T, 2 * ca.mtimes(Mx, Phid) + ca.mtimes(Cx, Phi))
    KG = ca.mtimes(Phi.T, ca.mtimes(Mx, Phidd) + ca.mtimes(Cx, Phid) + ca.mtimes(Kx, Phi))
    FG = ca.mtimes(Phi.T, Fx)
    nullspace = ca.Function("nullspace", drive_in + [phys], [Phi, Phid, Phidd, MG, CG, KG, FG],
                            names + ["phys"], ["Phi", "Phid", "Phidd", "MG", "CG", "KG", "FG"])
    reduced = ca.Function("reduced", drive_in + [phys], [MG, CG, KG], names + ["phys"], ["MG", "CG", "KG"])
    qi, qid, qidd = (ca.SX.sym(nm, len(ind)) for nm in ("qi", "qid", "qidd"))
    q_full = ca.mtimes(Phi, qi)
    qd_full = ca.mtimes(Phi, qid) + ca.mtimes(Phid, qi)
    qdd_full = ca.mtimes(Phi, qidd) + 2 * ca.mtimes(Phid, qid) + ca.mtimes(Phidd, qi)
    f_full = Fx - ca.mtimes(Cx, qd_full) - ca.mtimes(Kx, q_full)
    mu = ca.solve(G_d.T, (ca.mtimes(Mx, qdd_full) - f_full)[dep])
    recover = ca.Function("recover", [qi, qid, qidd] + drive_in + [phys],
                          [q_full, qd_full, mu, ca.mtimes(Gx, q_full)],
                          ["qi", "qid", "qidd"] + names + ["phys"], ["q", "qd", "mu", "g"])
    forcing = ca.Function("forcing", drive_in + [phys], [FG], names + ["phys"], ["FG"])
    lift = ca.Function("lift", [qi, qid] + drive_in + [phys], [q_full, qd_full],
                       ["qi", "qid"] + names + ["phys"], ["q", "qd"])
    return {"nullspace": nullspace, "reduced": reduced, "forcing": forcing, "recover": recover, "lift": lift}
