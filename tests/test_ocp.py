"""The profile optimizer: collocation order, a small OCP checked by re-simulation, limits, raising."""

import logging

import numpy as np
import pytest

import hoist_ocp as ho
from hoist_ocp.cli import main
from hoist_ocp.planning import ocp


@pytest.mark.parametrize("scheme, degree, order", [("radau", 3, 5), ("legendre", 3, 6), ("radau", 2, 3)])
def test_collocation_convergence_order(scheme, degree, order):
    """y' = -y + cos t, y(0) = 0 (exact: (sin t + cos t - e^-t) / 2) on [0, 2] by the package's
    collocation coefficients: the end-point error falls like h^order (2d - 1 Radau, 2d Gauss)."""
    tau, C, D, B = ocp.collocation(degree, scheme)
    exact = 0.5 * (np.sin(2.0) + np.cos(2.0) - np.exp(-2.0))
    errors = []
    for N in (4, 8, 16):
        h, y = 2.0 / N, 0.0
        for k in range(N):
            t = (k + tau[1:]) * h
            # sum_r C[r, j] Z_r = h (-Z_j + cos t_j), Z_0 = y: a linear system for Z_1..Z_d
            A = C[1:, :].T + h * np.eye(degree)
            rhs = h * np.cos(t) - C[0, :] * y
            Z = np.linalg.solve(A, rhs)
            y = D[0] * y + D[1:] @ Z
        errors.append(abs(y - exact))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert rates[-1] == pytest.approx(order, abs=0.3)
    assert B.sum() == pytest.approx(1.0)


@pytest.fixture(scope="module")
def short_trip():
    """A short trip (4 -> 40 m in 12 s), internal model n = 2, coarse grid, no sheave excitation."""
    p = ho.load_model("paper", l_end=40.0, e_amp=0.0, n=4)
    # monotone: 36 iterations here, where adaptive wandered (>100); raising is the other way round.
    # 2 modes and degree 3 keep this fixture at ~15 s (the defaults, 3 and 5, took 71 s);
    # test_raising_and_bad_durations runs the defaults.
    sol = ocp.optimize_profile(p, 12.0, intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone",
                               ocp_modes=2, degree=3, w_u=1.0)
    return p, sol


def test_small_ocp_solves_and_respects_limits(short_trip):
    p, sol = short_trip
    assert sol.stats["success"] and sol.stats["iterations"] > 0
    prof = sol.profile
    assert prof.arrival == pytest.approx(12.0)
    table = ocp.profile_table(prof, 0.01)
    t, l, v, a, jerk = table.T
    assert l[0] == pytest.approx(p.l0) and l[-1] == pytest.approx(p.l_end, abs=1e-6)
    assert abs(v[-1]) < 1e-6 and abs(a[-1]) < 1e-6
    assert v.min() >= -1e-6 and v.max() <= p.v_max + 1e-6
    assert np.abs(a).max() <= p.a_max + 1e-6 and np.abs(jerk).max() <= 5.0 + 1e-6
    assert np.all((l >= p.l0 - 1e-6) & (l <= p.l_end + 1e-6))


def test_inertia_corrections_are_counted(short_trip):
    """stats["regularized_iterations"]: the iterations IPOPT shifted the Hessian in (regularization_size > 0)."""
    from hoist_ocp.planning.transcription import regularized_iterations
    _, sol = short_trip
    count = sol.stats["regularized_iterations"]
    assert isinstance(count, int) and 0 <= count <= sol.stats["iterations"]
    assert regularized_iterations({"iterations": {"regularization_size": [0.0, 1e-4, 0.0, 3.3e-5]}}) == 2
    assert regularized_iterations({"iterations": {"regularization_size": []}}) == 0
    assert regularized_iterations({}) is None


def test_small_ocp_prediction_matches_resimulation(short_trip):
    """The optimum re-simulated with the optimizer's own model: u1 and theta1 at the interval
    nodes agree with the NLP's prediction (the collocation is accurate, not only feasible) to 5 %
    of the peak on this coarse grid (h = 0.3 s; measured 3.2 % for u1, at arrival)."""
    p, sol = short_trip
    p_int = ocp.internal_model_params(p, sol.options)
    res = ho.simulate(p_int, sol.profile, t_end=12.0, method="fixed", dt=0.005)
    pr = sol.predicted
    for name in ("u1", "theta1"):
        sim = np.interp(pr["t"], res.t, getattr(res, name))
        assert np.abs(sim - pr[name]).max() < 0.05 * np.abs(sim).max(), name
    # the same check as the report's column: the torsion peak of the re-simulation against the
    # prediction (the dynamic bounce here is 0.2 mm of ringing between the nodes: not compared)
    internal, predicted = ocp.collocation_check(sol, dt=0.005), ocp.predicted_metrics(sol)
    assert predicted["peak_theta1"] == pytest.approx(internal["peak_theta1"], rel=0.1)
    assert internal["transit_time"] == pytest.approx(12.0)


def test_small_ocp_beats_the_scurve_on_the_converged_model(short_trip):
    p, sol = short_trip
    runs = ocp.verify(p, {"scurve": ho.scurve_profile(p, 5.0, duration=12.0), "optimized": sol.profile}, after=3.0)
    s, o = runs["scurve"]["metrics"], runs["optimized"]["metrics"]
    assert o["peak_theta1"] < s["peak_theta1"] and o["peak_u1_dyn"] < s["peak_u1_dyn"]
    assert o["transit_time"] == pytest.approx(12.0)


@pytest.mark.slow
def test_turning_sheave_optimum_is_predicted_and_beats_the_trapezoid():
    """A turning sheave (D = 0.955 m: 2 Hz at 6 m/s) on the short trip: the NLP's excitation is the
    profile's own (phase 2 (l - l0) / D), so its prediction agrees with the internal model
    re-simulated with the sheave (measured 1.6 % of the peak bounce on this grid, 120 intervals),
    not with the fixed excitation (33 %); the optimum beats the trapezoid on the converged model."""
    p = ho.load_model("paper", l_end=40.0, n=4, excitation="sheave", sheave_diameter=0.955)
    sol = ocp.optimize_profile(p, 12.0, intervals=120, jerk_max=5.0, verbose=False, mu_strategy="monotone",
                               ocp_modes=2, degree=3, w_u=1.0)
    assert sol.stats["success"]
    p_int = ocp.internal_model_params(p, sol.options)
    pr = sol.predicted
    errors = {}
    for excitation in ("sheave", "fixed"):
        res = ho.simulate(p_int.replace(excitation=excitation), sol.profile, t_end=12.0, method="fixed", dt=0.002)
        sim = np.interp(pr["t"], res.t, res.u1)
        errors[excitation] = np.abs(sim - pr["u1"]).max() / np.abs(sim).max()
    assert errors["sheave"] < 0.05 and errors["fixed"] > 0.2, errors
    runs = ocp.verify(p, {"trapezoid": ho.trapezoid_profile(p), "optimized": sol.profile}, after=3.0)
    t, o = runs["trapezoid"]["metrics"], runs["optimized"]["metrics"]
    for name in ("peak_theta1", "peak_u1_dyn", "residual_u1", "residual_theta1"):
        assert o[name] < t[name], name


@pytest.mark.slow
def test_torsion_bound_holds_at_the_solution(short_trip):
    """theta_max bounds |theta1| at the collocation points: at the solution the predicted torsion
    at the nodes stays within it (the bound active: the unbounded optimum's peak is above it), the
    objective rises, and the optimizer's own model re-simulated along the optimum keeps near it."""
    p, sol = short_trip
    peak = np.abs(sol.predicted["theta1"]).max()
    bound = 0.6 * peak
    kw = dict(intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone", ocp_modes=2, degree=3, w_u=1.0)
    capped = ocp.optimize_profile(p, 12.0, theta_max=bound, **kw)
    assert capped.stats["success"]
    assert np.abs(capped.predicted["theta1"]).max() <= bound * (1 + 1e-6)
    assert capped.stats["objective"] > sol.stats["objective"]
    p_int = ocp.internal_model_params(p, capped.options)
    res = ho.simulate(p_int, capped.profile, t_end=12.0, method="fixed", dt=0.005)
    assert np.abs(res.theta1).max() <= 1.1 * bound < peak
    with pytest.raises(ValueError, match="theta_max = 0"):
        ocp.OcpOptions(theta_max=0.0)


@pytest.mark.slow
def test_torsion_bound_declared_stage_by_stage_too():
    """FATROP's stage-by-stage declaration carries the same torsion-bound rows as the block one
    (counted on a two-iteration solve of a small problem with a hold, both declarations)."""
    p = ho.load_model("paper", l_end=40.0, n=3, e_amp=0.0)
    kw = dict(intervals=12, jerk_max=5.0, verbose=False, ocp_modes=2, degree=3, hold=2.0, max_iter=2)

    def constraints(**extra):
        try:
            return ocp.optimize_profile(p, 12.0, **kw, **extra).stats["constraints"]
        except ocp.OcpError as exc:  # two iterations do not converge: the counts are in its stats
            return exc.stats["constraints"]

    free, bounded = constraints(), constraints(theta_max=0.01)
    staged = constraints(theta_max=0.01, derivatives="ad", declaration="stages")
    points = (12 + 2) * 3  # collocation points of the trip (12 intervals of 1 s) and the hold (2)
    assert bounded - free == points and staged == bounded


@pytest.mark.slow
def test_raising_and_bad_durations():
    p = ho.load_model("paper", l0=40.0, l_end=4.0, e_amp=0.0, n=3)
    sol = ocp.optimize_profile(p, 12.0, intervals=30, jerk_max=5.0, verbose=False)  # adaptive: 62 iterations
    t, l, v, a, jerk = ocp.profile_table(sol.profile).T
    assert l[0] == pytest.approx(40.0) and l[-1] == pytest.approx(4.0, abs=1e-6)
    assert v.max() <= 1e-6 and v.min() >= -p.v_max - 1e-6
    with pytest.raises(ho.ProfileError, match="below the minimum") as refused:
        ocp.optimize_profile(p, 3.0, jerk_max=3.0, verbose=False)  # the shortest trip 9.6667 s
    shortest = float(str(refused.value).split("below the minimum ")[1].split(" s")[0])
    assert shortest >= ocp.minimum_duration(p, 3.0) > shortest - 1e-3  # rounded up: the given one is accepted
    with pytest.raises(ho.ProfileError, match=r"below the minimum \d\.\d+e\+\d+ s .* jerk 1e-300"):
        ocp.optimize_profile(p, 3.0, jerk_max=1e-300, verbose=False)
    with pytest.raises(ValueError, match="solver = 'snopt': allowed values are 'ipopt'"):
        ocp.optimize_profile(p, 12.0, solver="snopt")


def test_profile_csv_round_trip(short_trip, tmp_path):
    p, sol = short_trip
    path = tmp_path / "profile.csv"
    ocp.write_profile_csv(path, sol.profile)
    assert path.read_text().splitlines()[0] == "t,l,v,a,jerk"
    back = ho.profile_from_csv(path, p)
    t = np.linspace(0, 12.0, 97)
    np.testing.assert_allclose(back.evaluate(t)[0], sol.profile.evaluate(t)[0], atol=1e-9)


@pytest.mark.slow
def test_cli_optimize(tmp_path):
    from test_cli import run

    out, report, png = tmp_path / "profile.csv", tmp_path / "report.md", tmp_path / "cmp.png"
    small = ["--set", "l_end=40", "--set", "e_amp=0", "--modes", "3", "--intervals", "30", "--jerk-max", "5",
             "--ocp-modes", "2", "--degree", "3", "--hold", "0.8", "--w-hold", "2", "--mu-strategy", "monotone",
             "--tol", "1e-5"]
    r = run("optimize", *small, "--duration", "12", "--out", str(out), "--report", str(report), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    assert out.read_text().splitlines()[0] == "t,l,v,a,jerk"
    assert "ipopt iteration" in r.stderr and "infeasibility" in r.stderr
    text = report.read_text()
    for name in ocp.METRICS:
        assert f"| {name} |" in text
    assert "internal model re-simulated" in text
    assert "0.8 s hold after arrival" in text  # 2 intervals of 0.4 s
    assert png.stat().st_size > 10_000
    r = run("simulate", "--set", "l_end=40", "--modes", "3", "--profile", str(out), "--t-end", "13",
            "--out", str(tmp_path / "run.npz"), "--quiet")
    assert r.returncode == 0, r.stderr
    bad = tmp_path / "bad.csv"
    r = run("optimize", *small, "--duration", "3", "--out", str(bad))
    assert r.returncode == 2 and "below the minimum" in r.stderr and not bad.exists()


@pytest.mark.slow
def test_hold_phase_after_arrival_is_collocated_and_predicts_the_residual():
    """With ``hold`` the NLP continues past arrival (l held): its predicted bucket bounce there
    matches the optimizer's own model re-simulated along the optimum past T. No sheave excitation
    (degree 3 on 0.3 s intervals does not resolve a 2 Hz forcing), and u1 only: on this grid the
    0.5-2.7 Hz torsion is not resolved either (theta1 in the hold agreed at degree 5, 2 modes, to 5 %
    of its peak, in 124 s on a loaded machine: too slow for the suite)."""
    p = ho.load_model("paper", l_end=40.0, n=3, e_amp=0.0)
    hold = 2.4
    sol = ocp.optimize_profile(p, 12.0, intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone",
                               ocp_modes=2, degree=3, w_u=1.0, hold=hold)
    h = 12.0 / 40
    held = sol.predicted["hold"]
    assert sol.stats["hold"] == pytest.approx(hold) and held["t"].size == round(hold / h)
    assert held["t"][-1] == pytest.approx(12.0 + hold)
    p_int = ocp.internal_model_params(p, sol.options)
    res = ho.simulate(p_int, sol.profile, t_end=12.0 + hold, method="fixed", dt=0.005)
    sim = np.interp(held["t"], res.t, res.u1)
    assert np.abs(sim - held["u1"]).max() < 0.05 * np.abs(res.u1).max()
    predicted = ocp.predicted_metrics(sol)
    dyn = np.abs(held["u1"] - held["u1_qs"]).max()
    assert predicted["residual_u1"] == pytest.approx(max(dyn, abs(sol.predicted["u1"][-1] - sol.predicted["u1_qs"][-1])))
    with pytest.raises(ValueError, match="hold = -1"):
        ocp.optimize_profile(p, 12.0, hold=-1.0)


@pytest.mark.slow
def test_stagewise_declaration_is_the_same_nlp_and_fatrop_solves_it(short_trip):
    """FATROP needs the NLP declared stage by stage. That declaration has the block declaration's
    variables and constraints (counts equal) in another order; IPOPT on it and FATROP both solve
    it within the limits, FATROP by default condensed (the collocation coordinates eliminated, the
    stage order kept) and in the full space. The problem has more than one local optimum and which
    one a solver reaches depends on its path: measured here IPOPT (block) 0.4441, IPOPT (stage-wise)
    and FATROP 0.4825 (8.6 % higher); with a 0.9 s hold IPOPT 0.4453 both ways, FATROP 0.4869. So the
    objectives are held to [1, 1.15] x IPOPT's block optimum, not to equality. Free time with
    FATROP is refused."""
    p, sol = short_trip
    kw = dict(intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone", ocp_modes=2, degree=3, w_u=1.0)
    staged = ocp.optimize_profile(p, 12.0, **kw, declaration="stages")
    fat = ocp.optimize_profile(p, 12.0, **dict(kw, solver="fatrop", mu_strategy=None))
    assert fat.stats["condensed"]
    full = ocp.optimize_profile(p, 12.0, **dict(kw, solver="fatrop", mu_strategy=None, condensed=False))
    # FATROP in the full space takes the chain-rule derivatives (through nlpsol's function cache):
    # CasADi's AD of the whole NLP gives the same iterates
    fat_ad = ocp.optimize_profile(p, 12.0, **dict(kw, solver="fatrop", mu_strategy=None, derivatives="ad"))
    assert full.stats["derivatives"] == "chain_rule" and fat_ad.stats["iterations"] == full.stats["iterations"]
    assert full.stats["objective"] == pytest.approx(fat_ad.stats["objective"], rel=1e-9)
    assert not full.stats["condensed"] and not fat_ad.stats["condensed"]
    for name in ("variables", "constraints"):
        assert staged.stats[name] == fat.stats[name] == sol.stats[name]
    assert fat.stats["success"] and fat.stats["solver"] == "fatrop" and fat.stats["iterations"] > 0
    for other in (staged, fat, full):
        assert sol.stats["objective"] * (1 - 1e-6) <= other.stats["objective"] <= 1.15 * sol.stats["objective"]
    table = ocp.profile_table(fat.profile, 0.01)
    assert np.abs(table[:, 3]).max() <= p.a_max + 1e-6 and np.abs(table[:, 4]).max() <= 5.0 + 1e-6
    assert table[-1, 1] == pytest.approx(p.l_end, abs=1e-6) and abs(table[-1, 2]) < 1e-6
    assert table[:, 2].min() >= -1e-6 and table[:, 2].max() <= p.v_max + 1e-6
    with pytest.raises(ValueError, match="free_time = True: not with solver = 'fatrop'"):
        ocp.OcpOptions(solver="fatrop", free_time=True)
    with pytest.raises(ValueError, match="needs declaration = 'stages'"):
        ocp.OcpOptions(solver="fatrop", declaration="blocks")



@pytest.mark.parametrize("case", ["nominal", "force bounds", "robust", "robust mean", "turning sheave",
                                  "robust sheave"])
def test_chain_rule_derivatives_of_the_ocp_equal_casadi_ad(monkeypatch, case):
    """The Jacobian and Hessian IPOPT gets by default (the chain rule through the collocation
    points) against CasADi's AD of the same NLP, on a small problem with the sheave excitation and
    a hold after arrival (every part of the NLP), at random points: equal to round-off; also with
    the sheave-force bounds, for the robust NLP over two scenarios (epigraph, interval sums,
    arrival energy as point functions) and its mean (every scenario's integrals as objective points),
    and with a turning sheave (its excitation a function of the profile inside the points), alone and
    in a robust pair with a fixed-excitation scenario.  (The solver's path is not compared: on this
    problem it is sensitive to round-off, measured: equal to 8 digits for 4 iterations, then apart.)"""
    import casadi as ca

    from hoist_ocp.planning import planner, robust
    from hoist_ocp.scenarios import make_scenario

    module = planner
    captured = {}
    build = module.chain_rule_groups

    def capture(x, p_, f, g, *args, **kwargs):
        captured.update(x=x, p=p_, f=f, g=g, derivatives=build(x, p_, f, g, *args, **kwargs))
        return captured["derivatives"]

    def no_solve(self):
        raise RuntimeError("not solved: the test compares derivatives")

    monkeypatch.setattr(module, "chain_rule_groups", capture)
    monkeypatch.setattr(ca.Opti, "solve", no_solve)
    p = ho.load_model("paper", l_end=40.0, n=4)
    if "sheave" in case:
        p = p.replace(excitation="sheave", sheave_diameter=0.5, sheave_phase=0.3)
    kw = dict(intervals=12, jerk_max=5.0, verbose=False, ocp_modes=2, degree=3, hold=1.0, condensed=False)
    with pytest.raises(ocp.OcpError):
        if case in ("robust", "robust mean"):
            robust.optimize_robust(p, [make_scenario({}, "a"), make_scenario({"m": 3000.0, "e_omega": 11.0}, "b")],
                                   12.0, robust=case[7:] or None, **kw)
        elif case == "robust sheave":
            robust.optimize_robust(p, [make_scenario({}, "a"), make_scenario({"excitation": "fixed"}, "b")],
                                   12.0, **kw)
        else:
            ocp.optimize_profile(p, 12.0, **kw, **({"force_max": 2.1e4, "force_min": 1e4} if case != "nominal" else {}))
    x, g = captured["x"], captured["g"]
    ad = ca.nlpsol("ad", "ipopt", {"x": x, "p": captured["p"], "f": captured["f"], "g": g}, {"expand": False})
    chain = captured["derivatives"]
    rng = np.random.default_rng(7)
    for scale in (0.05, 0.5):
        xv, lam = scale * rng.standard_normal(x.shape[0]), rng.standard_normal(g.shape[0])
        J_ad, J_cr = ad.get_function("nlp_jac_g")(xv, [])[1], chain["jac_g"](xv, [])[1]
        assert J_cr.sparsity() == J_ad.sparsity()
        assert np.abs((J_cr - J_ad).full()).max() <= 1e-12 * np.abs(J_ad.full()).max()
        H_ad, H_cr = ad.get_function("nlp_hess_l")(xv, [], 0.8, lam), chain["hess_lag"](xv, [], 0.8, lam)
        assert np.abs((H_cr - H_ad).full()).max() <= 1e-12 * np.abs(H_ad.full()).max()
    with pytest.raises(ValueError, match="derivatives = 'chain_rule'"):
        ocp.OcpOptions(free_time=True, derivatives="chain_rule")
    with pytest.raises(ValueError, match="allowed values are 'chain_rule', 'ad'"):
        ocp.OcpOptions(derivatives="exact")
    assert ocp.OcpOptions(free_time=True).derivatives == "ad"
    assert ocp.OcpOptions(solver="fatrop").derivatives == "chain_rule"


def test_spline_tables_are_clamped_past_their_span():
    """CasADi's B-spline is zero outside its knots (an iterate at l_end + 1e-13 would make every matrix
    of the collocation residual vanish): the tables are widened by ocp.table_span and clamped there,
    so the residual is continuous across l_end, exact inside the widened span, constant beyond it;
    u1_qs likewise in l and a."""
    from hoist_ocp.model import physical_vector

    p = ho.load_model("paper", l_end=40.0, n=4)
    p_int = ocp.internal_model_params(p, ocp.OcpOptions(ocp_modes=2))
    model, phys = ho.model_for(p_int), physical_vector(p_int)
    drive_scale = (p.v_max, p.a_max, p.e_amp * p.e_omega, p.e_amp * p.e_omega**2)
    point = ocp.interpolated_dynamics(model, phys, p.l0, p.l_end, drive_scale)
    Ni = model.n_reduced
    rng = np.random.default_rng(3)
    x, xd = rng.standard_normal(2 * Ni) * 1e-3, rng.standard_normal(2 * Ni) * 1e-2
    z = np.array([1.5, 0.4, 0.05, -0.3])

    def residual(l):
        return np.asarray(point.residual(x, xd, np.append(l, z))).ravel()

    def exact(l):
        MG, CG, KG = (np.asarray(m) for m in model.reduced(l, *z, phys))
        FG = np.asarray(model.forcing(l, *z, phys)).ravel()
        return MG @ xd[Ni:] + CG @ x[Ni:] + KG @ x[:Ni] - FG

    lo, hi = ocp.table_span(p.l0, p.l_end)
    # the contract: [l0, l_end] strictly inside, the cable length positive, margins a small part of the range
    assert 0 < lo < p.l0 < p.l_end < hi and max(p.l0 - lo, hi - p.l_end) <= 0.02 * (p.l_end - p.l0)
    at_end = residual(p.l_end)
    scale = np.abs(at_end).max()
    assert scale > 0
    assert np.abs(residual(p.l_end + 1e-12) - at_end).max() <= 1e-9 * scale
    for l in (0.5 * (lo + p.l0), 0.5 * (hi + p.l_end)):  # inside the margins: the model itself
        assert np.abs(residual(l) - exact(l)).max() <= 1e-6 * np.abs(exact(l)).max()
    assert np.array_equal(residual(hi + 5.0), residual(hi))
    assert np.array_equal(residual(0.5 * lo), residual(lo))
    u1_qs = ocp.quasi_static_table(p_int, p.l0, p.l_end, p.a_max)
    at = np.asarray(u1_qs(np.array([[p.l_end, p.l_end + 1e-12, p.l_end], [p.a_max, p.a_max, p.a_max * (1 + 1e-12)]])))
    assert at[0, 0] != 0 and np.abs(at - at[0, 0]).max() <= 1e-9 * abs(at[0, 0])
    ref = ho.quasi_static_u1(p_int, np.array([0.5 * (hi + p.l_end)]), np.array([-p.a_max]))
    assert float(u1_qs(np.array([0.5 * (hi + p.l_end), -p.a_max]))) == pytest.approx(float(ref[0]), rel=1e-6)
    # the coefficients' table (A + B a + C a^2) against the model at lengths between its points, and
    # accelerations inside and past +-a_max
    ls, acc = np.linspace(lo, hi, 37)[1:-1] + 0.37, np.array([-1.3, -0.6, 0.0, 0.45, 1.0, 1.2]) * p.a_max
    L, A = np.meshgrid(ls, acc, indexing="ij")
    want = ho.quasi_static_u1(p_int, L, A)
    got = np.asarray(u1_qs(np.vstack([L.ravel(), A.ravel()]))).reshape(L.shape)
    assert np.abs(got - want).max() <= 1e-7 * np.abs(want).max()
    from hoist_ocp.model.modal import quasi_static_quadratic
    with pytest.raises(ValueError, match="a_max = 0.0 m/s\\^2: must be > 0"):
        quasi_static_quadratic(p_int, [10.0], 0.0)


def test_the_tolerance_is_the_solvers():
    """``tol`` is the solver's convergence tolerance (IPOPT's acceptable level 100 times it), and must be > 0."""
    from hoist_ocp.planning.transcription import solver_options
    _, ipopt = solver_options(ocp.OcpOptions(tol=1e-4))
    assert ipopt["tol"] == 1e-4 and ipopt["acceptable_tol"] == pytest.approx(1e-2)
    assert solver_options(ocp.OcpOptions(tol=1e-5, solver="fatrop"))[1]["tol"] == 1e-5
    for bad in (0.0, -1e-6):
        with pytest.raises(ValueError, match=f"tol = {bad!r}: .* must be > 0"):
            ocp.OcpOptions(tol=bad)


def test_a_warm_start_that_does_not_converge_is_replanned_cold(caplog):
    """A warm-started solve that has not converged in warm_max_iter iterations is abandoned with a
    warning and the plan solved from the S-curve: the cold solve's optimum, the attempt recorded in
    stats and in the report; warm_max_iter = None raises the warm start's failure instead."""
    p = ho.load_model("paper", l_end=60.0, n=4)
    kw = dict(intervals=60, degree=3, ocp_modes=2, verbose=False)
    base = ocp.optimize_profile(p, 16.0, **kw)
    q = p.replace(m=1500.0)
    cold = ocp.optimize_profile(q, 16.0, **kw)
    assert base.stats["warm_start"] is None and cold.stats["iterations"] > 2
    with caplog.at_level(logging.WARNING, logger="hoist_ocp.planning"):
        retried = ocp.optimize_profile(q, 16.0, warm_start=base, warm_max_iter=2, **kw)
    assert "solving again from the S-curve" in caplog.text
    record = retried.stats["warm_start"]
    assert record["outcome"] == "abandoned" and record["iterations"] == 2 and record["solve_time"] > 0
    assert retried.stats["iterations"] == cold.stats["iterations"]
    assert retried.stats["objective"] == pytest.approx(cold.stats["objective"], rel=1e-10)
    assert np.allclose(retried.profile.evaluate(np.linspace(0, 16, 33))[0], cold.profile.evaluate(np.linspace(0, 16, 33))[0])
    assert "The warm start was abandoned" in ocp.warm_start_line(retried.stats)
    assert ocp.warm_start_line(cold.stats) == ""
    with pytest.raises(ocp.OcpError, match="after 2 iterations"):
        ocp.optimize_profile(q, 16.0, warm_start=base, warm_max_iter=None, max_iter=2, **kw)
    converged = ocp.optimize_profile(p, 16.0, warm_start=base, **kw)
    assert converged.stats["warm_start"] == "converged"
    for bad in (0, 1.5, True, "10"):
        with pytest.raises(ValueError, match=f"warm_max_iter = {bad!r}: must be an integer >= 1 \\(or None\\)"):
            ocp.OcpOptions(warm_max_iter=bad)


@pytest.mark.slow
def test_warm_started_replans(tmp_path, capsys):
    """A re-solve of an unchanged problem from its own optimum (primal and multipliers) takes at most 3
    iterations to the same objective; a re-plan for another payload reaches the cold solve's optimum
    (objective to 1e-4, verified metrics within 2 %); the CLI re-plans from a saved profile file and
    refuses a start of another trip time, or overwriting it."""
    p = ho.load_model("paper", l_end=60.0, n=4)
    kw = dict(intervals=60, degree=3, ocp_modes=2, verbose=False)
    base = ocp.optimize_profile(p, 16.0, **kw)
    again = ocp.optimize_profile(p, 16.0, warm_start=base, **kw)
    assert again.stats["iterations"] <= 3
    assert again.stats["objective"] == pytest.approx(base.stats["objective"], rel=1e-8)
    q = p.replace(m=1500.0)
    warm = ocp.optimize_profile(q, 16.0, warm_start=base, **kw)
    cold = ocp.optimize_profile(q, 16.0, **kw)
    assert warm.stats["objective"] == pytest.approx(cold.stats["objective"], rel=1e-4)
    runs = ocp.verify(q, {"warm": warm.profile, "cold": cold.profile}, after=3.0)
    for name in ("peak_theta1", "peak_u1_dyn", "residual_u1", "residual_theta1"):
        w, c = runs["warm"]["metrics"][name], runs["cold"]["metrics"][name]
        assert abs(w - c) <= 0.02 * c, (name, w, c)
    with pytest.raises(ValueError, match="arrives at 16 s"):
        ocp.optimize_profile(p, 17.0, warm_start=base.profile, **kw)
    with pytest.raises(TypeError, match="warm_start"):
        ocp.optimize_profile(p, 16.0, warm_start="plan.csv", **kw)
    common = ["optimize", "--set", "l_end=60", "--modes", "4", "--duration", "16", "--intervals", "60", "--degree", "3",
              "--ocp-modes", "2", "--quiet"]
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    saved = tmp_path / "a.npz"
    assert main([*common, "--out", str(first), "--solution", str(saved)]) == 0
    assert main([*common, "--set", "m=1500", "--warm-start", str(first), "--out", str(second)]) == 0
    assert main([*common, "--set", "m=1500", "--warm-start", str(saved), "--out", str(second), "--force"]) == 0
    report = tmp_path / "b.md"
    assert main([*common, "--set", "m=1500", "--warm-start", str(saved), "--warm-max-iter", "1", "--out", str(second),
                 "--report", str(report), "--force"]) == 0
    assert "The warm start was abandoned (Maximum_Iterations_Exceeded after 1 iterations" in report.read_text()
    assert "solving again from the S-curve" in capsys.readouterr().err
    assert main([*common, "--warm-start", str(first), "--out", str(first), "--force"]) == 2
    assert "the input --warm-start" in capsys.readouterr().err
    assert main([*common, "--warm-start", str(saved), "--out", str(second), "--solution", str(saved), "--force"]) == 2
    assert "the input --warm-start" in capsys.readouterr().err
    assert main([*common, "--warm-start", str(first), "--out", str(second), "--solution", str(tmp_path / "s.csv"),
                 "--force"]) == 2
    assert "--solution" in capsys.readouterr().err


def test_solution_saved_and_reloaded(tmp_path):
    """A solution written as .npz reads back equal (profile, predictions, primal-dual point, options,
    model, statistics), and a warm start from the file re-solves the unchanged problem in <= 3
    iterations; a file that is not a solution (a simulation result, truncated, a member of another
    shape than its options' grid) is refused in one line naming the file."""
    p = ho.load_model("paper", l_end=40.0, n=4)
    kw = dict(intervals=20, degree=3, ocp_modes=2, verbose=False, jerk_max=5.0)
    sol = ocp.optimize_profile(p, 12.0, **kw)
    path = tmp_path / "s.npz"
    ocp.write_solution(path, sol)
    back = ocp.read_solution(path)
    assert np.array_equal(back.profile.breaks, sol.profile.breaks)
    assert np.array_equal(back.profile.coeffs, sol.profile.coeffs)
    for name, series in sol.predicted.items():
        want = series if name != "hold" else None
        if want is None:
            for key, value in series.items():
                assert np.array_equal(back.predicted["hold"][key], value)
        else:
            assert np.array_equal(back.predicted[name], want)
    for name, value in sol.iterate["values"].items():
        assert np.array_equal(back.iterate["values"][name], value)
    assert np.array_equal(back.iterate["lam_g"], sol.iterate["lam_g"])
    assert back.options == sol.options and back.params == sol.params and back.scenarios is None
    assert back.stats["objective"] == sol.stats["objective"]
    again = ocp.optimize_profile(p, 12.0, warm_start=back, **kw)
    assert again.stats["iterations"] <= 3
    result = tmp_path / "r.npz"
    ho.simulate(p, sol.profile, t_end=1.0).save(result)
    with pytest.raises(ValueError, match="r.npz.*not a solution saved by hoist_ocp"):
        ocp.read_solution(result)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(ValueError, match="cut.npz.*not a solution"):
        ocp.read_solution(cut)
    with np.load(path) as archive:
        members = dict(archive)
    members["s0_x_nodes"] = members["s0_x_nodes"][:, :-1]
    other = tmp_path / "other.npz"
    np.savez(other, **members)
    with pytest.raises(ValueError, match="other.npz.*s0_x_nodes has shape"):
        ocp.read_solution(other)
