"""Simulation of the hoist: one model, three integration paths.

* ``"idas"``: the index-1 DAE in (q, qd) with the accelerations and the four multipliers as
  algebraic states, Baumgarte-stabilised, integrated by IDAS (:mod:`hoist_ocp.simulation.idas`);
* ``"nullspace"``: the reduced ODE of Eq. (19) in the independent coordinates, integrated by
  CVODES (:mod:`hoist_ocp.simulation.nullspace`);
* ``"fixed"``: 3-stage Radau IIA collocation (order 5, L-stable) with a fixed step on the reduced
  ODE (:mod:`hoist_ocp.simulation.radau`).

All three integrate piecewise between the profile's breakpoints: the time grid is the union of
the output times and the breakpoints, and each grid interval lies inside one polynomial piece.
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np

from ..model.hoist import HoistModel, model_for, physical_vector
from ..params import HoistParams
from ..profiles import Profile
from .common import (MAX_FIXED_STEPS, AccuracyWarning, TimeGrid, drive_at, excitation_at, finite, is_int,
                     positive)
from .compiled import CompileWarning, compiled_dae, compiled_fixed_path
from .idas import integrate_idas
from .nullspace import integrate_nullspace
from .radau import FREEZE_STEPS, default_step, integrate_radau
from .results import SimResult

METHODS = ("idas", "nullspace", "fixed")
#: rayleigh_beta (s) from which the ``idas`` path defaults to BDF order 3 instead of 5. Undamped, the
#: rope modes sit on the imaginary axis, where BDF of order >= 3 is unstable, so IDAS resolves them and
#: order 5 takes the fewest steps (order 3 did not finish 10 s of the paper case in 5 minutes, order 5
#: took 84 s); stiffness-proportional damping moves them off the axis. Paper case, 50 s, rtol 1e-6
#: (measured): 1 % damping (beta = 1.45e-4 s) order 3 7.0 s against 11.4 s (2.0k against 5.0k Jacobian
#: setups, u1 trace error 4.2e-5 against 7.3e-5); 0.1 % (beta = 1.45e-5 s) 38.3 s against 37.7 s: the
#: crossover.
IDAS_ORDER3_BETA = 1.5e-5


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
    t_end = p.t_end if t_end is None else finite("t_end", t_end, "s")
    dt_out = p.dt_out if dt_out is None else finite("dt_out", dt_out, "s")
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
            qi, qid, stats = integrate_nullspace(model, p, phys, grid, ind(q0), ind(qd0), rtol=rtol,
                                                 atol=atol or rtol * 1e-3,
                                                 max_steps=max_steps, progress=progress)
        else:
            qi, qid, stats = integrate_radau(model, p, phys, grid, ind(q0), ind(qd0), dt=dt,
                                             progress=progress, loop=loop,
                                             freeze_steps=FREEZE_STEPS if freeze_steps is None else freeze_steps)
        q, qd, mu = reduced_to_full(model, p, phys, grid, qi, qid)
    stats = dict(stats, wall_time=time.perf_counter() - started)
    if compiled is not False:  # False in stats: no compiler, the VM was used
        stats["compiled"] = (model is not symbolic) if method == "fixed" else dae is not None
    return _assemble(model, p, phys, grid, q, qd, mu, method, stats)


#: ``compiled=None`` compiles automatically only up to this many trial functions per field (the
#: C compiler's time grows steeply with the generated code's length).
AUTO_COMPILE_MAX_MODES = 12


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
        positive("dt", opts["dt"], "s")
    if opts["freeze_steps"] is not None and not is_int(opts["freeze_steps"], 1):
        raise ValueError(f"freeze_steps = {opts['freeze_steps']!r}: must be an integer >= 1")
    if opts["max_order"] is not None and not is_int(opts["max_order"], 1, 5):
        raise ValueError(f"max_order = {opts['max_order']!r}: must be an integer in [1, 5]")
    if opts["atol_velocity"] is not None:
        positive("atol_velocity", opts["atol_velocity"], "m/s, rad/s")
    if method != "fixed":
        positive("rtol", opts["rtol"], "", upper=1.0)
        if opts["atol"] is not None:
            positive("atol", opts["atol"], "m, rad")
        if not is_int(opts["max_steps"], 1):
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
