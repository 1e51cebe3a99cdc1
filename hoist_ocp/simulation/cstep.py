"""The C step of the ``fixed`` path: one source for the exported ``hoist_step_factor`` /
``hoist_step_apply`` (:mod:`hoist_ocp.export.codegen`) and the compiled step loop of
``simulate(..., compiled=True)`` (:mod:`hoist_ocp.simulation.compiled`).

The stage systems of the 3-stage Radau IIA step of :mod:`hoist_ocp.simulation.radau`, decoupled
through the eigenvectors of the Radau matrix into one real and one complex system, are formed from
the generated ``hoist_step_matrices`` (the null-space MG, CG, KG, frozen per block) and solved by
LU with partial pivoting in a fill-reducing order; its numpy twin, operation for operation, is a
test helper (``tests/step_twin.py``).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from ..model.hoist import DRIVE, PHYSICAL_PARAMETERS, HoistModel, split_drive
from .tableau import RADAU_LAM_C, RADAU_LAM_R, RADAU_ROW_A, RADAU_ROW_A2, RADAU_TC, RADAU_TINV, RADAU_TS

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


def step_system_functions(model: HoistModel):
    """Symbolic pieces of one Radau IIA step of :func:`hoist_ocp.simulation.radau.integrate_radau`.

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


# the scalars of the right-hand sides, as hoist.c spells them
RADAU_TS0R, RADAU_TC0R = float(RADAU_TS[0].real), float(RADAU_TC[0].real)
RADAU_TS1R, RADAU_TC1R, RADAU_TS1I, RADAU_TC1I = float(RADAU_TS[1].real), float(RADAU_TC[1].real), float(RADAU_TS[1].imag), float(RADAU_TC[1].imag)


def step_function(model: HoistModel):
    """One Radau IIA step of :func:`hoist_ocp.simulation.radau.integrate_radau` as a CasADi Function.

    ``hoist_step(xi, h, drive4, phys)``, drive4 the drive at the point where MG, CG, KG are
    frozen (column 0) and at the three stage times: the Function a Python user calls, with
    CasADi's QR solves (the C ``hoist_step_eval`` solves the same two systems by LU; its
    operation-for-operation numpy twin is in ``tests/step_twin.py``). The complex system is solved in
    real form, ``[[Ar, -Ai], [Ai, Ar]] [wr; wi] = [rr; ri]``.
    """
    matrices, forces = step_system_functions(model)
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


#: The hand-written C of the step and of the fixed path's loop (package data).
C_DIR = Path(__file__).resolve().parent / "c"


def c_source(name: str) -> str:
    """The text of a hand-written C file of :data:`C_DIR` (``hoist_step.c``, ``hoist_fixed_run.c``)."""
    return (C_DIR / name).read_text()


def step_header_lines(model: HoistModel) -> list:
    """What ``hoist_step.c`` needs of its generated header beyond the sizes and structs: the
    elimination order (:func:`elimination_order`), the structural nonzero runs of CG and KG
    (:func:`damping_runs`), HOIST_RUN_GAP (:data:`RUN_GAP`), and the Radau IIA constants of the
    decoupled stage systems (:data:`STAGE_LAM`; the stage forces' and the state update's
    coefficients), written as the shortest decimals that round-trip."""
    def lit(x):
        return repr(float(x))

    order = ", ".join(str(int(i)) for i in elimination_order(model))
    (cg_ptr, cg_run), (kg_ptr, kg_run) = ([", ".join(str(int(i)) for i in x) for x in pair]
                                          for pair in damping_runs(model))
    a0, a1 = RADAU_ROW_A[0], RADAU_ROW_A[1]
    b0, b1 = RADAU_ROW_A2[0], RADAU_ROW_A2[1]
    constants = {"HOIST_LAM_R": STAGE_LAM[0], "HOIST_LAM_R2": STAGE_LAM[1], "HOIST_LAM_C_RE": STAGE_LAM[2],
                 "HOIST_LAM_C2_RE": STAGE_LAM[3], "HOIST_LAM_C_IM": STAGE_LAM[4], "HOIST_LAM_C2_IM": STAGE_LAM[5],
                 "HOIST_TS0": RADAU_TS0R, "HOIST_TC0": RADAU_TC0R, "HOIST_TS1_RE": RADAU_TS1R, "HOIST_TC1_RE": RADAU_TC1R,
                 "HOIST_TS1_IM": RADAU_TS1I, "HOIST_TC1_IM": RADAU_TC1I, "HOIST_ROW_A_0": a0.real,
                 "HOIST_ROW_A_1_RE": a1.real, "HOIST_ROW_A_1_IM": a1.imag, "HOIST_ROW_A2_0": b0.real,
                 "HOIST_ROW_A2_1_RE": b1.real, "HOIST_ROW_A2_1_IM": b1.imag}
    return [
        "/* the order in which the stage systems eliminate the coordinates (fill-reducing; see",
        " * hoist_ocp.simulation.cstep.elimination_order): row and column i of the factors is coordinate hoist_order[i] */",
        f"static const int hoist_order[HOIST_N_I] = {{{order}}};",
        "",
        "/* the nonzero runs (as hoist_pattern) of the columns of CG and KG, from their structure */",
        f"static const int hoist_cg_ptr[HOIST_N_I + 1] = {{{cg_ptr}}}, hoist_cg_run[] = {{{cg_run}}};",
        f"static const int hoist_kg_ptr[HOIST_N_I + 1] = {{{kg_ptr}}}, hoist_kg_run[] = {{{kg_run}}};",
        "",
        "/* zeros inside a run of nonzero rows that do not end it */",
        f"#define HOIST_RUN_GAP {RUN_GAP}",
        "",
        "/* Radau IIA: the stage systems' coefficients h lam, h^2 lam^2 (real and complex eigenvalue of the",
        " * Radau matrix), the stage forces' T^-1 1 and T^-1 c, the last row of a T and of a^2 T */",
        *(f"#define {name} {lit(value)}" for name, value in constants.items()),
    ]


def wrapper_prototypes(functions) -> list:
    """Declarations of the ``<name>_eval`` wrappers of :func:`wrapper_source`."""
    out = []
    for f in functions:
        ins = ", ".join(f"const double *{f.name_in(i)}" for i in range(f.n_in()))
        outs = ", ".join(f"double *{f.name_out(i)}" for i in range(f.n_out()))
        out.append(f"int {f.name()}_eval({ins}, {outs}, hoist_work *work);")
    return out


def wrapper_source(functions):
    """C of the ``<name>_eval`` wrappers of ``functions``: each fills ``hoist_work``'s argument and
    result pointers and calls the generated function (needs the declarations of ``hoist.h``)."""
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
    return "\n".join(lines)


def fixed_run_sources(model: HoistModel) -> tuple:
    """C sources of a library running the ``fixed`` path's whole step loop (``hoist_fixed_run``):
    ``(generated, hand_written, headers)``.

    Two translation units: the generated ``hoist_step_matrices`` / ``hoist_step_forces`` of the
    export, and the hand-written part — the wrappers, ``hoist_step.c`` (as in the export's
    ``hoist.c``) and ``hoist_fixed_run.c`` — so that each can be compiled at its own optimisation
    level; ``headers`` holds the generated ``hoist.h`` they include. The Python side only tabulates
    the drive. :mod:`hoist_ocp.simulation.compiled` compiles and caches it for
    ``simulate(..., compiled=True)``.
    """
    functions = list(step_system_functions(model))
    gen = ca.CodeGenerator("hoist_fixed_run.c", {"with_header": False, "verbose": False})
    for f in functions:
        gen.add(f)
    header = ["#ifndef HOIST_H", "#define HOIST_H", "#include <stddef.h>", "#include <stdint.h>", "#include <string.h>",
              "#define casadi_real double", "#define casadi_int long long int"]
    header += [f"int {f.name()}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, "
               "int mem);" for f in functions]
    header += ["", f"#define HOIST_N_I {model.n_reduced}", f"#define HOIST_N_XI {2 * model.n_reduced}",
               *work_struct(work_sizes(functions)), "", *wrapper_prototypes(functions), "",
               *step_header_lines(model), "", "#endif", ""]
    hand = ['#include "hoist.h"', "", wrapper_source(functions), c_source("hoist_step.c"), c_source("hoist_fixed_run.c")]
    return gen.dump(), "\n".join(hand), {"hoist.h": "\n".join(header)}



