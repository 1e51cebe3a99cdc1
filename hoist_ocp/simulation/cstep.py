"""The C step of the ``fixed`` path: one source for the exported ``hoist_step_factor`` /
``hoist_step_apply`` (:mod:`hoist_ocp.export.codegen`) and the compiled step loop of
``simulate(..., compiled=True)`` (:mod:`hoist_ocp.simulation.compiled`).

The stage systems of the 3-stage Radau IIA step of :mod:`hoist_ocp.simulation.radau`, decoupled
through the eigenvectors of the Radau matrix into one real and one complex system, are formed from
the generated ``hoist_step_matrices`` (the null-space MG, CG, KG, frozen per block) and solved by
LU with partial pivoting in a fill-reducing order; :func:`step_reference` is the numpy twin of the
hand-written C, operation for operation.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model.hoist import DRIVE, PHYSICAL_PARAMETERS, HoistModel, split_drive
from .radau import RADAU_LAM_C, RADAU_LAM_R, RADAU_ROW_A, RADAU_ROW_A2, RADAU_TC, RADAU_TINV, RADAU_TS

#: The stage systems' coefficients (the eigenvalues lam of the Radau matrix): real, complex real
#: and imaginary parts of lam and of lam^2; hoist.c spells them as these literals.
STAGE_LAM = (float(RADAU_LAM_R), float(RADAU_LAM_R**2), float(RADAU_LAM_C.real), float((RADAU_LAM_C**2).real),
              float(RADAU_LAM_C.imag), float((RADAU_LAM_C**2).imag))


def stage_matrices(MG, CG, KG, h):
    """The two stage systems of a Radau IIA step, ``A = MG + h lam CG + h^2 lam^2 KG``: (A_r, the
    real and the imaginary part of the complex one), in the operation order of hoist.c's
    ``hoist_step_factor`` (numpy arrays or CasADi expressions alike)."""
    l1, l2, c1, c2, i1, i2 = STAGE_LAM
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
    MG, CG, KG = model.reduced(*split_drive(drive), phys)
    # dense outputs: the hand-written C step reads them as plain column-major arrays and forms the
    # stage systems itself, in the same pass as their scaling
    matrices = ca.Function("hoist_step_matrices", [drive, phys], [ca.densify(x) for x in (MG, CG, KG)],
                           ["drive", "phys"], ["MG", "CG", "KG"])
    drive3 = ca.MX.sym("drive3", 5, 3)
    FG = [model.forcing(*split_drive(drive3[:, i]), phys) for i in range(3)]

    def transformed(row, part):  # sum_j TINV[row, j] FG_j, real or imaginary part
        return sum(float(getattr(RADAU_TINV[row, j], part)) * FG[j] for j in range(3))

    forces = ca.Function("hoist_step_forces", [drive3, phys],
                         [ca.densify(transformed(0, "real")), ca.densify(transformed(1, "real")),
                          ca.densify(transformed(1, "imag"))],
                         ["drive3", "phys"], ["f0r", "f1r", "f1i"])
    return matrices, forces


def step_system_functions(model: HoistModel):
    """``hoist_step_matrices`` and ``hoist_step_forces`` (exported; the C step solves their systems)."""
    return _step_parts(model)


# the scalars of the right-hand sides, as hoist.c spells them
RADAU_TS0R, RADAU_TC0R = float(RADAU_TS[0].real), float(RADAU_TC[0].real)
RADAU_TS1R, RADAU_TC1R, RADAU_TS1I, RADAU_TC1I = float(RADAU_TS[1].real), float(RADAU_TC[1].real), float(RADAU_TS[1].imag), float(RADAU_TC[1].imag)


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
    r0 = f0r - float(RADAU_TS[0].real) * (Cp + Kq) - h * float(RADAU_TC[0].real) * Kp
    r1r = f1r - float(RADAU_TS[1].real) * (Cp + Kq) - h * float(RADAU_TC[1].real) * Kp
    r1i = f1i - float(RADAU_TS[1].imag) * (Cp + Kq) - h * float(RADAU_TC[1].imag) * Kp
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

    dp, dq = combine(RADAU_ROW_A), combine(RADAU_ROW_A2)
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


def work_sizes(functions):
    return {"arg": max(f.sz_arg() for f in functions), "res": max(f.sz_res() for f in functions),
            "iw": max(max(f.sz_iw(), 1) for f in functions), "w": max(max(f.sz_w(), 1) for f in functions)}


def work_struct(sizes):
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


def step_source(order, runs):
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
    a0, a1 = RADAU_ROW_A[0], RADAU_ROW_A[1]
    b0, b1 = RADAU_ROW_A2[0], RADAU_ROW_A2[1]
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
    const double r1 = hh * {lit(STAGE_LAM[0])}, r2 = h2 * {lit(STAGE_LAM[1])};
    const double c1 = hh * {lit(STAGE_LAM[2])}, c2 = h2 * {lit(STAGE_LAM[3])};
    const double i1 = hh * {lit(STAGE_LAM[4])}, i2 = h2 * {lit(STAGE_LAM[5])};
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
        r0[i] = r0[i] - {lit(RADAU_TS0R)} * base - hh * {lit(RADAU_TC0R)} * kp[i];
        r1r[i] = r1r[i] - {lit(RADAU_TS1R)} * base - hh * {lit(RADAU_TC1R)} * kp[i];
        r1i[i] = r1i[i] - {lit(RADAU_TS1I)} * base - hh * {lit(RADAU_TC1I)} * kp[i];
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
    return "\n".join(lines) + step_source(elimination_order(model), damping_runs(model))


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
            *work_struct(work_sizes(functions)), "", wrapper_source(functions, model), RUN_LOOP]
    return gen.dump(), "\n".join(hand)


RUN_LOOP = """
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


