"""The symbolic hoist model against the paper's closed-form matrices and exact mechanics."""

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

import hoist_ocp as ho
from hoist_ocp.analysis import modal_analysis, quasi_static_u1
from hoist_ocp.model import build_model, model_for, physical_vector
from hoist_ocp.model.modes import Basis, gauss_legendre, quadrature_points_for


def _integrals(basis, npts=600):
    """Reference integrals of the paper's Section 2.1 by an independent 600-point rule."""
    x, w = gauss_legendre(npts)
    U, dU = basis.values(x), basis.slopes(x)

    def I(f, g, weight=1.0):
        return (f * (w * weight)[:, None]).T @ g

    return {
        "A": I(U, U), "Ap": I(dU, dU),
        "B": I(U, dU, 1 - x),             # B_ij = int (1 - xi) U_i U_j'
        "D": I(dU, dU, (1 - x) ** 2),
        "E": I(dU, U, x),                 # E_ij = int xi U_i' U_j  (the paper's extra v^2/l term)
        "intU": U.T @ w, "intU1": dU.T @ (w * (1 - x)), "intdU": dU.T @ w,
    }


def close(actual, desired, rel=1e-11, scale=None):
    """Equal to round-off relative to the size of the matrix (entries span 12 decades)."""
    desired = np.asarray(desired)
    scale = np.abs(desired).max() if scale is None else scale
    np.testing.assert_allclose(actual, desired, rtol=0, atol=rel * max(scale, 1e-300))


@pytest.fixture(scope="module")
def paper():
    """The paper's model as printed (its basis, Eq. 12), against its Section 2.1 matrices."""
    return ho.load_model("paper", basis="paper")


@pytest.mark.parametrize("l, v, a, ed, edd", [(100.0, 6.0, 2.0, 0.0, 0.0), (37.0, -4.0, -1.5, 0.02, -0.3)])
def test_matrices_against_paper_section_2_1(paper, l, v, a, ed, edd):
    p = paper
    model = build_model(p.n, "paper")
    M, C, K, F, G = (np.asarray(x) for x in model.matrices(l, v, a, ed, edd, physical_vector(p)))
    b = model.layout.blocks
    R = _integrals(model.cable_basis)
    A, Ap, B, D, E = R["A"], R["Ap"], R["B"], R["D"], R["E"]
    uu, tt, y1, y2 = b["u"], b["theta"], b["y1"], b["y2"]
    iu1, it1 = model.layout.index("u1"), model.layout.index("theta1")
    # --- M: exactly the paper's
    close(M[uu, uu], p.rho1 * l * A)
    close(M[tt, tt], p.J1 * l * A)
    close(M[y1, y1], p.rho2 * p.L * np.eye(p.n))
    close(M[y2, y2], p.rho2 * p.L * np.eye(p.n))
    assert M[iu1, iu1] == pytest.approx(p.m) and M[it1, it1] == pytest.approx(p.J)
    # --- C: the paper prints the transpose of what the Lagrangian gives (its skew part flips sign)
    C_paper_uu = p.rho1 * v * (B.T - B + A)
    close(C[uu, uu], C_paper_uu.T)
    # torsional transport terms, dropped by the paper (C_tt = 0 there)
    close(C[tt, tt], p.J1 * v * (A + B - B.T))
    # --- K: Lagrangian vs paper
    K_paper_uu = p.Q1 / l * Ap + p.rho1 * a * B.T + p.rho1 * v**2 / l * (E - D)
    K_lagrange_uu = p.Q1 / l * Ap + p.rho1 * a * B - p.rho1 * v**2 / l * D
    close(K[uu, uu], K_lagrange_uu)
    # pinned difference: the a-term's index order, and no rho1 v^2/l int xi U'U term
    close(K[uu, uu] - K_paper_uu, p.rho1 * a * (B - B.T) - p.rho1 * v**2 / l * E, scale=np.abs(K_paper_uu).max())
    close(K[uu, tt], p.Q23 / l * Ap)
    close(K[tt, uu], p.Q23 / l * Ap)
    close(K[tt, tt], p.Q4 / l * Ap + p.J1 * a * B - p.J1 * v**2 / l * D)
    W = Basis("sine", p.n)
    x, w = gauss_legendre(600)
    for blk, Tb in ((y1, p.Tb1), (y2, p.Tb2)):
        tension = Tb + p.rho2 * p.g * p.L * (1 - x)
        close(K[blk, blk], (W.slopes(x) * (w * tension)[:, None]).T @ W.slopes(x) / p.L)
    # --- F: the paper's, plus the sheave-excitation terms (zero when ed = edd = 0)
    w_ = v + ed
    F_paper_u = (p.rho1 * v**2 * (R["intU1"] - R["intU"]) + p.rho1 * l * (p.g - a) * R["intU"]
                 - (p.m * p.g * R["intdU"] + p.rho1 * p.g * l * (R["intU1"])))
    F_exc_u = -p.rho1 * (v * ed + l * edd) * R["intU"] + p.rho1 * v * ed * R["intU1"]
    np.testing.assert_allclose(F[uu, 0], F_paper_u + F_exc_u, rtol=1e-10, atol=1e-7)
    assert F[iu1, 0] == pytest.approx(p.m * (p.g - a - edd))
    assert np.all(F[tt, 0] == 0) and F[it1, 0] == 0
    del w_
    # --- G: Eq. (10)
    U1 = model.cable_basis.values([1.0])[0]
    Wl = W.values([l / p.L])[0]
    G_expected = np.zeros_like(G)
    G_expected[0, uu], G_expected[0, iu1] = U1, -1
    G_expected[1, tt], G_expected[1, it1] = p.lam * U1, -1
    G_expected[2, y1], G_expected[2, it1] = Wl, -p.a
    G_expected[3, y2], G_expected[3, it1] = Wl, p.b
    np.testing.assert_allclose(G, G_expected, atol=1e-14)


@pytest.mark.parametrize("kind, n, rel", [("quarter_sine+linear", 10, 2e-12), ("quarter_sine", 40, 2e-13),
                                           ("sine", 80, 2e-13)])
def test_quadrature_rule_is_converged(kind, n, rel):
    """The package's rule (quadrature_points_for) equals a rule twice as long to round-off (the
    orthonormalised static shape is a difference of O(1) terms ~400x its size at n = 10)."""
    basis = Basis(kind, n)
    npts = quadrature_points_for(basis.max_wavenumber)
    R1, R2 = _integrals(basis, npts), _integrals(basis, 2 * npts)
    for key in ("A", "Ap", "B", "D", "E"):
        close(R1[key], R2[key], rel=rel)


def test_proportional_coefficients_are_combined_exactly():
    """combine_proportional sums the matrices of coefficients that are constant multiples of each
    other (v^2 / l and -2 v^2 / l), keeps the others apart (v, v^2 / l + 1), and the combined sum
    equals the term-by-term one."""
    from hoist_ocp.model.modes import combine_proportional

    v, l = ca.SX.sym("v"), ca.SX.sym("l")
    rng = np.random.default_rng(2)
    mats = [rng.standard_normal((3, 3)) for _ in range(4)]
    coeffs = [v**2 / l, -2 * v**2 / l, v, v**2 / l + 1]
    combined = combine_proportional(list(zip(coeffs, mats)))
    assert len(combined) == 3
    fn = ca.Function("f", [v, l], [sum(c * ca.DM(m) for c, m in zip(coeffs, mats)),
                                   sum(c * ca.DM(m) for c, m in combined)])
    direct, grouped = (np.asarray(x) for x in fn(0.7, 3.1))
    np.testing.assert_allclose(grouped, direct, rtol=1e-14, atol=1e-14 * np.abs(direct).max())


def test_enriched_basis_is_orthonormal_and_spans_xi():
    basis = Basis("quarter_sine+linear", 10)
    R = _integrals(basis)
    close(R["A"], np.eye(basis.size), rel=1e-11)
    x = np.linspace(0, 1, 7)
    V = basis.values(x)
    np.testing.assert_allclose(V @ np.linalg.lstsq(V, x, rcond=None)[0], x, atol=1e-10)
    assert basis.slopes([1.0])[0][0] != 0.0 and np.allclose(basis.slopes([1.0])[0][1:], 0.0, atol=1e-12)


@pytest.mark.parametrize("basis", ["paper", "enriched"])
@pytest.mark.parametrize("lam", [0.0, 1e-5, 0.5, 1.0])
def test_nullspace_partition_is_regular_for_every_swivel(lam, basis):
    p = ho.load_model("paper", lam=lam, basis=basis)
    model = model_for(p)
    for l in (4.0, 120.0, 244.0):
        Phi = np.asarray(model.nullspace(l, 1.0, 0.5, 0.0, 0.0, physical_vector(p))[0])
        G = np.asarray(model.matrices(l, 1.0, 0.5, 0.0, 0.0, physical_vector(p))[4])
        assert np.all(np.isfinite(Phi))
        assert np.abs(G @ Phi).max() < 1e-13
        assert np.linalg.matrix_rank(Phi) == model.n_reduced


def _tip_mass_bar(p, l, count):
    """Exact longitudinal frequencies (Hz) of a bar fixed at the top with a tip mass."""
    r = p.rho1 * l / p.m
    c = np.sqrt(p.Q1 / p.rho1)
    betas = [brentq(lambda b: b * np.tan(b) - r, k * np.pi + 1e-12, k * np.pi + np.pi / 2 - 1e-12)
             for k in range(count)]
    return np.array(betas) * c / l / (2 * np.pi)


def _longitudinal(p, l, count):
    f, _, dominant = modal_analysis(p, l)
    return np.array([fi for fi, d in zip(f, dominant) if d in ("u", "u1")][:count])


@pytest.mark.slow
def test_tip_mass_bar_paper_basis_converges_slowly():
    errs = []
    for n in (5, 10, 20, 40):
        p = ho.load_model("paper", Q23=0.0, n=n, basis="paper")
        errs.append(_longitudinal(p, 100.0, 1)[0] / _tip_mass_bar(p, 100.0, 1)[0] - 1)
    errs = np.array(errs)
    # O(1/n): 1.0 % high at n = 10 halves with each doubling of n
    assert errs[1] == pytest.approx(0.0101, abs=0.0005)
    np.testing.assert_allclose(errs[:-1] / errs[1:], 2.0, rtol=0.05)


def test_tip_mass_bar_enriched_basis_reaches_frequency_equation():
    p = ho.load_model("paper", Q23=0.0, n=10, basis="enriched")
    for l in (20.0, 100.0, 240.0):
        f, ex = _longitudinal(p, l, 3), _tip_mass_bar(p, l, 3)
        assert abs(f[0] / ex[0] - 1) < 1e-6
        assert abs(f[1] / ex[1] - 1) < 1e-5
    p5 = ho.load_model("paper", Q23=0.0, n=5, basis="enriched")
    assert abs(_longitudinal(p5, 100.0, 1)[0] / _tip_mass_bar(p5, 100.0, 1)[0] - 1) < 1e-9


@pytest.mark.parametrize("basis, rtol", [("enriched", 1e-5), ("paper", 0.05)])
def test_static_stretch_under_constant_acceleration(basis, rtol):
    """u1 = -a (m l + rho1 l^2 / 2) / Q_eff: Q_eff = Q1 (Q23 = 0) or Q1 - Q23^2/Q4 (free swivel)."""
    a = 1.3
    for l in (30.0, 200.0):
        p = ho.load_model("paper", Q23=0.0, basis=basis)
        exact = -a * (p.m * l + p.rho1 * l**2 / 2) / p.Q1
        assert quasi_static_u1(p, l, a) == pytest.approx(exact, rel=rtol)
        p0 = ho.load_model("paper", lam=0.0, basis=basis)
        exact0 = -a * (p0.m * l + p0.rho1 * l**2 / 2) / (p0.Q1 - p0.Q23**2 / p0.Q4)
        assert quasi_static_u1(p0, l, a) == pytest.approx(exact0, rel=rtol)


@pytest.mark.parametrize("basis", ["paper", "enriched"])
def test_energy_conserved_at_fixed_length(basis):
    """v = a = 0, no excitation: T + V is constant along an IDAS trajectory (1e-8 relative)."""
    p = ho.load_model("paper", n=4, e_amp=0.0, lam=0.5, basis=basis)
    l = 60.0
    model = model_for(p)
    phys = physical_vector(p)
    _, shapes, _ = modal_analysis(p, l)
    q0 = 0.02 * (shapes[:, 0] + shapes[:, 1] - 0.5 * shapes[:, 2]) / np.abs(shapes[:, 0]).max()
    qd0 = 0.1 * shapes[:, 3] / np.abs(shapes[:, 3]).max()
    prof = ho.profiles.constant_profile(l, 2.0)
    res = ho.simulate(p, prof, t_end=2.0, dt_out=0.05, method="idas", rtol=1e-12, atol=1e-14,
                      initial=(q0, qd0))
    energy = model.energy.map(res.t.size)
    T, V = (np.asarray(x).ravel() for x in energy(res.q.T, res.qd.T, l, 0.0, 0.0, phys))
    E = T + V
    assert np.abs(res.q).max() > 0.01
    assert np.abs(E - E[0]).max() / abs(E[0]) < 1e-8


# --- the guiding cables' static-correction shape (sleeve-load tent) ------------------------------

def _numeric_flexibility(eta, Tb, r, L, npts=60):
    """F(eta) = int_0^eta L / T(e) de by an independent dense rule."""
    x, w = gauss_legendre(npts)
    return float(np.sum(w * eta * L / (Tb + r * (1 - eta * x))))


def test_sleeve_shape_flexibility_and_stiffness():
    from hoist_ocp.model.modes import SleeveShape

    Tb, r, L = 1.5e4, 0.2 * 9.81 * 250.0, 250.0
    for eta in (0.016, 0.4, 0.976):
        assert SleeveShape.flexibility(eta, Tb, r, L) == pytest.approx(_numeric_flexibility(eta, Tb, r, L), rel=1e-12)
        Fs, F1 = _numeric_flexibility(eta, Tb, r, L), _numeric_flexibility(1.0, Tb, r, L)
        assert SleeveShape.stiffness(eta, Tb, r, L) == pytest.approx(1 / Fs + 1 / (F1 - Fs), rel=1e-12)
    # uniform-tension limit: the tent is piecewise linear and kappa = Tb / (L eta (1 - eta))
    assert SleeveShape.stiffness(0.3, Tb, 1e-9, L) == pytest.approx(Tb / (L * 0.3 * 0.7), rel=1e-9)
    eta = np.linspace(0, 1, 11)
    np.testing.assert_allclose(SleeveShape.values(eta, 0.3, Tb, 1e-9, L),
                               np.where(eta <= 0.3, eta / 0.3, (1 - eta) / 0.7), atol=1e-9)


def _sleeve_compliance(p, l):
    """Static deflection at the sleeve of guiding cable 1 per unit sleeve force (m/N), from K."""
    model = model_for(p)
    K = np.asarray(model.matrices(l, 0.0, 0.0, 0.0, 0.0, physical_vector(p))[2])
    G = np.asarray(model.matrices(l, 0.0, 0.0, 0.0, 0.0, physical_vector(p))[4])
    b = model.layout.blocks
    idx = list(range(b["y1"].start, b["y1"].stop)) + list(range(b["s1"].start, b["s1"].stop))
    w = G[2, idx]  # the sleeve constraint's row: y1(l/L) as a function of the guide coordinates
    return w @ np.linalg.solve(K[np.ix_(idx, idx)], w)


@pytest.mark.parametrize("l", [4.0, 120.0, 244.0])
def test_static_correction_makes_sleeve_compliance_exact(l):
    """y(l/L) under a unit sleeve force is 1/kappa for any guide-mode count with the tent; the
    sines alone reach it only as an O(1/n) series (the cause of the creeping bucket torsion)."""
    from hoist_ocp.model.modes import SleeveShape

    p = ho.load_model("paper")
    exact = 1 / SleeveShape.stiffness(l / p.L, p.Tb1, p.rho2 * p.g * p.L, p.L)
    for n_guide in (2, 10):
        q = p.replace(n=4, n_guide=n_guide, guide_basis="sine+static")
        assert _sleeve_compliance(q, l) == pytest.approx(exact, rel=1e-12)
    sines = [_sleeve_compliance(p.replace(n=4, n_guide=k, guide_basis="sine"), l) / exact - 1 for k in (10, 20, 40)]
    assert all(-1 < e < -1e-3 for e in sines)       # too stiff, by a visible margin (68 % at l = 4 m)
    assert abs(sines[2]) < abs(sines[1]) < abs(sines[0])


def test_moving_tent_kinetic_energy_against_finite_differences():
    """The guides' kinetic energy with a moving sleeve (v != 0), from the model's energy Function,
    against 1/2 rho2 L int ydot^2 with ydot from a central difference of y(eta; l(t)) in time."""
    from hoist_ocp.model.modes import SleeveShape

    p = ho.load_model("paper", n=3, n_guide=4)
    model, phys = model_for(p), physical_vector(p)
    b = model.layout.blocks
    rng = np.random.default_rng(3)
    q, qd = np.zeros(model.n_q), np.zeros(model.n_q)
    for name in ("y1", "s1"):
        q[b[name]] = 0.01 * rng.standard_normal(b[name].stop - b[name].start)
        qd[b[name]] = 0.05 * rng.standard_normal(b[name].stop - b[name].start)
    l, v, h = 90.0, 5.0, 1e-5
    guide = model.guide_basis
    r = p.rho2 * p.g * p.L

    def y(eta, t):  # guide 1 at time t, coordinates moving with qd, the sleeve with v
        coords = q[b["y1"]] + t * qd[b["y1"]]
        c = q[b["s1"]][0] + t * qd[b["s1"]][0]
        return guide.values(eta) @ coords + c * SleeveShape.values(eta, (l + v * t) / p.L, p.Tb1, r, p.L)

    x, w = gauss_legendre(200)
    total = 0.0
    eta_s = l / p.L
    for lo, width in ((0.0, eta_s), (eta_s, 1 - eta_s)):
        eta = lo + width * x
        ydot = (y(eta, h) - y(eta, -h)) / (2 * h)
        total += 0.5 * p.rho2 * p.L * width * np.sum(w * ydot**2)
    T_all = float(model.energy(q, qd, l, v, 0.0, phys)[0])
    T_rest = float(model.energy(np.zeros(model.n_q), np.zeros(model.n_q), l, v, 0.0, phys)[0])
    assert T_all - T_rest == pytest.approx(total, rel=1e-7)


def test_sleeve_moment_rates_are_the_derivatives_of_the_moments():
    """sleeve_moments' rates (Leibniz' rule with the jumps at the kink) equal the exact
    derivative of its quadrature in l (AD through the moving nodes), for both preloads, several
    sleeve positions and raising (v < 0)."""
    from hoist_ocp.model.hoist import sleeve_moments, sleeve_quadrature

    p = ho.load_model("paper", n=3, n_guide=6)
    guide = model_for(p).guide_basis
    l, v = ca.SX.sym("l"), ca.SX.sym("v")
    phys = ca.SX.sym("phys", len(ho.PHYSICAL_PARAMETERS))
    P = {name: phys[i] for i, name in enumerate(ho.PHYSICAL_PARAMETERS)}
    for Tb in (P["Tb1"], 0.2 * P["Tb2"]):
        values, rates = sleeve_moments(guide, sleeve_quadrature(guide, l / P["L"]), l, v, Tb, P)
        fn = ca.Function("moments", [l, v, phys], [rates, ca.jacobian(values, l) * v])
        for lv, vv in ((4.0, 6.0), (120.0, 5.0), (243.0, -6.0)):
            leibniz, ad = (np.asarray(x).ravel() for x in fn(lv, vv, physical_vector(p)))
            assert np.abs(leibniz - ad).max() <= 1e-10 * np.abs(ad).max(), (lv, vv)


def test_enriched_fields_include_the_tent():
    """SimResult.field('y1') adds the tent, so the sleeve follows a theta1 (the constraint)."""
    p = ho.load_model("paper", n=3)
    r = ho.simulate(p, ho.trapezoid_profile(p), t_end=6.0, method="fixed")
    y1 = r.field("y1", r.l / p.L)
    assert np.abs(r.theta1).max() > 1e-4
    np.testing.assert_allclose(np.diag(y1), p.a * r.theta1, atol=1e-10 * max(1.0, np.abs(r.theta1).max()))
