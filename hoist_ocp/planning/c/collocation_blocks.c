/* The condensed planner's block kernels: LU factorisations and solves of a stack of square
   blocks C_k (the collocation blocks, hoist_ocp.planning.blocks), gathered from the full
   Jacobian's nonzeros. LAPACK's getrf / getrs come as function pointers (SciPy's LAPACK), so this
   file links against nothing. Each call works on the blocks [first, last): the caller splits the
   stack between threads. The factors are stored column-major, as LAPACK's (the same factorisations
   as SciPy's getrf of each block). */

typedef void (*getrf_fn)(int *m, int *n, double *a, int *lda, int *ipiv, int *info);
typedef void (*getrs_fn)(char *trans, int *n, int *nrhs, double *a, int *lda, int *ipiv, double *b, int *ldb,
                         int *info);

/* dst (rows x cols, column-major) = scale * values[index[i][j]] (index row-major; 0 where negative). */
static void gather(double *dst, const long *index, const double *values, int rows, int cols, double scale) {
    for (int i = 0; i < rows; ++i)
        for (int j = 0; j < cols; ++j) {
            long e = index[(long)i * cols + j];
            dst[i + (long)j * rows] = e >= 0 ? scale * values[e] : 0.0;
        }
}

/* lu_k = C_k with C_k[i][j] = values[index_k[i][j]] (index row-major; 0 where it is negative),
   factorised; 0, or 1 + the index of the first singular block. */
int hoist_blocks_factor(getrf_fn getrf, long first, long last, int n, const double *values, const long *index,
                        double *lu, int *piv) {
    long size = (long)n * n;
    for (long k = first; k < last; ++k) {
        double *a = lu + k * size;
        int info = 0;
        gather(a, index + k * size, values, n, n, 1.0);
        getrf(&n, &n, a, &n, piv + k * n, &info);
        if (info != 0) return (int)(k + 1);
    }
    return 0;
}

/* b_k <- C_k^{-1} b_k (transposed: C_k^{-T} b_k) in place, b row-major (blocks, n, m); work: n * m
   doubles of the caller's thread. 0, or 1 + the index of the block LAPACK refused. */
int hoist_blocks_solve(getrs_fn getrs, long first, long last, int n, int m, const double *lu, const int *piv,
                       double *b, int transposed, double *work) {
    char trans = transposed ? 'T' : 'N';
    long size = (long)n * n, rhs = (long)n * m;
    for (long k = first; k < last; ++k) {
        double *bk = b + k * rhs, *x = m == 1 ? bk : work;
        int info = 0;
        if (m > 1)
            for (int i = 0; i < n; ++i)
                for (int j = 0; j < m; ++j) work[i + (long)j * n] = bk[(long)i * m + j];
        getrs(&trans, &n, &m, (double *)lu + k * size, &n, (int *)piv + k * n, x, &n, &info);
        if (info != 0) return (int)(k + 1);
        if (m > 1)
            for (int i = 0; i < n; ++i)
                for (int j = 0; j < m; ++j) bk[(long)i * m + j] = work[i + (long)j * n];
    }
    return 0;
}

/* out_k = scale C_k^{-1} R_k with R_k[i][j] = values[index_k[i][j]] (index and out row-major
   (blocks, n, m); 0 where the index is negative): Y_w = -C^{-1} dc/dw gathered from the Jacobian's
   nonzeros in one pass; work: n * m doubles of the caller's thread. */
int hoist_blocks_solve_gathered(getrs_fn getrs, long first, long last, int n, int m, const double *lu,
                                const int *piv, const double *values, const long *index, double scale, double *out,
                                double *work) {
    char trans = 'N';
    long size = (long)n * n, rhs = (long)n * m;
    for (long k = first; k < last; ++k) {
        double *ok = out + k * rhs;
        int info = 0;
        gather(work, index + k * rhs, values, n, m, scale);
        getrs(&trans, &n, &m, (double *)lu + k * size, &n, (int *)piv + k * n, work, &n, &info);
        if (info != 0) return (int)(k + 1);
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < m; ++j) ok[(long)i * m + j] = work[i + (long)j * n];
    }
    return 0;
}
