"""Force and torque along the hoisting cable, from its displacement and torsion fields.

With x measured down from the head sheave and xi = x / l, the axial force (N) and the torque (N*m)
of the cable are (Eq. 3 and the constitutive law of the potential energy)

    N(x, t) = T0(x, t) + Q1 du/dx + Q23 dtheta/dx,    T0 = [m + rho1 (l - x)] g,
    M(x, t) = Q23 du/dx + Q4 dtheta/dx,

with du/dx = (1 / l) du/dxi. u and theta are measured from the static state (q = 0 is static
equilibrium), so T0 is the static tension and the rest the dynamic part. The elastic force only:
Rayleigh damping's viscous part is not included.

The paper's trial functions all have zero slope at xi = 1: in that basis du/dx and dtheta/dx vanish
at the bucket identically, so N(l) = m g and M(l) = 0 whatever happens (:data:`BUCKET_END_WARNING`).
The default basis has xi in it and gives the strain at the bucket.
"""

from __future__ import annotations

import numpy as np

#: Said when a bucket-end force or torque is asked of a result in the paper's basis.
BUCKET_END_WARNING = ("the paper basis has zero slope at the bucket (xi = 1): its rope force there is m g and its "
                      "torque 0 whatever happens; use the default basis ('enriched') for the bucket-end force")

#: The force fields of :func:`rope_fields`, with units.
FORCE_FIELDS = {"axial_force": "N", "torque": "N*m"}


class BucketEndWarning(UserWarning):
    """A rope force at the bucket was asked of a result whose basis cannot represent it."""


def rope_fields(p, cable_basis, q_u, q_theta, l, xi) -> dict:
    """N and M (:data:`FORCE_FIELDS`) at the points ``xi`` in [0, 1]: arrays (len(l), len(xi)).

    ``q_u``, ``q_theta``: the cable's generalised coordinates (len(l), n_cable); ``l``: the cable
    length (m) at the same times."""
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    l = np.atleast_1d(np.asarray(l, dtype=float))[:, None]
    slopes = cable_basis.slopes(xi).T
    u_x = (np.atleast_2d(q_u) @ slopes) / l
    theta_x = (np.atleast_2d(q_theta) @ slopes) / l
    static = (p.m + p.rho1 * l * (1.0 - xi[None, :])) * p.g
    return {"axial_force": static + p.Q1 * u_x + p.Q23 * theta_x, "torque": p.Q23 * u_x + p.Q4 * theta_x}


def static_sheave_force(p, l) -> np.ndarray:
    """The static force at the head sheave (N), [m + rho1 l] g: the reference of the dynamic load factor."""
    return (p.m + p.rho1 * np.asarray(l, dtype=float)) * p.g
