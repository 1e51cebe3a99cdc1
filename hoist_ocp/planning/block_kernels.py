"""The condensed solve's block LU factorisations and solves in C, on both cores.

Every derivative point of the condensed NLP (:mod:`.condensing`) factorises each collocation block
C_b = dc_b/dy_b (a few hundred blocks of 80 x 80 on the default problem) and solves with them for
Y_w; every trial point takes a few Newton steps with them. LAPACK's own work dominates (about
60 µs an LU), so the gain is in running the stack's two halves on two threads: the hand-written
``c/collocation_blocks.c`` loops over a range of blocks, calling SciPy's LAPACK (``getrf``,
``getrs``) through function pointers, and ctypes releases the interpreter's lock while it runs.
The same numbers as :class:`.condensing.BlockLU` (the same LAPACK calls), which serves where no C
compiler is found.
"""

from __future__ import annotations

import ctypes
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from scipy.linalg import cython_lapack

from ..simulation.compiled import CompileWarning, compile_source

#: The hand-written C of the kernels (package data).
C_FILE = Path(__file__).resolve().parent / "c" / "collocation_blocks.c"
#: Stacks of fewer blocks run on one thread (a thread's hand-over costs some 50 µs).
MIN_SPLIT = 16

POINTER = ctypes.c_void_p


def lapack_pointer(name: str) -> int:
    """The address of SciPy's LAPACK routine ``name`` (its Cython API capsule)."""
    capsule = cython_lapack.__pyx_capi__[name]
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype, api.PyCapsule_GetName.argtypes = ctypes.c_char_p, [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    return api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))


def address(a: np.ndarray):
    return a.ctypes.data_as(POINTER)


class BlockKernels:
    """The compiled kernels and a pool of ``threads`` worker threads (default: the cores, at most 2)."""

    def __init__(self, library: Path, threads: int | None = None):
        lib = ctypes.CDLL(str(library))
        lib.hoist_blocks_factor.restype = lib.hoist_blocks_solve.restype = ctypes.c_int
        lib.hoist_blocks_solve_gathered.restype = ctypes.c_int
        lib.hoist_blocks_solve_gathered.argtypes = [POINTER, ctypes.c_long, ctypes.c_long, ctypes.c_int, ctypes.c_int,
                                                    POINTER, POINTER, POINTER, POINTER, ctypes.c_double, POINTER,
                                                    POINTER]
        lib.hoist_blocks_factor.argtypes = [POINTER, ctypes.c_long, ctypes.c_long, ctypes.c_int, POINTER, POINTER,
                                            POINTER, POINTER]
        lib.hoist_blocks_solve.argtypes = [POINTER, ctypes.c_long, ctypes.c_long, ctypes.c_int, ctypes.c_int, POINTER,
                                           POINTER, POINTER, ctypes.c_int, POINTER]
        self.lib, self.getrf, self.getrs = lib, POINTER(lapack_pointer("dgetrf")), POINTER(lapack_pointer("dgetrs"))
        self.threads = max(1, min(2, os.cpu_count() or 1) if threads is None else int(threads))
        self.pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def ranges(self, count: int) -> list:
        parts = self.threads if count >= MIN_SPLIT else 1
        bounds = np.linspace(0, count, parts + 1).round().astype(int)
        return list(zip(bounds[:-1], bounds[1:]))

    def run(self, call, count: int) -> int:
        """``call(first, last)`` over the stack's ranges, on the pool; the first nonzero result or 0."""
        parts = self.ranges(count)
        if len(parts) == 1 or self.pool is None:
            results = [call(a, b) for a, b in parts]
        else:
            results = list(self.pool.map(lambda r: call(*r), parts))
        return next((r for r in results if r != 0), 0)

    def factor(self, values: np.ndarray, index: np.ndarray) -> "CompiledBlockLU":
        """The LU factorisations of the blocks C_k[i, j] = values[index[k, i, j]] (0 where negative)."""
        values = np.ascontiguousarray(values, dtype=float)
        index = np.ascontiguousarray(index, dtype=np.int64)
        count, n, _ = index.shape
        lu, piv = np.empty((count, n, n)), np.empty((count, n), dtype=np.int32)
        bad = self.run(lambda a, b: self.lib.hoist_blocks_factor(self.getrf, a, b, n, address(values), address(index),
                                                                 address(lu), address(piv)), count)
        if bad:
            raise np.linalg.LinAlgError(f"the collocation block {bad - 1} is singular (getrf)")
        return CompiledBlockLU(self, lu, piv)


class CompiledBlockLU:
    """The factorisations of :meth:`BlockKernels.factor`; :meth:`solve` as :meth:`.condensing.BlockLU.solve`."""

    def __init__(self, kernels: BlockKernels, lu: np.ndarray, piv: np.ndarray):
        self.kernels, self.lu, self.piv = kernels, lu, piv

    def solve(self, rhs: np.ndarray, transposed: bool = False) -> np.ndarray:
        """C_b^{-1} rhs_b (or C_b^{-T} rhs_b) for every block; rhs (B, n) or (B, n, k)."""
        out = np.array(rhs, dtype=float, order="C")
        count, n = self.lu.shape[:2]
        m = 1 if out.ndim == 2 else out.shape[2]
        lib, k = self.kernels.lib, self.kernels

        def call(a, b):
            work = np.empty(n * m)
            return lib.hoist_blocks_solve(k.getrs, a, b, n, m, address(self.lu), address(self.piv), address(out),
                                          int(transposed), address(work))
        return self.finish(k.run(call, count), out)

    def solve_gathered(self, values: np.ndarray, index: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """scale C_b^{-1} R_b for every block, R_b[i, j] = values[index[b, i, j]] (0 where negative):
        the right-hand sides gathered from a nonzero vector in the same pass (index (B, n, k))."""
        values = np.ascontiguousarray(values, dtype=float)
        index = np.ascontiguousarray(index, dtype=np.int64)
        count, n, m = index.shape
        out = np.empty((count, n, m))
        lib, k = self.kernels.lib, self.kernels

        def call(a, b):
            work = np.empty(n * m)
            return lib.hoist_blocks_solve_gathered(k.getrs, a, b, n, m, address(self.lu), address(self.piv),
                                                   address(values), address(index), float(scale), address(out),
                                                   address(work))
        return self.finish(k.run(call, count), out)

    @staticmethod
    def finish(bad: int, out: np.ndarray) -> np.ndarray:
        if bad:
            raise np.linalg.LinAlgError(f"the collocation block {bad - 1}: getrs failed")
        return out


def block_kernels(threads: int | None = None) -> BlockKernels | None:
    """The compiled :class:`BlockKernels` (cached on disk as the other compiled code), or None with a
    :class:`~hoist_ocp.simulation.compiled.CompileWarning` when no C compiler is found or it fails."""
    try:
        library = compile_source("hoist_collocation_blocks", [(C_FILE.read_text(), False)])
    except RuntimeError as exc:
        warnings.warn(f"the collocation blocks' kernels: {exc}; using SciPy's LAPACK block by block", CompileWarning,
                      stacklevel=2)
        return None
    return BlockKernels(library, threads)
