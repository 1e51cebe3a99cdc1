/* hoist_fixed_run.c - the fixed path's whole step loop (hoist_fixed_run), called by
 * hoist_ocp.simulation.compiled once per chunk of steps: one hoist_step_factor per block of steps,
 * one hoist_step_apply per step, the states written to the output rows. Compiles against a
 * generated hoist.h (see hoist_step.c). */
#include "hoist.h"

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
