"""Force and torque along the hoisting cable, from its displacement and torsion fields.

With x measured down from the head sheave and xi = x / l, the axial force (N) and the torque (N*m)
of the cable are (Eq. 3 and the constitutive law of the potential energy)

    N(x, t) = T0(x, t) + Q1 du/dx + Q23 dtheta/dx,    T0 = [m + rho1 (l - x)] g,
    M(x, t) = Q23 du/dx + Q4 dtheta/dx,

with du/dx = (1 / l) du/dxi. u and theta are measured from the static state (q = 0 is static
equilibrium), so T0 is the static tension and the rest the dynamic part. The elastic force only:
Rayleigh damping's viscous part is not included.

**Static correction** (the mode-acceleration method). The trial functions carry the rope weight's
linear strain only as a truncated series, so the strain of a finite basis misses part of the
quasi-static response to the rigid acceleration a_r = a + e'' of the whole rope (the hoisting
acceleration plus the sheave's): under a constant a_r the exact force is [m + rho1 (l - x)] (g - a_r)
(lowering positive), the Ritz force differs by O(1/n). With ``acceleration`` given, :func:`rope_fields`
adds a_r(t) c(x, l(t)), c = -[m + rho1 (l - x)] - N_Ritz(x; q_1(l)), q_1 the model's quasi-static
state under a unit acceleration (:func:`hoist_ocp.model.modal.quasi_static_state`): exact in the
quasi-static limit, and the higher modes' quasi-static share of the dynamic response too (they are
far above any excitation). c is tabulated on Chebyshev points in l (:data:`CORRECTION_NODES`). The
torque is not corrected.

The paper's trial functions all have zero slope at xi = 1: in that basis du/dx and dtheta/dx vanish
at the bucket identically, so N(l) = m (g - a - e'') (the static correction alone) and M(l) = 0
whatever happens (:data:`BUCKET_END_WARNING`).
The default basis has xi in it and gives the strain at the bucket.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.polynomial import chebyshev

from .hoist import model_for
from .modal import quasi_static_state
from .rope import axial_force, rope_torque, tension_only

__all__ = ["axial_force", "rope_torque", "rope_fields", "static_correction", "static_sheave_force",
           "BucketEndWarning", "BUCKET_END_WARNING", "FORCE_FIELDS"]

#: Said when a bucket-end force or torque is asked of a result in the paper's basis.
BUCKET_END_WARNING = ("the paper basis has zero slope at the bucket (xi = 1): its rope force there is the quasi-static "
                      "m (g - a - e'') and its torque 0 whatever happens (no dynamic part); use the default basis "
                      "('enriched') for the bucket-end force")

#: The force fields of :func:`rope_fields`, with units.
FORCE_FIELDS = {"axial_force": "N", "torque": "N*m"}


class BucketEndWarning(UserWarning):
    """A rope force at the bucket was asked of a result whose basis cannot represent it."""


#: Chebyshev points in l on which the static correction is tabulated (interpolated between them).
CORRECTION_NODES = 24


def rope_fields(p, cable_basis, q_u, q_theta, l, xi, acceleration=None) -> dict:
    """N and M (:data:`FORCE_FIELDS`) at the points ``xi`` in [0, 1]: arrays (len(l), len(xi)); for
    ``p.rope = "tension_only"`` those of that law (:func:`hoist_ocp.model.rope.tension_only`: N >= 0, and
    where slack the torque at zero tension), from the statically corrected linear force.

    ``q_u``, ``q_theta``: the cable's generalised coordinates (len(l), n_cable); ``l``: the cable
    length (m) at the same times; ``acceleration``: the rigid acceleration a + e'' (m/s^2) at the
    same times, for the static correction of N (module docstring; None: the Ritz force alone)."""
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    l = np.atleast_1d(np.asarray(l, dtype=float))[:, None]
    slopes = cable_basis.slopes(xi).T
    u_xi, theta_xi = np.atleast_2d(q_u) @ slopes, np.atleast_2d(q_theta) @ slopes
    axial = axial_force(p.m, p.rho1, p.g, p.Q1, p.Q23, l, u_xi, theta_xi, xi[None, :])
    if acceleration is not None:
        a_r = np.atleast_1d(np.asarray(acceleration, dtype=float))[:, None]
        axial = axial + a_r * static_correction(p, cable_basis, l[:, 0], xi)
    torque = rope_torque(p.Q23, p.Q4, l, u_xi, theta_xi)
    if p.rope == "tension_only":
        axial, torque = tension_only(axial, torque, p.Q1, p.Q23, np)
    return {"axial_force": axial, "torque": torque}


def static_correction(p, cable_basis, l, xi) -> np.ndarray:
    """c(xi, l) (N per m/s^2) of the module docstring at the lengths ``l`` and points ``xi``: (len(l), len(xi))."""
    l = np.atleast_1d(np.asarray(l, dtype=float))
    lo, hi = float(l.min()), float(l.max())
    nodes, q_u, q_theta = _unit_states(p, lo, hi)
    slopes = cable_basis.slopes(xi).T
    c = -axial_force(p.m, p.rho1, 1.0, p.Q1, p.Q23, nodes[:, None], q_u @ slopes, q_theta @ slopes, xi[None, :])
    if len(nodes) == 1:
        return np.repeat(c, len(l), axis=0)
    s = (2.0 * l - (lo + hi)) / (hi - lo)  # to [-1, 1]
    coeffs = chebyshev.chebfit((2.0 * nodes - (lo + hi)) / (hi - lo), c, len(nodes) - 1)
    return chebyshev.chebval(s, coeffs).T


@functools.lru_cache(maxsize=32)
def _unit_states(p, lo: float, hi: float):
    """Chebyshev points in [lo, hi] and the cable's u, theta coordinates of the quasi-static state under
    a unit acceleration at each (one point when lo = hi)."""
    k = np.arange(CORRECTION_NODES)
    nodes = np.array([lo]) if hi - lo < 1e-9 * max(1.0, hi) else \
        0.5 * (lo + hi) + 0.5 * (hi - lo) * np.cos(np.pi * (k + 0.5) / CORRECTION_NODES)
    blocks = model_for(p).layout.blocks
    q = np.stack([quasi_static_state(p, float(x), 1.0) for x in nodes])
    return nodes, q[:, blocks["u"]], q[:, blocks["theta"]]


def static_sheave_force(p, l) -> np.ndarray:
    """The static force at the head sheave (N), [m + rho1 l] g: the reference of the dynamic load factor."""
    return (p.m + p.rho1 * np.asarray(l, dtype=float)) * p.g
