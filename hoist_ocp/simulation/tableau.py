"""The 3-stage Radau IIA tableau (order 5, L-stable) and the constants of its decoupled stage
systems: a = T diag(lam) T^-1 with one real eigenvalue and a complex-conjugate pair (ordered real,
complex, conjugate); T^-1 applied to the stage-constant vector and to the nodes; the last row of
a T and a^2 T (the stiffly accurate update). One source for the fixed path's numpy loop
(:mod:`.radau`), its C step (:mod:`.cstep`) and the C export."""

from __future__ import annotations

import math

import numpy as np

_S6 = math.sqrt(6.0)
RADAU_A = np.array([
    [(88 - 7 * _S6) / 360, (296 - 169 * _S6) / 1800, (-2 + 3 * _S6) / 225],
    [(296 + 169 * _S6) / 1800, (88 + 7 * _S6) / 360, (-2 - 3 * _S6) / 225],
    [(16 - _S6) / 36, (16 + _S6) / 36, 1 / 9],
])
RADAU_C = RADAU_A.sum(axis=1)
RADAU_A2 = RADAU_A @ RADAU_A


# Eigen-decomposition of the Radau matrix, a = T diag(lam) T^-1: one real eigenvalue and a
# complex-conjugate pair, ordered (real, complex, conjugate).
_EIG, _T = np.linalg.eig(RADAU_A)
_ORDER = [int(np.argmin(np.abs(_EIG.imag)))] + [int(i) for i in np.argsort(-_EIG.imag) if abs(_EIG[i].imag) > 1e-12][:1]
RADAU_LAM_R, RADAU_LAM_C = float(_EIG[_ORDER[0]].real), complex(_EIG[_ORDER[1]])
RADAU_T = np.column_stack([_T[:, _ORDER[0]], _T[:, _ORDER[1]], np.conj(_T[:, _ORDER[1]])])
RADAU_TINV = np.linalg.inv(RADAU_T)
RADAU_ROW_A, RADAU_ROW_A2 = RADAU_A[2] @ RADAU_T, RADAU_A2[2] @ RADAU_T


# T^-1 applied to the stage-constant vector (1, 1, 1) and to the stage nodes c
RADAU_TS = RADAU_TINV @ np.ones(3)
RADAU_TC = RADAU_TINV @ RADAU_C
RADAU_TS0, RADAU_TC0, RADAU_TS1, RADAU_TC1 = float(RADAU_TS[0].real), float(RADAU_TC[0].real), complex(RADAU_TS[1]), complex(RADAU_TC[1])
# rows of the last stage's update: (q, p) increments from (w0, w1)
RADAU_COMB = np.array([[RADAU_ROW_A2[0].real, 2 * RADAU_ROW_A2[1]], [RADAU_ROW_A[0].real, 2 * RADAU_ROW_A[1]]])


