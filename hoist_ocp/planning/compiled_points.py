"""The collocation point's SX Functions compiled to C, cached on disk.

The planner's evaluations run the point residual (in every g) and its Jacobian and Hessian (at every
derivative point) once per collocation point, over a thousand points per call. In CasADi's virtual
machine the three SX Functions take most of that time; generated as C and compiled they run about
three times faster and give the same numbers (the generated code performs the same operations).
They take the spline's Taylor coefficients and the sheave's constants as inputs, so one compilation
serves every payload, sheave phase and trip of one internal-model structure; the shared objects are
cached by the SHA-256 of their source (:func:`hoist_ocp.simulation.compiled.compile_source`, the
simulator's cache directory).

The compiled Functions cannot be differentiated: they serve the condensed solve, which evaluates the
NLP's derivatives from the points' own (:mod:`.chain_rule`), never CasADi's AD of the NLP.
"""

from __future__ import annotations

import warnings

import casadi as ca

from ..simulation.compiled import CompileWarning, compile_source


def compiled_functions(functions: tuple) -> tuple:
    """``functions`` (SX Functions of distinct names) compiled to C in one shared object, as
    ``casadi.external`` Functions of the same names and signatures; ``functions`` themselves with a
    :class:`~hoist_ocp.simulation.compiled.CompileWarning` when no C compiler is found or it fails."""
    gen = ca.CodeGenerator("hoist_collocation_point.c", {"with_header": False})
    for fn in functions:
        gen.add(fn)
    try:
        path = compile_source("hoist_collocation_point", [(gen.dump(), True)])
    except RuntimeError as exc:
        warnings.warn(f"the collocation point's functions: {exc}; using CasADi's virtual machine", CompileWarning,
                      stacklevel=2)
        return tuple(functions)
    return tuple(ca.external(fn.name(), str(path)) for fn in functions)
