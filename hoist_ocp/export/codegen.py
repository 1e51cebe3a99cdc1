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

* ``hoist_dae_residual(x, xdot, z, drive, phys) -> res`` — the index-1 DAE of :mod:`hoist_ocp.simulation.idas`,
  x = (q, qd), z = (qdd, mu), with Baumgarte stabilisation; ``hoist_dae_jac`` its Jacobians
  d res / d(x, xdot, z);
* ``hoist_ode(xi, drive, phys) -> xi_dot`` — the null-space ODE (Eq. 19), xi = (q_i, qd_i);
  ``hoist_ode_jac`` its Jacobian;
* ``hoist_matrices(drive, phys) -> M, C, K, F, G`` — ``M qdd + C qd + K q = F + G^T mu``, ``G q = 0``;
* ``hoist_step(xi, h, drive4, phys) -> xi_next`` — one step of the fixed-step 3-stage Radau IIA of
  :mod:`hoist_ocp.simulation.radau` (MG, CG, KG frozen at drive4's first column, FG at the stage times); ``drive4`` is
  5 x 4 column-major: the drive where the matrices are frozen, then at the three stage times
  t + c_i h. Hand-written C (in ``hoist.c``) in two parts, as the fixed path runs it:
  ``hoist_step_factor`` forms and factorises the stage systems of a block of steps (from the
  generated ``hoist_step_matrices``: the null-space MG, CG, KG) once, into a ``hoist_factor``;
  ``hoist_step_apply`` advances one step of the block with it (generated ``hoist_step_forces``, hand-written products and two
  triangular solves); LU with partial pivoting (much faster than CasADi's generated QR);
  its numpy twin, equal to rounding, is a test helper (``tests/step_twin.py``);
* ``hoist_outputs(xi, drive, phys) -> u1, theta1, theta_end`` — bucket displacement (m),
  bucket rotation (rad), torsion of the cable at the bucket (rad);
* ``hoist_signals(xi, drive, phys) -> signals`` — the :data:`SIGNALS` (those three, the guide
  deflections at the sleeve, the four constraint forces, the rope force at the sheave and at the
  bucket with the static correction, the torque at the sheave): what the FMU
  (:mod:`hoist_ocp.export.fmu`) outputs.

Generation is deterministic: the same model and options give byte-identical files.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import casadi as ca
import numpy as np

from ..model.rope import axial_force, rope_torque
from ..model.hoist import MULTIPLIERS, PHYSICAL_PARAMETERS, HoistModel, model_for, split_drive
from ..outputs import OutputError, check_directory, staged_directory
from ..params import HoistParams, check_type
from ..simulation.cstep import (c_source, step_header_lines, step_system_functions, work_sizes, work_struct,
                               wrapper_source)
from ..simulation.idas import BAUMGARTE_ALPHA
from ..simulation.radau import BLOCK_RATE_MARGIN, FREEZE_STEPS
from ..simulation.results import SERIES
from ..simulation.tableau import RADAU_C

FUNCTIONS = ("hoist_dae_residual", "hoist_dae_jac", "hoist_ode", "hoist_ode_jac", "hoist_matrices",
             "hoist_step_matrices", "hoist_step_forces", "hoist_step", "hoist_outputs", "hoist_signals")

SERIES_BY_NAME = {s[0]: s for s in SERIES}
#: Points in xi at which ``hoist_signals`` takes the smallest rope force (those of :func:`hoist_ocp.analysis.rope_design`).
ROPE_POINTS = 41
#: The signals of ``hoist_signals``, in order: name (as :class:`~hoist_ocp.simulation.results.SimResult`
#: calls the series), unit, meaning.
SIGNALS = (
    *(SERIES_BY_NAME[name] for name in ("u1", "theta1", "theta_end")),
    ("y1_sleeve", "m", "deflection of guiding cable 1 at the sleeve, y1(l/L, t)"),
    ("y2_sleeve", "m", "deflection of guiding cable 2 at the sleeve, y2(l/L, t)"),
    *MULTIPLIERS,
    *(SERIES_BY_NAME[name] for name in ("sheave_force", "bucket_force", "sheave_torque")),
    ("min_rope_force", "N", f"the smallest axial force along the hoisting cable ({ROPE_POINTS} points in xi, with the "
                            "static correction); below zero the linear rope pushes: a real rope is slack there"),
)


class ExportError(OutputError):
    """The C export's output directory cannot be used (see :func:`export_c`)."""


def dae_functions(model: HoistModel, alpha: float = BAUMGARTE_ALPHA):
    """The index-1 DAE residual (:meth:`HoistModel.index1_dae`, as xdot - ode and alg) and its
    Jacobians as CasADi Functions (SX)."""
    N = model.n_q
    x, xdot = ca.SX.sym("x", 2 * N), ca.SX.sym("xdot", 2 * N)
    z = ca.SX.sym("z", N + 4)
    drive, phys = ca.SX.sym("drive", 5), ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    ode, alg = model.index1_dae(split_drive(drive), x, z, phys, alpha)
    res = ca.vertcat(xdot - ode, alg)
    names = ["x", "xdot", "z", "drive", "phys"]
    residual = ca.Function("hoist_dae_residual", [x, xdot, z, drive, phys], [res], names, ["res"])
    jac = ca.Function("hoist_dae_jac", [x, xdot, z, drive, phys],
                      [ca.jacobian(res, x), ca.jacobian(res, xdot), ca.jacobian(res, z)],
                      names, ["jac_x", "jac_xdot", "jac_z"])
    return residual, jac


def ode_functions(model: HoistModel):
    """The null-space ODE right-hand side (:meth:`HoistModel.reduced_ode`, QR) and its Jacobian (MX)."""
    xi = ca.MX.sym("xi", 2 * model.n_reduced)
    drive, phys = ca.MX.sym("drive", 5), ca.MX.sym("phys", len(PHYSICAL_PARAMETERS))
    rhs = model.reduced_ode(split_drive(drive), xi, phys, "qr")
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


def signals_function(model: HoistModel):
    """``hoist_signals(xi, drive, phys) -> signals``: the :data:`SIGNALS` of the independent state.

    q, qd from the model's ``lift``; the constraint forces from its ``multipliers`` (the saddle-point
    system at the state); the guide deflections at the sleeve, eta = l/L, including the tent (1 at
    its kink); the rope's axial force N = [m + rho1 l (1 - xi)] g + (Q1 u_xi + Q23 theta_xi) / l +
    (a + e'') c(xi, l) at xi = 0 and 1 and its minimum over :data:`ROPE_POINTS` points, and the torque
    M = (Q23 u_xi + Q4 theta_xi) / l at xi = 0
    (:mod:`hoist_ocp.model.forces`). The static correction c is computed, not tabulated:
    c = -[m + rho1 l (1 - xi)] - (Q1 u_xi + Q23 theta_xi) / l of the quasi-static state under a unit
    acceleration, KG q_i = FG at (l, 0, 1, 0, 0) (:func:`hoist_ocp.model.modal.quasi_static_state`),
    by a QR solve (MX)."""
    Ni, lay = model.n_reduced, model.layout
    xi, drive = ca.MX.sym("xi", 2 * Ni), ca.MX.sym("drive", 5)
    phys = ca.MX.sym("phys", len(PHYSICAL_PARAMETERS))
    P = {name: phys[i] for i, name in enumerate(PHYSICAL_PARAMETERS)}
    d = split_drive(drive)
    q, qd = model.lift(xi[:Ni], xi[Ni:], *d, phys)
    mu = model.multipliers(*d, q, qd, phys)
    theta_end = ca.mtimes(ca.DM(model.bucket_end_rows()[1]).T, xi)
    W = model.guide_basis.symbolic_values(d[0] / P["L"])
    sleeve = [ca.mtimes(W, q[lay.blocks[name]]) + (q[lay.blocks[s].start] if lay.n_static else 0)
              for name, s in (("y1", "s1"), ("y2", "s2"))]
    unit = [d[0], 0.0, 1.0, 0.0, 0.0, phys]
    qs = ca.solve(model.reduced(*unit)[2], model.forcing(*unit), "qr")
    rigid = d[2] + d[4]  # the rope's rigid acceleration a + e''

    def strains(x, state):  # (u_xi, theta_xi) at xi = x of a state (its coordinates first)
        rows = model.cable_slope_rows(x)[:, :state.numel()]
        return ca.mtimes(ca.DM(rows[0]).T, state), ca.mtimes(ca.DM(rows[1]).T, state)

    def axial(x):
        correction = -axial_force(P["m"], P["rho1"], 1.0, P["Q1"], P["Q23"], d[0], *strains(x, qs), x)
        return axial_force(P["m"], P["rho1"], P["g"], P["Q1"], P["Q23"], d[0], *strains(x, xi), x) + rigid * correction

    along = ca.mmin(ca.vertcat(*(axial(float(x)) for x in np.linspace(0.0, 1.0, ROPE_POINTS))))
    out = ca.vertcat(q[lay.index("u1")], q[lay.index("theta1")], theta_end, *sleeve, mu, axial(0.0), axial(1.0),
                     rope_torque(P["Q23"], P["Q4"], d[0], *strains(0.0, xi)), along)
    return ca.Function("hoist_signals", [xi, drive, phys], [out], ["xi", "drive", "phys"], ["signals"])


def matrices_function(model: HoistModel):
    """M, C, K, F, G with the drive as one vector."""
    drive, phys = ca.SX.sym("drive", 5), ca.SX.sym("phys", len(PHYSICAL_PARAMETERS))
    outs = model.matrices(*split_drive(drive), phys)
    return ca.Function("hoist_matrices", [drive, phys], list(outs), ["drive", "phys"], ["M", "C", "K", "F", "G"])


def check_linear_rope(p: HoistParams, what: str):
    """Refuse a tension-only rope: the exported dynamics are the linear model's."""
    if p.rope != "linear":
        raise ValueError(f"rope = {p.rope!r}: {what} carries the linear rope only (rope = 'linear'); the tension-only "
                         "rope is simulated by hoist_ocp.simulate (methods 'fixed' and 'idas')")


def export_functions(model: HoistModel) -> list:
    """The CasADi-generated Functions of the export (all of :data:`FUNCTIONS` but the hand-written
    ``hoist_step``)."""
    residual, dae_jac = dae_functions(model)
    ode, ode_jac = ode_functions(model)
    return [residual, dae_jac, ode, ode_jac, matrices_function(model), *step_system_functions(model),
            outputs_function(model), signals_function(model)]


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
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    check_linear_rope(p, "the C export")
    check_type(outdir, (str, os.PathLike), "outdir", "the path of the output directory")
    try:
        outdir = check_directory(outdir, EXPORT_FILES + BUILD_PRODUCTS, force=force)
    except OutputError as exc:
        raise ExportError(str(exc), exc.needs_force) from None
    model = model_for(p)
    functions = export_functions(model)
    with staged_directory(outdir, ".hoist-export-") as tmp:
        write_library(p, model, functions, tmp)
        (tmp / "example_main.c").write_text(_example(p, model))
        (tmp / "Makefile").write_text((C_DIR / "Makefile").read_text())
        files = sorted(x.name for x in tmp.iterdir())
    return files


#: The files :func:`write_library` writes.
LIBRARY_FILES = ("hoist.c", "hoist.h", "hoist_model.c", "hoist_model.h")


def write_library(p: HoistParams, model: HoistModel, functions, directory: Path):
    """Write the C library of ``functions`` (CasADi Functions of :func:`export_functions`, a subset
    or all) into ``directory``: :data:`LIBRARY_FILES` — the generated ``hoist_model.c`` / ``.h``, the
    wrappers, the hand-written step and excitation (``hoist.c``) and their header (``hoist.h``)."""
    cg = ca.CodeGenerator("hoist_model.c", {"with_header": True, "verbose": False})
    for f in functions:
        cg.add(f)
    cg.generate(str(directory) + "/")
    (directory / "hoist.h").write_text(_header(p, model, functions, work_sizes(functions)))
    (directory / "hoist.c").write_text(_wrappers(functions, model))


def _dims(f, io, i):
    sp = f.sparsity_in(i) if io == "in" else f.sparsity_out(i)
    dense = "dense" if sp.is_dense() else f"sparse, {sp.nnz()} nonzeros (CasADi CCS: see hoist_model.h)"
    return f"{sp.size1()} x {sp.size2()} {dense}"


#: hoist.h's declaration of the hand-written excitation (``export/c/hoist_excitation.c``).
EXCITATION_LINES = (
    "/* The head-sheave excitation (hoist_ocp.excitation), its parameters at run time: kind",
    " * HOIST_EXCITATION_FIXED, e = amp sin(omega t) (amp m, omega rad/s); HOIST_EXCITATION_SHEAVE, a turning",
    " * sheave of diameter D (m), e = amp sin(2 (l - l0) / D + phase) (phase rad, l0 m): frequency |v| / (pi D),",
    " * none at rest. hoist_excitation_eval sets drive[3], drive[4] (ed, edd) from t (s) and",
    " * drive[0..2] = (l, v, a); returns 0, or 1 (drive unchanged) for an unknown kind or D <= 0.",
    " * hoist_excitation_displacement is e itself (m) at t and drive[0] = l (0 for an unknown kind). */",
    "#define HOIST_EXCITATION_FIXED 0",
    "#define HOIST_EXCITATION_SHEAVE 1",
    "typedef struct { int kind; double amp, omega, diameter, phase, l0; } hoist_excitation;",
    "int hoist_excitation_eval(const hoist_excitation *exc, double t, double *drive);",
    "double hoist_excitation_displacement(const hoist_excitation *exc, double t, const double *drive);",
    "",
)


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
        *EXCITATION_LINES,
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
    lines += [*step_header_lines(model), "", *_defaults_lines(p), "#endif /* HOIST_H */", ""]
    return "\n".join(lines)


def _wrappers(functions, model):
    """``hoist.c``: the generated wrappers, then the hand-written step (``hoist_step.c``)."""
    return "\n".join(["/* hoist.c - plain wrappers around the CasADi-generated functions (generated), then the",
                      " * hand-written fixed-step integrator step (hoist_step.c) and excitation (hoist_excitation.c).",
                      " * Do not edit. */", '#include "hoist.h"', ""]) + "\n" + wrapper_source(functions) \
        + c_source("hoist_step.c") + (C_DIR / "hoist_excitation.c").read_text()


#: The hand-written C and the Makefile of the export (package data).
C_DIR = Path(__file__).resolve().parent / "c"


def _example(p, model):
    """``example_main.c``: the hand-written example program (package data); the model's values it
    runs with are the HOIST_DEFAULT_* of ``hoist.h`` (:func:`_defaults_lines`)."""
    return (C_DIR / "example_main.c").read_text()


def _defaults_lines(p) -> list:
    """The exported model's values, the example's defaults: the physical parameters, the trip, the
    excitation, the output step and time, and the fixed path's block rule."""
    index = {k: PHYSICAL_PARAMETERS.index(k) for k in ("m", "Q1", "rho1")}
    phys = ", ".join(f"{getattr(p, name)!r}" for name in PHYSICAL_PARAMETERS)
    values = {"HOIST_DEFAULT_L0": p.l0, "HOIST_DEFAULT_L_END": p.l_end, "HOIST_DEFAULT_V_MAX": p.v_max,
              "HOIST_DEFAULT_A_MAX": p.a_max, "HOIST_DEFAULT_E_AMP": p.e_amp, "HOIST_DEFAULT_E_OMEGA": p.e_omega,
              "HOIST_DEFAULT_SHEAVE_DIAMETER": p.sheave_diameter, "HOIST_DEFAULT_SHEAVE_PHASE": p.sheave_phase,
              "HOIST_DEFAULT_T_END": p.t_end, "HOIST_DEFAULT_DT": p.dt_out,
              "HOIST_BLOCK_RATE_MARGIN": BLOCK_RATE_MARGIN, "HOIST_TWO_PI": 2.0 * math.pi}
    return ["/* The exported model's values: the defaults of the example program (example_main.c). */",
            f"#define HOIST_DEFAULT_PHYS {{{phys}}}",
            *(f"#define {name} {value!r}" for name, value in values.items()),
            f"#define HOIST_FREEZE_STEPS {FREEZE_STEPS}",
            f"#define HOIST_DEFAULT_EXCITATION HOIST_EXCITATION_{p.excitation.upper()}",
            *(f"#define HOIST_PHYS_{name.upper()} {k}" for name, k in index.items()), ""]
