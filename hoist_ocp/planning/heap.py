"""The C heap held through a plan's build and solve, so that the large arrays an iteration allocates
and frees are reused instead of being mapped and their pages faulted in again at every call.

An interior-point iteration allocates the same large arrays each time: the full NLP's Jacobian and
Hessian nonzeros, the blocks' sensitivities Y_w, MUMPS's factors (tens of MB each on a robust plan).
glibc's malloc serves an allocation above its mmap threshold (128 KiB at start, raised by the
program's own frees to at most 32 MiB) by a fresh mapping, and gives memory at the heap's top back to
the system above its trim threshold; every such array then costs its pages' first-touch faults
again, which on a virtual machine are slow. :func:`kept_heap` raises both thresholds for the
duration of a solve (:data:`SOLVE_SETTINGS`) and afterwards sets them to glibc's dynamic upper values
(:data:`AFTER_SETTINGS`) and trims the heap, so the memory the solve held goes back to the system.

Only with glibc (Linux). It does nothing elsewhere, where the user has set glibc's malloc tunables
(``MALLOC_*_`` or ``GLIBC_TUNABLES``: their choice is kept), and with ``HOIST_OCP_HEAP=0``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import threading

#: mallopt's parameter numbers (glibc's malloc.h).
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
#: bytes, during a solve: allocations up to 1 GiB from the heap, which gives back its free top only
#: beyond 2 GiB and grows 64 MiB at a time.
SOLVE_SETTINGS = ((M_MMAP_THRESHOLD, 1 << 30), (M_TRIM_THRESHOLD, (1 << 31) - 1), (M_TOP_PAD, 64 << 20))
#: bytes, after the last solve: glibc's own upper values of its dynamic thresholds (32 MiB, twice that)
#: and its default top pad (128 KiB).
AFTER_SETTINGS = ((M_MMAP_THRESHOLD, 32 << 20), (M_TRIM_THRESHOLD, 64 << 20), (M_TOP_PAD, 128 << 10))
#: The environment variables with which the user has tuned glibc's malloc (then left alone).
MALLOC_VARIABLES = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_MAX_",
                    "GLIBC_TUNABLES")


class HeapKeeper:
    """Counts the solves inside :meth:`kept` (threads may run several at once; mallopt's settings are
    the process's): the first in sets :data:`SOLVE_SETTINGS`, the last out :data:`AFTER_SETTINGS` (if
    any setting was accepted), and trims. ``libc``: glibc's library, None where there is none; or
    ``load``: the function that finds it (:func:`glibc`), called at the first solve, not at import."""

    def __init__(self, libc=None, load=None):
        self.libc, self.load, self.depth, self.accepted, self.lock = libc, load, 0, [], threading.Lock()

    def apply(self, settings) -> list:
        """mallopt of every (parameter, value); which were accepted."""
        return [self.libc.mallopt(param, value) == 1 for param, value in settings]

    @contextlib.contextmanager
    def kept(self):
        with self.lock:
            if self.load is not None:
                self.libc, self.load = self.load(), None
            if self.depth == 0:
                self.accepted = self.apply(SOLVE_SETTINGS) if self.libc is not None and wanted() else []
            self.depth += 1
            applied = bool(self.accepted) and all(self.accepted)
        try:
            yield applied
        finally:
            with self.lock:
                self.depth -= 1
                if self.depth == 0 and any(self.accepted):
                    self.apply(AFTER_SETTINGS)
                    self.libc.malloc_trim(0)
                    self.accepted = []


def wanted() -> bool:
    """Not switched off (``HOIST_OCP_HEAP=0``) and glibc's malloc not tuned by the user."""
    return os.environ.get("HOIST_OCP_HEAP", "1") != "0" and not any(name in os.environ for name in MALLOC_VARIABLES)


def glibc():
    """glibc's shared library when this process runs on it, else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
        libc.mallopt.argtypes, libc.mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
        libc.malloc_trim.argtypes, libc.malloc_trim.restype = (ctypes.c_size_t,), ctypes.c_int
    except (OSError, AttributeError):  # musl or another libc: no mallopt of these parameters
        return None
    return libc


#: The process's one keeper: mallopt's settings are the process's, so the count of solves is too.
KEEPER = HeapKeeper(load=glibc)


def kept_heap():
    """Context manager for a solve: glibc's heap kept through it (see the module); yields whether all
    the settings were accepted (any that were are restored at the end)."""
    return KEEPER.kept()
