"""The ``fixed`` path for the tension-only rope: 3-stage Radau IIA with an active-set Newton iteration.

The reduced ODE of a tension-only rope (:mod:`hoist_ocp.model.rope`) is the linear one plus the
slack force of the cable's independent coordinates (all of them are independent, so the null-space
basis leaves it as it is) ::

    MG qdd + CG qd + KG q = FG + G^T W chi (N + beta D qd),   N = T0 + D q,

with N the linear rope's force at the slack quadrature nodes (weights W), D = (Q1 / l) G their
strain rows, G = Bu + (Q23 / Q1) Bth, and chi the nodes where N < 0. For a fixed set chi the system is
linear; a step solves the coupled stage system of Radau IIA (the stage sets chi_i may differ, so the
stages do not decouple through the Radau matrix's eigenvectors) ::

    MG A_i + (CG - beta S_i) P_i + (KG - S_i) Q_i = FG_i + G^T W chi_i T0,   S_i = G^T W chi_i D,
    P_i = p + h sum_j a_ij A_j,   Q_i = q + h c_i p + h^2 sum_j (a^2)_ij A_j,

and iterates on chi_i (the slack nodes of the stages' Q_i) until it repeats: the Newton method of
the piecewise-linear system, exact once the sets are right. MG, CG, KG, D and T0 are frozen at the
step's midpoint (the ``freeze_steps=1`` of the linear path), FG at each stage time; the new state is
the last stage (stiffly accurate). L-stability damps the unresolved rope modes, which a snapping
rope excites. A step that starts taut is first tried as the linear one, decoupled through the Radau
matrix's eigenvectors a = T diag(lam) T^-1 with the inverses of MG + h lam CG + h^2 lam^2 KG formed for
a whole chunk of steps at once; it stands when no stage has a slack node (then it is the coupled
system's answer for empty sets), which is most steps.
"""

from __future__ import annotations

import numpy as np

from ..model.rope import axial_force
from .common import SimulationError, drive_on, map_size, scaled_inverse, steps_and_storage
from .tableau import RADAU_A, RADAU_A2, RADAU_C, RADAU_LAM_C, RADAU_LAM_R, RADAU_T, RADAU_TINV

#: The most active-set iterations of one step before it is halved; the sets settle after 1-3 in practice.
MAX_ITERATIONS = 12
#: The most halvings of one step: a step over which the rope snaps taut may need its waves resolved for
#: the active sets to settle (a step of h / 2^k has the rope's mass dominate its stiffness there).
MAX_HALVINGS = 10
#: About this many steps' matrices are evaluated together (one CasADi map call per chunk of blocks).
CHUNK_STEPS = 1024


def integrate_radau_slack(model, p, phys, grid, q0, qd0, dt, first, progress=None):
    """Integrate the tension-only reduced ODE on ``grid`` with steps no longer than ``dt``, MG, CG, KG and
    the slack rows frozen over the blocks of steps starting at ``first`` (the linear path's blocks,
    :func:`hoist_ocp.simulation.radau.frozen_blocks`; the last entry the step count); returns the
    independent coordinates and velocities at the output times, and statistics (``newton_iterations``
    the total of the active-set iterations, ``slack_steps`` the steps with a slack node)."""
    t_start, h, interval, grid_of_step_end, Q, Pv = steps_and_storage(grid, dt, q0, qd0)
    rows = SlackRows(model, p)
    y = np.stack([Q[0], Pv[0]])
    counts = np.zeros(2, dtype=int)
    b0 = 0
    while b0 < first.size - 1:
        b1 = min(first.size - 1, max(b0 + 1, int(np.searchsorted(first, first[b0] + CHUNK_STEPS, side="right")) - 1))
        chunk = ChunkMatrices(model, p, phys, grid, t_start, h, interval, first[b0:b1 + 1])
        for b in range(b1 - b0):
            step = StageSystem(*chunk.frozen(b), rows.at(chunk.length[b]))
            for k in range(first[b0 + b], first[b0 + b + 1]):
                y, iterations, slack = chunk.advance(step, b, k, y)
                if iterations < 0:
                    raise SimulationError(f"the slack rope's active-set iteration did not settle in {MAX_ITERATIONS} "
                                          f"iterations on steps halved {MAX_HALVINGS} times",
                                          t_reached=float(t_start[k]), status="NEWTON")
                counts += (iterations, slack)
                if grid_of_step_end[k] >= 0:
                    Q[grid_of_step_end[k]], Pv[grid_of_step_end[k]] = y
        if not np.all(np.isfinite(y)):
            raise SimulationError("fixed-step state is not finite", t_reached=float(t_start[first[b0]]),
                                  status="NONFINITE")
        if progress is not None:
            last = first[b1] - 1
            progress(float(t_start[last] + h[last]), float(grid.t[-1]))
        b0 = b1
    stats = {"steps": int(t_start.size), "dt_max": float(h.max()), "step_loop": "numpy",
             "newton_iterations": int(counts[0]), "slack_steps": int(counts[1])}
    return Q[grid.output], Pv[grid.output], stats


class ChunkMatrices:
    """The frozen matrices of a chunk of blocks (``first``: their first steps and the end), at each
    block's midpoint, the inverses of the decoupled stage systems per block, and FG at every stage
    time of the chunk's steps."""

    def __init__(self, model, p, phys, grid, t_start, h, interval, first):
        self.model, self.p, self.phys, self.grid = model, p, phys, grid
        self.t_start, self.h, self.interval, self.s0 = t_start, h, interval, int(first[0])
        starts, lasts = first[:-1], first[1:] - 1
        tm = 0.5 * (t_start[starts] + t_start[lasts] + h[lasts])
        mid = drive_on(p, grid, interval[starts], tm)
        self.length, self.hb = mid[0], h[starts]
        self.MG, self.CG, self.KG = model.evaluate("reduced", *mid, phys[:, None], chunk=map_size(starts.size))
        s0, s1 = int(first[0]), int(first[-1])
        ts = (t_start[s0:s1, None] + RADAU_C[None, :] * h[s0:s1, None]).ravel()
        stage = drive_on(p, grid, np.repeat(interval[s0:s1], 3), ts)
        self.FG = model.evaluate("forcing", *stage, phys[:, None])[0].reshape(s1 - s0, 3, -1)
        hh = self.hb[:, None, None]
        self.inverses = (scaled_inverse(self.MG + hh * RADAU_LAM_R * self.CG + hh**2 * RADAU_LAM_R**2 * self.KG),
                         scaled_inverse(self.MG + hh * RADAU_LAM_C * self.CG + hh**2 * RADAU_LAM_C**2 * self.KG))

    def frozen(self, b):
        """(MG, CG, KG, h) of block ``b``."""
        return self.MG[b], self.CG[b], self.KG[b], self.hb[b]

    def advance(self, step, b, k, y):
        """Step ``k`` (of block ``b``) from y: taut as the linear rope's when it stays taut, else by
        :meth:`StageSystem.advance`; (new y, active-set iterations, whether a node was slack)."""
        FG = self.FG[k - self.s0]
        taut = step.taut(y, FG, self.inverses[0][b], self.inverses[1][b])
        if taut is not None:
            return taut, 1, False
        forcing = StageForcing(self.model, self.p, self.phys, self.grid, self.interval[k])
        return step.advance(y, float(self.t_start[k]), FG, forcing)


class SlackRows:
    """The slack quadrature in the independent coordinates: G = Bu + (Q23 / Q1) Bth and the weights;
    :meth:`at` gives (G, W, D, T0) at a cable length (D = (Q1 / l) G, T0 the static tension there)."""

    def __init__(self, model, p):
        self.nodes, self.weights, bu, bth = model.slack_rows()
        self.G = bu + (p.Q23 / p.Q1) * bth
        self.p = p

    def at(self, length):
        p = self.p
        T0 = axial_force(p.m, p.rho1, p.g, p.Q1, p.Q23, length, 0.0, 0.0, self.nodes)  # the static tension
        return self.G, self.weights, (p.Q1 / length) * self.G, T0, p.rayleigh_beta


class StageForcing:
    """FG at the stage times of a halved step (the model's ``forcing``, on the step's profile piece)."""

    def __init__(self, model, p, phys, grid, interval):
        self.model, self.p, self.phys, self.grid, self.interval = model, p, phys, grid, interval

    def __call__(self, t0, h):
        ts = t0 + RADAU_C * h
        drive = drive_on(self.p, self.grid, np.full(3, self.interval), ts)
        return self.model.evaluate("forcing", *drive, self.phys[:, None])[0][..., 0]


class StageSystem:
    """Radau IIA steps of the tension-only rope (module docstring) with MG, CG, KG and the slack rows
    frozen: the linear stage matrix built once per step length, the slack sets' corrections added per
    active-set iteration; a step whose sets do not settle is done as two of half the length."""

    def __init__(self, MG, CG, KG, h, slack_rows):
        self.MG, self.CG, self.KG, self.h = MG, CG, KG, h
        self.G, self.W, self.D, self.T0, self.beta = slack_rows
        self.linear = {}

    def taut(self, y, FG, inv_r, inv_c):
        """The step from y = (q, p) as the linear rope's, through the decoupled stage systems (``inv_r``,
        ``inv_c`` the inverses for the real and the complex eigenvalue): the new y, or None when a
        node is slack at the start or at a stage."""
        q, p = y
        if np.any(self.T0 + self.D @ q < 0):
            return None
        h = self.h
        Q0 = q[None, :] + h * RADAU_C[:, None] * p[None, :]
        r = FG - (self.CG @ p)[None, :] - Q0 @ self.KG.T
        rt = RADAU_TINV @ r                                   # (3, n) in the eigenbasis
        w0, w1 = inv_r @ rt[0].real, inv_c @ rt[1]
        A = (RADAU_T @ np.stack([w0, w1, np.conj(w1)])).real  # the stage accelerations
        Qs = Q0 + h * h * RADAU_A2 @ A
        if np.any(self.T0[None, :] + Qs @ self.D.T < 0):
            return None
        return np.stack([Qs[2], p + h * RADAU_A[2] @ A])

    def advance(self, y, t0, FG, forcing, h=None, depth=0):
        """The step of length ``h`` (default the system's) from y = (q, p) at t0, FG at its stage times:
        (new y, active-set iterations (of all halves) or -1 when they do not settle, whether a node
        was slack)."""
        h = self.h if h is None else h
        new, iterations, slack = self.solve(y, FG, h)
        if iterations > 0 or depth >= MAX_HALVINGS:
            return new, iterations, slack
        total = MAX_ITERATIONS
        for half in range(2):
            start = t0 + 0.5 * h * half
            y, iterations, slack_half = self.advance(y, start, forcing(start, 0.5 * h), forcing, 0.5 * h, depth + 1)
            if iterations < 0:
                return y, -1, True
            total, slack = total + iterations, slack or slack_half
        return y, total, slack

    def solve(self, y, FG, h):
        """One step of length h from y = (q, p): (new y, active-set iterations or -1 when they do not
        settle in :data:`MAX_ITERATIONS`, whether a node was slack)."""
        q, p = y
        Q0 = q[None, :] + h * RADAU_C[:, None] * p[None, :]          # stages without the accelerations
        chi = np.repeat((self.T0 + self.D @ q < 0)[None, :], 3, axis=0)
        for iteration in range(1, MAX_ITERATIONS + 1):
            A = self._accelerations(Q0, p, chi, FG, h)
            Qs = Q0 + h * h * RADAU_A2 @ A
            new = self.T0[None, :] + Qs @ self.D.T < 0
            if np.array_equal(new, chi):
                Ps = p[None, :] + h * RADAU_A @ A
                return np.stack([Qs[2], Ps[2]]), iteration, bool(chi.any())
            chi = new
        return y, -1, True

    def _linear(self, h):
        if h not in self.linear:
            self.linear[h] = (np.kron(np.eye(3), self.MG) + h * np.kron(RADAU_A, self.CG)
                              + h * h * np.kron(RADAU_A2, self.KG))
        return self.linear[h]

    def _accelerations(self, Q0, p, chi, FG, h):
        """The stage accelerations (3, n) for the slack sets ``chi`` (3, nodes)."""
        n = self.MG.shape[0]
        J = self._linear(h).copy()
        # the slack force's weight in stage i's row from stage j's accelerations: beta h a_ij + h^2 (a^2)_ij
        couple = self.beta * h * RADAU_A + h * h * RADAU_A2
        r = FG - (self.CG @ p)[None, :] - Q0 @ self.KG.T
        for i in range(3):
            if not chi[i].any():
                continue
            w = self.W * chi[i]
            S = (self.G.T * w) @ self.D
            for j in range(3):
                J[i * n:(i + 1) * n, j * n:(j + 1) * n] -= couple[i, j] * S
            r[i] += self.G.T @ (w * (self.T0 + self.D @ (Q0[i] + self.beta * p)))
        d = 1.0 / np.sqrt(np.abs(np.diag(J)))  # the coordinates' scales span ~10 decades
        x = np.linalg.solve(J * d[:, None] * d[None, :], d * r.ravel())
        return (d * x).reshape(3, n)
