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

import time

import numpy as np

from ..model.hoist import model_for, physical_vector
from ..params import HoistParams, check_type
from ..profiles import Profile
from .common import AUTO_COMPILE_MAX_MODES, MAX_STEPS, RTOL, TimeGrid, finite, grid_drive
from .idas import IDAS_ORDER3_BETA, IdasMethod
from .nullspace import NullspaceMethod
from .radau import FixedMethod, fixed_step
from .results import SimResult

__all__ = ["METHODS", "METHOD_SPECIFIC", "AUTO_COMPILE_MAX_MODES", "IDAS_ORDER3_BETA", "check_run", "simulate"]

#: The integration paths, one module each behind one interface (:class:`.common.Method`).
METHODS = {m.name: m for m in (IdasMethod, NullspaceMethod, FixedMethod)}
#: Options that only some methods take: given to another, they are refused.
METHOD_SPECIFIC = ("dt", "freeze_steps", "max_order", "atol_velocity")


def simulate(p: HoistParams, profile: Profile, t_end: float | None = None, dt_out: float | None = None,
             method: str = "fixed", *, dt: float | None = None, freeze_steps: int | None = None,
             rtol: float = RTOL, atol: float | None = None, max_steps: int = MAX_STEPS, initial=None,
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
    progress : called as ``progress(t_reached, t_end, None)`` during long runs (s; the package's one
        progress signature ``progress(done, total, item)``, no item for a run in time).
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
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    check_type(profile, Profile, "profile", "a Profile (hoist_ocp.trapezoid_profile, profile_from_csv)")
    if progress is not None and not callable(progress):
        raise TypeError(f"progress: expected a callable progress(t_reached, t_end, item) or None, got {type(progress).__name__}")
    cls = METHODS.get(method) if isinstance(method, str) else None
    if cls is None:
        raise ValueError(f"method = {method!r}: allowed values are {', '.join(map(repr, METHODS))}")
    options = dict(dt=dt, freeze_steps=freeze_steps, rtol=rtol, atol=atol, max_steps=max_steps, compiled=compiled,
                   max_order=max_order, atol_velocity=atol_velocity)
    for name in METHOD_SPECIFIC:
        if options[name] is not None and name not in cls.OPTIONS:
            owners = " and ".join(repr(m.name) for m in METHODS.values() if name in m.OPTIONS)
            raise ValueError(f"{name} = {options[name]!r}: only the {owners} method takes it (method = {method!r})")
    solver = cls(p, **{name: options[name] for name in cls.OPTIONS})
    t_end = p.t_end if t_end is None else finite("t_end", t_end, "s")
    dt_out = p.dt_out if dt_out is None else finite("dt_out", dt_out, "s")
    profile.check_within(p, t_end)
    grid = TimeGrid.build(profile, t_end, dt_out)
    model = solver.prepare(p, profile, grid, dt_out, model_for(p))
    phys = physical_vector(p)
    q0, qd0 = _initial_state(model, p, phys, grid, initial)
    started = time.perf_counter()
    report = None if progress is None else (lambda t_reached, t_total: progress(t_reached, t_total, None))
    q, qd, mu, stats = solver.integrate(p, phys, grid, q0, qd0, report)
    stats = dict(stats, wall_time=time.perf_counter() - started)
    return _assemble(model, p, phys, grid, q, qd, mu, method, stats)


def check_run(p: HoistParams, profile: Profile, t_end: float, dt_out: float | None = None, method: str = "fixed"):
    """Refuse, before any model is built, a run :func:`simulate` would refuse for its size or its
    profile: the profile within the model's limits up to ``t_end`` (s), at most
    :data:`.common.MAX_SAMPLES` output samples of ``dt_out`` (default ``p.dt_out``) and, for the
    ``fixed`` method, at most :data:`.common.MAX_FIXED_STEPS` steps of its default step."""
    dt_out = p.dt_out if dt_out is None else finite("dt_out", dt_out, "s")
    profile.check_within(p, finite("t_end", t_end, "s"))
    grid = TimeGrid.build(profile, t_end, dt_out)
    if method == "fixed":
        fixed_step(p, profile, grid, dt_out, None)


def _initial_state(model, p, phys, grid, initial):
    """Validated initial (q0, qd0): zero by default; otherwise consistent with the constraints."""
    N = model.n_q
    if initial is None:
        return np.zeros(N), np.zeros(N)
    q0, qd0 = (np.asarray(x, dtype=float).ravel() for x in initial)
    if q0.size != N or qd0.size != N:
        raise ValueError(f"initial: q0 and qd0 must have {N} entries (the model's coordinates)")
    lv, vv, av, ed, edd = grid_drive(p, grid, np.array([0]))
    _, _, G, _, g, gdot = model.kkt(lv[0], vv[0], av[0], ed[0], edd[0], q0, qd0, phys)
    scale = max(1.0, float(np.max(np.abs(q0))), float(np.max(np.abs(qd0))))
    if np.max(np.abs(np.asarray(g))) > 1e-10 * scale or np.max(np.abs(np.asarray(gdot))) > 1e-10 * scale:
        raise ValueError("initial: q0, qd0 violate the constraints of Eq. (10) (g(q0) = 0 and its rate)")
    return q0, qd0


def _assemble(model, p, phys, grid, q, qd, mu, method, stats) -> SimResult:
    idx = grid.output
    lv, vv, av, _, _ = grid_drive(p, grid, idx)
    t = grid.t[idx]
    g = model.evaluate("outputs", q.T, lv, phys[:, None])[3][..., 0]
    residual = np.max(np.abs(g), axis=1)
    return SimResult(t=t, l=lv, v=vv, a=av, q=q, qd=qd, multipliers=mu, constraint_residual=residual,
                     params=p, method=method, stats=stats)
