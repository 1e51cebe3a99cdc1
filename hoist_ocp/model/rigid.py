"""A separate rigid-rail model: the bucket cannot rotate (theta1 = 0), no guiding cables.

The paper's Fig. 7 checks its cable-guided model in the limit Tb -> infinity against a rigid-rail
model. Here that model is built from the same hoisting-cable energy. Its trial functions
(:data:`RIGID_BASES`):

* ``"enriched"`` (default): for u the quarter sines plus the static shape xi (fixed at the sheave,
  the bucket at the end). The bucket's inertia is carried by the strain at the bucket end,
  Q1 du/dx + Q23 dtheta/dx = N(l), which every quarter sine has zero there: without xi that end force
  is missing and the answer converges slowly (as the paper basis does). For theta, with a swivel that
  transmits torque (lam > 0), full sines sqrt(2) sin(i pi xi), which vanish at both ends because
  theta(l) = theta1 / lam = 0 (their slopes at the bucket are free); for lam = 0 the cable end twists
  freely (its torque Q23 du/dx + Q4 dtheta/dx = 0 there) and theta gets the quarter sines plus xi too.
* ``"paper"``: quarter sines for u (and for theta with lam = 0), the reproduction of the printed Fig. 7.

The one constraint u(1) = u1 is eliminated with u1 as the dependent coordinate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .hoist import PHYSICAL_PARAMETERS, evaluate_batch, hoisting_cable_energy
from .lagrange import LagrangianSystem, derive_equations
from .modes import Basis


@dataclass(frozen=True)
class RigidRailModel:
    """Coordinates q = (q_u, q_theta, u1) (``u_basis.size``, ``theta_basis.size``, 1); reduced ones drop u1."""

    n: int
    u_basis: Basis
    theta_basis: Basis
    nullspace: ca.Function = field(repr=False)
    reduced: ca.Function = field(repr=False)
    forcing: ca.Function = field(repr=False)
    Phi: np.ndarray = field(repr=False)
    _maps: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_q(self) -> int:
        return self.u_basis.size + self.theta_basis.size + 1

    @property
    def n_reduced(self) -> int:
        return self.n_q - 1

    @property
    def theta_slice(self) -> slice:
        """Where theta's coordinates are in q."""
        return slice(self.u_basis.size, self.u_basis.size + self.theta_basis.size)

    def evaluate(self, name, *columns, chunk: int = 256):
        """As :meth:`hoist_ocp.model.hoist.HoistModel.evaluate`."""
        return evaluate_batch(self, name, columns, chunk)


#: The rigid-rail model's trial-function sets (module docstring).
RIGID_BASES = ("enriched", "paper")


def build_rigid_rail_model(n: int, torque_transmitting: bool = True, basis: str = "enriched") -> RigidRailModel:
    """Build the rigid-rail model with ``n`` sines per field (plus xi in the ``"enriched"`` basis)."""
    if basis not in RIGID_BASES:
        raise ValueError(f"basis = {basis!r}: allowed values are {', '.join(map(repr, RIGID_BASES))}")
    end_kind = "quarter_sine+linear" if basis == "enriched" else "quarter_sine"
    ub = Basis(end_kind, n)
    tb = Basis("sine" if torque_transmitting else end_kind, n)
    nu, nt = ub.size, tb.size
    N = nu + nt + 1
    q, qd = ca.SX.sym("q", N), ca.SX.sym("qd", N)
    z = ca.vertcat(q, qd)
    phys = ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    P = {name: phys[i] for i, name in enumerate(PHYSICAL_PARAMETERS)}
    l, v, w = (ca.SX.sym(nm) for nm in ("l", "v", "w"))
    acc, ed, edd = ca.SX.sym("a"), ca.SX.sym("ed"), ca.SX.sym("edd")
    sd, sdd = ca.SX.sym("sd", 3), ca.SX.sym("sdd", 3)

    def rows(start, size, shape_fn, velocity=False):
        def fn(nodes):
            out = np.zeros((len(nodes), 2 * N))
            off = (N if velocity else 0) + start
            out[:, off:off + size] = shape_fn(nodes)
            return out
        return fn

    T, V = hoisting_cable_energy(ub, tb, rows(0, nu, ub.values, True), rows(0, nu, ub.values),
                                 rows(0, nu, ub.slopes), rows(nu, nt, tb.values, True), rows(nu, nt, tb.slopes),
                                 z, P, l, v, w)
    T += 0.5 * P["m"] * (w + qd[N - 1]) ** 2
    V += -P["m"] * P["g"] * q[N - 1]
    U1 = ca.DM(ub.values([1.0]))
    constraint = ca.mtimes(U1, q[:nu]) - q[N - 1]
    eom = derive_equations(LagrangianSystem(q=q, qd=qd, s=ca.vertcat(l, v, w), sd=sd, sdd=sdd,
                                            kinetic=T, potential=V, constraints=constraint))
    subs = ca.substitute([eom.M, eom.f], [w, sd, sdd],
                         [v + ed, ca.vertcat(v, acc, acc + edd), ca.vertcat(acc, 0, 0)])
    M, f = subs
    C, K = -ca.jacobian(f, qd), -ca.jacobian(f, q)
    F = ca.substitute(f, z, ca.DM.zeros(2 * N))
    Phi = np.zeros((N, N - 1))
    Phi[:N - 1, :] = np.eye(N - 1)
    Phi[N - 1, :nu] = ub.values([1.0])[0]        # u1 = u(1)
    Pm = ca.DM(Phi)
    zero = ca.DM.zeros(N, N - 1)
    drive = [l, v, acc, ed, edd, phys]
    names = ["l", "v", "a", "ed", "edd", "phys"]
    MG, CG, KG, FG = ca.mtimes([Pm.T, M, Pm]), ca.mtimes([Pm.T, C, Pm]), ca.mtimes([Pm.T, K, Pm]), ca.mtimes(Pm.T, F)
    nullspace = ca.Function("nullspace_rigid", drive, [Pm, zero, zero, MG, CG, KG, FG], names,
                            ["Phi", "Phid", "Phidd", "MG", "CG", "KG", "FG"])
    reduced = ca.Function("reduced_rigid", drive, [MG, CG, KG], names, ["MG", "CG", "KG"])
    forcing = ca.Function("forcing_rigid", drive, [FG], names, ["FG"])
    return RigidRailModel(n=n, u_basis=ub, theta_basis=tb, nullspace=nullspace, reduced=reduced,
                          forcing=forcing, Phi=Phi)
