/* hoist_step.c - the fixed-step 3-stage Radau IIA step of the hoist's null-space ODE, hand-written:
 * hoist_step_factor (the stage systems of a block of steps, formed from the generated
 * hoist_step_matrices and factorised by LU), hoist_step_apply (one step with that factorisation, the
 * stage forces from the generated hoist_step_forces) and hoist_step_eval (both, for one step).
 *
 * Compiles against a generated hoist.h, which gives the sizes (HOIST_N_I), the structs (hoist_work,
 * hoist_factor, hoist_pattern), the generated functions' wrappers, the elimination order and the
 * nonzero runs of CG and KG (hoist_order, hoist_cg_*, hoist_kg_*), HOIST_RUN_GAP, and the Radau IIA
 * constants (HOIST_LAM_*, HOIST_TS*, HOIST_TC*, HOIST_ROW_A*). Its numpy twin is
 * step_reference of the tests (tests/step_twin.py), operation for operation.
 */
#include "hoist.h"
#include <math.h>


/* The structure of the stage systems: the reduced matrices couple each cable field's modes with
 * those of the fields it meets (about half of the N_I^2 entries are zero, and LU keeps most of
 * them zero), so every loop below runs over the nonzero runs of a column only. Runs are found from
 * the values (exact zeros), so row interchanges are handled like any other fill; a zero inside a
 * run costs one multiply-add, which is why gaps shorter than HOIST_RUN_GAP do not end a run.
 * Skipping a zero changes no sum: the results are those of the dense loops. */

/* Runs [run[2r], run[2r + 1]) of rows lo <= i < hi where (re[i], im[i]) != 0 (im may be NULL). */
static int hoist_runs(const double *re, const double *im, int lo, int hi, int *run) {
    int nr = 0, i = lo;
    while (i < hi) {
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
    }
    return nr;
}

/* The runs above the diagonal of every column of the n x n column-major (re, im): an upper
 * factor's off-diagonal part. */
static void hoist_upper_runs(int n, const double *re, const double *im, hoist_pattern *p) {
    int j, nr = 0;
    for (j = 0; j < n; ++j) {
        p->ptr[j] = nr;
        nr += hoist_runs(re + j * n, im ? im + j * n : NULL, 0, j, p->run + 2 * nr);
    }
    p->ptr[n] = nr;
}

/* In-place LU with partial pivoting of the n x n column-major a; 1 if singular. The interchanges
 * are LINPACK's: rows are swapped in the columns not yet factorised only, so each column of
 * multipliers stays where it was computed and its runs (lo) are final when found; the solve
 * interleaves the interchanges with the columns (the same operations as swapping all first). */
static int hoist_lu_real(int n, double *a, int *piv, hoist_pattern *lo) {
    int i, j, k, r, nr, *run;
    lo->ptr[0] = 0;
    for (k = 0; k < n; ++k) {
        int p = k;
        double big = fabs(a[k + k * n]), inv, *ck = a + k * n;
        for (i = k + 1; i < n; ++i)
            if (fabs(ck[i]) > big) { big = fabs(ck[i]); p = i; }
        piv[k] = p;
        if (big == 0.0) return 1;
        if (p != k)
            for (j = k; j < n; ++j) { double t = a[k + j * n]; a[k + j * n] = a[p + j * n]; a[p + j * n] = t; }
        inv = 1.0 / ck[k];
        run = lo->run + 2 * lo->ptr[k];
        nr = hoist_runs(ck, NULL, k + 1, n, run);
        lo->ptr[k + 1] = lo->ptr[k] + nr;
        for (r = 0; r < nr; ++r)
            for (i = run[2 * r]; i < run[2 * r + 1]; ++i) ck[i] *= inv;
        for (j = k + 1; j < n; ++j) {
            double ukj = a[k + j * n], *cj = a + j * n;
            if (ukj != 0.0)
                for (r = 0; r < nr; ++r)
                    for (i = run[2 * r]; i < run[2 * r + 1]; ++i) cj[i] -= ck[i] * ukj;
        }
    }
    return 0;
}

/* Solve with the factors of hoist_lu_real (lo its runs, up: hoist_upper_runs(a)). */
static void hoist_lu_solve_real(int n, const double *a, const int *piv, const hoist_pattern *lo,
                                const hoist_pattern *up, double *b) {
    int i, k, r;
    for (k = 0; k < n; ++k) {
        const double *ck = a + k * n;
        double bk;
        if (piv[k] != k) { double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }
        bk = b[k];
        for (r = lo->ptr[k]; r < lo->ptr[k + 1]; ++r)
            for (i = lo->run[2 * r]; i < lo->run[2 * r + 1]; ++i) b[i] -= ck[i] * bk;
    }
    for (k = n - 1; k >= 0; --k) {
        const double *ck = a + k * n;
        double bk;
        b[k] /= ck[k];
        bk = b[k];
        for (r = up->ptr[k]; r < up->ptr[k + 1]; ++r)
            for (i = up->run[2 * r]; i < up->run[2 * r + 1]; ++i) b[i] -= ck[i] * bk;
    }
}

/* The same for the complex matrix ar + i ai (pivot on |a_ik|^2). */
static int hoist_lu_complex(int n, double *ar, double *ai, int *piv, hoist_pattern *lo) {
    int i, j, k, r, nr, *run;
    lo->ptr[0] = 0;
    for (k = 0; k < n; ++k) {
        int p = k;
        double *lr = ar + k * n, *li = ai + k * n;
        double big = lr[k] * lr[k] + li[k] * li[k], den, ir, ii;
        for (i = k + 1; i < n; ++i) {
            double m = lr[i] * lr[i] + li[i] * li[i];
            if (m > big) { big = m; p = i; }
        }
        piv[k] = p;
        if (big == 0.0) return 1;
        if (p != k)
            for (j = k; j < n; ++j) {
                double t = ar[k + j * n]; ar[k + j * n] = ar[p + j * n]; ar[p + j * n] = t;
                t = ai[k + j * n]; ai[k + j * n] = ai[p + j * n]; ai[p + j * n] = t;
            }
        den = big;
        ir = lr[k] / den;   /* 1 / a_kk = conj(a_kk) / |a_kk|^2 */
        ii = -li[k] / den;
        run = lo->run + 2 * lo->ptr[k];
        nr = hoist_runs(lr, li, k + 1, n, run);
        lo->ptr[k + 1] = lo->ptr[k] + nr;
        for (r = 0; r < nr; ++r)
            for (i = run[2 * r]; i < run[2 * r + 1]; ++i) {
                double xr = lr[i], xi_ = li[i];
                lr[i] = xr * ir - xi_ * ii;
                li[i] = xr * ii + xi_ * ir;
            }
        for (j = k + 1; j < n; ++j) {
            double ur = ar[k + j * n], ui = ai[k + j * n], *cr = ar + j * n, *ci = ai + j * n;
            if (ur != 0.0 || ui != 0.0)
                for (r = 0; r < nr; ++r)
                    for (i = run[2 * r]; i < run[2 * r + 1]; ++i) {
                        cr[i] -= lr[i] * ur - li[i] * ui;
                        ci[i] -= lr[i] * ui + li[i] * ur;
                    }
        }
    }
    return 0;
}

static void hoist_lu_solve_complex(int n, const double *ar, const double *ai, const int *piv,
                                   const hoist_pattern *lo, const hoist_pattern *up, double *br, double *bi) {
    int i, k, r;
    for (k = 0; k < n; ++k) {
        const double *lr = ar + k * n, *li = ai + k * n;
        double xr, xi_;
        if (piv[k] != k) {
            double t = br[k]; br[k] = br[piv[k]]; br[piv[k]] = t;
            t = bi[k]; bi[k] = bi[piv[k]]; bi[piv[k]] = t;
        }
        xr = br[k]; xi_ = bi[k];
        for (r = lo->ptr[k]; r < lo->ptr[k + 1]; ++r)
            for (i = lo->run[2 * r]; i < lo->run[2 * r + 1]; ++i) {
                br[i] -= lr[i] * xr - li[i] * xi_;
                bi[i] -= lr[i] * xi_ + li[i] * xr;
            }
    }
    for (k = n - 1; k >= 0; --k) {
        const double *ur = ar + k * n, *ui = ai + k * n;
        double dr = ur[k], di = ui[k], den = dr * dr + di * di;
        double xr = (br[k] * dr + bi[k] * di) / den, xi_ = (bi[k] * dr - br[k] * di) / den;
        br[k] = xr; bi[k] = xi_;
        for (r = up->ptr[k]; r < up->ptr[k + 1]; ++r)
            for (i = up->run[2 * r]; i < up->run[2 * r + 1]; ++i) {
                br[i] -= ur[i] * xr - ui[i] * xi_;
                bi[i] -= ur[i] * xi_ + ui[i] * xr;
            }
    }
}

size_t hoist_work_size(void) { return sizeof(hoist_work); }
size_t hoist_factor_size(void) { return sizeof(hoist_factor); }

int hoist_step_factor(const double *h, const double *drive, const double *phys, hoist_factor *factor,
                      hoist_work *work) {
    const int n = HOIST_N_I;
    double *ar = factor->ar, *cr = factor->cr, *ci = factor->ci, *d = factor->d;
    const double *mg = work->step_mg, *cg = factor->cg, *kg = factor->kg, hh = *h, h2 = hh * hh;
    /* A = MG + h lam CG + h^2 lam^2 KG for the real and the complex eigenvalue lam (stage_matrices) */
    const double r1 = hh * HOIST_LAM_R, r2 = h2 * HOIST_LAM_R2;
    const double c1 = hh * HOIST_LAM_C_RE, c2 = h2 * HOIST_LAM_C2_RE;
    const double i1 = hh * HOIST_LAM_C_IM, i2 = h2 * HOIST_LAM_C2_IM;
    int i, j, flag;
    factor->ready = 0;
    flag = hoist_step_matrices_eval(drive, phys, work->step_mg, factor->cg, factor->kg, work);
    if (flag) return flag;
    /* symmetric diagonal scaling: masses and stiffnesses span ~10 decades */
    for (i = 0; i < n; ++i) {
        const int ii = i + i * n;
        double a = fabs(mg[ii] + r1 * cg[ii] + r2 * kg[ii]);
        if (a == 0.0) return 1;
        d[i] = 1.0 / sqrt(a);
    }
    /* the stage systems, scaled and permuted to the elimination order, in one pass */
    for (j = 0; j < n; ++j) {
        const int oj = hoist_order[j];
        for (i = 0; i < n; ++i) {
            const int oi = hoist_order[i], k = oi + oj * n;
            const double s = d[oi] * d[oj], m = mg[k], c = cg[k], q = kg[k];
            ar[i + j * n] = (m + r1 * c + r2 * q) * s;
            cr[i + j * n] = (m + c1 * c + c2 * q) * s;
            ci[i + j * n] = (i1 * c + i2 * q) * s;
        }
    }
    if (hoist_lu_real(n, ar, factor->piv, &factor->lr)) return 1;
    if (hoist_lu_complex(n, cr, ci, factor->pivc, &factor->lc)) return 1;
    hoist_upper_runs(n, ar, NULL, &factor->ur);
    hoist_upper_runs(n, cr, ci, &factor->uc);
    factor->h = *h;
    factor->ready = 1;
    return 0;
}

/* y = a x over the runs (ptr, run) of a's columns, column by column (the order of the Python
 * twin's sums) */
static void hoist_matvec(int n, const double *a, const int *ptr, const int *run, const double *x, double *y) {
    int i, j, r;
    for (i = 0; i < n; ++i) y[i] = 0.0;
    for (j = 0; j < n; ++j) {
        const double xj = x[j], *aj = a + j * n;
        for (r = ptr[j]; r < ptr[j + 1]; ++r)
            for (i = run[2 * r]; i < run[2 * r + 1]; ++i) y[i] += aj[i] * xj;
    }
}

int hoist_step_apply(const hoist_factor *factor, const double *xi, const double *drive3, const double *phys,
                     double *xi_next, hoist_work *work) {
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
    for (i = 0; i < n; ++i) {
        double base = cp[i] + kq[i];
        r0[i] = r0[i] - HOIST_TS0 * base - hh * HOIST_TC0 * kp[i];
        r1r[i] = r1r[i] - HOIST_TS1_RE * base - hh * HOIST_TC1_RE * kp[i];
        r1i[i] = r1i[i] - HOIST_TS1_IM * base - hh * HOIST_TC1_IM * kp[i];
    }
    for (i = 0; i < n; ++i) {
        const int k = hoist_order[i];
        p0[i] = d[k] * r0[k]; p1r[i] = d[k] * r1r[k]; p1i[i] = d[k] * r1i[k];
    }
    hoist_lu_solve_real(n, factor->ar, factor->piv, &factor->lr, &factor->ur, p0);
    hoist_lu_solve_complex(n, factor->cr, factor->ci, factor->pivc, &factor->lc, &factor->uc, p1r, p1i);
    for (j = 0; j < n; ++j) {
        const int i = hoist_order[j];
        double w0 = d[i] * p0[j], wr = d[i] * p1r[j], wi = d[i] * p1i[j];
        /* Re(row[0] w0 + 2 row[1] w1) for the rows of a and a^2 at the last stage */
        double dp = HOIST_ROW_A_0 * w0 + 2 * (HOIST_ROW_A_1_RE * wr - HOIST_ROW_A_1_IM * wi);
        double dq = HOIST_ROW_A2_0 * w0 + 2 * (HOIST_ROW_A2_1_RE * wr - HOIST_ROW_A2_1_IM * wi);
        xi_next[i] = xi[i] + hh * xi[n + i] + hh * hh * dq;
        xi_next[n + i] = xi[n + i] + hh * dp;
    }
    return 0;
}

int hoist_step_eval(const double *xi, const double *h, const double *drive4, const double *phys,
                    double *xi_next, hoist_factor *factor, hoist_work *work) {
    int flag = hoist_step_factor(h, drive4, phys, factor, work);
    return flag ? flag : hoist_step_apply(factor, xi, drive4 + 5, phys, xi_next, work);
}
