"""Fixed-step 3-stage Radau IIA collocation on the null-space ODE (order 5, L-stable).

For the second-order system ``MG qdd + CG qd + KG q = FG`` (Eq. 19) and a step h from
(q_n, p_n), the stage accelerations A_j satisfy, with the Butcher matrix a and c = a 1,

    MG_i A_i + CG_i (p_n + h sum_j a_ij A_j) + KG_i (q_n + h c_i p_n + h^2 sum_j (a^2)_ij A_j) = FG_i,

i = 1..3, the matrices taken at the stage times t_n + c_i h.  The system is linear, so a step
is one linear solve of size 3 (4n - 2).  Radau IIA is stiffly accurate: the new state is the
last stage.  L-stability damps the unresolved rope modes (~1e4 rad/s at l = 4 m) instead of
letting them ring, while the resolved ones keep fifth-order accuracy.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lu_factor, lu_solve

_S6 = math.sqrt(6.0)
RADAU_A = np.array([
    [(88 - 7 * _S6) / 360, (296 - 169 * _S6) / 1800, (-2 + 3 * _S6) / 225],
    [(296 + 169 * _S6) / 1800, (88 + 7 * _S6) / 360, (-2 - 3 * _S6) / 225],
    [(16 - _S6) / 36, (16 + _S6) / 36, 1 / 9],
])
RADAU_C = RADAU_A.sum(axis=1)
RADAU_A2 = RADAU_A @ RADAU_A


def step_grid(grid, dt):
    """Steps (t_start, h, interval) splitting each grid interval into equal steps <= dt."""
    if not dt > 0:
        raise ValueError(f"dt = {dt!r} s: must be > 0")
    gaps = np.diff(grid.t)
    counts = np.maximum(1, np.ceil(gaps / dt - 1e-9).astype(int))
    interval = np.repeat(np.arange(gaps.size), counts)
    h = (gaps / counts)[interval]
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    local = np.arange(interval.size) - first[interval]
    t_start = grid.t[interval] + local * h
    return t_start, h, interval, np.cumsum(counts)  # cumsum: step count after each interval


def _steps_and_storage(grid, dt, q0, qd0):
    """The step grid, and arrays for the coordinates and velocities at every grid point (the
    outputs are a subset); ``grid_of_step_end[k]`` is the grid point step k ends on, or -1."""
    t_start, h, interval, done_after = step_grid(grid, dt)
    Ni = len(q0)
    Q = np.zeros((grid.t.size, Ni))
    Pv = np.zeros((grid.t.size, Ni))
    Q[0], Pv[0] = q0, qd0
    grid_of_step_end = np.full(t_start.size, -1)
    grid_of_step_end[done_after - 1] = np.arange(1, grid.t.size)
    return t_start, h, interval, grid_of_step_end, Q, Pv


# Eigen-decomposition of the Radau matrix, a = T diag(lam) T^-1: one real eigenvalue and a
# complex-conjugate pair, ordered (real, complex, conjugate).
_EIG, _T = np.linalg.eig(RADAU_A)
_ORDER = [int(np.argmin(np.abs(_EIG.imag)))] + [int(i) for i in np.argsort(-_EIG.imag) if abs(_EIG[i].imag) > 1e-12][:1]
_LAM_R, _LAM_C = float(_EIG[_ORDER[0]].real), complex(_EIG[_ORDER[1]])
_T = np.column_stack([_T[:, _ORDER[0]], _T[:, _ORDER[1]], np.conj(_T[:, _ORDER[1]])])
_TINV = np.linalg.inv(_T)
_ROW_A, _ROW_A2 = RADAU_A[2] @ _T, RADAU_A2[2] @ _T


def integrate_radau(model, p, phys, grid, q0, qd0, dt, progress=None, chunk_steps=500, exact_stages=False):
    """Integrate the reduced ODE on ``grid`` with steps no longer than ``dt``.

    Default (``exact_stages=False``): MG, CG, KG are frozen at the step midpoint while FG is taken
    at the three stage times. The stage system then decouples through the eigenvectors of the
    Radau matrix, a = T diag(lam) T^-1, into one real and one complex system of size 4n - 2,

        (MG + h lam_k CG + h^2 lam_k^2 KG) W_k = [(T^-1 (x) I) R]_k,   stage accelerations = (T (x) I) W,

    whose LU factors (inverses for small systems) are formed for a whole chunk of steps at once,
    leaving two triangular solves (matrix-vector products) per step in the time loop. Freezing the
    slowly varying matrices (time scale l/v >= 0.6 s against h = 0.01 s) costs little accuracy; ``exact_stages=True`` solves the full coupled stage system
    with the matrices at each stage time (slower; the reference for the tests).

    Returns the independent coordinates and velocities at the output times, and statistics.
    """
    if exact_stages:
        return _integrate_radau_exact(model, p, phys, grid, q0, qd0, dt, progress, chunk_steps)
    from .simulate import drive_at, excitation_at

    t_start, h, interval, grid_of_step_end, Q, Pv = _steps_and_storage(grid, dt, q0, qd0)
    nsteps, Ni = t_start.size, Q.shape[1]
    y_q, y_p = Q[0].copy(), Pv[0].copy()
    for c0 in range(0, nsteps, chunk_steps):
        c1 = min(c0 + chunk_steps, nsteps)
        nk = c1 - c0
        hc = h[c0:c1]
        tm = t_start[c0:c1] + 0.5 * hc
        lv, vv, av = drive_at(grid.seg_coeffs[interval[c0:c1]], grid.seg_start[interval[c0:c1]], tm)
        _, ed, edd = excitation_at(p, tm)
        MG, CG, KG = model.evaluate("reduced", lv, vv, av, ed, edd, phys[:, None])
        ts = (t_start[c0:c1, None] + RADAU_C[None, :] * hc[:, None]).ravel()
        iv = np.repeat(interval[c0:c1], 3)
        lv, vv, av = drive_at(grid.seg_coeffs[iv], grid.seg_start[iv], ts)
        _, ed, edd = excitation_at(p, ts)
        FG = model.evaluate("forcing", lv, vv, av, ed, edd, phys[:, None])[0].reshape(nk, 3, Ni)
        hh = hc[:, None, None]
        S_r = MG + hh * _LAM_R * CG + hh**2 * _LAM_R**2 * KG
        S_c = MG + hh * _LAM_C * CG + hh**2 * _LAM_C**2 * KG
        if Ni >= _LU_FROM:
            # batched LU factors (scipy >= 1.15 batches lu_factor): a third of the cost of inverting;
            # two triangular solves per step in the loop
            lu_r, lu_c = lu_factor(S_r, check_finite=False), lu_factor(S_c, check_finite=False)

            def solve_r(k, r):
                return lu_solve((lu_r[0][k], lu_r[1][k]), r, check_finite=False)

            def solve_c(k, r):
                return lu_solve((lu_c[0][k], lu_c[1][k]), r, check_finite=False)
        else:
            # small systems: a solve call costs more than the whole inverse's matrix-vector product
            inv_r, inv_c = np.linalg.inv(S_r), np.linalg.inv(S_c)

            def solve_r(k, r):
                return inv_r[k] @ r

            def solve_c(k, r):
                return inv_c[k] @ r
        # stage-independent part of the right-hand sides, transformed by T^-1
        FGt = np.einsum("ij,kjn->kin", _TINV, FG)
        for k in range(nk):
            hk = hc[k]
            Kq = KG[k] @ y_q
            Kp = KG[k] @ y_p
            Cp = CG[k] @ y_p
            # R_i = FG_i - CG p - KG (q + h c_i p);  (T^-1 R)_m = FGt_m - s_m (Cp + Kq) - h t_m Kp
            base = Cp + Kq
            r0 = FGt[k, 0] - _TS[0] * base - hk * _TC[0] * Kp
            r1 = FGt[k, 1] - _TS[1] * base - hk * _TC[1] * Kp
            w0 = solve_r(k, r0.real)
            w1 = solve_c(k, r1)
            dp = (_ROW_A[0] * w0 + 2 * (_ROW_A[1] * w1)).real
            dq = (_ROW_A2[0] * w0 + 2 * (_ROW_A2[1] * w1)).real
            y_q = y_q + hk * y_p + hk * hk * dq
            y_p = y_p + hk * dp
            g = grid_of_step_end[c0 + k]
            if g >= 0:
                Q[g], Pv[g] = y_q, y_p
        if not (np.all(np.isfinite(y_q)) and np.all(np.isfinite(y_p))):
            from .simulate import SimulationError

            raise SimulationError("fixed-step state is not finite", t_reached=float(t_start[c0]), status="NONFINITE")
        if progress is not None:
            progress(float(t_start[c1 - 1] + h[c1 - 1]), float(grid.t[-1]))
    stats = {"steps": int(nsteps), "factorizations": int(2 * nsteps), "dt_max": float(h.max())}
    return Q[grid.output], Pv[grid.output], stats


# Independent coordinates from which batched LU factors beat batched inverses (measured per 500
# steps, inverses vs LU: 7.9 vs 16.7 ms at 14, 22 vs 22 at 26, 49 vs 33 at 38, 77 vs 43 at 46)
_LU_FROM = 26

# T^-1 applied to the stage-constant vector (1, 1, 1) and to the stage nodes c
_TS = _TINV @ np.ones(3)
_TC = _TINV @ RADAU_C


def _integrate_radau_exact(model, p, phys, grid, q0, qd0, dt, progress, chunk_steps):
    """Radau IIA with the matrices at each stage time: the coupled 3(4n - 2) stage system."""
    from .simulate import drive_at, excitation_at

    t_start, h, interval, grid_of_step_end, Q, Pv = _steps_and_storage(grid, dt, q0, qd0)
    nsteps, Ni = t_start.size, Q.shape[1]
    y_q, y_p = Q[0].copy(), Pv[0].copy()
    eye3 = np.eye(3)
    for c0 in range(0, nsteps, chunk_steps):
        c1 = min(c0 + chunk_steps, nsteps)
        ts = (t_start[c0:c1, None] + RADAU_C[None, :] * h[c0:c1, None]).ravel()
        iv = np.repeat(interval[c0:c1], 3)
        lv, vv, av = drive_at(grid.seg_coeffs[iv], grid.seg_start[iv], ts)
        _, ed, edd = excitation_at(p, ts)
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
        if progress is not None:
            progress(float(t_start[c1 - 1] + h[c1 - 1]), float(grid.t[-1]))
    stats = {"steps": int(nsteps), "factorizations": int(nsteps), "dt_max": float(h.max())}
    return Q[grid.output], Pv[grid.output], stats
