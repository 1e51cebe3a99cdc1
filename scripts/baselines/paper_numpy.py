"""Baseline: the paper's model written by hand in plain numpy/scipy, as a user without hoist_ocp would.

The matrices of Section 2.1 (with the two index corrections pinned in tests/test_model.py, the
torsional transport terms dropped as in the paper, plus the sheave-excitation forcing, which the paper leaves
out), the null-space reduction of Section 2.2 with the regular partition (u1, theta1, first guide
modes), and two integrators: ``scipy.integrate.solve_ivp`` (LSODA or BDF, analytic Jacobian) and a
fixed-step implicit trapezoid (one linear solve per step). Everything is vectorised where it can be.
"""

import math

import numpy as np
import scipy.integrate
import scipy.linalg


class PaperModel:
    """M, C, K, F of the paper (Section 2.1) and the reduced Eq. (19), assembled with numpy."""

    def __init__(self, p, n, quad=200):
        self.p, self.n = p, n
        x, w = np.polynomial.legendre.leggauss(quad)
        x, w = 0.5 * (x + 1), 0.5 * w
        k = (2 * np.arange(1, n + 1) - 1) * np.pi / 2
        U, dU = math.sqrt(2) * np.sin(np.outer(x, k)), math.sqrt(2) * k * np.cos(np.outer(x, k))
        kg = np.arange(1, n + 1) * np.pi
        dW = math.sqrt(2) * kg * np.cos(np.outer(x, kg))

        def I(a, b, wt=1.0):
            return (a * (w * wt)[:, None]).T @ b

        self.A, self.Ap = I(U, U), I(dU, dU)
        self.B = I(U, dU, 1 - x)              # int (1 - xi) U_i U_j'
        self.D, self.E = I(dU, dU, (1 - x) ** 2), I(dU, U, x)
        self.iU, self.iU1, self.idU = U.T @ w, dU.T @ (w * (1 - x)), dU.T @ w
        self.Kg = [I(dW, dW, p_T) / p.L for p_T in (p.Tb1 + p.rho2 * p.g * p.L * (1 - x),
                                                      p.Tb2 + p.rho2 * p.g * p.L * (1 - x))]
        self.U1 = math.sqrt(2) * np.sin(k)
        self.kg = kg
        N = 4 * n + 2
        self.N = N
        self.iu, self.it, self.iy1, self.iy2 = (slice(j * n, (j + 1) * n) for j in range(4))
        self.u1, self.th1 = 4 * n, 4 * n + 1
        self.dep = [self.u1, self.th1, 2 * n, 3 * n]
        self.ind = [i for i in range(N) if i not in self.dep]
        M = np.zeros((N, N))
        M[self.iy1, self.iy1] = M[self.iy2, self.iy2] = p.rho2 * p.L * np.eye(n)
        M[self.u1, self.u1], M[self.th1, self.th1] = p.m, p.J
        self.M_const = M

    def matrices(self, l, v, a, ed, edd):
        p = self.p
        M = self.M_const.copy()
        M[self.iu, self.iu] = p.rho1 * l * self.A
        M[self.it, self.it] = p.J1 * l * self.A
        C = np.zeros_like(M)
        C[self.iu, self.iu] = p.rho1 * v * (self.B.T - self.B + self.A).T  # paper's, as a row-equation matrix
        K = np.zeros_like(M)
        K[self.iu, self.iu] = p.Q1 / l * self.Ap + p.rho1 * a * self.B - p.rho1 * v**2 / l * self.D
        K[self.iu, self.it] = K[self.it, self.iu] = p.Q23 / l * self.Ap
        K[self.it, self.it] = p.Q4 / l * self.Ap
        K[self.iy1, self.iy1], K[self.iy2, self.iy2] = self.Kg
        F = np.zeros(self.N)
        w_ = v + ed
        F[self.iu] = (p.rho1 * v * w_ * self.iU1 - p.rho1 * (v * w_ + l * (a + edd)) * self.iU
                      + p.rho1 * l * p.g * self.iU - (p.m * p.g * self.idU + p.rho1 * p.g * l * self.iU1))
        F[self.u1] = p.m * (p.g - a - edd)
        return M, C, K, F

    def phi(self, l, v, a):
        """Phi, Phi', Phi'' of q = Phi q_i (closed form: W(l/L) and its l-derivatives)."""
        p, n = self.p, self.n
        s = l / p.L
        W = math.sqrt(2) * np.sin(self.kg * s)
        dW = math.sqrt(2) * self.kg / p.L * np.cos(self.kg * s)
        ddW = -math.sqrt(2) * (self.kg / p.L) ** 2 * np.sin(self.kg * s)
        lam = p.lam
        out = []
        for Wv, d in ((W, 0), (dW, 1), (ddW, 2)):
            Phi = np.zeros((self.N, len(self.ind)))
            if d == 0:
                for col, i in enumerate(self.ind):
                    Phi[i, col] = 1.0
            # u1 = U1 . q_u ; theta1 = lam U1 . q_theta
            # y1_1 = (a theta1 - sum_{j>1} W_j y1_j) / W_1 ; y2_1 = (-b theta1 - sum W_j y2_j) / W_1
            out.append(Phi)
        idx = {i: c for c, i in enumerate(self.ind)}
        Phi, dPhi, ddPhi = out
        for j in range(n):
            Phi[self.u1, idx[j]] = self.U1[j]
            Phi[self.th1, idx[n + j]] = lam * self.U1[j]
        # guide rows: y_1 = r(l) . (stuff), r = c / W1; differentiate the ratios in l
        W1, dW1, ddW1 = W[0], dW[0], ddW[0]
        inv, dinv = 1 / W1, -dW1 / W1**2
        ddinv = 2 * dW1**2 / W1**3 - ddW1 / W1**2
        for row, blk, sign, arm in ((2 * n, self.iy1, 1, p.a), (3 * n, self.iy2, -1, p.b)):
            for j in range(1, n):  # other guide modes of the same cable
                c = idx[blk.start + j]
                f, df, ddf = -W[j], -dW[j], -ddW[j]
                Phi[row, c] = f * inv
                dPhi[row, c] = df * inv + f * dinv
                ddPhi[row, c] = ddf * inv + 2 * df * dinv + f * ddinv
            for j in range(n):  # through theta1 = lam U1 . q_theta
                c = idx[n + j]
                base = sign * arm * lam * self.U1[j]
                Phi[row, c] = base * inv
                dPhi[row, c] = base * dinv
                ddPhi[row, c] = base * ddinv
        return Phi, dPhi * v, ddPhi * v**2 + dPhi * a

    def reduced(self, l, v, a, ed, edd):
        M, C, K, F = self.matrices(l, v, a, ed, edd)
        Phi, Phid, Phidd = self.phi(l, v, a)
        PtM = Phi.T @ M
        return (PtM @ Phi, 2 * PtM @ Phid + Phi.T @ C @ Phi,
                PtM @ Phidd + Phi.T @ C @ Phid + Phi.T @ K @ Phi, Phi.T @ F)


def drive(prof, p, t):
    l, v, a, _ = prof.evaluate(t)
    w = p.e_omega
    return float(l), float(v), float(a), p.e_amp * w * math.cos(w * t), -p.e_amp * w**2 * math.sin(w * t)


def _pieces(prof, t_end):
    cuts = [b for b in prof.breaks if 0 < b < t_end]
    return list(zip([0.0] + cuts, cuts + [t_end]))


def solve_ivp_baseline(model, prof, t_end, t_out, method="LSODA", rtol=1e-6, atol=1e-9):
    """First-order form y' = A(t) y + b(t) with the analytic Jacobian A(t), piecewise."""
    Ni = len(model.ind)
    p = model.p

    def sys(t):
        MG, CG, KG, FG = model.reduced(*drive(prof, p, t))
        Minv = np.linalg.inv(MG)
        A = np.block([[np.zeros((Ni, Ni)), np.eye(Ni)], [-Minv @ KG, -Minv @ CG]])
        return A, np.concatenate([np.zeros(Ni), Minv @ FG])

    def rhs(t, y):
        A, b = sys(t)
        return A @ y + b

    y = np.zeros(2 * Ni)
    out, nfev, njev = [], 0, 0
    for t0, t1 in _pieces(prof, t_end):
        last = t1 >= t_end
        te = t_out[(t_out >= t0) & ((t_out <= t1) if last else (t_out < t1))]
        evals = np.union1d(te, [t1])  # the piece's end carries the state over the breakpoint
        sol = scipy.integrate.solve_ivp(rhs, (t0, t1), y, method=method, t_eval=evals, rtol=rtol, atol=atol,
                                        jac=lambda t, y: sys(t)[0])
        if not sol.success:
            raise RuntimeError(sol.message)
        keep = np.isin(sol.t, te)
        out.append(sol.y.T[keep])
        y = sol.y[:, -1]
        nfev += sol.nfev
        njev += sol.njev
    return np.vstack(out)[:, :Ni], {"nfev": nfev, "njev": njev}


def trapezoid_baseline(model, prof, t_end, dt):
    """Implicit trapezoid (second order, A-stable) on (q_i, p_i) with matrices at the step ends."""
    Ni = len(model.ind)
    p = model.p
    q, v_ = np.zeros(Ni), np.zeros(Ni)
    ts, qs = [0.0], [q.copy()]
    for t0, t1 in _pieces(prof, t_end):
        nsteps = max(1, int(math.ceil((t1 - t0) / dt - 1e-9)))
        h = (t1 - t0) / nsteps
        t = t0
        MG0, CG0, KG0, FG0 = model.reduced(*drive(prof, p, t0 + 1e-12))
        a_ = np.linalg.solve(MG0, FG0 - CG0 @ v_ - KG0 @ q)
        for _ in range(nsteps):
            tn = t + h
            MG, CG, KG, FG = model.reduced(*drive(prof, p, tn - 1e-12))
            # q+ = q + h/2 (v + v+), v+ = v + h/2 (a + a+), MG a+ + CG v+ + KG q+ = FG
            S = MG + h / 2 * CG + h * h / 4 * KG
            rhs = FG - CG @ (v_ + h / 2 * a_) - KG @ (q + h * v_ + h * h / 4 * a_)
            a_new = scipy.linalg.solve(S, rhs, check_finite=False)
            v_new = v_ + h / 2 * (a_ + a_new)
            q = q + h / 2 * (v_ + v_new)
            v_, a_, t = v_new, a_new, tn
            ts.append(t)
            qs.append(q.copy())
    return np.array(ts), np.array(qs)
