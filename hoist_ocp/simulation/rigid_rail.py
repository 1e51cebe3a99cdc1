"""The rigid-rail model (:mod:`hoist_ocp.model.rigid`) simulated by the fixed-step path."""

from __future__ import annotations

import numpy as np

from ..model.hoist import physical_vector
from ..model.rigid import build_rigid_rail_model
from .common import TimeGrid
from .radau import integrate_radau


def simulate_rigid_rail(p, profile, t_end=None, dt_out=None, dt=None, basis: str = "enriched"):
    """Fixed-step simulation of the rigid-rail model for the parameters ``p`` (its n and lam) in
    ``basis`` (:data:`hoist_ocp.model.rigid.RIGID_BASES`).

    Returns (t, q) with q the full coordinates (q_u, q_theta, u1) at the output times, and the model.
    """
    model = build_rigid_rail_model(p.n, torque_transmitting=p.lam > 0, basis=basis)
    t_end = p.t_end if t_end is None else t_end
    dt_out = p.dt_out if dt_out is None else dt_out
    grid = TimeGrid.build(profile, t_end, dt_out)
    zeros = np.zeros(model.n_reduced)
    qi, _, _ = integrate_radau(model, p, physical_vector(p), grid, zeros, zeros, dt=dt or dt_out)
    return grid.t[grid.output], qi @ model.Phi.T, model
