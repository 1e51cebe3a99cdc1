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

from ..model.lagrange import index1_residual
from ..model.hoist import PHYSICAL_PARAMETERS, HoistModel, model_for, split_drive
from ..outputs import OutputError, check_directory, replace_directory_files
from ..params import HoistParams
from ..simulation.cstep import step_system_functions, work_sizes, work_struct, wrapper_source
from ..simulation.idas import BAUMGARTE_ALPHA
from ..simulation.radau import BLOCK_RATE_MARGIN, FREEZE_STEPS, RADAU_C

FUNCTIONS = ("hoist_dae_residual", "hoist_dae_jac", "hoist_ode", "hoist_ode_jac", "hoist_matrices",
             "hoist_step_matrices", "hoist_step_forces", "hoist_step", "hoist_outputs")


class ExportError(OutputError):
    """The C export's output directory cannot be used (see :func:`export_c`)."""


def dae_functions(model: HoistModel, alpha: float = BAUMGARTE_ALPHA):
    """The index-1 DAE residual and its Jacobians as CasADi Functions (SX)."""
    N = model.n_q
    x, xdot = ca.SX.sym("x", 2 * N), ca.SX.sym("xdot", 2 * N)
    z = ca.SX.sym("z", N + 4)
    drive, phys = ca.SX.sym("drive", 5), ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    q, qd, qdd, mu = x[:N], x[N:], z[:N], z[N:]
    M, f, G, gamma, g, gdot = model.kkt(*split_drive(drive), q, qd, phys)
    res = ca.vertcat(xdot[:N] - qd, xdot[N:] - qdd, *index1_residual(M, f, G, gamma, g, gdot, qdd, mu, alpha))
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
    MG, CG, KG = model.reduced(*split_drive(drive), phys)
    FG = model.forcing(*split_drive(drive), phys)
    qi, qid = xi[:Ni], xi[Ni:]
    qidd = ca.solve(MG, FG - ca.mtimes(CG, qid) - ca.mtimes(KG, qi), "qr")
    rhs = ca.vertcat(qid, qidd)
    names = ["xi", "drive", "phys"]
    ode = ca.Function("hoist_ode", [xi, drive, phys], [rhs], names, ["xi_dot"])
    jac = ca.Function("hoist_ode_jac", [xi, drive, phys], [ca.jacobian(rhs, xi)], names, ["jac_xi"])
    return ode, jac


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
    outs = model.matrices(*split_drive(drive), phys)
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
        sizes = work_sizes(functions)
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


def _dims(f, io, i):
    sp = f.sparsity_in(i) if io == "in" else f.sparsity_out(i)
    dense = "dense" if sp.is_dense() else f"sparse, {sp.nnz()} nonzeros (CasADi CCS: see hoist_model.h)"
    return f"{sp.size1()} x {sp.size2()} {dense}"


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
        *work_struct(sizes),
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


def _wrappers(functions, model):
    return "\n".join(["/* hoist.c - plain wrappers around the CasADi-generated functions, and the hand-written",
                      " * fixed-step integrator step hoist_step_eval (generated; do not edit). */",
                      '#include "hoist.h"', ""]) + "\n" + wrapper_source(functions, model)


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
