"""A separate rigid-rail model: the bucket cannot rotate (theta1 = 0), no guiding cables.

The paper's Fig. 7 checks its cable-guided model in the limit Tb -> infinity against a rigid-rail
model. Here that model is built from the same hoisting-cable energy, with trial functions that suit
it: quarter sines for u (fixed at the sheave, bucket at the end) and, for a swivel that transmits
torque (lam > 0), full sines sqrt(2) sin(i pi xi) for theta, which vanish at both ends because
theta(l) = theta1 / lam = 0. For lam = 0 the cable end twists freely and theta keeps quarter sines.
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
    """Coordinates q = (q_u [n], q_theta [n], u1); reduced coordinates drop u1."""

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
        return 2 * self.n + 1

    @property
    def n_reduced(self) -> int:
        return 2 * self.n

    def evaluate(self, name, *columns, chunk: int = 256):
        """As :meth:`hoist_ocp.model.hoist.HoistModel.evaluate`."""
        return evaluate_batch(self, name, columns, chunk)


def build_rigid_rail_model(n: int, torque_transmitting: bool = True) -> RigidRailModel:
    """Build the rigid-rail model with ``n`` trial functions per field."""
    ub = Basis("quarter_sine", n)
    tb = Basis("sine" if torque_transmitting else "quarter_sine", n)
    N = 2 * n + 1
    q, qd = ca.SX.sym("q", N), ca.SX.sym("qd", N)
    z = ca.vertcat(q, qd)
    phys = ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    P = {name: phys[i] for i, name in enumerate(PHYSICAL_PARAMETERS)}
    l, v, w = (ca.SX.sym(nm) for nm in ("l", "v", "w"))
    acc, ed, edd = ca.SX.sym("a"), ca.SX.sym("ed"), ca.SX.sym("edd")
    sd, sdd = ca.SX.sym("sd", 3), ca.SX.sym("sdd", 3)

    def rows(start, shape_fn, velocity=False):
        def fn(nodes):
            out = np.zeros((len(nodes), 2 * N))
            off = (N if velocity else 0) + start
            out[:, off:off + n] = shape_fn(nodes)
            return out
        return fn

    T, V = hoisting_cable_energy(ub, tb, rows(0, ub.values, True), rows(0, ub.values), rows(0, ub.slopes),
                                 rows(n, tb.values, True), rows(n, tb.slopes), z, P, l, v, w)
    T += 0.5 * P["m"] * (w + qd[N - 1]) ** 2
    V += -P["m"] * P["g"] * q[N - 1]
    U1 = ca.DM(ub.values([1.0]))
    constraint = ca.mtimes(U1, q[:n]) - q[N - 1]
    eom = derive_equations(LagrangianSystem(q=q, qd=qd, s=ca.vertcat(l, v, w), sd=sd, sdd=sdd,
                                            kinetic=T, potential=V, constraints=constraint))
    subs = ca.substitute([eom.M, eom.f], [w, sd, sdd],
                         [v + ed, ca.vertcat(v, acc, acc + edd), ca.vertcat(acc, 0, 0)])
    M, f = subs
    C, K = -ca.jacobian(f, qd), -ca.jacobian(f, q)
    F = ca.substitute(f, z, ca.DM.zeros(2 * N))
    Phi = np.zeros((N, 2 * n))
    Phi[:2 * n, :] = np.eye(2 * n)
    Phi[N - 1, :n] = ub.values([1.0])[0]        # u1 = u(1)
    Pm = ca.DM(Phi)
    zero = ca.DM.zeros(N, 2 * n)
    drive = [l, v, acc, ed, edd, phys]
    names = ["l", "v", "a", "ed", "edd", "phys"]
    MG, CG, KG, FG = ca.mtimes([Pm.T, M, Pm]), ca.mtimes([Pm.T, C, Pm]), ca.mtimes([Pm.T, K, Pm]), ca.mtimes(Pm.T, F)
    nullspace = ca.Function("nullspace_rigid", drive, [Pm, zero, zero, MG, CG, KG, FG], names,
                            ["Phi", "Phid", "Phidd", "MG", "CG", "KG", "FG"])
    reduced = ca.Function("reduced_rigid", drive, [MG, CG, KG], names, ["MG", "CG", "KG"])
    forcing = ca.Function("forcing_rigid", drive, [FG], names, ["FG"])
    return RigidRailModel(n=n, u_basis=ub, theta_basis=tb, nullspace=nullspace, reduced=reduced,
                          forcing=forcing, Phi=Phi)
