"""numpy twins of the C step and of the exact-stage Radau IIA, for the tests only.

``step_reference`` repeats ``hoist_step_eval`` (``hoist_step_factor`` then ``hoist_step_apply``, in
``hoist_ocp/simulation/c/hoist_step.c``) operation for operation, so the two agree to rounding;
``integrate_radau_exact`` solves the coupled stage system with the matrices at every stage time, the
reference of the fixed path's frozen matrices.
"""

import numpy as np

from hoist_ocp.excitation import excitation_at
from hoist_ocp.simulation.common import drive_at
from hoist_ocp.simulation.cstep import (RADAU_TC0R, RADAU_TC1I, RADAU_TC1R, RADAU_TS0R, RADAU_TS1I, RADAU_TS1R,
                                        stage_matrices)
from hoist_ocp.simulation.common import steps_and_storage
from hoist_ocp.simulation.tableau import RADAU_A, RADAU_A2, RADAU_C, RADAU_ROW_A, RADAU_ROW_A2


def _matvec(A, x):
    """A x column by column, the order of ``hoist_matvec`` (so the sums round alike)."""
    acc = np.zeros(A.shape[0])
    for j in range(A.shape[1]):
        acc = acc + A[:, j] * x[j]
    return acc


def _lu_real(a):
    """LU with partial pivoting, the operations of ``hoist_lu_real`` in the same order (so the C
    step and :func:`step_reference` agree to rounding, whatever the matrix's condition)."""
    a = a.copy()
    n = a.shape[0]
    piv = np.zeros(n, dtype=int)
    for k in range(n):
        p = k + int(np.argmax(np.abs(a[k:, k])))  # first maximum, as the C loop's strict '>'
        piv[k] = p
        if p != k:
            a[[k, p], :] = a[[p, k], :]
        a[k + 1:, k] *= 1.0 / a[k, k]
        a[k + 1:, k + 1:] -= np.outer(a[k + 1:, k], a[k, k + 1:])
    return a, piv


def _lu_solve(a, piv, b):
    b = b.copy()
    for k, p in enumerate(piv):
        if p != k:
            b[[k, p]] = b[[p, k]]
    n = b.size
    for k in range(n):
        b[k + 1:] -= a[k + 1:, k] * b[k]
    for k in range(n - 1, -1, -1):
        b[k] /= a[k, k]
        b[:k] -= a[:k, k] * b[k]
    return b


def _lu_complex(ar, ai):
    """``hoist_lu_complex`` in numpy: real and imaginary parts apart, the C formulas verbatim
    (numpy's complex division rounds differently, and the stage matrices amplify rounding)."""
    ar, ai = ar.copy(), ai.copy()
    n = ar.shape[0]
    piv = np.zeros(n, dtype=int)
    for k in range(n):
        mag = ar[k:, k] * ar[k:, k] + ai[k:, k] * ai[k:, k]
        p = k + int(np.argmax(mag))
        piv[k] = p
        if p != k:
            ar[[k, p], :] = ar[[p, k], :]
            ai[[k, p], :] = ai[[p, k], :]
        den = mag[p - k]
        ir, ii = ar[k, k] / den, -ai[k, k] / den
        xr, xi = ar[k + 1:, k].copy(), ai[k + 1:, k].copy()
        ar[k + 1:, k] = xr * ir - xi * ii
        ai[k + 1:, k] = xr * ii + xi * ir
        lr, li = ar[k + 1:, k], ai[k + 1:, k]
        ur, ui = ar[k, k + 1:], ai[k, k + 1:]
        ar[k + 1:, k + 1:] -= np.outer(lr, ur) - np.outer(li, ui)
        ai[k + 1:, k + 1:] -= np.outer(lr, ui) + np.outer(li, ur)
    return ar, ai, piv


def _lu_solve_complex(ar, ai, piv, br, bi):
    br, bi = br.copy(), bi.copy()
    for k, p in enumerate(piv):
        if p != k:
            br[[k, p]] = br[[p, k]]
            bi[[k, p]] = bi[[p, k]]
    n = br.size
    for k in range(n):
        r, i = br[k], bi[k]
        br[k + 1:] -= ar[k + 1:, k] * r - ai[k + 1:, k] * i
        bi[k + 1:] -= ar[k + 1:, k] * i + ai[k + 1:, k] * r
    for k in range(n - 1, -1, -1):
        dr, di = ar[k, k], ai[k, k]
        den = dr * dr + di * di
        xr, xi = (br[k] * dr + bi[k] * di) / den, (bi[k] * dr - br[k] * di) / den
        br[k], bi[k] = xr, xi
        br[:k] -= ar[:k, k] * xr - ai[:k, k] * xi
        bi[:k] -= ar[:k, k] * xi + ai[:k, k] * xr
    return br, bi


def step_reference(step_functions, xi, h, drive4, phys, order=None) -> np.ndarray:
    """numpy twin of the C ``hoist_step_eval`` (``hoist_step_factor`` then ``hoist_step_apply``):
    the stage systems of ``step_functions`` (``hoist_ocp.simulation.cstep.step_system_functions``) scaled, permuted to
    ``order`` (``cstep.elimination_order``; None: the natural order) and solved by LU with partial
    pivoting, as in C.

    Real and imaginary parts are kept apart with the C formulas, so the two agree to rounding.
    """
    matrices, forces = step_functions
    drive4 = np.asarray(drive4, dtype=float)
    xi = np.asarray(xi, dtype=float).ravel()
    h = float(np.asarray(h).ravel()[0])
    MG, CG, KG = (np.asarray(x, dtype=float) for x in matrices(drive4[:, 0], phys))
    A_r, Ac_r, Ac_i = stage_matrices(MG, CG, KG, h)
    f0r, f1r, f1i = (np.asarray(x, dtype=float).ravel() for x in forces(drive4[:, 1:], phys))
    n = A_r.shape[0]
    q, p = xi[:n], xi[n:]
    kq, kp, cp = _matvec(KG, q), _matvec(KG, p), _matvec(CG, p)
    base = cp + kq
    r0 = f0r - RADAU_TS0R * base - h * RADAU_TC0R * kp
    r1r = f1r - RADAU_TS1R * base - h * RADAU_TC1R * kp
    r1i = f1i - RADAU_TS1I * base - h * RADAU_TC1I * kp
    d = 1.0 / np.sqrt(np.abs(np.diag(A_r)))
    s = np.outer(d, d)
    o = np.arange(n) if order is None else np.asarray(order)
    sub = np.ix_(o, o)
    a, piv = _lu_real((A_r * s)[sub])
    w0, wr, wi = np.empty(n), np.empty(n), np.empty(n)
    w0[o] = d[o] * _lu_solve(a, piv, (d * r0)[o])
    cr, ci, pivc = _lu_complex((Ac_r * s)[sub], (Ac_i * s)[sub])
    pr, pi = _lu_solve_complex(cr, ci, pivc, (d * r1r)[o], (d * r1i)[o])
    wr[o], wi[o] = d[o] * pr, d[o] * pi
    a0, a1, b0, b1 = RADAU_ROW_A[0], RADAU_ROW_A[1], RADAU_ROW_A2[0], RADAU_ROW_A2[1]
    dp = a0.real * w0 + 2 * (a1.real * wr - a1.imag * wi)
    dq = b0.real * w0 + 2 * (b1.real * wr - b1.imag * wi)
    return np.concatenate([xi[:n] + h * xi[n:] + h * h * dq, xi[n:] + h * dp])



def integrate_radau_exact(model, p, phys, grid, q0, qd0, dt, chunk_steps=500):
    """Radau IIA with the matrices at each stage time: the coupled 3(4n - 2) stage system (what
    ``hoist_ocp.simulation.radau.integrate_radau`` returns: coordinates, velocities, statistics)."""
    from scipy.linalg import lu_factor, lu_solve

    t_start, h, interval, grid_of_step_end, Q, Pv = steps_and_storage(grid, dt, q0, qd0)
    nsteps, Ni = t_start.size, Q.shape[1]
    y_q, y_p = Q[0].copy(), Pv[0].copy()
    eye3 = np.eye(3)
    for c0 in range(0, nsteps, chunk_steps):
        c1 = min(c0 + chunk_steps, nsteps)
        ts = (t_start[c0:c1, None] + RADAU_C[None, :] * h[c0:c1, None]).ravel()
        iv = np.repeat(interval[c0:c1], 3)
        lv, vv, av = drive_at(grid.seg_coeffs[iv], grid.seg_start[iv], ts)
        _, ed, edd = excitation_at(p, ts, lv, vv, av)
        _, _, _, MG, CG, KG, FG = model.evaluate("nullspace", lv, vv, av, ed, edd, phys[:, None])
        nk = c1 - c0
        MG, CG, KG = (m.reshape(nk, 3, Ni, Ni) for m in (MG, CG, KG))
        FG = FG.reshape(nk, 3 * Ni)
        hk = h[c0:c1, None, None, None, None]
        # Stage matrix S[k] (3Ni x 3Ni): block (i, j) = d_ij MG_i + h a_ij CG_i + h^2 (a^2)_ij KG_i.
        S = (eye3[None, :, :, None, None] * MG[:, :, None]
             + hk * RADAU_A[None, :, :, None, None] * CG[:, :, None]
             + hk**2 * RADAU_A2[None, :, :, None, None] * KG[:, :, None])
        S = S.transpose(0, 1, 3, 2, 4).reshape(nk, 3 * Ni, 3 * Ni)
        # rhs = FG - Bp p_n - Bq q_n with Bp = CG_i + h c_i KG_i, Bq = KG_i (stacked over stages)
        Bp = (CG + h[c0:c1, None, None, None] * RADAU_C[None, :, None, None] * KG).reshape(nk, 3 * Ni, Ni)
        Bq = KG.reshape(nk, 3 * Ni, Ni)
        for k in range(nk):
            hk_ = h[c0 + k]
            # scipy's getrf/getrs wrappers: a multi-threaded numpy.linalg.solve is 3-5x slower
            # at this size (n ~ 100) on two cores.
            acc = lu_solve(lu_factor(S[k], check_finite=False),
                           FG[k] - Bp[k] @ y_p - Bq[k] @ y_q, check_finite=False).reshape(3, Ni)
            y_q = y_q + hk_ * y_p + hk_ * hk_ * (RADAU_A2[2] @ acc)
            y_p = y_p + hk_ * (RADAU_A[2] @ acc)
            g = grid_of_step_end[c0 + k]
            if g >= 0:
                Q[g], Pv[g] = y_q, y_p
    stats = {"steps": int(nsteps), "factorizations": int(nsteps), "dt_max": float(h.max())}
    return Q[grid.output], Pv[grid.output], stats
