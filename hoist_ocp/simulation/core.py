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
#: rayleigh_beta (s) from which the ``idas`` path defaults to BDF order 3 instead of 5: undamped, the
#: rope modes sit on the imaginary axis, where BDF of order >= 3 is unstable and order 5 takes the
#: fewest steps; stiffness-proportional damping moves them off the axis, where order 3 needs fewer
#: Newton iterations. 1.5e-5 s (0.1 % damping in the paper case) is where the two tie.
IDAS_ORDER3_BETA = 1.5e-5


def simulate(p: HoistParams, profile: Profile, t_end: float | None = None, dt_out: float | None = None,
             method: str = "fixed", *, dt: float | None = None, freeze_steps: int | None = None,
             rtol: float = 1e-6, atol: float | None = None, max_steps: int = 1_000_000, initial=None,
             progress=None, compiled: bool | None = None, max_order: int | None = None,
             atol_velocity: float | None = None) -> SimResult:
    """Simulate the hoist along a hoisting profile, from rest in static equilibrium.

    p : the model (its n, basis and guide modes choose the discretisation); profile : l(t).
    t_end, dt_out : end time and output step (s); default ``p.t_end``, ``p.dt_out``.
    method : ``"fixed"`` (default: Radau IIA, fixed step), ``"idas"`` (the DAE with the multipliers
        as states) or ``"nullspace"`` (the reduced ODE, CVODES); see the module docstring.
    dt : ``fixed``: the step (s); default the output step, at most 1 / (8 f_max), f_max the bucket's
        bounce frequency at the run's shortest length or the excitation's (:func:`.radau.default_step`);
        a longer ``dt`` gives an :class:`AccuracyWarning`.
    freeze_steps : ``fixed``: the most steps of one piece sharing MG, CG, KG frozen at their midpoint
        and one factorisation (default 4; blocks also stay below :func:`.radau.max_block_duration`).
    rtol, atol, max_steps : ``idas`` and ``nullspace``: tolerances (``atol`` default ``rtol * 1e-3``)
        and step limit.
    initial : (q0, qd0) satisfying the constraints of Eq. (10); default rest, q = qd = 0.
    progress : called as ``progress(t_reached, t_end)`` during long runs.
    compiled : None (default): compiled when n and the guide modes are at most
        :data:`AUTO_COMPILE_MAX_MODES`, the method is ``fixed`` or ``idas`` and ``HOIST_OCP_COMPILED``
        is not ``0``, silently uncompiled without a C compiler; True: compiled, with a
        :class:`~.compiled.CompileWarning` if that fails; False: never. ``fixed``: the step loop in C
        (the C export's step) and the other Functions compiled, equal to rounding; ``idas``: the DAE
        residual and its Jacobian in C, the same steps bit for bit. Compiled objects are cached on
        disk, one compilation per discretisation. ``stats["compiled"]`` says what ran.
    max_order : ``idas``: the largest BDF order, 1-5; default 3 when ``rayleigh_beta`` >=
        :data:`IDAS_ORDER3_BETA`, else 5.
    atol_velocity : ``idas``: the absolute tolerance of the velocities (m/s, rad/s); default ``atol``.
        Above the excited high rope modes' own velocities (~1e-5 m/s at l = 4 m) they leave the error
        test, and with ``max_order=2`` (A-stable) BDF damps them instead of resolving them: a setting
        for lowering, not a general one (docs/model.md).

    Returns a :class:`SimResult`; raises ValueError for a bad option (naming it and its range),
    ProfileError for a profile outside the model's limits, SimulationError when the solver fails.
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
    this is Eq. (19)'s answer (tested), and the full model's matrices cost half the reduced ones.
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
