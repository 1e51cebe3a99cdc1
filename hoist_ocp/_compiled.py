"""The model's numeric Functions compiled to C, cached on disk (``simulate(..., compiled=True)``).

CasADi evaluates an SX Function in its virtual machine at ~4.5 ns per instruction; the same
Function generated as C and compiled runs ~5-9x faster (measured: ``reduced`` of the paper
basis at n = 10, 25k instructions, 170 -> 19 us per point) and gives bit-identical results (the
generated code performs the same operations in the same order). Compiling costs seconds (3 s for
that Function with ``cc -O1``; -O2 was no faster and took 5.7 s), so the shared objects are cached
by the SHA-256 of their source, compiler and flags: one compilation per discretisation (n,
basis, guide modes) serves every parameter set, since the physical parameters are a runtime input.

Cache directory: ``$HOIST_OCP_CACHE``, else ``$XDG_CACHE_HOME/hoist_ocp``, else
``~/.cache/hoist_ocp``. Compiler: ``$CC``, else ``cc``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shlex
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import casadi as ca

#: Functions of :class:`hoist_ocp.model.HoistModel` evaluated numerically by the ``fixed`` path.
COMPILED_FUNCTIONS = ("reduced", "forcing", "kkt", "lift", "outputs")
CFLAGS = ("-O1", "-fPIC", "-shared")

_LOCK = threading.Lock()
_LOADED: dict = {}  # (model id, cache dir) -> compiled model; the models themselves are cached per process


class CompileWarning(UserWarning):
    """``compiled=True`` could not compile (no C compiler, or it failed): the VM is used instead."""


def cache_dir() -> Path:
    """The directory of the compiled shared objects (see the module docstring)."""
    if os.environ.get("HOIST_OCP_CACHE"):
        return Path(os.environ["HOIST_OCP_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hoist_ocp"


def compiled_function(fn: ca.Function, directory: Path | None = None) -> ca.Function:
    """``fn`` generated as C, compiled (or found in the cache) and loaded with ``casadi.external``.

    Raises
    ------
    RuntimeError
        The compiler is missing or failed (its message included).
    """
    directory = cache_dir() if directory is None else Path(directory)
    gen = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    gen.add(fn)
    source = gen.dump()
    compiler = shlex.split(os.environ.get("CC", "cc"))
    key = hashlib.sha256("\n".join([source, " ".join(compiler), " ".join(CFLAGS), ca.__version__]).encode())
    target = directory / f"{fn.name()}_{key.hexdigest()[:20]}.so"
    if not target.exists():
        directory.mkdir(parents=True, exist_ok=True)
        # compile into a private temporary name, then rename: concurrent processes never load a
        # half-written object, and a failed compilation leaves nothing behind
        with tempfile.TemporaryDirectory(dir=directory) as tmp:
            src, out = Path(tmp) / f"{fn.name()}.c", Path(tmp) / target.name
            src.write_text(source)
            try:
                run = subprocess.run([*compiler, *CFLAGS, str(src), "-o", str(out), "-lm"], capture_output=True,
                                     text=True)
            except OSError as exc:
                raise RuntimeError(f"C compiler {compiler[0]!r} not found ({exc}); set CC") from exc
            if run.returncode != 0:
                raise RuntimeError(f"{' '.join(compiler)} failed on {fn.name()}: {run.stderr.strip()[:2000]}")
            os.replace(out, target)
    return ca.external(fn.name(), str(target))


def compiled_model(model, directory: Path | None = None):
    """``model`` with the Functions of :data:`COMPILED_FUNCTIONS` compiled (:func:`compiled_function`).

    The result evaluates the same numbers (bit for bit) faster; it cannot be differentiated, so it
    serves the ``fixed`` path only. Falls back to ``model`` itself with a :class:`CompileWarning`
    when compilation fails.
    """
    directory = cache_dir() if directory is None else Path(directory)
    key = (id(model), str(directory))
    with _LOCK:
        if key in _LOADED:
            return _LOADED[key][1]
        try:
            functions = {name: compiled_function(getattr(model, name), directory) for name in COMPILED_FUNCTIONS}
        except RuntimeError as exc:
            warnings.warn(f"compiled=True: {exc}; using CasADi's virtual machine", CompileWarning, stacklevel=3)
            return model
        fast = dataclasses.replace(model, **functions, _maps={})
        _LOADED[key] = (model, fast)  # holding the model keeps its id from being reused
        return fast
