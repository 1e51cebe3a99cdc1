"""The simulation paths' numeric work compiled to C, cached on disk (``simulate(..., compiled=True)``).

* ``fixed``: the whole step loop (:class:`FixedStepLoop`: the C export's LU step of
  :mod:`hoist_ocp.export.codegen`, called once per chunk of steps through ctypes) and the Functions
  around it (:data:`COMPILED_FUNCTIONS`: multipliers, lift, outputs at the output times);
* ``idas``: the DAE residual and its Jacobian in the states (:func:`compiled_dae`), which IDAS
  calls in place of the symbolic DAE.

CasADi evaluates an SX Function in its virtual machine at ~4.5 ns per instruction; the same
Function generated as C and compiled runs ~5-9x faster and gives bit-identical results (the
generated code performs the same operations in the same order). Compiling costs seconds to
minutes (gcc -O1 on long straight-line functions), so the shared objects are cached by the
SHA-256 of their sources, compiler and flags: one compilation per discretisation (n, basis, guide
modes) serves every parameter set, since the physical parameters are a runtime input.

Cache directory: ``$HOIST_OCP_CACHE``, else ``$XDG_CACHE_HOME/hoist_ocp``, else
``~/.cache/hoist_ocp``. Compiler: ``$CC``, else ``cc``.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from .cstep import fixed_run_sources

#: Functions of :class:`hoist_ocp.model.HoistModel` evaluated numerically by the ``fixed`` path
#: around its step loop (which :class:`FixedStepLoop` runs in C).
COMPILED_FUNCTIONS = ("multipliers", "lift", "outputs")
#: Link flags, and the optimisation of CasADi's generated code (long straight-line code: -O1, since
#: -O2 runs it no faster and compiles it much longer) and of the hand-written loops (-O2).
CFLAGS = ("-fPIC", "-shared")
GENERATED_OPT = ("-O1",)
HAND_WRITTEN_OPT = ("-O2",)
#: Added for GCC on the generated code: its dominator optimisations take half of the -O1 compile
#: time of these long functions for no run-time gain.
GCC_GENERATED_OPT = ("-fno-tree-dominator-opts",)

_LOCK = threading.Lock()
_LOADED: dict = {}  # (kind, model id, cache dir) -> (model, what _load_once built); models are cached per process


class CompileWarning(UserWarning):
    """``compiled=True`` could not compile (no C compiler, or it failed): the VM is used instead."""


def cache_dir() -> Path:
    """The directory of the compiled shared objects (see the module docstring)."""
    if os.environ.get("HOIST_OCP_CACHE"):
        return Path(os.environ["HOIST_OCP_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hoist_ocp"


def compile_source(name: str, parts, directory: Path | None = None, headers: dict | None = None) -> Path:
    """The shared object of the C sources ``parts`` — (source, generated) pairs, one translation
    unit each, ``generated`` telling CasADi's generated code (compiled with :data:`GENERATED_OPT`)
    from hand-written code (:data:`HAND_WRITTEN_OPT`) — compiled into ``directory`` (the cache)
    unless already there; ``headers`` ({file name: text}) are written beside the sources.

    Raises
    ------
    RuntimeError
        The compiler is missing or failed (its message included).
    """
    directory = cache_dir() if directory is None else Path(directory)
    compiler = _compiler()
    generated_opt = (*GENERATED_OPT, *GCC_GENERATED_OPT) if _is_gcc(tuple(compiler)) else GENERATED_OPT
    parts = [(src, generated_opt if generated else HAND_WRITTEN_OPT) for src, generated in parts]
    headers = dict(headers or {})
    text = [" ".join(compiler), " ".join(CFLAGS), ca.__version__] + [f"{' '.join(o)}\n{src}" for src, o in parts]
    text += [f"{k}\n{v}" for k, v in sorted(headers.items())]
    key = hashlib.sha256("\n".join(text).encode())
    target = directory / f"{name}_{key.hexdigest()[:20]}.so"
    if not target.exists():
        directory.mkdir(parents=True, exist_ok=True)
        # compile into a private temporary name, then rename: concurrent processes never load a
        # half-written object, and a failed compilation leaves nothing behind
        with tempfile.TemporaryDirectory(dir=directory) as tmp:
            for header, header_text in headers.items():
                (Path(tmp) / header).write_text(header_text)
            objects = []
            for i, (source, opt) in enumerate(parts):
                src, obj = Path(tmp) / f"{name}_{i}.c", Path(tmp) / f"{name}_{i}.o"
                src.write_text(source)
                _run_compiler(compiler, [*opt, "-fPIC", "-c", str(src), "-o", str(obj)], name)
                objects.append(str(obj))
            out = Path(tmp) / target.name
            _run_compiler(compiler, [*CFLAGS, *objects, "-o", str(out), "-lm"], name)
            os.replace(out, target)
    return target


def _compiler() -> list:
    return shlex.split(os.environ.get("CC", "cc"))


def compiler_found() -> str | None:
    """The C compiler :func:`compile_source` would run (``$CC``, else ``cc``) if it is on the PATH, else None."""
    compiler = _compiler()
    return shutil.which(compiler[0]) if compiler else None


@functools.lru_cache(maxsize=8)
def _is_gcc(compiler: tuple) -> bool:
    """Whether ``compiler`` is GCC (clang defines __GNUC__ too, and __clang__)."""
    try:
        run = subprocess.run([*compiler, "-dM", "-E", "-x", "c", os.devnull], capture_output=True, text=True)
    except OSError:
        return False
    return "__GNUC__" in run.stdout and "__clang__" not in run.stdout


def _run_compiler(compiler, args, name):
    try:
        run = subprocess.run([*compiler, *args], capture_output=True, text=True)
    except OSError as exc:
        raise RuntimeError(f"C compiler {compiler[0]!r} not found ({exc}); set CC") from exc
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(compiler)} failed on {name}: {run.stderr.strip()[:2000]}")


def _generated(*fns: ca.Function) -> str:
    """One C source with the generated code of ``fns`` (named after the first)."""
    gen = ca.CodeGenerator(f"{fns[0].name()}.c", {"with_header": False})
    for fn in fns:
        gen.add(fn)
    return gen.dump()


def _load_once(kind: str, model, directory, build, fallback):
    """``build(directory)`` once per process, ``kind``, model and cache directory (under the lock;
    the result is kept with the model, which keeps its id from being reused). A compiler failure
    (RuntimeError) gives ``fallback`` and a :class:`CompileWarning` at the simulate caller's line."""
    directory = cache_dir() if directory is None else Path(directory)
    key = (kind, id(model), str(directory))
    with _LOCK:
        if key not in _LOADED:
            try:
                _LOADED[key] = (model, build(directory))
            except RuntimeError as exc:
                warnings.warn(f"compiled=True: {exc}; using CasADi's virtual machine", CompileWarning, stacklevel=4)
                return fallback
        return _LOADED[key][1]


def compiled_fixed_path(model, directory: Path | None = None):
    """(model with :data:`COMPILED_FUNCTIONS` compiled, its :class:`FixedStepLoop`), built once per
    process and cache directory; the C compilations run in parallel, one per core. (model, None)
    with a :class:`CompileWarning` when compilation fails."""
    def build(directory):
        paths = {k: _known(directory, name, model) for k, name in FIXED_OBJECTS.items()}
        missing = [k for k, path in paths.items() if path is None]
        if missing:
            # sources are generated here (CasADi is not thread-safe); only the compiler runs in threads
            jobs = {k: (FIXED_OBJECTS[k], *_fixed_parts(model, k)) for k in missing}
            with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), os.cpu_count() or 1))) as pool:
                futures = {k: pool.submit(compile_source, name, parts, directory, headers)
                           for k, (name, parts, headers) in jobs.items()}
                for k, f in futures.items():
                    paths[k] = _remember(directory, FIXED_OBJECTS[k], model, f.result())
        functions = {name: ca.external(name, str(paths[name])) for name in COMPILED_FUNCTIONS}
        return dataclasses.replace(model, **functions, _maps={}), FixedStepLoop(paths["loop"], model.n_reduced)

    return _load_once("fixed", model, directory, build, (model, None))


#: The shared objects of the ``fixed`` path: the model's Functions and the step loop.
FIXED_OBJECTS = {**{name: name for name in COMPILED_FUNCTIONS}, "loop": "hoist_fixed_run"}


def _fixed_parts(model, key):
    """(parts, headers) of :func:`compile_source` for the object ``key`` of :data:`FIXED_OBJECTS`."""
    if key != "loop":
        return [(_generated(getattr(model, key)), True)], {}
    generated, hand_written, headers = fixed_run_sources(model)
    return [(generated, True), (hand_written, False)], headers


def _model_key(name: str, model) -> str:
    """A key for the generated sources of ``name`` for ``model`` that needs no code generation:
    the package's own source files (which generate them), the discretisation, the Functions'
    sizes, CasADi's version, the compiler and its flags. Generating C of the long Functions takes
    longer than the rest of a short simulation, so a cached object is found by this key."""
    fingerprint = [name, repr(model.layout), repr(model.cable_basis), repr(model.guide_basis), str(model.n_reduced),
                   ca.__version__, " ".join(_compiler()),
                   " ".join(CFLAGS + GENERATED_OPT + HAND_WRITTEN_OPT + GCC_GENERATED_OPT), _package_digest()]
    fingerprint += [f"{f.name()}:{f.n_instructions()}" for f in (getattr(model, n) for n in COMPILED_FUNCTIONS)]
    return hashlib.sha256("\n".join(fingerprint).encode()).hexdigest()[:20]


@functools.lru_cache(maxsize=1)
def _package_digest() -> str:
    h = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.rglob("*")):
        if path.suffix in (".py", ".c", ".h", ".mk") and path.is_file():
            h.update(path.name.encode() + path.read_bytes())
    return h.hexdigest()


def _known(directory: Path, name: str, model) -> Path | None:
    """The cached object recorded for ``name`` and ``model`` (:func:`_model_key`), if it is there."""
    index = Path(directory) / f"{name}_{_model_key(name, model)}.key"
    try:
        target = Path(directory) / index.read_text().strip()
    except OSError:
        return None
    return target if target.name and target.is_file() else None


def _remember(directory: Path, name: str, model, target: Path) -> Path:
    index = Path(directory) / f"{name}_{_model_key(name, model)}.key"
    tmp = index.with_name(index.name + f".{os.getpid()}.tmp")
    tmp.write_text(target.name)
    os.replace(tmp, index)
    return target


def compiled_dae(model, functions, directory: Path | None = None, kind: str = "dae") -> ca.Function | None:
    """The ``idas`` path's DAE compiled to C together with its Jacobian in the states:
    ``functions()`` gives the two (:func:`hoist_ocp.simulation.idas.dae_function` and
    :func:`~hoist_ocp.simulation.idas.state_jacobian`, named ``jac_hoist_dae``, which
    ``casadi.external`` finds in the same library and IDAS uses for its Newton matrix). None with a
    :class:`CompileWarning` when it cannot be compiled. For forward simulation only: the Jacobian's
    blocks in t, p and u are structurally zero. ``kind`` keeps apart the DAEs of one model (one per
    excitation model) in the process's cache."""
    def build(directory):
        fn, jac = functions()
        path = compile_source(fn.name(), [(_generated(fn, jac), True)], directory)
        return ca.external(fn.name(), str(path))

    return _load_once(kind, model, directory, build, None)


def compiled_model(model, directory: Path | None = None):
    """``model`` with the Functions of :data:`COMPILED_FUNCTIONS` compiled (:func:`compiled_fixed_path`).

    The result evaluates the same numbers (bit for bit) faster; it cannot be differentiated, so it
    serves the ``fixed`` path only. Falls back to ``model`` itself with a :class:`CompileWarning`
    when compilation fails.
    """
    return compiled_fixed_path(model, directory)[0]


def compiled_step_loop(model, directory: Path | None = None):
    """The :class:`FixedStepLoop` of ``model``'s discretisation (compiled once, cached on disk), or
    None with a :class:`CompileWarning` when it cannot be compiled."""
    return compiled_fixed_path(model, directory)[1]


class FixedStepLoop:
    """The ``fixed`` path's whole step loop in C (:func:`hoist_ocp.simulation.cstep.fixed_run_sources`),
    called through ctypes: the C export's ``hoist_step_factor`` / ``hoist_step_apply`` per block and
    step, so that Python only tabulates the drive (and no Python statement runs per step)."""

    def __init__(self, path: Path, n_reduced: int):
        lib = ctypes.CDLL(str(path))
        lib.hoist_fixed_work_size.restype = ctypes.c_size_t
        lib.hoist_fixed_work_size.argtypes = []
        ptr = ctypes.c_void_p
        lib.hoist_fixed_run.restype = ctypes.c_int
        lib.hoist_fixed_run.argtypes = [ctypes.c_int64] + [ptr] * 9
        self._lib, self._run = lib, lib.hoist_fixed_run
        self.work_size = int(lib.hoist_fixed_work_size())
        self.n_reduced = int(n_reduced)

    def new_work(self) -> np.ndarray:
        """A zeroed work area (one per simulation; it holds the current block's factorisation)."""
        return np.zeros(self.work_size, dtype=np.uint8)

    def run(self, first, h_block, drive_mid, drive_stage, phys, xi, out_row, xi_out, work) -> int:
        """Advance ``xi`` (2 N_I, in place) over the blocks of steps ``first`` (block b is steps
        first[b] .. first[b + 1] - 1, step ``h_block[b]``); ``drive_mid`` (blocks, 5) the drive where
        each block's matrices are frozen, ``drive_stage`` (steps, 3, 5) the drive at the stage times;
        the state after step k goes to ``xi_out[out_row[k]]`` when out_row[k] >= 0.
        Returns 0, or 1 + the block whose stage matrix is singular."""
        n_state = 2 * self.n_reduced
        first = np.ascontiguousarray(first, dtype=np.int64)
        nb = first.size - 1
        nsteps = int(first[-1])
        h_block = np.ascontiguousarray(h_block, dtype=float)
        drive_mid = np.ascontiguousarray(drive_mid, dtype=float)
        drive_stage = np.ascontiguousarray(drive_stage, dtype=float)
        out_row = np.ascontiguousarray(out_row, dtype=np.int64)
        phys = np.ascontiguousarray(phys, dtype=float).ravel()
        # the C side trusts the sizes: check them here
        if (first[0] != 0 or np.any(np.diff(first) < 1)
                or h_block.shape != (nb,) or drive_mid.shape != (nb, 5) or drive_stage.shape != (nsteps, 3, 5)
                or out_row.shape != (nsteps,) or xi.shape != (n_state,) or xi.dtype != float or not xi.flags.c_contiguous
                or xi_out.ndim != 2 or xi_out.shape[1] != n_state or xi_out.dtype != float
                or not xi_out.flags.c_contiguous or (nsteps and out_row.max() >= xi_out.shape[0])
                or work.nbytes < self.work_size):
            raise ValueError("FixedStepLoop.run: inconsistent array shapes")

        def p(a):
            return a.ctypes.data_as(ctypes.c_void_p)

        return int(self._run(nb, p(first), p(h_block), p(drive_mid), p(drive_stage), p(phys), p(xi), p(out_row),
                             p(xi_out), p(work)))
