/* example_main.c - the paper case simulated in C: trapezoidal profile, head-sheave excitation,
 * fixed-step Radau IIA (hoist_step_factor / hoist_step_apply), from rest in static equilibrium.
 * Writes CSV to stdout: t (s), u1 (m), theta1 (rad), theta_end (rad).
 * Usage: ./example [t_end (s)] [dt (s)] [freeze (steps sharing one factorisation)] [threads]
 *                  [sheave_diameter (m): > 0 a turning head sheave of that diameter, 0 the fixed excitation]
 * Every argument is one whole number token (strtod / strtol), finite and in its range; anything
 * else, or more than five arguments, prints the usage line and exits with status 1 (nothing on stdout).
 * Built with -DHOIST_THREADS -pthread (the Makefile's default, THREADS=1), `threads` (default 2)
 * POSIX threads share the work: the others factorise the next blocks while the first steps the
 * state. Without HOIST_THREADS it is plain C99 and runs serially. The CSV is the same bit for bit
 * with any number of threads and in the serial build.   (generated)
 */
#ifdef HOIST_THREADS
#define _POSIX_C_SOURCE 200112L  /* before any header: pthreads under -std=c99 */
#endif
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hoist.h"
#ifdef HOIST_THREADS
#include <pthread.h>
#define HOIST_DEFAULT_THREADS 2
#else
#define HOIST_DEFAULT_THREADS 1
#endif

#define CHUNK 8  /* blocks per stage of the factorise-ahead pipeline */
#define MAX_THREADS 64
#define MAX_ROWS 1000000L   /* output rows, as hoist_ocp's output-sample limit */
#define MIN_DT 1e-6         /* s, the shortest output step (hoist_ocp.params.MIN_STEP) */
#define STEPS_PER_TURN 8.0  /* a turning sheave's period resolved by this many steps (the fixed path's rule) */

/* model values of the export (same order as HOIST_N_PHYS in hoist.h) */
static const double PHYS[HOIST_N_PHYS] = HOIST_DEFAULT_PHYS;
static const double L0 = HOIST_DEFAULT_L0, L_END = HOIST_DEFAULT_L_END, V_MAX = HOIST_DEFAULT_V_MAX, A_MAX = HOIST_DEFAULT_A_MAX;
/* the excitation (hoist_excitation_eval); the fifth argument may change it before any thread starts */
static hoist_excitation EXC = {HOIST_DEFAULT_EXCITATION, HOIST_DEFAULT_E_AMP, HOIST_DEFAULT_E_OMEGA,
                               HOIST_DEFAULT_SHEAVE_DIAMETER, HOIST_DEFAULT_SHEAVE_PHASE, HOIST_DEFAULT_L0};

/* trapezoid: accelerate at A_MAX, cruise at V_MAX, decelerate; a triangle when the trip is short */
static double T1, T2, T3, DIR;

static void trapezoid_setup(void) {
    double dist = fabs(L_END - L0), vpk = V_MAX;
    DIR = L_END >= L0 ? 1.0 : -1.0;
    if (vpk * vpk / A_MAX > dist) vpk = sqrt(dist * A_MAX);
    T1 = vpk / A_MAX;
    T2 = T1 + (dist - vpk * vpk / A_MAX) / vpk;
    T3 = T2 + T1;
}

static void profile(double t, int piece, double *drive) {
    /* piece: 0 accelerate, 1 cruise, 2 decelerate, 3 at rest (chosen by the caller per interval,
       so a step never evaluates the profile across a kink) */
    double l, v, a, vpk = A_MAX * T1, tau;
    if (piece == 0) { tau = t; a = A_MAX; v = A_MAX * tau; l = 0.5 * A_MAX * tau * tau; }
    else if (piece == 1) { tau = t - T1; a = 0.0; v = vpk; l = 0.5 * vpk * T1 + vpk * tau; }
    else if (piece == 2) { tau = t - T2; a = -A_MAX; v = vpk - A_MAX * tau;
                          l = 0.5 * vpk * T1 + vpk * (T2 - T1) + vpk * tau - 0.5 * A_MAX * tau * tau; }
    else { a = 0.0; v = 0.0; l = fabs(L_END - L0); }
    drive[0] = L0 + DIR * l;
    drive[1] = DIR * v;
    drive[2] = DIR * a;
    hoist_excitation_eval(&EXC, t, drive);  /* checked in main */
}

static int piece_of(double tmid) {
    return tmid < T1 ? 0 : tmid < T2 ? 1 : tmid < T3 ? 2 : 3;
}

/* The longest block (s) at cable length l: below half the period of the bucket's bounce,
   f_b = sqrt(Q1 / (l (m + rho1 l / 3))) / (2 pi), by the margin HOIST_BLOCK_RATE_MARGIN: block-rate jumps of the
   frozen matrices near 2 f_b excite the bounce parametrically (hoist_ocp.simulation.radau.max_block_duration) */
static double max_block_duration(double l) {
    double fb = sqrt(PHYS[HOIST_PHYS_Q1] / (l * (PHYS[HOIST_PHYS_M] + PHYS[HOIST_PHYS_RHO1] * l / 3.0))) / HOIST_TWO_PI;
    return 1.0 / (2.0 * HOIST_BLOCK_RATE_MARGIN * fb);
}

/* Blocks of at most `freeze` consecutive steps of one profile piece and one step length, and at
   most max_block_duration at the run's shortest length, share MG, CG, KG (frozen at the block's
   midpoint) and one factorisation: a run of such steps is cut into ceil(len / k) blocks of equal
   size, up to one step (as hoist_ocp's fixed path). */
static long next_block(const double *ts, const double *hs, const int *ps, long s, long nsteps, int freeze,
                       long *run_start, long *run_end, long *run_k) {
    long r0 = *run_start, r1 = *run_end, nb, i;
    if (s >= r1) {  /* a new run starts at s */
        double lmin = HUGE_VAL, drive[5], kmax;
        r0 = s;
        r1 = s + 1;
        while (r1 < nsteps && ps[r1] == ps[r0] && fabs(hs[r1] - hs[r1 - 1]) <= 1e-9 * hs[r1]) ++r1;
        for (i = r0; i < r1; ++i) {
            profile(ts[i], ps[i], drive);
            if (drive[0] < lmin) lmin = drive[0];
            profile(ts[i] + hs[i], ps[i], drive);
            if (drive[0] < lmin) lmin = drive[0];
        }
        kmax = floor(max_block_duration(lmin) / hs[r0] + 1e-9);
        *run_k = kmax < 1.0 ? 1 : kmax < freeze ? (long)kmax : freeze;
        *run_start = r0; *run_end = r1;
    }
    nb = (r1 - r0 + *run_k - 1) / *run_k;
    for (i = 0; i < nb; ++i)
        if (r0 + (i * (r1 - r0)) / nb == s) return r0 + ((i + 1) * (r1 - r0)) / nb;
    return s + 1;  /* not reached */
}

/* What the threads of the pipeline share: the plan (steps, blocks), the ring of 2 CHUNK
   factorisations (block b in slot b % (2 CHUNK)) and what one thread hands to another. */
typedef struct {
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
} pipeline;

/* The next block of chunk c that no thread has taken (or one past the chunk's end). */
static long take_block(pipeline *pl, long c) {
    long b;
#ifdef HOIST_THREADS
    pthread_mutex_lock(&pl->lock);
#endif
    b = c * CHUNK + pl->taken[c]++;
#ifdef HOIST_THREADS
    pthread_mutex_unlock(&pl->lock);
#endif
    return b;
}

/* Wait until every thread has arrived. Waiting sleeps on a condition variable rather than spins:
   spinning threads that Linux started on one processor would share it until its load balancer
   moves one. */
static void barrier(pipeline *pl) {
#ifdef HOIST_THREADS
    int generation;
    pthread_mutex_lock(&pl->lock);
    generation = pl->generation;
    if (++pl->arrived == pl->threads) {
        pl->arrived = 0;
        ++pl->generation;
        pthread_cond_broadcast(&pl->wake);
    } else
        while (generation == pl->generation) pthread_cond_wait(&pl->wake, &pl->lock);
    pthread_mutex_unlock(&pl->lock);
#else
    (void)pl;
#endif
}

/* Factorise the blocks of chunk c that no other thread has taken, each into its slot. */
static void factor_chunk(pipeline *pl, long c, hoist_work *work) {
    for (;;) {
        long b = take_block(pl, c), s, s1;
        double drive[5];
        if (b >= pl->nb || b >= (c + 1) * CHUNK) return;
        s = pl->first[b];
        s1 = pl->first[b + 1];
        profile(0.5 * (pl->ts[s] + pl->ts[s1 - 1] + pl->hs[s1 - 1]), pl->ps[s], drive);  /* the block's midpoint */
        pl->fstatus[b] = hoist_step_factor(&pl->hs[s], drive, PHYS, &pl->slots[b % (2 * CHUNK)], work);
    }
}

/* Step the state through the blocks of chunk c (factorised), writing the output rows; *row: the
   last one written. Returns 0, or hoist_step_factor's / hoist_step_apply's failure. */
static int step_chunk(pipeline *pl, long c, long *row, hoist_work *work) {
    double next[HOIST_N_XI], drive3[5 * 3], drive[5], *xi = pl->xi;
    long b, k;
    int i, status;
    for (b = c * CHUNK; b < pl->nb && b < (c + 1) * CHUNK; ++b) {
        if (pl->fstatus[b]) return pl->fstatus[b];
        for (k = pl->first[b]; k < pl->first[b + 1]; ++k) {
            for (i = 0; i < 3; ++i) profile(pl->ts[k] + HOIST_RADAU_C[i] * pl->hs[k], pl->ps[k], drive3 + 5 * i);
            status = hoist_step_apply(&pl->slots[b % (2 * CHUNK)], xi, drive3, PHYS, next, work);
            if (status) return status;
            for (i = 0; i < HOIST_N_XI; ++i) xi[i] = next[i];
            if (pl->out_of[k] >= 0) {
                long o = pl->out_of[k];
                double tb = (o == pl->n_out) ? pl->t_end : o * pl->dt, *r = pl->rows + 4 * o;
                profile(tb, piece_of(tb - 1e-12), drive);
                r[0] = tb;
                hoist_outputs_eval(xi, drive, PHYS, r + 1, r + 2, r + 3, work);
                *row = o;
            }
        }
    }
    return 0;
}

/* Print the output rows after pl->printed up to last (CSV, round-trip precision). */
static void print_rows(pipeline *pl, long last) {
    for (; pl->printed < last; ++pl->printed) {
        const double *r = pl->rows + 4 * (pl->printed + 1);
        printf("%.17g,%.17g,%.17g,%.17g\n", r[0], r[1], r[2], r[3]);
    }
}

/* One thread of the pipeline. Per chunk c: thread 0 steps through chunk c, the last thread prints
   chunk c - 1's rows, then every thread takes blocks of chunk c + 1 to factorise until none is
   left; a barrier ends the phase. What a phase reads (the factorisations, fstatus, cstatus,
   chunk_row of the chunk before) was written before a barrier every thread has passed, and the
   slots it overwrites were last read before one. Every thread reads the same cstatus after the
   barrier, so all stop at the same chunk. */
typedef struct { pipeline *pl; int me; } worker_arg;

static void *worker(void *arg) {
    pipeline *pl = ((worker_arg *)arg)->pl;
    const int me = ((worker_arg *)arg)->me;
    hoist_work *work = pl->works + me;
    long ch, row = 0;
    factor_chunk(pl, 0, work);
    barrier(pl);
    for (ch = 0; ch < pl->nchunks && (ch == 0 || !pl->cstatus[ch - 1]); ++ch) {
        if (me == 0) {
            pl->cstatus[ch] = step_chunk(pl, ch, &row, work);
            pl->chunk_row[ch] = row;
        }
        if (me == pl->threads - 1 && ch > 0) print_rows(pl, pl->chunk_row[ch - 1]);
        if (ch + 1 < pl->nchunks) factor_chunk(pl, ch + 1, work);
        barrier(pl);
    }
    if (me == 0) print_rows(pl, pl->chunk_row[ch - 1]);
    return NULL;
}

/* Run the pipeline on pl->threads threads (this one and pl->threads - 1 started here; fewer if
   the system refuses to start them). Returns 0, or the first failure. */
static int run_pipeline(pipeline *pl) {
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
    for (t = 1; t < pl->threads; ++t) {
        args[t].pl = pl;
        args[t].me = t;
        if (pthread_create(&ids[t], NULL, worker, &args[t])) break;
    }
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
}

/* a whole token as a finite double / an int in [lo, hi]: 1 on success, 0 otherwise */
static int plain_number(const char *text) {  /* decimal notation only: no blanks, no hexadecimal */
    return text[0] != '\0' && !isspace((unsigned char)text[0]) && !strpbrk(text, "xXpP");
}

static int parse_double(const char *text, double *out) {
    char *end;
    double v;
    if (!plain_number(text)) return 0;
    errno = 0;
    v = strtod(text, &end);
    if (end == text || *end != '\0' || errno == ERANGE || !isfinite(v)) return 0;
    *out = v;
    return 1;
}

static int parse_int(const char *text, long lo, long hi, int *out) {
    char *end;
    long v;
    if (!plain_number(text)) return 0;
    errno = 0;
    v = strtol(text, &end, 10);
    if (end == text || *end != '\0' || errno == ERANGE || v < lo || v > hi) return 0;
    *out = (int)v;
    return 1;
}

static int usage(const char *program, const char *why) {
    fprintf(stderr, "%s: %s; usage: %s [t_end >= dt (s), at most %ld rows of dt] [dt >= %g (s)] [freeze >= 1] "
            "[threads >= 1] [sheave_diameter >= 0 (m), 0: the fixed excitation]\n", program, why, program, MAX_ROWS,
            MIN_DT);
    return 1;
}

/* the arguments into *t_end, *dt, *freeze, *threads, *diameter (defaults where not given); 0 when
   every one is a whole number in its range, else the usage line on stderr and 1 */
static int parse_arguments(int argc, char **argv, double *t_end, double *dt, int *freeze, int *threads,
                           double *diameter) {
    double rows, f_sheave;
    if (argc > 6) return usage(argv[0], "at most five arguments");
    if (argc > 1 && !parse_double(argv[1], t_end)) return usage(argv[0], "t_end is not a finite number");
    if (argc > 2 && !parse_double(argv[2], dt)) return usage(argv[0], "dt is not a finite number");
    if (argc > 3 && !parse_int(argv[3], 1, 1000000L, freeze)) return usage(argv[0], "freeze is not an integer >= 1");
    if (argc > 4 && !parse_int(argv[4], 1, 1000000L, threads)) return usage(argv[0], "threads is not an integer >= 1");
    if (argc > 5 && !parse_double(argv[5], diameter)) return usage(argv[0], "sheave_diameter is not a finite number");
    if (!(*dt >= MIN_DT)) return usage(argv[0], "dt is below its minimum");
    if (!(*t_end >= *dt)) return usage(argv[0], "t_end is below dt");
    rows = floor(*t_end / *dt + 0.5);
    if (rows > (double)MAX_ROWS) return usage(argv[0], "t_end / dt is more output rows than allowed");
    if (!(*diameter >= 0.0)) return usage(argv[0], "sheave_diameter is negative");
    f_sheave = *diameter > 0.0 ? V_MAX / (0.5 * HOIST_TWO_PI * *diameter) : 0.0;  /* |v|/(pi D) at v_max */
    if (f_sheave * *dt > 1.0 / STEPS_PER_TURN) {
        fprintf(stderr, "%s: sheave_diameter = %g m turns at up to %g Hz at v_max = %g m/s: dt = %g s does not "
                "resolve it (at most 1/(%g f) = %g s); give a larger diameter or a shorter dt\n", argv[0], *diameter,
                f_sheave, V_MAX, *dt, STEPS_PER_TURN, 1.0 / (STEPS_PER_TURN * f_sheave));
        return 1;
    }
    return 0;
}

int main(int argc, char **argv) {
    double t_end = HOIST_DEFAULT_T_END, dt = HOIST_DEFAULT_DT;
    int freeze = HOIST_FREEZE_STEPS, threads = HOIST_DEFAULT_THREADS;
    double diameter = EXC.kind == HOIST_EXCITATION_SHEAVE ? EXC.diameter : 0.0;
    double xi[HOIST_N_XI] = {0}, drive[5], cuts[3], *ts, *hs;
    long k, n_out, nsteps = 0, s, nb, run_start = 0, run_end = 0, run_k = 1, *out_of, *first;
    int j, c, *ps, status;
    pipeline pl;
    if (parse_arguments(argc, argv, &t_end, &dt, &freeze, &threads, &diameter)) return 1;
    EXC.kind = diameter > 0.0 ? HOIST_EXCITATION_SHEAVE : HOIST_EXCITATION_FIXED;
    EXC.diameter = diameter;
    trapezoid_setup();
    cuts[0] = T1; cuts[1] = T2; cuts[2] = T3;
    n_out = (long)floor(t_end / dt + 0.5);
    /* the steps: each output interval [ta, tb], split at the profile's kinks (never step across one) */
    ts = malloc(sizeof(double) * 4 * (n_out + 1));
    hs = malloc(sizeof(double) * 4 * (n_out + 1));
    ps = malloc(sizeof(int) * 4 * (n_out + 1));
    out_of = malloc(sizeof(long) * 4 * (n_out + 1));  /* output index a step ends on, or -1 */
    first = malloc(sizeof(long) * (4 * (n_out + 1) + 1));  /* the first step of each block */
    if (!ts || !hs || !ps || !out_of || !first) {
        fprintf(stderr, "%s: out of memory for %ld output rows\n", argv[0], n_out);
        return 1;
    }
    for (k = 0; k < n_out; ++k) {
        double ta = k * dt, tb = (k + 1 == n_out) ? t_end : (k + 1) * dt, pts[5];
        int npts = 0;
        pts[npts++] = ta;
        for (c = 0; c < 3; ++c)
            if (cuts[c] > ta + 1e-9 && cuts[c] < tb - 1e-9) pts[npts++] = cuts[c];
        pts[npts++] = tb;
        for (j = 0; j + 1 < npts; ++j) {
            ts[nsteps] = pts[j];
            hs[nsteps] = pts[j + 1] - pts[j];
            ps[nsteps] = piece_of(pts[j] + 0.5 * hs[nsteps]);
            out_of[nsteps] = j + 2 == npts ? k + 1 : -1;
            ++nsteps;
        }
    }
    for (nb = 0, s = 0; s < nsteps; ++nb) {
        first[nb] = s;
        s = next_block(ts, hs, ps, s, nsteps, freeze, &run_start, &run_end, &run_k);
    }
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
    if (!pl.slots || !pl.fstatus || !pl.cstatus || !pl.taken || !pl.chunk_row || !pl.rows || !pl.works) {
        fprintf(stderr, "%s: out of memory for %ld output rows\n", argv[0], n_out);
        return 1;
    }
    printf("t,u1,theta1,theta_end\n");
    profile(0.0, 0, drive);
    pl.rows[0] = 0.0;
    hoist_outputs_eval(xi, drive, PHYS, pl.rows + 1, pl.rows + 2, pl.rows + 3, pl.works);
    printf("%.17g,%.17g,%.17g,%.17g\n", pl.rows[0], pl.rows[1], pl.rows[2], pl.rows[3]);
    status = run_pipeline(&pl);
    if (status)
        fprintf(stderr, "%s: a step failed after t = %g s (status %d: 1 a singular stage matrix)\n", argv[0],
                pl.rows[4 * pl.printed], status);
    free(pl.works); free(pl.slots); free(pl.fstatus); free(pl.cstatus); free(pl.taken); free(pl.chunk_row);
    free(pl.rows); free(ts); free(hs); free(ps); free(out_of); free(first);
    return status;
}
