"""What the simulation methods share: the time grid, the drive and the excitation along it, the
solver-message capture, the error and warning types, and the checks of option values.

A leaf of the simulation layer: it imports only the base layer's parameters, profiles and excitation.
"""

from __future__ import annotations

import math
import os
import re
import sys
import tempfile
import threading
from dataclasses import dataclass

import numpy as np

from ..excitation import excitation_at
from ..params import MIN_STEP
from ..profiles import DEGREE, Profile

#: The most output samples and ``fixed`` steps of one simulation: each sample stores the full
#: coordinates and velocities (~0.7 kB at n = 10), and 2 million steps are hours of simulated time.
MAX_SAMPLES = 1_000_000
MAX_FIXED_STEPS = 2_000_000
#: The variable-step methods' (``idas``, ``nullspace``) relative tolerance and step limit when none
#: is given.
RTOL = 1e-6
MAX_STEPS = 1_000_000


class SimulationError(RuntimeError):
    """The integrator failed; ``t_reached`` is the simulated time reached (s)."""

    def __init__(self, message, t_reached=float("nan"), status=""):
        super().__init__(message)
        self.t_reached = t_reached
        self.status = status


#: ``compiled=None`` compiles automatically only up to this many trial functions per field (the
#: C compiler's time grows steeply with the generated code's length).
AUTO_COMPILE_MAX_MODES = 12


def automatic_compilation() -> bool:
    """Whether ``compiled=None`` may compile (anywhere in the package): unless ``HOIST_OCP_COMPILED=0``."""
    return os.environ.get("HOIST_OCP_COMPILED", "1") != "0"


def check_compiled(compiled, p, can_compile=True, method=""):
    """``compiled`` validated: True, False, or None (automatic) — None stays None when automatic
    compilation applies (n and the guide modes <= :data:`AUTO_COMPILE_MAX_MODES`, and
    ``HOIST_OCP_COMPILED`` is not ``0``) and becomes False otherwise."""
    if compiled is not None and not isinstance(compiled, (bool, np.bool_)):
        raise ValueError(f"compiled = {compiled!r}: must be True, False or None (automatic)")
    if compiled and not can_compile:
        raise ValueError(f"compiled = True: for the 'fixed' and 'idas' methods only (method = {method!r})")
    if compiled is None:
        automatic = can_compile and max(p.n, p.guide_modes) <= AUTO_COMPILE_MAX_MODES and automatic_compilation()
        return None if automatic else False
    return bool(compiled)


def check_tolerances(rtol, atol, max_steps):
    """The variable-step methods' rtol in (0, 1), atol > 0 (default rtol * 1e-3: displacements are
    of order 0.1 m, rotations up to tens of rad) and max_steps >= 1; returns (rtol, atol)."""
    rtol = positive("rtol", rtol, "", upper=1.0)
    atol = rtol * 1e-3 if atol is None else positive("atol", atol, "m, rad")
    if not is_int(max_steps, 1):
        raise ValueError(f"max_steps = {max_steps!r}: must be an integer >= 1")
    return rtol, atol


class Method:
    """One integration path of :func:`hoist_ocp.simulate`, one subclass per module (as scipy's
    ``integrate._ivp``): the constructor validates the method's own options (:attr:`OPTIONS`),
    :meth:`prepare` builds or compiles what the run needs and returns the model to start from,
    :meth:`integrate` returns the full coordinates, velocities and multipliers at the output
    times, and statistics."""

    name = ""
    #: the keyword options of :func:`hoist_ocp.simulate` this method takes
    OPTIONS: tuple = ()

    def prepare(self, p, profile, grid, dt_out, symbolic):
        raise NotImplementedError

    def integrate(self, p, phys, grid, q0, qd0, progress):
        raise NotImplementedError


def grid_drive(p, grid, idx):
    """Drive (l, v, a, ed, edd) at grid points ``idx``, each taken on the piece to its left
    (the right end of the last interval included), except the first point."""
    t = grid.t[idx]
    interval = np.clip(idx - 1, 0, grid.seg_start.size - 1)
    lv, vv, av = drive_at(grid.seg_coeffs[interval], grid.seg_start[interval], t)
    _, ed, edd = excitation_at(p, t, lv, vv, av)
    return lv, vv, av, ed, edd


def reduced_to_full(model, p, phys, grid, qi, qid, multipliers="multipliers"):
    """Full coordinates, velocities and multipliers from the reduced (independent) ones.

    ``q = Phi qi`` and ``qd = Phi qid + Phid qi`` (``lift``); the multipliers from the saddle-point
    system of the full model at the output times, ``M qdd = f + G^T mu``, ``G qdd = gamma``, by its
    Schur complement (the model's ``multipliers``). For the consistent states of the reduced paths
    this is Eq. (19)'s answer (tested), and the full model's matrices cost half the reduced ones.
    ``multipliers``: the model Function to take them from (``"multipliers_tension_only"`` for that rope).
    """
    drive = grid_drive(p, grid, grid.output)
    q, qd = (x[..., 0] for x in model.evaluate("lift", qi.T, qid.T, *drive, phys[:, None]))
    mu = model.evaluate(multipliers, *drive, q.T, qd.T, phys[:, None])[0][..., 0]
    return q, qd, mu




class AccuracyWarning(UserWarning):
    """An option makes the result less accurate than the defaults would (a ``fixed`` step longer
    than the one the dynamics need)."""


def finite(name, value, unit):
    if isinstance(value, bool):
        raise ValueError(f"{name} = {value!r}: must be a number ({unit})")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be a number ({unit})") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} {unit}: must be finite")
    return value


def positive(name, value, unit, upper=None):
    value = finite(name, value, unit)
    if not value > 0 or (upper is not None and not value < upper):
        bound = f"in (0, {upper:g})" if upper is not None else "positive (> 0)"
        raise ValueError(f"{name} = {value!r}{' ' + unit if unit else ''}: must be {bound}")
    return value


def is_int(value, lo, hi=None):
    return (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= lo
            and (hi is None or value <= hi))


@dataclass(frozen=True)
class TimeGrid:
    """Integration grid: times, and for each interval the polynomial piece it lies in.

    Attributes
    ----------
    t : ndarray (K + 1,)
        Grid times: output times and breakpoints.
    seg_start : ndarray (K,)
        Start time of the profile piece of each interval.
    seg_coeffs : ndarray (K, DEGREE + 1)
        Its polynomial coefficients.
    output : ndarray of int
        Indices into ``t`` of the requested output times.
    """

    t: np.ndarray
    seg_start: np.ndarray
    seg_coeffs: np.ndarray
    output: np.ndarray

    @classmethod
    def build(cls, profile: Profile, t_end: float, dt_out: float) -> "TimeGrid":
        t0 = float(profile.breaks[0])
        if not (math.isfinite(t_end) and t_end >= t0 + MIN_STEP):
            raise ValueError(f"t_end = {t_end!r} s: must be finite and at least {MIN_STEP:g} s after the profile "
                             f"start {t0!r} s")
        if not (math.isfinite(dt_out) and dt_out >= MIN_STEP):
            raise ValueError(f"dt_out = {dt_out!r} s: must be finite and >= {MIN_STEP:g} s")
        n_out = int(round((t_end - t0) / dt_out))
        if n_out + 1 > MAX_SAMPLES:
            raise ValueError(f"dt_out = {dt_out!r} s over {t_end - t0:.6g} s: {n_out + 1} output samples, more than "
                             f"the {MAX_SAMPLES} allowed; use a longer output step or a shorter t_end")
        t_out = t0 + dt_out * np.arange(n_out + 1)
        t_out = t_out[t_out < t_end - 1e-9 * min(dt_out, t_end - t0)]
        t_out = np.append(t_out, t_end)
        pieces = profile.segments_until(t_end)
        cuts = np.array([s for s, _, _ in pieces[1:]])
        t_all = np.union1d(t_out, cuts)
        # merge points closer than 1e-9 s (a breakpoint on an output time up to round-off)
        keep = np.concatenate([[True], np.diff(t_all) > 1e-9])
        t_all = t_all[keep]
        mids = 0.5 * (t_all[:-1] + t_all[1:])
        starts = np.array([s for s, _, _ in pieces])
        k = np.clip(np.searchsorted(starts, mids, side="right") - 1, 0, len(pieces) - 1)
        coeffs = np.array([c for _, _, c in pieces])[k]
        output = np.searchsorted(t_all, t_out - 1e-9)
        output = np.clip(output, 0, t_all.size - 1)
        return cls(t=t_all, seg_start=starts[k], seg_coeffs=coeffs, output=output)


def drive_on(p, grid, interval, t):
    """(l, v, a, ed, edd) at times ``t`` on the profile pieces of the grid intervals ``interval``."""
    drive = drive_at(grid.seg_coeffs[interval], grid.seg_start[interval], t)
    return (*drive, *excitation_at(p, t, *drive)[1:])


def drive_at(coeffs, start, t):
    """l, v, a of the polynomial pieces ``coeffs`` (rows) started at ``start``, at times ``t``."""
    tau = np.asarray(t) - np.asarray(start)
    c = np.asarray(coeffs)
    lv = np.zeros_like(tau, dtype=float)
    vv = np.zeros_like(lv)
    av = np.zeros_like(lv)
    for j in range(DEGREE, -1, -1):  # Horner for l, with its derivatives alongside
        av = av * tau + 2 * vv
        vv = vv * tau + lv
        lv = lv * tau + c[..., j]
    return lv, vv, av


def drive_polynomial(t, u):
    """l, v, a at time ``t`` of the piece ``u = (start, c_0, ..., c_DEGREE)``, l = sum_j c_j (t - start)^j,
    as CasADi expressions (SX or MX; the symbolic twin of :func:`drive_at`)."""
    tau = t - u[0]
    l = sum(u[1 + j] * tau**j for j in range(DEGREE + 1))
    v = sum(j * u[1 + j] * tau ** (j - 1) for j in range(1, DEGREE + 1))
    acc = sum(j * (j - 1) * u[1 + j] * tau ** (j - 2) for j in range(2, DEGREE + 1))
    return l, v, acc


#: fd 2 is process-wide: threads that capture the solver's messages take turns.
_STDERR_LOCK = threading.Lock()


def run_capturing_solver_messages(fn, *args, **kwargs):
    """Call ``fn``; on failure turn the SUNDIALS message printed on the C-level stderr ("At t = ...")
    into a SimulationError carrying the time reached. The message is passed on to stderr as well."""
    with _STDERR_LOCK:
        sys.stderr.flush()
        saved = os.dup(2)
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                result = fn(*args, **kwargs)
                error = None
            except RuntimeError as exc:
                result, error = None, exc
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
    if error is not None and "KeyboardInterrupt" in text + str(error):  # Ctrl-C inside the solver
        raise KeyboardInterrupt from None
    if text:
        sys.stderr.write(text)
    if error is None:
        return result
    times = re.findall(r"At t = ([-+0-9.eE]+)", text)
    status = re.findall(r'returned "([A-Z_]+)"', str(error))
    raise SimulationError(f"{status[0] if status else 'solver error'}: {text.strip() or error}",
                          t_reached=float(times[-1]) if times else float("nan"),
                          status=status[0] if status else "") from None


def step_grid(grid, dt):
    """Steps (t_start, h, interval) splitting each grid interval into equal steps <= dt."""
    if not dt > 0:
        raise ValueError(f"dt = {dt!r} s: must be > 0")
    gaps = np.diff(grid.t)
    counts = np.maximum(1, np.ceil(gaps / dt - 1e-9).astype(int))
    interval = np.repeat(np.arange(gaps.size), counts)
    h = (gaps / counts)[interval]
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    local = np.arange(interval.size) - first[interval]
    t_start = grid.t[interval] + local * h
    return t_start, h, interval, np.cumsum(counts)  # cumsum: step count after each interval


def steps_and_storage(grid, dt, q0, qd0):
    """The step grid, and arrays for the coordinates and velocities at every grid point (the
    outputs are a subset); ``grid_of_step_end[k]`` is the grid point step k ends on, or -1."""
    t_start, h, interval, done_after = step_grid(grid, dt)
    Ni = len(q0)
    Q = np.zeros((grid.t.size, Ni))
    Pv = np.zeros((grid.t.size, Ni))
    Q[0], Pv[0] = q0, qd0
    grid_of_step_end = np.full(t_start.size, -1)
    grid_of_step_end[done_after - 1] = np.arange(1, grid.t.size)
    return t_start, h, interval, grid_of_step_end, Q, Pv


def map_size(n):
    """Size of the CasADi map for n points: a power of two >= 16, so that few sizes are built."""
    return max(16, 1 << (int(n) - 1).bit_length())


def diagonal_scaling(S):
    """d = |diag S|^-1/2 of the stacked matrices S (k, n, n), for the symmetric scaling D S D: the
    coordinates' masses and stiffnesses span ~10 decades (cable torsion vs bucket), and the scaling
    keeps the error of an inverse or a solve at the scaled matrix's condition."""
    return 1.0 / np.sqrt(np.abs(np.einsum("kii->ki", S)))


def scaled_inverse(S):
    """Inverses of the stacked matrices S, through D S D (:func:`diagonal_scaling`)."""
    d = diagonal_scaling(S)
    return d[:, :, None] * np.linalg.inv(S * d[:, :, None] * d[:, None, :]) * d[:, None, :]
