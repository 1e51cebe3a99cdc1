"""Simulation of the hoist: one model, three integration paths.

* ``"idas"``: the index-1 DAE in (q, qd) with the accelerations and the four multipliers as
  algebraic states, Baumgarte-stabilised, integrated by IDAS (:mod:`hoist_ocp._idas`);
* ``"nullspace"``: the reduced ODE of Eq. (19) in the independent coordinates, integrated by
  CVODES (:mod:`hoist_ocp._nullspace`);
* ``"fixed"``: 3-stage Radau IIA collocation (order 5, L-stable) with a fixed step on the reduced
  ODE (:mod:`hoist_ocp._radau`).

All three integrate piecewise between the profile's breakpoints: the time grid is the union of
the output times and the breakpoints, and each grid interval lies inside one polynomial piece.
"""

from __future__ import annotations

import math
import os
import re
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ._compiled import CompileWarning, compiled_dae, compiled_fixed_path
from ._radau import default_step
from .model import HoistModel, model_for, physical_vector
from .params import MIN_STEP, HoistParams
from .profiles import DEGREE, Profile
from .results import SimResult

METHODS = ("idas", "nullspace", "fixed")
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


#: rayleigh_beta (s) from which the ``idas`` path defaults to BDF order 3 instead of 5. Undamped, the
#: rope modes sit on the imaginary axis, where BDF of order >= 3 is unstable, so IDAS resolves them and
#: order 5 takes the fewest steps (order 3 did not finish 10 s of the paper case in 5 minutes, order 5
#: took 84 s); stiffness-proportional damping moves them off the axis. Paper case, 50 s, rtol 1e-6
#: (measured): 1 % damping (beta = 1.45e-4 s) order 3 7.0 s against 11.4 s (2.0k against 5.0k Jacobian
#: setups, u1 trace error 4.2e-5 against 7.3e-5); 0.1 % (beta = 1.45e-5 s) 38.3 s against 37.7 s: the
#: crossover.
IDAS_ORDER3_BETA = 1.5e-5


class SimulationError(RuntimeError):
    """The integrator failed; ``t_reached`` is the simulated time reached (s)."""

    def __init__(self, message, t_reached=float("nan"), status=""):
        super().__init__(message)
        self.t_reached = t_reached
        self.status = status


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


def excitation_at(p: HoistParams, t):
    """Head-sheave excitation e(t) = e_amp sin(e_omega t) and its first two derivatives."""
    t = np.asarray(t, dtype=float)
    w = p.e_omega
    return (p.e_amp * np.sin(w * t), p.e_amp * w * np.cos(w * t), -p.e_amp * w**2 * np.sin(w * t))


def simulate(p: HoistParams, profile: Profile, t_end: float | None = None, dt_out: float | None = None,
             method: str = "fixed", *, dt: float | None = None, freeze_steps: int | None = None,
             rtol: float = 1e-6, atol: float | None = None, max_steps: int = 1_000_000, initial=None,
             progress=None, compiled: bool | None = None, max_order: int | None = None,
             atol_velocity: float | None = None) -> SimResult:
    """Simulate the hoist along a hoisting profile, from rest in static equilibrium.

    Parameters
    ----------
    p : HoistParams
        The model (its ``n``, ``basis`` and guide modes choose the discretisation).
    profile : Profile
        The hoisting profile l(t).
    t_end, dt_out : float, optional
        End time and output step (s); default ``p.t_end``, ``p.dt_out``.
    method : {"idas", "nullspace", "fixed"}
        Integration path (see the module docstring); default ``"fixed"``, the fast one.
        ``"idas"`` is the DAE with the multipliers as states.
    dt : float, optional
        Step of the ``fixed`` method (s). Default: the output step, but at most
        1 / (8 f_max), f_max the bucket's bounce frequency at the run's shortest cable length or
        the excitation frequency if higher (:func:`hoist_ocp._radau.default_step`), so a coarse
        output never coarsens the integration. Each output interval is split into equal steps no
        longer than ``dt``; a ``dt`` above that bound gives an :class:`AccuracyWarning`.
    freeze_steps : int, optional
        ``fixed`` method: the most consecutive steps (of one profile piece) that share the reduced
        matrices MG, CG, KG, frozen at their common midpoint, and one factorisation; default 4.
        1 freezes them per step. Blocks are also kept shorter than
        :func:`hoist_ocp._radau.max_block_duration` at the run's shortest cable length (a block
        rate near twice the bucket's bounce frequency would excite it parametrically).
    rtol, atol : float
        Tolerances of the ``idas`` and ``nullspace`` methods; ``atol`` defaults to ``rtol * 1e-3``
        (displacements are of order 0.1 m, rotations up to tens of rad).
    max_steps : int
        Step limit of the variable-step methods.
    initial : (q0, qd0), optional
        Initial coordinates and velocities (full vector q of the model's layout); they must
        satisfy the constraints of Eq. (10). Default: rest in static equilibrium, q = qd = 0.
    progress : callable, optional
        Called as ``progress(t_reached, t_end)`` during long runs.
    compiled : bool, optional
        Default (None): compiled when the discretisation is small enough to compile in seconds
        (n and the guide modes <= :data:`AUTO_COMPILE_MAX_MODES`), the method is ``fixed`` or
        ``idas``, and the environment variable ``HOIST_OCP_COMPILED`` is not ``0``; without a C
        compiler the uncompiled path runs, silently. True: compile whatever the size; False: never.
        ``fixed`` method: run the step loop in C (the C export's step, :mod:`hoist_ocp.codegen`) and
        evaluate the model's other Functions compiled to C (:mod:`hoist_ocp._compiled`): the same
        numbers to rounding (LU solves where numpy multiplies by inverses: 1e-11 of the peaks at
        n = 10, measured); the 50 s case at n = 10 in 0.071 s against 0.79 s (paper basis), 0.14
        against 1.4 s (default model). The first use per discretisation compiles (with ``cc``, two
        jobs in parallel: 2.0 s / 4–8 s at n = 10, paper basis / default model; 91 s for the paper
        basis at n = 30) and caches the result on disk; without a compiler a
        :class:`~hoist_ocp._compiled.CompileWarning` is issued and the numpy loop and CasADi's
        virtual machine are used. ``stats["step_loop"]`` says which loop ran.
        ``idas`` method: hand IDAS the DAE residual and its Jacobian in the states compiled to C
        (:func:`hoist_ocp._compiled.compiled_dae`): the same steps and numbers (bit for bit,
        measured), 0.98 s against 4.7 s for the damped 50 s case at n = 10 (paper basis), 13.8 s
        against 71 s undamped; the first use compiles for ~2 s. ``stats["compiled"]`` says
        whether compiled code ran.

    max_order : int, optional
        ``idas`` method: the largest BDF order, 1-5. Default: 3 when the stiffness-proportional
        Rayleigh coefficient is at least :data:`IDAS_ORDER3_BETA`, else 5 (see there).
    atol_velocity : float, optional
        ``idas`` method: absolute tolerance of the velocities q̇ (m/s for the displacement
        coordinates, rad/s for the rotations); default ``atol``. The error test weights component
        i by ``rtol |y_i| + atol_i``: the excited high rope modes of the undamped model have tiny
        velocities of their own (~1e-5 m/s at l = 4 m), and with ``atol_velocity`` above that they
        leave the error test, so that BDF of order 2 (``max_order=2``, A-stable) damps them
        instead of resolving them, as the ``fixed`` path's L-stable step does. Paper case
        (lowering, n = 10, undamped, compiled): ``rtol=2e-7, atol=2e-10, atol_velocity=1e-3,
        max_order=2`` takes 3.9 s against 13.8 s at the defaults, u1 within 0.11 % of its peak;
        it is no general setting — raising (the rope's high modes excited at 244 m, where they
        are slow and large) took 165 s against 62 s at the defaults (measured; see the README).

    Returns
    -------
    SimResult
    """
    method, compiled = _check_options(p, method, dict(dt=dt, freeze_steps=freeze_steps, rtol=rtol, atol=atol,
                                                     max_steps=max_steps, compiled=compiled, max_order=max_order,
                                                     atol_velocity=atol_velocity))
    t_end = p.t_end if t_end is None else _finite("t_end", t_end, "s")
    dt_out = p.dt_out if dt_out is None else _finite("dt_out", dt_out, "s")
    profile.check_within(p, t_end)
    grid = TimeGrid.build(profile, t_end, dt_out)
    if method == "fixed":
        dt = _fixed_step(p, profile, grid, dt_out, dt)
    model = symbolic = model_for(p)
    loop = dae = None
    with warnings.catch_warnings():
        if compiled is None:  # automatic: fall back silently (stats["compiled"] says which ran)
            warnings.simplefilter("ignore", CompileWarning)
        if compiled is not False and method == "fixed":
            model, loop = compiled_fixed_path(symbolic)
        elif compiled is not False:
            dae = compiled_dae(symbolic)
    phys = physical_vector(p)
    q0, qd0 = _initial_state(model, p, phys, grid, initial)
    started = time.perf_counter()
    if method == "idas":
        from ._idas import integrate_idas

        if max_order is None:
            max_order = 3 if p.rayleigh_beta >= IDAS_ORDER3_BETA else 5
        q, qd, mu, stats = integrate_idas(model, p, phys, grid, q0, qd0, rtol=rtol, atol=atol or rtol * 1e-3,
                                          max_steps=max_steps, progress=progress, max_order=max_order,
                                          atol_velocity=atol_velocity, compiled_dae=dae)
        stats["max_order"] = int(max_order)
    else:
        def ind(x):
            return x[list(model.layout.independent)]

        if method == "nullspace":
            from ._nullspace import integrate_nullspace

            qi, qid, stats = integrate_nullspace(model, p, phys, grid, ind(q0), ind(qd0), rtol=rtol,
                                                 atol=atol or rtol * 1e-3,
                                                 max_steps=max_steps, progress=progress)
        else:
            from ._radau import FREEZE_STEPS, integrate_radau

            qi, qid, stats = integrate_radau(model, p, phys, grid, ind(q0), ind(qd0), dt=dt,
                                             progress=progress, loop=loop,
                                             freeze_steps=FREEZE_STEPS if freeze_steps is None else freeze_steps)
        q, qd, mu = reduced_to_full(model, p, phys, grid, qi, qid)
    stats = dict(stats, wall_time=time.perf_counter() - started)
    if compiled is not False:  # False in stats: no compiler, the VM was used
        stats["compiled"] = (model is not symbolic) if method == "fixed" else dae is not None
    return _assemble(model, p, phys, grid, q, qd, mu, method, stats)


#: The most output samples and ``fixed`` steps of one simulation: each sample stores the full
#: coordinates and velocities (~0.7 kB at n = 10), and 2 million steps are hours of simulated time.
MAX_SAMPLES = 1_000_000
MAX_FIXED_STEPS = 2_000_000
#: ``compiled=None`` compiles automatically only up to this many trial functions per field (the
#: C compiler's time grows steeply with the generated code's length).
AUTO_COMPILE_MAX_MODES = 12


class AccuracyWarning(UserWarning):
    """An option makes the result less accurate than the defaults would (a ``fixed`` step longer
    than the one the dynamics need)."""


def _finite(name, value, unit):
    if isinstance(value, bool):
        raise ValueError(f"{name} = {value!r}: must be a number ({unit})")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be a number ({unit})") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} {unit}: must be finite")
    return value


def _positive(name, value, unit, upper=None):
    value = _finite(name, value, unit)
    if not value > 0 or (upper is not None and not value < upper):
        bound = f"in (0, {upper:g})" if upper is not None else "positive (> 0)"
        raise ValueError(f"{name} = {value!r}{' ' + unit if unit else ''}: must be {bound}")
    return value


def _check_options(p, method, opts):
    """Validate the per-method options of :func:`simulate`; returns (method, compiled) where an
    automatic ``compiled=None`` has become True or False."""
    if method not in METHODS:
        raise ValueError(f"method = {method!r}: allowed values are {', '.join(map(repr, METHODS))}")
    owners = {"freeze_steps": ("fixed",), "dt": ("fixed",), "max_order": ("idas",), "atol_velocity": ("idas",)}
    for name, allowed in owners.items():
        if opts[name] is not None and method not in allowed:
            raise ValueError(f"{name} = {opts[name]!r}: only the {' and '.join(map(repr, allowed))} method takes "
                             f"it (method = {method!r})")
    if opts["dt"] is not None:
        _positive("dt", opts["dt"], "s")
    if opts["freeze_steps"] is not None and not _is_int(opts["freeze_steps"], 1):
        raise ValueError(f"freeze_steps = {opts['freeze_steps']!r}: must be an integer >= 1")
    if opts["max_order"] is not None and not _is_int(opts["max_order"], 1, 5):
        raise ValueError(f"max_order = {opts['max_order']!r}: must be an integer in [1, 5]")
    if opts["atol_velocity"] is not None:
        _positive("atol_velocity", opts["atol_velocity"], "m/s, rad/s")
    if method != "fixed":
        _positive("rtol", opts["rtol"], "", upper=1.0)
        if opts["atol"] is not None:
            _positive("atol", opts["atol"], "m, rad")
        if not _is_int(opts["max_steps"], 1):
            raise ValueError(f"max_steps = {opts['max_steps']!r}: must be an integer >= 1")
    compiled = opts["compiled"]
    if compiled is not None and not isinstance(compiled, (bool, np.bool_)):
        raise ValueError(f"compiled = {compiled!r}: must be True, False or None (automatic)")
    if compiled and method == "nullspace":
        raise ValueError(f"compiled = True: for the 'fixed' and 'idas' methods only "
                         f"(method = {method!r}: CVODES differentiates the symbolic null-space ODE)")
    if compiled is None:
        automatic = (method != "nullspace" and max(p.n, p.guide_modes) <= AUTO_COMPILE_MAX_MODES
                     and os.environ.get("HOIST_OCP_COMPILED", "1") != "0")
        compiled = None if automatic else False
    return method, compiled


def _is_int(value, lo, hi=None):
    return (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= lo
            and (hi is None or value <= hi))


def _fixed_step(p, profile, grid, dt_out, dt):
    """The ``fixed`` path's step: ``dt`` if given (warned when longer than the default), else
    :func:`hoist_ocp._radau.default_step` at the run's shortest cable length; refused when the
    run would take more than :data:`MAX_FIXED_STEPS` steps."""
    shortest = float(profile.evaluate(np.union1d(grid.t, profile.breaks[profile.breaks <= grid.t[-1]]))[0].min())
    needed = default_step(p, shortest, dt_out)
    if dt is None:
        dt = needed
    elif dt > needed * (1 + 1e-9):
        warnings.warn(f"dt = {dt!r} s is longer than the {needed:.4g} s the bucket's bounce at l = {shortest:.4g} m "
                      "needs (8 steps per period): the fixed path's answer is not accurate", AccuracyWarning,
                      stacklevel=3)
    steps = int(np.sum(np.maximum(1, np.ceil(np.diff(grid.t) / dt - 1e-9))))
    if steps > MAX_FIXED_STEPS:
        raise ValueError(f"dt = {dt:.4g} s over {grid.t[-1] - grid.t[0]:.6g} s: {steps} fixed steps, more than "
                         f"the {MAX_FIXED_STEPS} allowed; use a longer step or a shorter t_end")
    return dt


def _initial_state(model, p, phys, grid, initial):
    """Validated initial (q0, qd0): zero by default; otherwise consistent with the constraints."""
    N = model.n_q
    if initial is None:
        return np.zeros(N), np.zeros(N)
    q0, qd0 = (np.asarray(x, dtype=float).ravel() for x in initial)
    if q0.size != N or qd0.size != N:
        raise ValueError(f"initial: q0 and qd0 must have {N} entries (the model's coordinates)")
    lv, vv, av, ed, edd = _grid_drive(p, grid, np.array([0]))
    _, _, G, _, g, gdot = model.kkt(lv[0], vv[0], av[0], ed[0], edd[0], q0, qd0, phys)
    scale = max(1.0, float(np.max(np.abs(q0))), float(np.max(np.abs(qd0))))
    if np.max(np.abs(np.asarray(g))) > 1e-10 * scale or np.max(np.abs(np.asarray(gdot))) > 1e-10 * scale:
        raise ValueError("initial: q0, qd0 violate the constraints of Eq. (10) (g(q0) = 0 and its rate)")
    return q0, qd0


def _grid_drive(p, grid, idx):
    """Drive (l, v, a, ed, edd) at grid points ``idx``, each taken on the piece to its left
    (the right end of the last interval included), except the first point."""
    t = grid.t[idx]
    interval = np.clip(idx - 1, 0, grid.seg_start.size - 1)
    lv, vv, av = drive_at(grid.seg_coeffs[interval], grid.seg_start[interval], t)
    _, ed, edd = excitation_at(p, t)
    return lv, vv, av, ed, edd


def reduced_to_full(model: HoistModel, p, phys, grid, qi, qid):
    """Full coordinates, velocities and multipliers from the reduced (independent) ones.

    ``q = Phi qi`` and ``qd = Phi qid + Phid qi`` (``lift``); the multipliers from the saddle-point
    system of the full model at the output times, ``M qdd = f + G^T mu``, ``G qdd = gamma``, by its
    Schur complement (the model's ``multipliers``). For the consistent states of the reduced paths
    this is Eq. (19)'s answer (equal to 1e-12, measured), and the full model's matrices cost half
    the reduced ones (no null-space products).
    """
    drive = _grid_drive(p, grid, grid.output)
    q, qd = (x[..., 0] for x in model.evaluate("lift", qi.T, qid.T, *drive, phys[:, None]))
    mu = model.evaluate("multipliers", *drive, q.T, qd.T, phys[:, None])[0][..., 0]
    return q, qd, mu


def _assemble(model, p, phys, grid, q, qd, mu, method, stats) -> SimResult:
    idx = grid.output
    lv, vv, av, _, _ = _grid_drive(p, grid, idx)
    t = grid.t[idx]
    g = model.evaluate("outputs", q.T, lv, phys[:, None])[3][..., 0]
    residual = np.max(np.abs(g), axis=1)
    return SimResult(t=t, l=lv, v=vv, a=av, q=q, qd=qd, multipliers=mu, constraint_residual=residual,
                     params=p, method=method, stats=stats)
