"""C code export of the hoist dynamics: self-contained C99, no Python and no CasADi runtime.

:func:`export_c` writes, for one discretisation (n, basis, guide modes fixed at export; the
physical parameters a runtime vector, :data:`~hoist_ocp.model.PHYSICAL_PARAMETERS`):

* ``hoist_model.c`` / ``hoist_model.h`` — the CasADi-generated functions (standard CasADi C API:
  ``f(arg, res, iw, w, mem)`` with ``f_work`` for the work sizes);
* ``hoist.h`` / ``hoist.c`` — plain wrappers with documented signatures, a scratch struct
  (``hoist_work``, one per thread) and a block's factorisation (``hoist_factor``);
* ``example_main.c`` and ``Makefile`` — the paper case (trapezoid, 50 s) simulated in C, CSV out;
  with POSIX threads (the Makefile's default; ``make THREADS=0`` for plain C99, serial) it
  factorises the blocks ahead on a second thread (they depend on the profile, not on the state),
  with the serial build's CSV byte for byte.

Exported functions (``drive`` = (l, v, a, ed, edd): cable length (m), speed (m/s), acceleration
(m/s^2), sheave-excitation velocity (m/s) and acceleration (m/s^2)):

* ``hoist_dae_residual(x, xdot, z, drive, phys) -> res`` — the index-1 DAE of :mod:`._idas`,
  x = (q, qd), z = (qdd, mu), with Baumgarte stabilisation; ``hoist_dae_jac`` its Jacobians
  d res / d(x, xdot, z);
* ``hoist_ode(xi, drive, phys) -> xi_dot`` — the null-space ODE (Eq. 19), xi = (q_i, qd_i);
  ``hoist_ode_jac`` its Jacobian;
* ``hoist_matrices(drive, phys) -> M, C, K, F, G`` — ``M qdd + C qd + K q = F + G^T mu``, ``G q = 0``;
* ``hoist_step(xi, h, drive4, phys) -> xi_next`` — one step of the fixed-step 3-stage Radau IIA of
  :mod:`._radau` (MG, CG, KG frozen at drive4's first column, FG at the stage times); ``drive4`` is
  5 x 4 column-major: the drive where the matrices are frozen, then at the three stage times
  t + c_i h. Hand-written C (in ``hoist.c``) in two parts, as the fixed path runs it:
  ``hoist_step_factor`` forms and factorises the stage systems of a block of steps (from the
  generated ``hoist_step_matrices``: the null-space MG, CG, KG) once, into a ``hoist_factor``;
  ``hoist_step_apply`` advances one step of the block with it (generated ``hoist_step_forces``, hand-written products and two
  triangular solves); LU with partial pivoting (7x faster than CasADi's generated QR at n = 10,
  measured); :func:`step_reference` is its numpy twin, equal to rounding;
* ``hoist_outputs(xi, drive, phys) -> u1, theta1, theta_end`` — bucket displacement (m),
  bucket rotation (rad), torsion of the cable at the bucket (rad).

Generation is deterministic: the same model and options give byte-identical files.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from ._idas import BAUMGARTE_ALPHA
from ._radau import BLOCK_RATE_MARGIN, FREEZE_STEPS, RADAU_C, _LAM_C, _LAM_R, _ROW_A, _ROW_A2, _TC, _TINV, _TS
from .model import PHYSICAL_PARAMETERS, HoistModel, model_for
from .params import HoistParams
from .outputs import OutputError, check_directory, replace_directory_files

DRIVE = ("l", "v", "a", "ed", "edd")
FUNCTIONS = ("hoist_dae_residual", "hoist_dae_jac", "hoist_ode", "hoist_ode_jac", "hoist_matrices",
             "hoist_step_matrices", "hoist_step_forces", "hoist_step", "hoist_outputs")


class ExportError(OutputError):
    """The C export's output directory cannot be used (see :func:`export_c`)."""


def _split_drive(d):
    return [d[i] for i in range(len(DRIVE))]


def dae_functions(model: HoistModel, alpha: float = BAUMGARTE_ALPHA):
    """The index-1 DAE residual and its Jacobians as CasADi Functions (SX)."""
    N = model.n_q
    x, xdot = ca.SX.sym("x", 2 * N), ca.SX.sym("xdot", 2 * N)
    z = ca.SX.sym("z", N + 4)
    drive, phys = ca.SX.sym("drive", 5), ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    q, qd, qdd, mu = x[:N], x[N:], z[:N], z[N:]
    M, f, G, gamma, g, gdot = model.kkt(*_split_drive(drive), q, qd, phys)
    res = ca.vertcat(xdot[:N] - qd, xdot[N:] - qdd,
                     ca.mtimes(M, qdd) - f - ca.mtimes(G.T, mu),
                     ca.mtimes(G, qdd) - gamma + 2 * alpha * gdot + alpha**2 * g)
    names = ["x", "xdot", "z", "drive", "phys"]
    residual = ca.Function("hoist_dae_residual", [x, xdot, z, drive, phys], [res], names, ["res"])
    jac = ca.Function("hoist_dae_jac", [x, xdot, z, drive, phys],
                      [ca.jacobian(res, x), ca.jacobian(res, xdot), ca.jacobian(res, z)],
                      names, ["jac_x", "jac_xdot", "jac_z"])
    return residual, jac


def ode_functions(model: HoistModel):
    """The null-space ODE right-hand side and its Jacobian (MX with a QR linear solve)."""
    Ni = model.n_reduced
    xi = ca.MX.sym("xi", 2 * Ni)
    drive, phys = ca.MX.sym("drive", 5), ca.MX.sym("phys", len(PHYSICAL_PARAMETERS))
    MG, CG, KG = model.reduced(*_split_drive(drive), phys)
    FG = model.forcing(*_split_drive(drive), phys)
    qi, qid = xi[:Ni], xi[Ni:]
    qidd = ca.solve(MG, FG - ca.mtimes(CG, qid) - ca.mtimes(KG, qi), "qr")
    rhs = ca.vertcat(qid, qidd)
    names = ["xi", "drive", "phys"]
    ode = ca.Function("hoist_ode", [xi, drive, phys], [rhs], names, ["xi_dot"])
    jac = ca.Function("hoist_ode_jac", [xi, drive, phys], [ca.jacobian(rhs, xi)], names, ["jac_xi"])
    return ode, jac


#: The stage systems' coefficients (the eigenvalues lam of the Radau matrix): real, complex real
#: and imaginary parts of lam and of lam^2; hoist.c spells them as these literals.
_STAGE_LAM = (float(_LAM_R), float(_LAM_R**2), float(_LAM_C.real), float((_LAM_C**2).real),
              float(_LAM_C.imag), float((_LAM_C**2).imag))


def stage_matrices(MG, CG, KG, h):
    """The two stage systems of a Radau IIA step, ``A = MG + h lam CG + h^2 lam^2 KG``: (A_r, the
    real and the imaginary part of the complex one), in the operation order of hoist.c's
    ``hoist_step_factor`` (numpy arrays or CasADi expressions alike)."""
    l1, l2, c1, c2, i1, i2 = _STAGE_LAM
    hh = h * h
    return (MG + (h * l1) * CG + (hh * l2) * KG, MG + (h * c1) * CG + (hh * c2) * KG,
            (h * i1) * CG + (hh * i2) * KG)


def _step_parts(model: HoistModel):
    """Symbolic pieces of one Radau IIA step of :func:`hoist_ocp._radau.integrate_radau`.

    The step is split as the fixed path splits it: the matrices of a block of steps, MG, CG, KG
    frozen at one drive (``drive``), and the stage forces of one step (the drive at t + c_i h,
    ``drive3``). In real form the two stage systems are ``A_r w0 = r0`` and
    ``(Ac_r + i Ac_i) w1 = r1r + i r1i``, with ``A = MG + h lam CG + h^2 lam^2 KG`` (lam the
    eigenvalues of the Radau matrix; :func:`stage_matrices`) and
    ``r_m = f_m - TS_m (CG p + KG q) - h TC_m KG p``, ``f_m = (T^-1 FG)_m`` (real part of row 0,
    real and imaginary parts of row 1). Returns (``hoist_step_matrices``, ``hoist_step_forces``);
    MX, so that the generated code calls the model's ``reduced`` and ``forcing`` instead of
    inlining a copy of them.
    """
    drive = ca.MX.sym("drive", 5)
    phys = ca.MX.sym("phys", len(PHYSICAL_PARAMETERS))
    MG, CG, KG = model.reduced(*_split_drive(drive), phys)
    # dense outputs: the hand-written C step reads them as plain column-major arrays and forms the
    # stage systems itself, in the same pass as their scaling
    matrices = ca.Function("hoist_step_matrices", [drive, phys], [ca.densify(x) for x in (MG, CG, KG)],
                           ["drive", "phys"], ["MG", "CG", "KG"])
    drive3 = ca.MX.sym("drive3", 5, 3)
    FG = [model.forcing(*_split_drive(drive3[:, i]), phys) for i in range(3)]

    def transformed(row, part):  # sum_j TINV[row, j] FG_j, real or imaginary part
        return sum(float(getattr(_TINV[row, j], part)) * FG[j] for j in range(3))

    forces = ca.Function("hoist_step_forces", [drive3, phys],
                         [ca.densify(transformed(0, "real")), ca.densify(transformed(1, "real")),
                          ca.densify(transformed(1, "imag"))],
                         ["drive3", "phys"], ["f0r", "f1r", "f1i"])
    return matrices, forces


def step_system_functions(model: HoistModel):
    """``hoist_step_matrices`` and ``hoist_step_forces`` (exported; the C step solves their systems)."""
    return _step_parts(model)


# the scalars of the right-hand sides, as hoist.c spells them
_TS0R, _TC0R = float(_TS[0].real), float(_TC[0].real)
_TS1R, _TC1R, _TS1I, _TC1I = float(_TS[1].real), float(_TC[1].real), float(_TS[1].imag), float(_TC[1].imag)


def _matvec(A, x):
    """A x column by column, the order of ``hoist_matvec`` (so the sums round alike)."""
    acc = np.zeros(A.shape[0])
    for j in range(A.shape[1]):
        acc = acc + A[:, j] * x[j]
    return acc


def step_function(model: HoistModel):
    """One Radau IIA step of :func:`hoist_ocp._radau.integrate_radau` as a CasADi Function.

    ``hoist_step(xi, h, drive4, phys)``, drive4 the drive at the point where MG, CG, KG are
    frozen (column 0) and at the three stage times: the Function a Python user calls, with
    CasADi's QR solves (the C ``hoist_step_eval`` solves the same two systems by LU; its
    operation-for-operation twin is :func:`step_reference`). The complex system is solved in
    real form, ``[[Ar, -Ai], [Ai, Ar]] [wr; wi] = [rr; ri]``.
    """
    matrices, forces = _step_parts(model)
    Ni = model.n_reduced
    xi, h = ca.MX.sym("xi", 2 * Ni), ca.MX.sym("h")
    drive4, phys = ca.MX.sym("drive4", 5, 4), ca.MX.sym("phys", len(PHYSICAL_PARAMETERS))
    MG, CG, KG = matrices(drive4[:, 0], phys)
    A_r, Ac_r, Ac_i = stage_matrices(MG, CG, KG, h)
    y_q, y_p = xi[:Ni], xi[Ni:]
    Kq, Kp, Cp = ca.mtimes(KG, y_q), ca.mtimes(KG, y_p), ca.mtimes(CG, y_p)
    f0r, f1r, f1i = forces(drive4[:, 1:], phys)
    r0 = f0r - float(_TS[0].real) * (Cp + Kq) - h * float(_TC[0].real) * Kp
    r1r = f1r - float(_TS[1].real) * (Cp + Kq) - h * float(_TC[1].real) * Kp
    r1i = f1i - float(_TS[1].imag) * (Cp + Kq) - h * float(_TC[1].imag) * Kp
    # Symmetric diagonal scaling before the QR solve: the coordinates' masses and stiffnesses span
    # ~10 decades (cable torsion vs bucket), and unscaled Householder QR loses digits to that.
    d_r = 1 / ca.sqrt(ca.fabs(ca.diag(A_r)))
    w0 = d_r * ca.solve(A_r * ca.mtimes(d_r, d_r.T), d_r * r0, "qr")
    A_c = ca.vertcat(ca.horzcat(Ac_r, -Ac_i), ca.horzcat(Ac_i, Ac_r))
    d_c = ca.vertcat(d_r, d_r)
    w1 = d_c * ca.solve(A_c * ca.mtimes(d_c, d_c.T), d_c * ca.vertcat(r1r, r1i), "qr")
    w1r, w1i = w1[:Ni], w1[Ni:]

    def combine(row):  # Re(row[0] w0 + 2 row[1] w1)
        return (float(row[0].real) * w0 + 2 * (float(row[1].real) * w1r - float(row[1].imag) * w1i))

    dp, dq = combine(_ROW_A), combine(_ROW_A2)
    nxt = ca.vertcat(y_q + h * y_p + h * h * dq, y_p + h * dp)
    return ca.Function("hoist_step", [xi, h, drive4, phys], [nxt], ["xi", "h", "drive4", "phys"], ["xi_next"])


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


def reduced_patterns(model: HoistModel) -> list:
    """The structural nonzero patterns of MG, CG, KG (``casadi.Sparsity``): the entries of the
    reduced matrices that are not identically zero as built, whatever the drive and parameters
    (the Function's outputs are dense, with those zeros as constants)."""
    sym = [ca.SX.sym(name) for name in DRIVE] + [ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))]
    return [ca.sparsify(x).sparsity() for x in model.reduced(*sym)]


def elimination_order(model: HoistModel) -> list:
    """The order in which the C step eliminates the independent coordinates: greedy minimum degree
    on the joint pattern of MG, CG, KG (:func:`reduced_patterns`, symmetrised; ties to the lower
    index).

    The reduced matrices couple the hoisting cable's u modes with its theta modes, and the theta
    modes with each guide's modes, but not the guides with each other or with u, so eliminating
    u and the guides before theta keeps the LU factors sparse (n = 10: 1,024 of 42^2 nonzeros with
    partial pivoting against 1,214 in the natural order, 37 % fewer operations).
    """
    pattern = np.zeros((model.n_reduced, model.n_reduced), dtype=bool)
    for sp in reduced_patterns(model):
        rows, cols = sp.get_triplet()
        pattern[rows, cols] = True
    pattern = pattern | pattern.T
    neighbours = [set(np.flatnonzero(row).tolist()) - {i} for i, row in enumerate(pattern)]
    order, left = [], set(range(len(neighbours)))
    while left:
        k = min(left, key=lambda i: (len(neighbours[i]), i))
        order.append(k)
        left.remove(k)
        for i in neighbours[k]:  # eliminating k joins its neighbours into a clique
            neighbours[i] |= neighbours[k]
            neighbours[i] -= {i, k}
    return order


#: zeros inside a run of nonzero rows that do not end it (hoist.c's HOIST_RUN_GAP)
RUN_GAP = 4


def column_runs(pattern: ca.Sparsity, gap: int = RUN_GAP) -> tuple:
    """The runs of rows [start, end) of each column of ``pattern`` that hold its nonzeros, with
    gaps shorter than ``gap`` inside a run (the rule of hoist.c's ``hoist_runs``): (ptr, run),
    column j's runs being run[2 r], run[2 r + 1] for ptr[j] <= r < ptr[j + 1]."""
    ptr, run = [0], []
    for j in range(pattern.size2()):
        rows = pattern.row()[pattern.colind()[j]:pattern.colind()[j + 1]]
        for i in rows:
            if run and len(run) // 2 > ptr[-1] and i < run[-1] + gap:
                run[-1] = i + 1
            else:
                run += [i, i + 1]
        ptr.append(len(run) // 2)
    return ptr, run


def damping_runs(model: HoistModel) -> tuple:
    """``column_runs`` of the structural patterns of CG and KG (:func:`reduced_patterns`), which
    the C step's products skip."""
    return tuple(column_runs(sp) for sp in reduced_patterns(model)[1:])


def step_reference(step_functions, xi, h, drive4, phys, order=None) -> np.ndarray:
    """numpy twin of the C ``hoist_step_eval`` (``hoist_step_factor`` then ``hoist_step_apply``):
    the stage systems of ``step_functions`` (:func:`step_system_functions`) scaled, permuted to
    ``order`` (:func:`elimination_order`; None: the natural order) and solved by LU with partial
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
    r0 = f0r - _TS0R * base - h * _TC0R * kp
    r1r = f1r - _TS1R * base - h * _TC1R * kp
    r1i = f1i - _TS1I * base - h * _TC1I * kp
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
    a0, a1, b0, b1 = _ROW_A[0], _ROW_A[1], _ROW_A2[0], _ROW_A2[1]
    dp = a0.real * w0 + 2 * (a1.real * wr - a1.imag * wi)
    dq = b0.real * w0 + 2 * (b1.real * wr - b1.imag * wi)
    return np.concatenate([xi[:n] + h * xi[n:] + h * h * dq, xi[n:] + h * dp])


def outputs_function(model: HoistModel):
    """u1, theta1 and theta(l, t) from the independent state (:meth:`HoistModel.bucket_end_rows`)."""
    xi = ca.SX.sym("xi", 2 * model.n_reduced)
    drive, phys = ca.SX.sym("drive", 5), ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    u_end, theta_end = (ca.mtimes(ca.DM(row).T, xi) for row in model.bucket_end_rows())
    lam = phys[PHYSICAL_PARAMETERS.index("lam")]
    return ca.Function("hoist_outputs", [xi, drive, phys], [u_end, lam * theta_end, theta_end],
                       ["xi", "drive", "phys"], ["u1", "theta1", "theta_end"])


def matrices_function(model: HoistModel):
    """M, C, K, F, G with the drive as one vector."""
    drive, phys = ca.SX.sym("drive", 5), ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    outs = model.matrices(*_split_drive(drive), phys)
    return ca.Function("hoist_matrices", [drive, phys], list(outs), ["drive", "phys"], ["M", "C", "K", "F", "G"])


def export_functions(model: HoistModel) -> list:
    """The CasADi-generated Functions of the export (all of :data:`FUNCTIONS` but the hand-written
    ``hoist_step``)."""
    residual, dae_jac = dae_functions(model)
    ode, ode_jac = ode_functions(model)
    return [residual, dae_jac, ode, ode_jac, matrices_function(model), *step_system_functions(model),
            outputs_function(model)]


#: The files :func:`export_c` writes, and the products of its Makefile: the only entries an
#: existing output directory may hold when it is replaced (``force``).
EXPORT_FILES = ("Makefile", "example_main.c", "hoist.c", "hoist.h", "hoist_model.c", "hoist_model.h")
BUILD_PRODUCTS = ("example", "libhoist.so", "example_main.o", "hoist.o", "hoist_model.o", "paper_case.csv")


def export_c(p: HoistParams, outdir, force: bool = False) -> list:
    """Write the C export for the discretisation of ``p`` into ``outdir``.

    Parameters
    ----------
    p : HoistParams
        Its n, basis and guide modes fix the model; its physical values go into the example
        program only (the library takes them at run time).
    outdir : path
        Created if missing (its parent must exist). An existing non-empty directory is refused
        unless ``force``; with ``force`` only the export's own files (:data:`EXPORT_FILES`, and the
        Makefile's :data:`BUILD_PRODUCTS`) may be in it, and the sources are replaced. Nothing
        else is ever deleted or overwritten (:mod:`hoist_ocp.outputs`). The files are generated
        in a temporary directory inside ``outdir`` and moved into place when all are written.

    Returns
    -------
    list of the written file names.

    Raises
    ------
    ExportError
        ``outdir`` cannot be used (see above).
    """
    try:
        outdir = check_directory(outdir, EXPORT_FILES + BUILD_PRODUCTS, force=force)
    except OutputError as exc:
        raise ExportError(str(exc), exc.needs_force) from None
    model = model_for(p)
    functions = export_functions(model)
    created = not outdir.exists()
    outdir.mkdir(exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".hoist-export-", dir=outdir))
    try:
        cg = ca.CodeGenerator("hoist_model.c", {"with_header": True, "verbose": False})
        for f in functions:
            cg.add(f)
        cg.generate(str(tmp) + "/")
        sizes = _work_sizes(functions)
        (tmp / "hoist.h").write_text(_header(p, model, functions, sizes))
        (tmp / "hoist.c").write_text(_wrappers(functions, model))
        (tmp / "example_main.c").write_text(_example(p, model))
        (tmp / "Makefile").write_text(_MAKEFILE)
        files = sorted(x.name for x in tmp.iterdir())
        replace_directory_files(outdir, tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if created:
            shutil.rmtree(outdir, ignore_errors=True)
        raise
    return files


def _work_sizes(functions):
    return {"arg": max(f.sz_arg() for f in functions), "res": max(f.sz_res() for f in functions),
            "iw": max(max(f.sz_iw(), 1) for f in functions), "w": max(max(f.sz_w(), 1) for f in functions)}


def _dims(f, io, i):
    sp = f.sparsity_in(i) if io == "in" else f.sparsity_out(i)
    dense = "dense" if sp.is_dense() else f"sparse, {sp.nnz()} nonzeros (CasADi CCS: see hoist_model.h)"
    return f"{sp.size1()} x {sp.size2()} {dense}"


def _work_struct(sizes):
    """Lines of the ``hoist_pattern``, ``hoist_factor`` and ``hoist_work`` typedefs (need HOIST_N_I and
    CasADi's casadi_real / casadi_int)."""
    return [
        "/* nonzero runs of a matrix's columns: those of column j are run[2 r] <= i < run[2 r + 1],",
        "   ptr[j] <= r < ptr[j + 1] (hoist_step's sparse loops) */",
        "typedef struct { int ptr[HOIST_N_I + 1], run[HOIST_N_I * (HOIST_N_I + 1) + 2]; } hoist_pattern;",
        "",
        "/* One block's factorisation (hoist_step_factor writes it, hoist_step_apply reads it): the frozen",
        "   CG and KG, the two stage systems factorised (column-major, in hoist_order), their scaling,",
        "   pivots and nonzero runs, the step h (s). It depends on the profile only, not on the state, so",
        "   blocks can be factorised ahead (example_main.c does, on a second thread). */",
        "typedef struct {",
        "    double ar[HOIST_N_I * HOIST_N_I], cr[HOIST_N_I * HOIST_N_I], ci[HOIST_N_I * HOIST_N_I];",
        "    double cg[HOIST_N_I * HOIST_N_I], kg[HOIST_N_I * HOIST_N_I], d[HOIST_N_I], h;",
        "    int piv[HOIST_N_I], pivc[HOIST_N_I], ready;",
        "    hoist_pattern lr, ur, lc, uc;",
        "} hoist_factor;",
        "",
        "/* Scratch of every call (CasADi's work vectors; hoist_step's MG and right-hand sides in the",
        "   natural and the eliminated order); nothing in it outlives a call. */",
        "typedef struct {",
        f"    const casadi_real *arg[{sizes['arg']}];",
        f"    casadi_real *res[{sizes['res']}];",
        f"    casadi_int iw[{sizes['iw']}];",
        f"    casadi_real w[{sizes['w']}];",
        "    double step_mg[HOIST_N_I * HOIST_N_I];",
        "    double step_r0[HOIST_N_I], step_r1r[HOIST_N_I], step_r1i[HOIST_N_I];",
        "    double step_p0[HOIST_N_I], step_p1r[HOIST_N_I], step_p1i[HOIST_N_I];",
        "    double step_kq[HOIST_N_I], step_kp[HOIST_N_I], step_cp[HOIST_N_I];",
        "} hoist_work;",
    ]


def _header(p, model, functions, sizes):
    lay = model.layout
    blocks = ", ".join(f"{k} [{s.start}, {s.stop})" for k, s in lay.blocks.items() if s.stop > s.start)
    indep = ", ".join(str(i) for i in lay.independent)
    lines = [
        "/* hoist.h - C export of the hoist_ocp model (generated; do not edit).",
        " *",
        f" * Discretisation fixed at export: n = {p.n} trial functions per hoisting-cable field, basis '{p.basis}',",
        f" * {p.guide_modes} sine modes per guiding cable, static-correction shape: {'yes' if p.guide_static else 'no'}.",
        " * Units SI throughout. All matrices are column-major. Outputs that are sparse (hoist_dae_jac,",
        " * hoist_ode_jac, hoist_matrices) are written as their nonzeros in CasADi's compressed-column",
        " * order; the sparsity patterns are in hoist_model.h (*_sparsity_out).",
        " *",
        f" * Full coordinates q ({lay.size}): {blocks}.",
        f" * Independent coordinates q_i ({model.n_reduced}, the null-space state is xi = (q_i, qd_i)):",
        f" *   indices into q: {indep}.",
        " * drive = (l, v, a, ed, edd): cable length (m), speed (m/s), acceleration (m/s^2),",
        " *   head-sheave excitation velocity (m/s) and acceleration (m/s^2).",
        " * phys = (" + ", ".join(PHYSICAL_PARAMETERS) + ")",
        " *   swivel coefficient (-), bucket mass (kg), bucket inertia (kg m^2), Q1 (N), Q23 (N m), Q4 (N m^2),",
        " *   rho1 (kg/m), J1 (kg m), rho2 (kg/m), Tb1 (N), Tb2 (N), a (m), b (m), L (m), g (m/s^2),",
        " *   Rayleigh alpha (1/s), Rayleigh beta (s).",
        " *",
        " * Every wrapper returns 0 on success. They keep no state of their own: pass a hoist_work you own",
        " * (scratch, large: allocate it statically or with calloc, one per thread; nothing in it outlives",
        " * a call). A block's factorisation is a hoist_factor of its own, written by hoist_step_factor",
        " * and read by hoist_step_apply, so several can be kept (factorised ahead, on other threads).",
        " */",
        "#ifndef HOIST_H",
        "#define HOIST_H",
        "",
        "#include <stddef.h>",
        '#include "hoist_model.h"',
        "",
        f"#define HOIST_N_Q {lay.size}",
        f"#define HOIST_N_I {model.n_reduced}",
        f"#define HOIST_N_X {2 * lay.size}",
        f"#define HOIST_N_XI {2 * model.n_reduced}",
        f"#define HOIST_N_Z {lay.size + 4}",
        f"#define HOIST_N_PHYS {len(PHYSICAL_PARAMETERS)}",
        "#define HOIST_N_DRIVE 5",
        "",
        "/* Radau IIA stage nodes c_i: hoist_step wants the drive at t + h/2 and at t + c_i h. */",
        "static const double HOIST_RADAU_C[3] = {" + ", ".join(f"{c:.17g}" for c in RADAU_C) + "};",
        "",
        *_work_struct(sizes),
        "",
        "/* The fixed-step 3-stage Radau IIA (order 5, L-stable) of the null-space ODE, the Python 'fixed'",
        " * path's step (hand-written, hoist.c), in two parts, as that path runs it: MG, CG, KG are frozen",
        " * over a block of consecutive steps of one profile piece and one step length h (s), at the",
        " * block's midpoint drive (5), and the two stage systems factorised once per block by LU with",
        " * partial pivoting after a symmetric diagonal scaling (hoist_step_factor); each step of the",
        " * block then takes the state xi (2 N_I) at t and drive3 (5 x 3, column-major) the drive at the",
        " * stage times t + c_i h to xi_next at t + h (hoist_step_apply: the stage forces, two",
        " * triangular solves). hoist_step_eval is one step alone: drive4 (5 x 4) = the drive at",
        " * t + h/2, then the three stage drives (factor: its scratch). Each returns 0, or 1 if a stage",
        " * matrix is singular (hoist_step_apply: 2 if factor holds no factorisation, e.g. zeroed). */",
        "int hoist_step_factor(const double *h, const double *drive, const double *phys, hoist_factor *factor,",
        "                      hoist_work *work);",
        "int hoist_step_apply(const hoist_factor *factor, const double *xi, const double *drive3, const double *phys,",
        "                     double *xi_next, hoist_work *work);",
        "int hoist_step_eval(const double *xi, const double *h, const double *drive4, const double *phys,",
        "                    double *xi_next, hoist_factor *factor, hoist_work *work);",
        "",
        "/* sizeof(hoist_work) and sizeof(hoist_factor), for callers through a foreign-function interface. */",
        "size_t hoist_work_size(void);",
        "size_t hoist_factor_size(void);",
        "",
    ]
    for f in functions:
        ins = ", ".join(f"const double *{f.name_in(i)}" for i in range(f.n_in()))
        outs = ", ".join(f"double *{f.name_out(i)}" for i in range(f.n_out()))
        lines.append(f"/* {f.name()}: " + "; ".join(f"{f.name_in(i)} {_dims(f, 'in', i)}" for i in range(f.n_in())))
        lines.append(" *   -> " + "; ".join(f"{f.name_out(i)} {_dims(f, 'out', i)}" for i in range(f.n_out())) + " */")
        lines.append(f"int {f.name()}_eval({ins}, {outs}, hoist_work *work);")
        lines.append("")
    lines += ["#endif /* HOIST_H */", ""]
    return "\n".join(lines)


def _step_source(order, runs):
    """C source of ``hoist_step_factor`` / ``hoist_step_apply`` / ``hoist_step_eval``: the stage
    systems formed from ``hoist_step_matrices`` (:func:`stage_matrices`) with the forces of
    ``hoist_step_forces``, solved by LU.

    Mirrors :func:`step_function` (and the numpy loop of :mod:`hoist_ocp._radau`): the real system
    and the complex one (real and imaginary parts kept apart), both scaled symmetrically by
    d = 1 / sqrt(|diag A_r|), factorised with partial pivoting (O(N_I^3 / 3) each, where CasADi's
    generated QR of the 2 N_I real form cost ~10x more), then combined into the new state. The
    loops skip the exact zeros (runs of nonzero rows per column): about half of the stage matrices'
    entries and a third of the factors' at n = 10, which made the 50 s case 8 % faster in C with the
    same results bit for bit (the C step equals :func:`step_reference` exactly, measured). The
    systems are factorised with their rows and columns in ``order`` (:func:`elimination_order`);
    ``runs``: the structural runs of CG and KG (:func:`damping_runs`), which the products use.
    """
    def lit(x):
        return repr(float(x))
    a0, a1 = _ROW_A[0], _ROW_A[1]
    b0, b1 = _ROW_A2[0], _ROW_A2[1]
    order_c = ", ".join(str(int(i)) for i in order)
    (cg_ptr, cg_run), (kg_ptr, kg_run) = ([", ".join(str(int(i)) for i in x) for x in pair] for pair in runs)
    return f"""
#include <math.h>

/* the order in which the stage systems eliminate the coordinates (fill-reducing; see
 * hoist_ocp.codegen.elimination_order): row and column i of the factors is coordinate hoist_order[i] */
static const int hoist_order[HOIST_N_I] = {{{order_c}}};

/* the nonzero runs (as hoist_pattern) of the columns of CG and KG, from their structure */
static const int hoist_cg_ptr[HOIST_N_I + 1] = {{{cg_ptr}}}, hoist_cg_run[] = {{{cg_run}}};
static const int hoist_kg_ptr[HOIST_N_I + 1] = {{{kg_ptr}}}, hoist_kg_run[] = {{{kg_run}}};

/* The structure of the stage systems: the reduced matrices couple each cable field's modes with
 * those of the fields it meets (about half of the N_I^2 entries are zero, and LU keeps most of
 * them zero), so every loop below runs over the nonzero runs of a column only. Runs are found from
 * the values (exact zeros), so row interchanges are handled like any other fill; a zero inside a
 * run costs one multiply-add, which is why gaps shorter than HOIST_RUN_GAP do not end a run.
 * Skipping a zero changes no sum: the results are those of the dense loops. */
#define HOIST_RUN_GAP {RUN_GAP}

/* Runs [run[2r], run[2r + 1]) of rows lo <= i < hi where (re[i], im[i]) != 0 (im may be NULL). */
static int hoist_runs(const double *re, const double *im, int lo, int hi, int *run) {{
    int nr = 0, i = lo;
    while (i < hi) {{
        int end;
        while (i < hi && re[i] == 0.0 && (!im || im[i] == 0.0)) ++i;
        if (i == hi) break;
        run[2 * nr] = i;
        end = i + 1;
        for (++i; i < hi && i < end + HOIST_RUN_GAP; ++i)
            if (re[i] != 0.0 || (im && im[i] != 0.0)) end = i + 1;
        run[2 * nr + 1] = end;
        ++nr;
        i = end;
    }}
    return nr;
}}

/* The runs above the diagonal of every column of the n x n column-major (re, im): an upper
 * factor's off-diagonal part. */
static void hoist_upper_runs(int n, const double *re, const double *im, hoist_pattern *p) {{
    int j, nr = 0;
    for (j = 0; j < n; ++j) {{
        p->ptr[j] = nr;
        nr += hoist_runs(re + j * n, im ? im + j * n : NULL, 0, j, p->run + 2 * nr);
    }}
    p->ptr[n] = nr;
}}

/* In-place LU with partial pivoting of the n x n column-major a; 1 if singular. The interchanges
 * are LINPACK's: rows are swapped in the columns not yet factorised only, so each column of
 * multipliers stays where it was computed and its runs (lo) are final when found; the solve
 * interleaves the interchanges with the columns (the same operations as swapping all first). */
static int hoist_lu_real(int n, double *a, int *piv, hoist_pattern *lo) {{
    int i, j, k, r, nr, *run;
    lo->ptr[0] = 0;
    for (k = 0; k < n; ++k) {{
        int p = k;
        double big = fabs(a[k + k * n]), inv, *ck = a + k * n;
        for (i = k + 1; i < n; ++i)
            if (fabs(ck[i]) > big) {{ big = fabs(ck[i]); p = i; }}
        piv[k] = p;
        if (big == 0.0) return 1;
        if (p != k)
            for (j = k; j < n; ++j) {{ double t = a[k + j * n]; a[k + j * n] = a[p + j * n]; a[p + j * n] = t; }}
        inv = 1.0 / ck[k];
        run = lo->run + 2 * lo->ptr[k];
        nr = hoist_runs(ck, NULL, k + 1, n, run);
        lo->ptr[k + 1] = lo->ptr[k] + nr;
        for (r = 0; r < nr; ++r)
            for (i = run[2 * r]; i < run[2 * r + 1]; ++i) ck[i] *= inv;
        for (j = k + 1; j < n; ++j) {{
            double ukj = a[k + j * n], *cj = a + j * n;
            if (ukj != 0.0)
                for (r = 0; r < nr; ++r)
                    for (i = run[2 * r]; i < run[2 * r + 1]; ++i) cj[i] -= ck[i] * ukj;
        }}
    }}
    return 0;
}}

/* Solve with the factors of hoist_lu_real (lo its runs, up: hoist_upper_runs(a)). */
static void hoist_lu_solve_real(int n, const double *a, const int *piv, const hoist_pattern *lo,
                                const hoist_pattern *up, double *b) {{
    int i, k, r;
    for (k = 0; k < n; ++k) {{
        const double *ck = a + k * n;
        double bk;
        if (piv[k] != k) {{ double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }}
        bk = b[k];
        for (r = lo->ptr[k]; r < lo->ptr[k + 1]; ++r)
            for (i = lo->run[2 * r]; i < lo->run[2 * r + 1]; ++i) b[i] -= ck[i] * bk;
    }}
    for (k = n - 1; k >= 0; --k) {{
        const double *ck = a + k * n;
        double bk;
        b[k] /= ck[k];
        bk = b[k];
        for (r = up->ptr[k]; r < up->ptr[k + 1]; ++r)
            for (i = up->run[2 * r]; i < up->run[2 * r + 1]; ++i) b[i] -= ck[i] * bk;
    }}
}}

/* The same for the complex matrix ar + i ai (pivot on |a_ik|^2). */
static int hoist_lu_complex(int n, double *ar, double *ai, int *piv, hoist_pattern *lo) {{
    int i, j, k, r, nr, *run;
    lo->ptr[0] = 0;
    for (k = 0; k < n; ++k) {{
        int p = k;
        double *lr = ar + k * n, *li = ai + k * n;
        double big = lr[k] * lr[k] + li[k] * li[k], den, ir, ii;
        for (i = k + 1; i < n; ++i) {{
            double m = lr[i] * lr[i] + li[i] * li[i];
            if (m > big) {{ big = m; p = i; }}
        }}
        piv[k] = p;
        if (big == 0.0) return 1;
        if (p != k)
            for (j = k; j < n; ++j) {{
                double t = ar[k + j * n]; ar[k + j * n] = ar[p + j * n]; ar[p + j * n] = t;
                t = ai[k + j * n]; ai[k + j * n] = ai[p + j * n]; ai[p + j * n] = t;
            }}
        den = big;
        ir = lr[k] / den;   /* 1 / a_kk = conj(a_kk) / |a_kk|^2 */
        ii = -li[k] / den;
        run = lo->run + 2 * lo->ptr[k];
        nr = hoist_runs(lr, li, k + 1, n, run);
        lo->ptr[k + 1] = lo->ptr[k] + nr;
        for (r = 0; r < nr; ++r)
            for (i = run[2 * r]; i < run[2 * r + 1]; ++i) {{
                double xr = lr[i], xi_ = li[i];
                lr[i] = xr * ir - xi_ * ii;
                li[i] = xr * ii + xi_ * ir;
            }}
        for (j = k + 1; j < n; ++j) {{
            double ur = ar[k + j * n], ui = ai[k + j * n], *cr = ar + j * n, *ci = ai + j * n;
            if (ur != 0.0 || ui != 0.0)
                for (r = 0; r < nr; ++r)
                    for (i = run[2 * r]; i < run[2 * r + 1]; ++i) {{
                        cr[i] -= lr[i] * ur - li[i] * ui;
                        ci[i] -= lr[i] * ui + li[i] * ur;
                    }}
        }}
    }}
    return 0;
}}

static void hoist_lu_solve_complex(int n, const double *ar, const double *ai, const int *piv,
                                   const hoist_pattern *lo, const hoist_pattern *up, double *br, double *bi) {{
    int i, k, r;
    for (k = 0; k < n; ++k) {{
        const double *lr = ar + k * n, *li = ai + k * n;
        double xr, xi_;
        if (piv[k] != k) {{
            double t = br[k]; br[k] = br[piv[k]]; br[piv[k]] = t;
            t = bi[k]; bi[k] = bi[piv[k]]; bi[piv[k]] = t;
        }}
        xr = br[k]; xi_ = bi[k];
        for (r = lo->ptr[k]; r < lo->ptr[k + 1]; ++r)
            for (i = lo->run[2 * r]; i < lo->run[2 * r + 1]; ++i) {{
                br[i] -= lr[i] * xr - li[i] * xi_;
                bi[i] -= lr[i] * xi_ + li[i] * xr;
            }}
    }}
    for (k = n - 1; k >= 0; --k) {{
        const double *ur = ar + k * n, *ui = ai + k * n;
        double dr = ur[k], di = ui[k], den = dr * dr + di * di;
        double xr = (br[k] * dr + bi[k] * di) / den, xi_ = (bi[k] * dr - br[k] * di) / den;
        br[k] = xr; bi[k] = xi_;
        for (r = up->ptr[k]; r < up->ptr[k + 1]; ++r)
            for (i = up->run[2 * r]; i < up->run[2 * r + 1]; ++i) {{
                br[i] -= ur[i] * xr - ui[i] * xi_;
                bi[i] -= ur[i] * xi_ + ui[i] * xr;
            }}
    }}
}}

size_t hoist_work_size(void) {{ return sizeof(hoist_work); }}
size_t hoist_factor_size(void) {{ return sizeof(hoist_factor); }}

int hoist_step_factor(const double *h, const double *drive, const double *phys, hoist_factor *factor,
                      hoist_work *work) {{
    const int n = HOIST_N_I;
    double *ar = factor->ar, *cr = factor->cr, *ci = factor->ci, *d = factor->d;
    const double *mg = work->step_mg, *cg = factor->cg, *kg = factor->kg, hh = *h, h2 = hh * hh;
    /* A = MG + h lam CG + h^2 lam^2 KG for the real and the complex eigenvalue lam (stage_matrices) */
    const double r1 = hh * {lit(_STAGE_LAM[0])}, r2 = h2 * {lit(_STAGE_LAM[1])};
    const double c1 = hh * {lit(_STAGE_LAM[2])}, c2 = h2 * {lit(_STAGE_LAM[3])};
    const double i1 = hh * {lit(_STAGE_LAM[4])}, i2 = h2 * {lit(_STAGE_LAM[5])};
    int i, j, flag;
    factor->ready = 0;
    flag = hoist_step_matrices_eval(drive, phys, work->step_mg, factor->cg, factor->kg, work);
    if (flag) return flag;
    /* symmetric diagonal scaling: masses and stiffnesses span ~10 decades */
    for (i = 0; i < n; ++i) {{
        const int ii = i + i * n;
        double a = fabs(mg[ii] + r1 * cg[ii] + r2 * kg[ii]);
        if (a == 0.0) return 1;
        d[i] = 1.0 / sqrt(a);
    }}
    /* the stage systems, scaled and permuted to the elimination order, in one pass */
    for (j = 0; j < n; ++j) {{
        const int oj = hoist_order[j];
        for (i = 0; i < n; ++i) {{
            const int oi = hoist_order[i], k = oi + oj * n;
            const double s = d[oi] * d[oj], m = mg[k], c = cg[k], q = kg[k];
            ar[i + j * n] = (m + r1 * c + r2 * q) * s;
            cr[i + j * n] = (m + c1 * c + c2 * q) * s;
            ci[i + j * n] = (i1 * c + i2 * q) * s;
        }}
    }}
    if (hoist_lu_real(n, ar, factor->piv, &factor->lr)) return 1;
    if (hoist_lu_complex(n, cr, ci, factor->pivc, &factor->lc)) return 1;
    hoist_upper_runs(n, ar, NULL, &factor->ur);
    hoist_upper_runs(n, cr, ci, &factor->uc);
    factor->h = *h;
    factor->ready = 1;
    return 0;
}}

/* y = a x over the runs (ptr, run) of a's columns, column by column (the order of the Python
 * twin's sums) */
static void hoist_matvec(int n, const double *a, const int *ptr, const int *run, const double *x, double *y) {{
    int i, j, r;
    for (i = 0; i < n; ++i) y[i] = 0.0;
    for (j = 0; j < n; ++j) {{
        const double xj = x[j], *aj = a + j * n;
        for (r = ptr[j]; r < ptr[j + 1]; ++r)
            for (i = run[2 * r]; i < run[2 * r + 1]; ++i) y[i] += aj[i] * xj;
    }}
}}

int hoist_step_apply(const hoist_factor *factor, const double *xi, const double *drive3, const double *phys,
                     double *xi_next, hoist_work *work) {{
    const int n = HOIST_N_I;
    const double *d = factor->d, hh = factor->h;
    double *r0 = work->step_r0, *r1r = work->step_r1r, *r1i = work->step_r1i;
    double *p0 = work->step_p0, *p1r = work->step_p1r, *p1i = work->step_p1i;
    double *kq = work->step_kq, *kp = work->step_kp, *cp = work->step_cp;
    int i, j, flag;
    if (factor->ready != 1) return 2;
    flag = hoist_step_forces_eval(drive3, phys, r0, r1r, r1i, work);
    if (flag) return flag;
    /* r_m = f_m - TS_m (CG p + KG q) - h TC_m KG p, then scaled and in the elimination order */
    hoist_matvec(n, factor->kg, hoist_kg_ptr, hoist_kg_run, xi, kq);
    hoist_matvec(n, factor->kg, hoist_kg_ptr, hoist_kg_run, xi + n, kp);
    hoist_matvec(n, factor->cg, hoist_cg_ptr, hoist_cg_run, xi + n, cp);
    for (i = 0; i < n; ++i) {{
        double base = cp[i] + kq[i];
        r0[i] = r0[i] - {lit(_TS0R)} * base - hh * {lit(_TC0R)} * kp[i];
        r1r[i] = r1r[i] - {lit(_TS1R)} * base - hh * {lit(_TC1R)} * kp[i];
        r1i[i] = r1i[i] - {lit(_TS1I)} * base - hh * {lit(_TC1I)} * kp[i];
    }}
    for (i = 0; i < n; ++i) {{
        const int k = hoist_order[i];
        p0[i] = d[k] * r0[k]; p1r[i] = d[k] * r1r[k]; p1i[i] = d[k] * r1i[k];
    }}
    hoist_lu_solve_real(n, factor->ar, factor->piv, &factor->lr, &factor->ur, p0);
    hoist_lu_solve_complex(n, factor->cr, factor->ci, factor->pivc, &factor->lc, &factor->uc, p1r, p1i);
    for (j = 0; j < n; ++j) {{
        const int i = hoist_order[j];
        double w0 = d[i] * p0[j], wr = d[i] * p1r[j], wi = d[i] * p1i[j];
        /* Re(row[0] w0 + 2 row[1] w1) for the rows of a and a^2 at the last stage */
        double dp = {lit(a0.real)} * w0 + 2 * ({lit(a1.real)} * wr - {lit(a1.imag)} * wi);
        double dq = {lit(b0.real)} * w0 + 2 * ({lit(b1.real)} * wr - {lit(b1.imag)} * wi);
        xi_next[i] = xi[i] + hh * xi[n + i] + hh * hh * dq;
        xi_next[n + i] = xi[n + i] + hh * dp;
    }}
    return 0;
}}

int hoist_step_eval(const double *xi, const double *h, const double *drive4, const double *phys,
                    double *xi_next, hoist_factor *factor, hoist_work *work) {{
    int flag = hoist_step_factor(h, drive4, phys, factor, work);
    return flag ? flag : hoist_step_apply(factor, xi, drive4 + 5, phys, xi_next, work);
}}
"""


def _wrappers(functions, model):
    return "\n".join(["/* hoist.c - plain wrappers around the CasADi-generated functions, and the hand-written",
                      " * fixed-step integrator step hoist_step_eval (generated; do not edit). */",
                      '#include "hoist.h"', ""]) + "\n" + wrapper_source(functions, model)


def wrapper_source(functions, model):
    """C of the ``<name>_eval`` wrappers of ``functions`` and of the hand-written step of ``model``
    (needs the declarations of ``hoist.h``: the generated functions, HOIST_N_I, ``hoist_work``)."""
    lines = []
    for f in functions:
        ins = ", ".join(f"const double *{f.name_in(i)}" for i in range(f.n_in()))
        outs = ", ".join(f"double *{f.name_out(i)}" for i in range(f.n_out()))
        lines.append(f"int {f.name()}_eval({ins}, {outs}, hoist_work *work) {{")
        for i in range(f.n_in()):
            lines.append(f"    work->arg[{i}] = {f.name_in(i)};")
        for i in range(f.n_out()):
            lines.append(f"    work->res[{i}] = {f.name_out(i)};")
        lines.append(f"    return {f.name()}(work->arg, work->res, work->iw, work->w, 0);")
        lines.append("}")
        lines.append("")
    return "\n".join(lines) + _step_source(elimination_order(model), damping_runs(model))


def fixed_run_sources(model: HoistModel) -> tuple:
    """C sources of a library running the ``fixed`` path's whole step loop (``hoist_fixed_run``).

    Two translation units: the generated ``hoist_step_matrices`` / ``hoist_step_forces`` of the
    export, and the hand-written part — its ``hoist_step_factor`` / ``hoist_step_apply`` (LU, as in
    ``hoist.c``) and a loop over blocks of steps — so that each can be compiled at its own
    optimisation level. The Python side only tabulates the drive. :mod:`hoist_ocp._compiled`
    compiles and caches it for ``simulate(..., compiled=True)``.
    """
    functions = list(step_system_functions(model))
    gen = ca.CodeGenerator("hoist_fixed_run.c", {"with_header": False, "verbose": False})
    for f in functions:
        gen.add(f)
    declarations = ["#include <stddef.h>", "#include <stdint.h>", "#include <string.h>",
                    "#define casadi_real double", "#define casadi_int long long int"]
    declarations += [f"int {f.name()}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, "
                     "int mem);" for f in functions]
    hand = [*declarations, "", f"#define HOIST_N_I {model.n_reduced}", f"#define HOIST_N_XI {2 * model.n_reduced}",
            *_work_struct(_work_sizes(functions)), "", wrapper_source(functions, model), _RUN_LOOP]
    return gen.dump(), "\n".join(hand)


_RUN_LOOP = """
/* the loop's work: the scratch and the current block's factorisation */
typedef struct { hoist_work work; hoist_factor factor; } hoist_fixed_work;

size_t hoist_fixed_work_size(void) { return sizeof(hoist_fixed_work); }

/* The fixed path's step loop. Block b (0 <= b < nb) is the steps first[b] .. first[b + 1] - 1, of
 * step h_block[b] (s), sharing one factorisation at the drive drive_mid + 5 b; step k takes the drive
 * at its three stage times, drive_stage + 15 k (5 x 3, column-major), and advances xi (2 N_I, in
 * place); when out_row[k] >= 0 the new state is copied to row out_row[k] of xi_out (rows of 2 N_I).
 * Returns 0, or 1 + the index of the block whose stage matrix is singular. */
int hoist_fixed_run(int64_t nb, const int64_t *first, const double *h_block, const double *drive_mid,
                    const double *drive_stage, const double *phys, double *xi, const int64_t *out_row,
                    double *xi_out, hoist_fixed_work *work) {
    double next[HOIST_N_XI];
    int64_t b, k;
    for (b = 0; b < nb; ++b) {
        if (hoist_step_factor(h_block + b, drive_mid + 5 * b, phys, &work->factor, &work->work)) return (int)(1 + b);
        for (k = first[b]; k < first[b + 1]; ++k) {
            if (hoist_step_apply(&work->factor, xi, drive_stage + 15 * k, phys, next, &work->work)) return (int)(1 + b);
            memcpy(xi, next, sizeof next);
            if (out_row[k] >= 0) memcpy(xi_out + HOIST_N_XI * out_row[k], xi, sizeof next);
        }
    }
    return 0;
}
"""


_MAKEFILE = """# Build the exported hoist model (C99, no other dependency) and the example program (C99, and
# POSIX threads unless THREADS=0).
CC ?= cc
CFLAGS ?= -O2 -Wall -Werror -std=c99
# THREADS=1: the example factorises ahead on a second POSIX thread; THREADS=0: plain C99, serial
THREADS ?= 1
ifeq ($(THREADS),1)
EXAMPLE_FLAGS = -DHOIST_THREADS -pthread
endif
LDLIBS = -lm

all: example libhoist.so

example: example_main.o hoist.o hoist_model.o
\t$(CC) $(CFLAGS) $(EXAMPLE_FLAGS) -o $@ $^ $(LDLIBS)

example_main.o: example_main.c hoist.h hoist_model.h
\t$(CC) $(CFLAGS) $(EXAMPLE_FLAGS) -c -o $@ $<

libhoist.so: hoist.c hoist_model.c
\t$(CC) $(CFLAGS) -fPIC -shared -o $@ $^ $(LDLIBS)

%.o: %.c hoist.h hoist_model.h
\t$(CC) $(CFLAGS) -c -o $@ $<

run: example
\t./example > paper_case.csv

clean:
\trm -f example libhoist.so *.o paper_case.csv

.PHONY: all run clean
"""


def _example(p, model):
    phys = ", ".join(f"{getattr(p, name)!r}" for name in PHYSICAL_PARAMETERS)
    t_end, dt_out, freeze = repr(p.t_end), repr(p.dt_out), FREEZE_STEPS
    i_m, i_q1, i_rho1 = (PHYSICAL_PARAMETERS.index(k) for k in ("m", "Q1", "rho1"))
    return f"""/* example_main.c - the paper case simulated in C: trapezoidal profile, head-sheave excitation,
 * fixed-step Radau IIA (hoist_step_factor / hoist_step_apply), from rest in static equilibrium.
 * Writes CSV to stdout: t (s), u1 (m), theta1 (rad), theta_end (rad).
 * Usage: ./example [t_end (s)] [dt (s)] [freeze (steps sharing one factorisation)] [threads]
 * Built with -DHOIST_THREADS -pthread (the Makefile's default, THREADS=1), `threads` (default 2)
 * POSIX threads share the work: the others factorise the next blocks while the first steps the
 * state. Without HOIST_THREADS it is plain C99 and runs serially. The CSV is the same bit for bit
 * with any number of threads and in the serial build.   (generated)
 */
#ifdef HOIST_THREADS
#define _POSIX_C_SOURCE 200112L  /* before any header: pthreads under -std=c99 */
#endif
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "hoist.h"
#ifdef HOIST_THREADS
#include <pthread.h>
#define HOIST_DEFAULT_THREADS 2
#else
#define HOIST_DEFAULT_THREADS 1
#endif

#define CHUNK 8  /* blocks per stage of the factorise-ahead pipeline */
#define MAX_THREADS 64

/* model values of the export (same order as HOIST_N_PHYS in hoist.h) */
static const double PHYS[HOIST_N_PHYS] = {{{phys}}};
static const double L0 = {p.l0!r}, L_END = {p.l_end!r}, V_MAX = {p.v_max!r}, A_MAX = {p.a_max!r};
static const double E_AMP = {p.e_amp!r}, E_OMEGA = {p.e_omega!r};

/* trapezoid: accelerate at A_MAX, cruise at V_MAX, decelerate; a triangle when the trip is short */
static double T1, T2, T3, DIR;

static void trapezoid_setup(void) {{
    double dist = fabs(L_END - L0), vpk = V_MAX;
    DIR = L_END >= L0 ? 1.0 : -1.0;
    if (vpk * vpk / A_MAX > dist) vpk = sqrt(dist * A_MAX);
    T1 = vpk / A_MAX;
    T2 = T1 + (dist - vpk * vpk / A_MAX) / vpk;
    T3 = T2 + T1;
}}

static void profile(double t, int piece, double *drive) {{
    /* piece: 0 accelerate, 1 cruise, 2 decelerate, 3 at rest (chosen by the caller per interval,
       so a step never evaluates the profile across a kink) */
    double l, v, a, vpk = A_MAX * T1, tau;
    if (piece == 0) {{ tau = t; a = A_MAX; v = A_MAX * tau; l = 0.5 * A_MAX * tau * tau; }}
    else if (piece == 1) {{ tau = t - T1; a = 0.0; v = vpk; l = 0.5 * vpk * T1 + vpk * tau; }}
    else if (piece == 2) {{ tau = t - T2; a = -A_MAX; v = vpk - A_MAX * tau;
                          l = 0.5 * vpk * T1 + vpk * (T2 - T1) + vpk * tau - 0.5 * A_MAX * tau * tau; }}
    else {{ a = 0.0; v = 0.0; l = fabs(L_END - L0); }}
    drive[0] = L0 + DIR * l;
    drive[1] = DIR * v;
    drive[2] = DIR * a;
    drive[3] = E_AMP * E_OMEGA * cos(E_OMEGA * t);
    drive[4] = -E_AMP * E_OMEGA * E_OMEGA * sin(E_OMEGA * t);
}}

static int piece_of(double tmid) {{
    return tmid < T1 ? 0 : tmid < T2 ? 1 : tmid < T3 ? 2 : 3;
}}

/* The longest block (s) at cable length l: below half the period of the bucket's bounce,
   f_b = sqrt(Q1 / (l (m + rho1 l / 3))) / (2 pi), by the margin {BLOCK_RATE_MARGIN!r}: block-rate jumps of the
   frozen matrices near 2 f_b excite the bounce parametrically (hoist_ocp._radau.max_block_duration) */
static double max_block_duration(double l) {{
    double fb = sqrt(PHYS[{i_q1}] / (l * (PHYS[{i_m}] + PHYS[{i_rho1}] * l / 3.0))) / {2.0 * math.pi!r};
    return 1.0 / (2.0 * {BLOCK_RATE_MARGIN!r} * fb);
}}

/* Blocks of at most `freeze` consecutive steps of one profile piece and one step length, and at
   most max_block_duration at the run's shortest length, share MG, CG, KG (frozen at the block's
   midpoint) and one factorisation: a run of such steps is cut into ceil(len / k) blocks of equal
   size, up to one step (as hoist_ocp's fixed path). */
static long next_block(const double *ts, const double *hs, const int *ps, long s, long nsteps, int freeze,
                       long *run_start, long *run_end, long *run_k) {{
    long r0 = *run_start, r1 = *run_end, nb, i;
    if (s >= r1) {{  /* a new run starts at s */
        double lmin = HUGE_VAL, drive[5], kmax;
        r0 = s;
        r1 = s + 1;
        while (r1 < nsteps && ps[r1] == ps[r0] && fabs(hs[r1] - hs[r1 - 1]) <= 1e-9 * hs[r1]) ++r1;
        for (i = r0; i < r1; ++i) {{
            profile(ts[i], ps[i], drive);
            if (drive[0] < lmin) lmin = drive[0];
            profile(ts[i] + hs[i], ps[i], drive);
            if (drive[0] < lmin) lmin = drive[0];
        }}
        kmax = floor(max_block_duration(lmin) / hs[r0] + 1e-9);
        *run_k = kmax < 1.0 ? 1 : kmax < freeze ? (long)kmax : freeze;
        *run_start = r0; *run_end = r1;
    }}
    nb = (r1 - r0 + *run_k - 1) / *run_k;
    for (i = 0; i < nb; ++i)
        if (r0 + (i * (r1 - r0)) / nb == s) return r0 + ((i + 1) * (r1 - r0)) / nb;
    return s + 1;  /* not reached */
}}

/* What the threads of the pipeline share: the plan (steps, blocks), the ring of 2 CHUNK
   factorisations (block b in slot b % (2 CHUNK)) and what one thread hands to another. */
typedef struct {{
    const double *ts, *hs;          /* step start (s) and length (s) */
    const int *ps;                  /* profile piece of each step */
    const long *out_of, *first;     /* output row a step ends on (or -1); first step of each block */
    long nb, nchunks, n_out;
    double dt, t_end;
    hoist_factor *slots;
    int *fstatus, *cstatus;         /* hoist_step_factor's result per block; step_chunk's per chunk */
    long *taken, *chunk_row;        /* blocks taken per chunk; last output row per chunk */
    long printed;                   /* output rows printed */
    double *rows, *xi;              /* output rows (t, u1, theta1, theta_end); the state */
    hoist_work *works;              /* one per thread */
    int threads;
#ifdef HOIST_THREADS
    pthread_mutex_t lock;           /* guards taken and the barrier; its lock/unlock order the memory */
    pthread_cond_t wake;
    int arrived, generation;
#endif
}} pipeline;

/* The next block of chunk c that no thread has taken (or one past the chunk's end). */
static long take_block(pipeline *pl, long c) {{
    long b;
#ifdef HOIST_THREADS
    pthread_mutex_lock(&pl->lock);
#endif
    b = c * CHUNK + pl->taken[c]++;
#ifdef HOIST_THREADS
    pthread_mutex_unlock(&pl->lock);
#endif
    return b;
}}

/* Wait until every thread has arrived. Waiting sleeps on a condition variable rather than spins:
   spinning threads that Linux started on one processor share it until its load balancer moves one
   (measured with OpenMP's spinning barriers: 52-60 ms for the paper case, against 41 ms). */
static void barrier(pipeline *pl) {{
#ifdef HOIST_THREADS
    int generation;
    pthread_mutex_lock(&pl->lock);
    generation = pl->generation;
    if (++pl->arrived == pl->threads) {{
        pl->arrived = 0;
        ++pl->generation;
        pthread_cond_broadcast(&pl->wake);
    }} else
        while (generation == pl->generation) pthread_cond_wait(&pl->wake, &pl->lock);
    pthread_mutex_unlock(&pl->lock);
#else
    (void)pl;
#endif
}}

/* Factorise the blocks of chunk c that no other thread has taken, each into its slot. */
static void factor_chunk(pipeline *pl, long c, hoist_work *work) {{
    for (;;) {{
        long b = take_block(pl, c), s, s1;
        double drive[5];
        if (b >= pl->nb || b >= (c + 1) * CHUNK) return;
        s = pl->first[b];
        s1 = pl->first[b + 1];
        profile(0.5 * (pl->ts[s] + pl->ts[s1 - 1] + pl->hs[s1 - 1]), pl->ps[s], drive);  /* the block's midpoint */
        pl->fstatus[b] = hoist_step_factor(&pl->hs[s], drive, PHYS, &pl->slots[b % (2 * CHUNK)], work);
    }}
}}

/* Step the state through the blocks of chunk c (factorised), writing the output rows; *row: the
   last one written. Returns 0, or hoist_step_factor's / hoist_step_apply's failure. */
static int step_chunk(pipeline *pl, long c, long *row, hoist_work *work) {{
    double next[HOIST_N_XI], drive3[5 * 3], drive[5], *xi = pl->xi;
    long b, k;
    int i, status;
    for (b = c * CHUNK; b < pl->nb && b < (c + 1) * CHUNK; ++b) {{
        if (pl->fstatus[b]) return pl->fstatus[b];
        for (k = pl->first[b]; k < pl->first[b + 1]; ++k) {{
            for (i = 0; i < 3; ++i) profile(pl->ts[k] + HOIST_RADAU_C[i] * pl->hs[k], pl->ps[k], drive3 + 5 * i);
            status = hoist_step_apply(&pl->slots[b % (2 * CHUNK)], xi, drive3, PHYS, next, work);
            if (status) return status;
            for (i = 0; i < HOIST_N_XI; ++i) xi[i] = next[i];
            if (pl->out_of[k] >= 0) {{
                long o = pl->out_of[k];
                double tb = (o == pl->n_out) ? pl->t_end : o * pl->dt, *r = pl->rows + 4 * o;
                profile(tb, piece_of(tb - 1e-12), drive);
                r[0] = tb;
                hoist_outputs_eval(xi, drive, PHYS, r + 1, r + 2, r + 3, work);
                *row = o;
            }}
        }}
    }}
    return 0;
}}

/* Print the output rows after pl->printed up to last (CSV, round-trip precision). */
static void print_rows(pipeline *pl, long last) {{
    for (; pl->printed < last; ++pl->printed) {{
        const double *r = pl->rows + 4 * (pl->printed + 1);
        printf("%.17g,%.17g,%.17g,%.17g\\n", r[0], r[1], r[2], r[3]);
    }}
}}

/* One thread of the pipeline. Per chunk c: thread 0 steps through chunk c, the last thread prints
   chunk c - 1's rows, then every thread takes blocks of chunk c + 1 to factorise until none is
   left; a barrier ends the phase. What a phase reads (the factorisations, fstatus, cstatus,
   chunk_row of the chunk before) was written before a barrier every thread has passed, and the
   slots it overwrites were last read before one. Every thread reads the same cstatus after the
   barrier, so all stop at the same chunk. */
typedef struct {{ pipeline *pl; int me; }} worker_arg;

static void *worker(void *arg) {{
    pipeline *pl = ((worker_arg *)arg)->pl;
    const int me = ((worker_arg *)arg)->me;
    hoist_work *work = pl->works + me;
    long ch, row = 0;
    factor_chunk(pl, 0, work);
    barrier(pl);
    for (ch = 0; ch < pl->nchunks && (ch == 0 || !pl->cstatus[ch - 1]); ++ch) {{
        if (me == 0) {{
            pl->cstatus[ch] = step_chunk(pl, ch, &row, work);
            pl->chunk_row[ch] = row;
        }}
        if (me == pl->threads - 1 && ch > 0) print_rows(pl, pl->chunk_row[ch - 1]);
        if (ch + 1 < pl->nchunks) factor_chunk(pl, ch + 1, work);
        barrier(pl);
    }}
    if (me == 0) print_rows(pl, pl->chunk_row[ch - 1]);
    return NULL;
}}

/* Run the pipeline on pl->threads threads (this one and pl->threads - 1 started here; fewer if
   the system refuses to start them). Returns 0, or the first failure. */
static int run_pipeline(pipeline *pl) {{
    worker_arg args[MAX_THREADS];
    long c;
    int status = 0;
#ifdef HOIST_THREADS
    pthread_t ids[MAX_THREADS];
    int t;
    pthread_mutex_init(&pl->lock, NULL);
    pthread_cond_init(&pl->wake, NULL);
    pl->arrived = pl->generation = 0;
    /* the workers start with take_block, under the lock: they see the final thread count */
    pthread_mutex_lock(&pl->lock);
    for (t = 1; t < pl->threads; ++t) {{
        args[t].pl = pl;
        args[t].me = t;
        if (pthread_create(&ids[t], NULL, worker, &args[t])) break;
    }}
    pl->threads = t;
    pthread_mutex_unlock(&pl->lock);
#else
    pl->threads = 1;
#endif
    args[0].pl = pl;
    args[0].me = 0;
    worker(&args[0]);
#ifdef HOIST_THREADS
    for (t = 1; t < pl->threads; ++t) pthread_join(ids[t], NULL);
    pthread_cond_destroy(&pl->wake);
    pthread_mutex_destroy(&pl->lock);
#endif
    for (c = 0; c < pl->nchunks && !status; ++c) status = pl->cstatus[c];
    return status;
}}

int main(int argc, char **argv) {{
    double t_end = argc > 1 ? atof(argv[1]) : {t_end};
    double dt = argc > 2 ? atof(argv[2]) : {dt_out};
    int freeze = argc > 3 ? atoi(argv[3]) : {freeze};
    int threads = argc > 4 ? atoi(argv[4]) : HOIST_DEFAULT_THREADS;
    double xi[HOIST_N_XI] = {{0}}, drive[5], cuts[3], *ts, *hs;
    long k, n_out, nsteps = 0, s, nb, run_start = 0, run_end = 0, run_k = 1, *out_of, *first;
    int j, c, *ps, status;
    pipeline pl;
    if (freeze < 1 || threads < 1 || !(dt > 0.0) || !(t_end >= dt)) {{
        fprintf(stderr, "usage: %s [t_end >= dt (s)] [dt > 0 (s)] [freeze >= 1] [threads >= 1]\\n", argv[0]);
        return 1;
    }}
    trapezoid_setup();
    cuts[0] = T1; cuts[1] = T2; cuts[2] = T3;
    n_out = (long)floor(t_end / dt + 0.5);
    /* the steps: each output interval [ta, tb], split at the profile's kinks (never step across one) */
    ts = malloc(sizeof(double) * 4 * (n_out + 1));
    hs = malloc(sizeof(double) * 4 * (n_out + 1));
    ps = malloc(sizeof(int) * 4 * (n_out + 1));
    out_of = malloc(sizeof(long) * 4 * (n_out + 1));  /* output index a step ends on, or -1 */
    first = malloc(sizeof(long) * (4 * (n_out + 1) + 1));  /* the first step of each block */
    if (!ts || !hs || !ps || !out_of || !first) return 1;
    for (k = 0; k < n_out; ++k) {{
        double ta = k * dt, tb = (k + 1 == n_out) ? t_end : (k + 1) * dt, pts[5];
        int npts = 0;
        pts[npts++] = ta;
        for (c = 0; c < 3; ++c)
            if (cuts[c] > ta + 1e-9 && cuts[c] < tb - 1e-9) pts[npts++] = cuts[c];
        pts[npts++] = tb;
        for (j = 0; j + 1 < npts; ++j) {{
            ts[nsteps] = pts[j];
            hs[nsteps] = pts[j + 1] - pts[j];
            ps[nsteps] = piece_of(pts[j] + 0.5 * hs[nsteps]);
            out_of[nsteps] = j + 2 == npts ? k + 1 : -1;
            ++nsteps;
        }}
    }}
    for (nb = 0, s = 0; s < nsteps; ++nb) {{
        first[nb] = s;
        s = next_block(ts, hs, ps, s, nsteps, freeze, &run_start, &run_end, &run_k);
    }}
    first[nb] = nsteps;
    /* The blocks' factorisations depend on the profile only, so they are made ahead, a chunk of
       CHUNK blocks at a time, while the state steps through the chunk before (worker). */
    pl.ts = ts; pl.hs = hs; pl.ps = ps; pl.out_of = out_of; pl.first = first;
    pl.nb = nb; pl.nchunks = (nb + CHUNK - 1) / CHUNK; pl.n_out = n_out; pl.dt = dt; pl.t_end = t_end;
    pl.slots = calloc(2 * CHUNK, sizeof(hoist_factor));
    pl.fstatus = calloc(nb + 1, sizeof(int));
    pl.cstatus = calloc(pl.nchunks + 1, sizeof(int));
    pl.taken = calloc(pl.nchunks + 1, sizeof(long));
    pl.chunk_row = calloc(pl.nchunks + 1, sizeof(long));
    pl.printed = 0;
    pl.rows = malloc(sizeof(double) * 4 * (n_out + 1));
    pl.xi = xi;
    pl.threads = threads < MAX_THREADS ? threads : MAX_THREADS;
    pl.works = calloc(pl.threads, sizeof(hoist_work));
    if (!pl.slots || !pl.fstatus || !pl.cstatus || !pl.taken || !pl.chunk_row || !pl.rows || !pl.works) return 1;
    printf("t,u1,theta1,theta_end\\n");
    profile(0.0, 0, drive);
    pl.rows[0] = 0.0;
    hoist_outputs_eval(xi, drive, PHYS, pl.rows + 1, pl.rows + 2, pl.rows + 3, pl.works);
    printf("%.17g,%.17g,%.17g,%.17g\\n", pl.rows[0], pl.rows[1], pl.rows[2], pl.rows[3]);
    status = run_pipeline(&pl);
    if (status)
        fprintf(stderr, "%s: a step failed after t = %g s (status %d: 1 a singular stage matrix)\\n", argv[0],
                pl.rows[4 * pl.printed], status);
    free(pl.works); free(pl.slots); free(pl.fstatus); free(pl.cstatus); free(pl.taken); free(pl.chunk_row);
    free(pl.rows); free(ts); free(hs); free(ps); free(out_of); free(first);
    return status;
}}
"""
