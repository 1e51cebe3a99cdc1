"""Fixed-step 3-stage Radau IIA collocation on the null-space ODE (order 5, L-stable).

For the second-order system ``MG qdd + CG qd + KG q = FG`` (Eq. 19) and a step h from
(q_n, p_n), the stage accelerations A_j satisfy, with the Butcher matrix a and c = a 1,

    MG_i A_i + CG_i (p_n + h sum_j a_ij A_j) + KG_i (q_n + h c_i p_n + h^2 sum_j (a^2)_ij A_j) = FG_i,

i = 1..3, the matrices taken at the stage times t_n + c_i h.  The system is linear, so a step
is one linear solve of size 3 (4n - 2).  Radau IIA is stiffly accurate: the new state is the
last stage.  L-stability damps the unresolved rope modes (~1e4 rad/s at l = 4 m) instead of
letting them ring, while the resolved ones keep fifth-order accuracy.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..excitation import peak_angular_frequency
from .common import (MAX_FIXED_STEPS, AccuracyWarning, Method, SimulationError, check_compiled, drive_at,
                     drive_on, is_int, map_size, positive, reduced_to_full, scaled_inverse, step_grid,
                     steps_and_storage)
from .radau_slack import integrate_radau_slack
from .compiled import CompileWarning, compiled_fixed_path
from .tableau import (RADAU_C, RADAU_COMB, RADAU_LAM_C, RADAU_LAM_R, RADAU_TC0, RADAU_TC1,
                      RADAU_TINV, RADAU_TS0, RADAU_TS1)

#: The most steps of a frozen-matrix block of the fixed path (0.04 s at the 0.01 s step): freezing
#: four steps costs about as much accuracy as the step itself (tested), five clearly more.
FREEZE_STEPS = 4
#: Blocks are also kept shorter than 1 / (2 BLOCK_RATE_MARGIN f_b), f_b the bucket's bounce
#: frequency at the shortest cable length of the run (:func:`bounce_frequency`): the frozen
#: matrices jump at every block boundary, a modulation at the block rate, and a block rate near
#: 2 f_b excites the bounce mode parametrically (principal parametric resonance). It is the
#: block's duration that counts, not its step count; the margin keeps the paper case at 4 steps.
BLOCK_RATE_MARGIN = 1.15


def bounce_frequency(p, length):
    """The bucket's bounce on the hoisting cable (Hz), as one degree of freedom,

        f_b = sqrt(Q1 / (l (m + rho1 l / 3))) / (2 pi),

    the cable a spring of stiffness Q1 / l carrying the bucket and a third of its own mass
    (10.47 Hz at l = 4 m for the paper's values; the full model's mode: 10.48 Hz with the default
    basis, 10.58 Hz with the paper's)."""
    length = np.asarray(length, dtype=float)
    return np.sqrt(p.Q1 / (length * (p.m + p.rho1 * length / 3.0))) / (2.0 * math.pi)


#: Steps of the ``fixed`` path per period of the fastest motion it must resolve (the bucket's
#: bounce at the run's shortest cable length, or the excitation if faster): the default step is
#: ``min(dt_out, 1 / (STEPS_PER_PERIOD f_max))`` (:func:`default_step`), so that the output
#: spacing never coarsens the integration.
STEPS_PER_PERIOD = 8


def default_step(p, shortest_length, dt_out):
    """The ``fixed`` path's default step (s): the output step, at most 1 / (STEPS_PER_PERIOD f_max)
    with f_max = max(f_b(l_min), the fastest excitation) (:func:`bounce_frequency`; the excitation's
    :func:`hoist_ocp.excitation.peak_angular_frequency` / 2 pi: a turning sheave's at v_max)."""
    f_max = max(float(bounce_frequency(p, shortest_length)), peak_angular_frequency(p) / (2.0 * math.pi))
    return min(float(dt_out), 1.0 / (STEPS_PER_PERIOD * f_max))


def max_block_duration(p, length):
    """The longest frozen-matrix block (s) at cable length ``length`` (m): 1 / (2 margin f_b)."""
    return 1.0 / (2.0 * BLOCK_RATE_MARGIN * bounce_frequency(p, length))


def integrate_radau(model, p, phys, grid, q0, qd0, dt, progress=None, freeze_steps=FREEZE_STEPS,
                    chunk_steps=1280, loop=None):
    """Integrate the reduced ODE on ``grid`` with steps no longer than ``dt``.

    MG, CG, KG are frozen over blocks of up to ``freeze_steps`` consecutive steps of one profile piece and one step length, at the block's midpoint, while FG
    is taken at every stage time; a block is also no longer than :func:`max_block_duration` at the
    run's shortest cable length (see :data:`BLOCK_RATE_MARGIN`). The stage system then decouples
    through the eigenvectors of the Radau matrix, a = T diag(lam) T^-1, into one real and one
    complex system of size 4n - 2,

        (MG + h lam_k CG + h^2 lam_k^2 KG) W_k = [(T^-1 (x) I) R]_k,   stage accelerations = (T (x) I) W,

    whose inverses (after a symmetric diagonal scaling) are formed once per block, all blocks of a
    chunk at once; the stage forces' part of W as well, W_k = f_k - inv_k (TS_k (CG p + KG q)
    + h TC_k KG p), leaving five matrix-vector products per step in the time loop. Freezing the slowly
    varying matrices (they depend on l and v only: the sheave excitation enters FG alone; time
    scale l/v >= 0.6 s against blocks of 0.04 s) costs little accuracy (see the README's speed
    table); what limits the block length is the parametric excitation of the bucket's bounce by
    the jumps at the block rate (:data:`BLOCK_RATE_MARGIN`); ``freeze_steps=1`` freezes them per
    step, at its midpoint (the coupled stage system with the matrices at every stage time, the
    reference of the tests, is ``tests/step_twin.py``).

    ``loop`` (a :class:`hoist_ocp.simulation.compiled.FixedStepLoop`) runs the same blocks and steps in C: the
    stage systems factorised by LU instead of inverted (equal to rounding), no Python per step.

    Returns the independent coordinates and velocities at the output times, and statistics.
    """
    if not (isinstance(freeze_steps, (int, np.integer)) and freeze_steps >= 1):
        raise ValueError(f"freeze_steps = {freeze_steps!r}: must be an integer >= 1")
    t_start, h, interval, grid_of_step_end, Q, Pv = steps_and_storage(grid, dt, q0, qd0)
    nsteps, Ni = t_start.size, Q.shape[1]
    first = frozen_blocks(p, grid, dt, freeze_steps)
    block_of_step = np.repeat(np.arange(first.size - 1), np.diff(first))
    y = np.stack([Q[0], Pv[0]])  # rows q, p
    if loop is not None:
        XI = np.concatenate([Q, Pv], axis=1)  # the C loop's states (q_i, qd_i) at the grid points
        xi, work = XI[0].copy(), loop.new_work()
    b0 = 0
    while b0 < first.size - 1:
        # whole blocks, about chunk_steps steps (bounds the memory of the stacked matrices)
        b1 = max(b0 + 1, int(np.searchsorted(first, first[b0] + chunk_steps, side="right")) - 1)
        b1 = min(b1, first.size - 1)
        s0, s1 = first[b0], first[b1]
        starts, lasts = first[b0:b1], first[b0 + 1:b1 + 1] - 1
        nb, ns = b1 - b0, s1 - s0
        hb = h[starts]
        tm = 0.5 * (t_start[starts] + t_start[lasts] + h[lasts])
        mid = drive_on(p, grid, interval[starts], tm)
        ts = (t_start[s0:s1, None] + RADAU_C[None, :] * h[s0:s1, None]).ravel()
        iv = np.repeat(interval[s0:s1], 3)
        stage = drive_on(p, grid, iv, ts)
        ends = grid_of_step_end[s0:s1]
        if loop is not None:
            status = loop.run(first[b0:b1 + 1] - s0, hb, np.stack(mid, axis=1), np.stack(stage, axis=1).reshape(ns, 3, 5),
                              phys, xi, ends, XI, work)
            if status:
                raise SimulationError("fixed-step stage matrix is singular", t_reached=float(t_start[starts[status - 1]]),
                                      status="SINGULAR")
            y = xi.reshape(2, Ni)
        else:
            y = _chunk_steps(model, phys, mid, stage, nb, ns, Ni, hb, h[s0:s1], block_of_step[s0:s1] - b0, ends, y, Q, Pv)
        if not np.all(np.isfinite(y)):
            raise SimulationError("fixed-step state is not finite", t_reached=float(t_start[s0]), status="NONFINITE")
        if progress is not None:
            progress(float(t_start[s1 - 1] + h[s1 - 1]), float(grid.t[-1]))
        b0 = b1
    if loop is not None:
        Q, Pv = XI[:, :Ni], XI[:, Ni:]
    stats = {"steps": int(nsteps), "factorizations": int(2 * (first.size - 1)), "dt_max": float(h.max()),
             "freeze_steps": int(freeze_steps), "step_loop": "C" if loop is not None else "numpy"}
    return Q[grid.output], Pv[grid.output], stats


def frozen_blocks(p, grid, dt, freeze_steps=FREEZE_STEPS):
    """The first step of each frozen-matrix block of the steps <= ``dt`` on ``grid`` (and the step count
    at the end): runs of one profile piece and one step length cut into blocks of at most
    ``freeze_steps`` steps and :func:`max_block_duration` at the run's shortest cable length."""
    t_start, h, interval, _ = step_grid(grid, dt)
    runs = _runs(interval, h, grid)
    return _blocks(runs, h, int(freeze_steps), max_block_duration(p, _run_lengths(runs, grid, interval, t_start, h)))


def _chunk_steps(model, phys, mid, stage, nb, ns, Ni, hb, hs, local, ends, y, Q, Pv):
    """The steps of one chunk of blocks in numpy; returns the last state (rows q, p)."""
    MG, CG, KG = model.evaluate("reduced", *mid, phys[:, None], chunk=map_size(nb))
    FG = model.evaluate("forcing", *stage, phys[:, None])[0].reshape(ns, 3, Ni)
    FGt = np.einsum("ij,kjn->kin", RADAU_TINV, FG)  # stage forces in the eigenbasis
    hh = hb[:, None, None]
    inv_r = scaled_inverse(MG + hh * RADAU_LAM_R * CG + hh**2 * RADAU_LAM_R**2 * KG)
    inv_c = scaled_inverse(MG + hh * RADAU_LAM_C * CG + hh**2 * RADAU_LAM_C**2 * KG)
    # stage forces through the inverses, all steps of the chunk at once
    f0 = np.einsum("kij,kj->ki", inv_r[local], FGt[:, 0].real)
    f1 = np.einsum("kij,kj->ki", inv_c[local], FGt[:, 1])
    KGt = KG.transpose(0, 2, 1)
    for k in range(ns):
        b, hk = local[k], hs[k]
        # R_m = (T^-1 FG)_m - TS_m (CG p + KG q) - h TC_m KG p;  w_m = inv_m R_m
        kq, kp = y @ KGt[b]
        base = CG[b] @ y[1] + kq
        w0 = f0[k] - inv_r[b] @ (RADAU_TS0 * base + hk * RADAU_TC0 * kp)
        w1 = f1[k] - inv_c[b] @ (RADAU_TS1 * base + hk * RADAU_TC1 * kp)
        # last stage: q + h p + h^2 Re(RA2_0 w0 + 2 RA2_1 w1), p + h Re(RA_0 w0 + 2 RA_1 w1)
        d = (RADAU_COMB[:, :1] * w0 + RADAU_COMB[:, 1:] * w1).real
        y = np.stack([y[0] + hk * y[1] + hk * hk * d[0], y[1] + hk * d[1]])
        if ends[k] >= 0:
            Q[ends[k]], Pv[ends[k]] = y
    return y


def _runs(interval, h, grid):
    """(starts, ends) of the runs of consecutive steps sharing the profile piece and the step length."""
    piece = grid.seg_start[interval]
    new = np.ones(interval.size, dtype=bool)
    new[1:] = (piece[1:] != piece[:-1]) | (np.abs(h[1:] - h[:-1]) > 1e-9 * h[1:])
    run_starts = np.flatnonzero(new)
    return run_starts, np.append(run_starts[1:], interval.size)


def _run_lengths(runs, grid, interval, t_start, h):
    """The shortest cable length (m) of each of the ``runs`` (:func:`_runs`), over its steps' ends."""
    c, st = grid.seg_coeffs[interval], grid.seg_start[interval]
    ends = np.minimum(drive_at(c, st, t_start)[0], drive_at(c, st, t_start + h)[0])
    return np.array([ends[r0:r1].min() for r0, r1 in zip(*runs)])


def _blocks(runs, h, freeze_steps, max_duration):
    """First step of each block (and the step count at the end): each of the ``runs``
    (:func:`_runs`) is cut into blocks of equal size, up to one step, of at most ``freeze_steps``
    steps and at most ``max_duration[run]`` seconds (but at least one step)."""
    first = []
    for r0, r1, tmax in zip(*runs, max_duration):
        k = max(1, min(freeze_steps, math.floor(tmax / h[r0] + 1e-9)))
        nb = -(-(r1 - r0) // k)
        first.extend(r0 + (np.arange(nb) * (r1 - r0)) // nb)
    return np.array(first + [runs[1][-1]], dtype=int)


class FixedMethod(Method):
    """``method="fixed"``: this module's Radau IIA with a fixed step on the reduced ODE.

    Options: ``dt`` (s; default :func:`default_step`, a longer one gives an
    :class:`AccuracyWarning`), ``freeze_steps`` (an integer >= 1; default :data:`FREEZE_STEPS`),
    ``compiled`` (the step loop in C, :func:`.compiled.compiled_fixed_path`; see
    :func:`.common.check_compiled`)."""

    name = "fixed"
    OPTIONS = ("dt", "freeze_steps", "compiled")

    def __init__(self, p, dt=None, freeze_steps=None, compiled=None):
        self.dt = None if dt is None else positive("dt", dt, "s")
        if freeze_steps is not None and not is_int(freeze_steps, 1):
            raise ValueError(f"freeze_steps = {freeze_steps!r}: must be an integer >= 1")
        self.freeze_steps = FREEZE_STEPS if freeze_steps is None else freeze_steps
        self.compiled = check_compiled(compiled, p)
        self.model = self.loop = None

    def prepare(self, p, profile, grid, dt_out, symbolic):
        self.dt = fixed_step(p, profile, grid, dt_out, self.dt)
        self.model = symbolic
        if self.compiled is not False:
            with warnings.catch_warnings():
                if self.compiled is None:  # automatic: fall back silently (stats["compiled"] says which ran)
                    warnings.simplefilter("ignore", CompileWarning)
                self.model, self.loop = compiled_fixed_path(symbolic)
        self.symbolic = symbolic
        return self.model

    def integrate(self, p, phys, grid, q0, qd0, progress):
        ind = list(self.model.layout.independent)
        if p.rope == "tension_only":
            qi, qid, stats = integrate_radau_slack(self.model, p, phys, grid, q0[ind], qd0[ind], self.dt,
                                                   frozen_blocks(p, grid, self.dt, self.freeze_steps), progress)
            stats["freeze_steps"] = int(self.freeze_steps)
            return (*reduced_to_full(self.model, p, phys, grid, qi, qid, "multipliers_tension_only"), stats)
        qi, qid, stats = integrate_radau(self.model, p, phys, grid, q0[ind], qd0[ind], dt=self.dt, progress=progress,
                                         loop=self.loop, freeze_steps=self.freeze_steps)
        if self.compiled is not False:  # False in stats: no compiler, the uncompiled path ran
            stats["compiled"] = self.model is not self.symbolic
        return (*reduced_to_full(self.model, p, phys, grid, qi, qid), stats)


#: The longest default step (s) of the fixed path for the tension-only rope: a snap is a wave event
#: of the rope, not the bucket's bounce; on the paper case the snap force at 10 ms is 3 % below its
#: value at 2 ms, which is within 2 % of the 1 ms one (docs/validation.md).
SLACK_STEP = 2e-3


def fixed_step(p, profile, grid, dt_out, dt):
    """The step: ``dt`` if given (warned when longer than the default), else :func:`default_step`
    at the run's shortest cable length (at most :data:`SLACK_STEP` for the tension-only rope); refused when the run would take more than
    :data:`.common.MAX_FIXED_STEPS` steps."""
    shortest = float(profile.evaluate(np.union1d(grid.t, profile.breaks[profile.breaks <= grid.t[-1]]))[0].min())
    needed = default_step(p, shortest, dt_out)
    if p.rope == "tension_only":
        needed = min(needed, SLACK_STEP)
    if dt is None:
        dt = needed
    elif dt > needed * (1 + 1e-9):
        warnings.warn(f"dt = {dt!r} s is longer than the {needed:.4g} s the bucket's bounce at l = {shortest:.4g} m "
                      "needs (8 steps per period): the fixed path's answer is not accurate", AccuracyWarning,
                      stacklevel=4)
    steps = int(np.sum(np.maximum(1, np.ceil(np.diff(grid.t) / dt - 1e-9))))
    if steps > MAX_FIXED_STEPS:
        raise ValueError(f"dt = {dt:.4g} s over {grid.t[-1] - grid.t[0]:.6g} s: {steps} fixed steps, more than "
                         f"the {MAX_FIXED_STEPS} allowed; use a longer step or a shorter t_end")
    return dt
