"""The hoist dynamics as an FMI 2.0 Co-Simulation FMU (:func:`export_fmu`).

The FMU wraps the C export (:mod:`.codegen`): the fixed-step Radau IIA step of the ``fixed``
simulation path and ``hoist_signals``, driven by the hand-written ``fmi2Functions.c`` (package
data). The discretisation (n, basis, guide modes) is fixed at export; every physical parameter,
the excitation and the start length are FMU parameters. The archive holds

* ``modelDescription.xml`` — the variables (:func:`fmu_variables`) with units and ranges;
* ``sources/`` — every C file needed to rebuild it (the FMI 2.0 headers included), listed in the
  XML's ``SourceFiles``;
* ``binaries/<platform>/hoist.so`` — built with the system C compiler when one is found;
* ``documentation/index.html`` — the variables table and the validity limits.

Input ``a`` (m/s^2) is held over each communication step; l and v integrate exactly from l0 at
rest. A communication step must be a whole multiple of the parameter ``step``; each internal step
freezes MG, CG, KG at its own midpoint (``simulate(method="fixed", freeze_steps=1, dt=step)``).
"""

from __future__ import annotations

import hashlib
import html
import os
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..model.hoist import PHYSICAL_PARAMETERS, model_for
from ..outputs import OutputError, atomic_write, check_file
from ..params import FIELDS, MAX_STATIC_STRAIN, MIN_STEP, HoistParams, check_type
from ..simulation.compiled import compile_source, compiler_found
from ..simulation.radau import STEPS_PER_PERIOD, default_step
from ..simulation.cstep import step_system_functions
from .codegen import C_DIR, SIGNALS, ExportError, check_linear_rope, outputs_function, signals_function, write_library

#: The identifier of the FMU's binary and functions.
MODEL_IDENTIFIER = "hoist"
#: FMU names of the physical parameters whose field name would collide with a signal (the input ``a``).
RENAMED = {"a": "a_guide", "b": "b_guide"}
#: The start length, the excitation and the internal step follow the physical parameters.
EXTRA_PARAMETERS = ("e_amp", "e_omega", "sheave_diameter", "sheave_phase", "l0")
#: The most internal steps of one communication step (a step that long is refused).
MAX_SUBSTEPS = 1_000_000
#: The FMI 2.0 headers (2-clause BSD, Modelica Association), shipped in ``sources/``.
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: FMI unit names of the project's units and their SI base-unit exponents (kg, m, s, rad).
UNITS = {"m": "m", "s": "s", "m/s": "m/s", "m/s^2": "m/s2", "N": "N", "N*m": "N.m", "N*m^2": "N.m2", "kg": "kg",
         "kg/m": "kg/m", "kg*m": "kg.m", "kg*m^2": "kg.m2", "1/s": "1/s", "rad": "rad", "rad/s": "rad/s"}
BASE_UNITS = {"m": {"m": 1}, "s": {"s": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
              "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2}, "N.m2": {"kg": 1, "m": 3, "s": -2},
              "kg": {"kg": 1}, "kg/m": {"kg": 1, "m": -1}, "kg.m": {"kg": 1, "m": 1}, "kg.m2": {"kg": 1, "m": 2},
              "1/s": {"s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}}


class FmuError(ExportError):
    """The FMU's output file cannot be written (see :func:`export_fmu`)."""


@dataclass(frozen=True)
class FmuVariable:
    """One variable of the FMU: ``kind`` "Real" or "Integer"; ``minimum`` inclusive unless
    ``strict``; None where there is no bound."""

    name: str
    value_reference: int
    kind: str
    causality: str
    unit: str
    description: str
    start: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    strict: bool = False


@dataclass(frozen=True)
class FmuExport:
    """What :func:`export_fmu` wrote: the file, the binary's path inside it (None: sources only,
    ``note`` says why), the variables."""

    path: Path
    binary: str | None
    note: str
    variables: tuple


def _parameter(name, fmu_name, vr, value):
    meta = FIELDS[name].metadata
    check, upper = meta["check"], meta.get("upper")
    minimum = {"positive": 0.0, "nonnegative": 0.0, "unit": 0.0}.get(check)
    maximum = 1.0 if check == "unit" else (upper[0] if upper else None)
    return FmuVariable(fmu_name, vr, "Real", "parameter", UNITS.get(meta["unit"], ""), meta["meaning"], float(value),
                       minimum, maximum, check == "positive")


def fmu_variables(p: HoistParams) -> tuple:
    """The FMU's variables for ``p`` (its values the start values): the Real parameters (the
    physical ones in the order of :data:`PHYSICAL_PARAMETERS`, ``a`` and ``b`` renamed by
    :data:`RENAMED`; then :data:`EXTRA_PARAMETERS` and ``step``), the input ``a``, the outputs
    ``l``, ``v``, ``e`` and the :data:`.codegen.SIGNALS`; then the Integer parameter ``excitation``."""
    out = [_parameter(name, RENAMED.get(name, name), vr, getattr(p, name))
           for vr, name in enumerate(PHYSICAL_PARAMETERS + EXTRA_PARAMETERS)]
    step = default_step(p, min(p.l0, p.l_end), p.dt_out)
    out.append(FmuVariable("step", len(out), "Real", "parameter", "s",
                           f"internal fixed step of the Radau IIA integration (at least {MIN_STEP:g} s); every "
                           "communication step must be a whole multiple of it", step, MIN_STEP))
    out.append(FmuVariable("a", len(out), "Real", "input", "m/s2", "hoisting acceleration d2l/dt2 (lowering "
                           "positive), held over each communication step; |a| < g", 0.0))
    outputs = (("l", "m", "hoisting-cable length"), ("v", "m/s", "hoisting speed dl/dt"),
               ("e", "m", "head-sheave excitation e(t)"), *SIGNALS)
    for name, unit, meaning in outputs:
        out.append(FmuVariable(name, len(out), "Real", "output", UNITS.get(unit, ""), meaning))
    out.append(FmuVariable("excitation", 0, "Integer", "parameter", "",
                           "excitation model: 0 fixed, e = e_amp sin(e_omega t); 1 a turning head sheave, "
                           "e = e_amp sin(2 (l - l0) / sheave_diameter + sheave_phase)",
                           float(1 if p.excitation == "sheave" else 0), 0.0, 1.0))
    return tuple(out)


def _number(x: float) -> str:
    return repr(float(x))


def _variable_xml(v: FmuVariable) -> str:
    attrs = [("name", v.name), ("valueReference", str(v.value_reference)), ("causality", v.causality),
             ("variability", "fixed" if v.causality == "parameter" else "continuous")]
    if v.causality == "parameter":
        attrs.append(("initial", "exact"))
    attrs.append(("description", v.description))
    inner = []
    if v.unit:
        inner.append(("unit", v.unit))
    for key, value in (("min", v.minimum), ("max", v.maximum)):
        if value is not None:
            inner.append((key, str(int(value)) if v.kind == "Integer" else _number(value)))
    if v.start is not None:
        inner.append(("start", str(int(v.start)) if v.kind == "Integer" else _number(v.start)))
    head = " ".join(f"{k}={quoteattr(val)}" for k, val in attrs)
    body = " ".join(f"{k}={quoteattr(val)}" for k, val in inner)
    return f"    <ScalarVariable {head}>\n      <{v.kind} {body}/>\n    </ScalarVariable>"


def model_description(p: HoistParams, variables, guid: str, sources) -> str:
    """``modelDescription.xml`` (FMI 2.0 Co-Simulation) of the variables."""
    units = sorted({v.unit for v in variables if v.unit})
    unit_xml = "\n".join(f"    <Unit name={quoteattr(u)}><BaseUnit "
                         + " ".join(f'{k}="{e}"' for k, e in BASE_UNITS[u].items()) + "/></Unit>" for u in units)
    outputs = "\n".join(f'      <Unknown index="{i + 1}"/>' for i, v in enumerate(variables) if v.causality == "output")
    files = "\n".join(f"      <File name={quoteattr(name)}/>" for name in sources)
    desc = (f"Cable-guided hoist (hoist_ocp): hoisting cable of time-varying length, swivel, bucket on two guiding "
            f"cables; n = {p.n} trial functions per hoisting-cable field, basis '{p.basis}', {p.guide_modes} guide "
            "modes (fixed at export)")
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="hoist_ocp_hoist" guid="{guid}" description={quoteattr(desc)}',
        '  generationTool="hoist_ocp" variableNamingConvention="flat" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"',
        '    canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"',
        '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"',
        '    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">',
        f"    <SourceFiles>\n{files}\n    </SourceFiles>",
        "  </CoSimulation>",
        f"  <UnitDefinitions>\n{unit_xml}\n  </UnitDefinitions>",
        '  <LogCategories>\n    <Category name="logStatusWarning"/>\n    <Category name="logStatusError"/>\n  </LogCategories>',
        f'  <DefaultExperiment startTime="0.0" stopTime="{_number(p.t_end)}" stepSize="{_number(variables_by_name(variables)["step"].start)}"/>',
        "  <ModelVariables>", *(_variable_xml(v) for v in variables), "  </ModelVariables>",
        "  <ModelStructure>",
        f"    <Outputs>\n{outputs}\n    </Outputs>",
        f"    <InitialUnknowns>\n{outputs}\n    </InitialUnknowns>",
        "  </ModelStructure>",
        "</fmiModelDescription>", ""])


def variables_by_name(variables) -> dict:
    return {v.name: v for v in variables}


def fmu_header(variables, guid: str) -> str:
    """``hoist_fmu.h``: the value references, start values and ranges ``fmi2Functions.c`` reads."""
    reals = [v for v in variables if v.kind == "Real"]
    params = [v for v in reals if v.causality == "parameter"]
    by_name = variables_by_name(variables)

    def array(kind, name, values):
        return f"static const {kind} {name}[] = {{{', '.join(values)}}};"

    lines = ["/* hoist_fmu.h - the FMU's variables (generated by hoist_ocp.export.fmu; do not edit). */",
             "#ifndef HOIST_FMU_H", "#define HOIST_FMU_H", "", f'#define HOIST_FMU_GUID "{guid}"',
             f"#define HOIST_FMU_N_REAL {len(reals)}", f"#define HOIST_FMU_N_PARAM {len(params)}",
             "#define HOIST_FMU_N_INTEGER 1", "#define HOIST_FMU_VR_excitation 0",
             f"#define HOIST_FMU_START_EXCITATION {int(by_name['excitation'].start)}",
             f"#define HOIST_FMU_VR_SIGNALS {by_name[SIGNALS[0][0]].value_reference}",
             f"#define HOIST_FMU_MAX_STATIC_STRAIN {_number(MAX_STATIC_STRAIN)}",
             f"#define HOIST_FMU_STEPS_PER_PERIOD {_number(STEPS_PER_PERIOD)}",
             f"#define HOIST_FMU_MAX_SUBSTEPS {MAX_SUBSTEPS}"]
    lines += [f"#define HOIST_FMU_VR_{v.name} {v.value_reference}" for v in reals
              if v.causality != "output" or v.name in ("l", "v", "e", "min_rope_force")]
    lines += [array("double", "HOIST_FMU_START", [_number(v.start or 0.0) for v in reals]),
              "/* the parameters' ranges: HOIST_FMU_MIN_KIND 0 none, 1 >= min, 2 > min */",
              array("double", "HOIST_FMU_MIN", [_number(v.minimum or 0.0) for v in params]),
              array("int", "HOIST_FMU_MIN_KIND", ["0" if v.minimum is None else "2" if v.strict else "1" for v in params]),
              array("double", "HOIST_FMU_MAX", [_number(v.maximum or 0.0) for v in params]),
              array("int", "HOIST_FMU_HAS_MAX", ["0" if v.maximum is None else "1" for v in params]),
              array("char *const", "HOIST_FMU_NAME", [f'"{v.name}"' for v in reals]),
              array("char *const", "HOIST_FMU_UNIT", [f'"{v.unit}"' for v in reals]), "", "#endif", ""]
    return "\n".join(lines)


def _documentation(p: HoistParams, variables) -> str:
    """``documentation/index.html``: the variables and the validity limits."""
    def row(v):
        rng = ("" if v.minimum is None else f"{'>' if v.strict else '≥'} {v.minimum:g}") + \
              ("" if v.maximum is None else f"{', ' if v.minimum is not None else ''}≤ {v.maximum:g}")
        start = "" if v.start is None else f"{v.start:.10g}"
        cells = (v.name, v.causality, v.unit or "-", start, rng, v.description)
        return "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>"

    limits = [f"n = {p.n} trial functions per hoisting-cable field, basis '{p.basis}', {p.guide_modes} guide modes: "
              "fixed at export (export another FMU for another discretisation).",
              "The cable length must stay within (0, L): a step that would leave it is refused (fmi2Error).",
              "|a| must stay below g (free fall: the rope would go slack).",
              "The rope is linear: it can push. A rope force below zero (min_rope_force, the smallest along the rope) "
              "means a real rope would go slack there; the answer is not valid from then on (a logger warning, once).",
              "Every communication step must be a whole multiple of the parameter step; fewer than "
              f"{STEPS_PER_PERIOD} steps per period of the bucket's bounce or of the excitation gives a warning.",
              "Start: rest in static equilibrium at l0 (q = 0)."]
    return "\n".join(["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8"><title>hoist_ocp hoist FMU</title>',
                      "</head><body>", "<h1>hoist_ocp: cable-guided hoist (FMI 2.0 Co-Simulation)</h1>",
                      "<p>Coupled longitudinal-torsional vibration of a hoisting cable of time-varying length, a swivel "
                      "and a bucket guided by two guiding cables. SI units throughout.</p>",
                      "<h2>Validity limits</h2><ul>", *(f"<li>{html.escape(x)}</li>" for x in limits), "</ul>",
                      "<h2>Variables</h2>", "<table border=\"1\"><tr><th>name</th><th>causality</th><th>unit</th>"
                      "<th>start</th><th>range</th><th>meaning</th></tr>", *(row(v) for v in variables), "</table>",
                      "</body></html>", ""])


def fmu_sources(p: HoistParams, variables) -> tuple:
    """``({file name: text}, guid)``: the C sources of the FMU (the library of the functions it calls,
    ``fmi2Functions.c``, ``hoist_fmu.h`` and :data:`FMI_HEADERS`). The GUID is a digest of the
    sources and the variables: the same model gives the same GUID."""
    model = model_for(p)
    # the generated Functions the FMU calls: the step's two, hoist_outputs and hoist_signals
    functions = [*step_system_functions(model), outputs_function(model), signals_function(model)]
    with tempfile.TemporaryDirectory() as tmp:  # CasADi's code generator writes into a directory
        write_library(p, model, functions, Path(tmp))
        files = {f.name: f.read_text() for f in sorted(Path(tmp).iterdir())}
    files["fmi2Functions.c"] = (C_DIR / "fmi2Functions.c").read_text()
    for name in FMI_HEADERS:
        files[name] = (C_DIR / "fmi2" / name).read_text()
    digest = hashlib.sha256("\n".join([*(files[k] for k in sorted(files)), repr(variables)]).encode())
    guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"
    files["hoist_fmu.h"] = fmu_header(variables, guid)
    return files, guid


#: The C files compiled into the binary (the rest are headers), in ``SourceFiles`` order.
COMPILED_SOURCES = ("fmi2Functions.c", "hoist.c", "hoist_model.c")


def _platform() -> tuple:
    """(FMI platform folder, shared-library suffix) of this machine, or None where no binary is built."""
    if sys.maxsize <= 2**32:
        return None
    if sys.platform.startswith("linux"):
        return "linux64", ".so"
    if sys.platform == "darwin":
        return "darwin64", ".dylib"
    return None


def build_binary(files: dict) -> tuple:
    """``(shared object path or None, note)``: the FMU's binary compiled from ``files`` with the
    system C compiler, cached like the simulator's (:func:`hoist_ocp.simulation.compiled.compile_source`);
    None and why when there is no compiler or no supported platform."""
    platform = _platform()
    if platform is None:
        return None, f"no binary for this platform ({sys.platform}): a sources-only FMU"
    if compiler_found() is None:
        return None, f"no C compiler ({os.environ.get('CC', 'cc')}) found: a sources-only FMU (the importing tool builds it)"
    headers = {k: v for k, v in files.items() if k.endswith(".h")}
    parts = [(files[name], name == "hoist_model.c") for name in COMPILED_SOURCES]
    try:
        return compile_source(f"fmu_{MODEL_IDENTIFIER}", parts, headers=headers), ""
    except (RuntimeError, OSError) as exc:  # a broken $CC or an unwritable cache: the sources still serve
        return None, f"the binary could not be built ({str(exc).splitlines()[0][:300]}): a sources-only FMU"


def export_fmu(p: HoistParams, path, force: bool = False, binary: bool = True) -> FmuExport:
    """Write the FMI 2.0 Co-Simulation FMU of ``p`` to ``path`` (``.fmu``).

    Parameters
    ----------
    p : HoistParams
        Its n, basis and guide modes fix the model; its values are the parameters' start values
        (and its l0, l_end, dt_out the default internal step: :func:`hoist_ocp.simulation.radau.default_step`).
    path : path
        The ``.fmu`` file; an existing one is refused unless ``force``. Written atomically.
    binary : bool
        Build ``binaries/<platform>/hoist.so`` with the system C compiler (default); without a
        compiler, or with False, the FMU carries the sources only (the importing tool builds them).

    Returns an :class:`FmuExport`; raises :class:`FmuError` when ``path`` cannot be written.
    """
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    check_linear_rope(p, "the FMU")
    check_type(path, (str, os.PathLike), "path", "the path of the .fmu file")
    try:
        target = check_file(path, (".fmu",), force=force, what="FMU")
    except OutputError as exc:
        raise FmuError(str(exc), exc.needs_force) from None
    variables = fmu_variables(p)
    files, guid = fmu_sources(p, variables)
    so, note = build_binary(files) if binary else (None, "no binary asked for: a sources-only FMU")
    platform = _platform()
    inside = f"binaries/{platform[0]}/{MODEL_IDENTIFIER}{platform[1]}" if so is not None else None
    entries = {"modelDescription.xml": model_description(p, variables, guid, COMPILED_SOURCES),
               "documentation/index.html": _documentation(p, variables),
               **{f"sources/{name}": text for name, text in sorted(files.items())}}

    def write(fh):
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
            for name, text in entries.items():
                z.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), text, zipfile.ZIP_DEFLATED)
            if so is not None:
                info = zipfile.ZipInfo(inside, date_time=(1980, 1, 1, 0, 0, 0))
                info.external_attr = 0o755 << 16
                z.writestr(info, Path(so).read_bytes(), zipfile.ZIP_DEFLATED)

    atomic_write(target, write)
    return FmuExport(target, inside, note, variables)
