"""Simulation: the paper's findings, agreement of the three paths, results I/O."""

import os
import shutil
import warnings

import numpy as np
import pytest

import hoist_ocp as ho
from hoist_ocp.analysis import resonance_time
from step_twin import integrate_radau_exact


@pytest.fixture(scope="module")
def paper_runs():
    """The paper case (n = 10, paper basis, trapezoid, 50 s) for four swivels, fixed step 0.01 s."""
    runs = {}
    for lam in (0.5, 1.0, 0.0, 1e-5):
        p = ho.load_model("paper", lam=lam, basis="paper")
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            runs[lam] = ho.simulate(p, ho.trapezoid_profile(p), method="fixed")
    return runs


@pytest.mark.parametrize("lam, expected", [(0.5, 23.0), (1.0, 23.0), (0.0, 10.0), (1e-5, 10.0)])
def test_resonance_times(paper_runs, lam, expected):
    r = paper_runs[lam]
    assert resonance_time(r.t, r.u1, 2.0) == pytest.approx(expected, abs=0.5)


def test_free_spinning_twist_is_much_larger(paper_runs):
    ratio = np.abs(paper_runs[0.0].theta_end).max() / np.abs(paper_runs[0.5].theta_end).max()
    assert ratio >= 20


def test_proportional_and_self_locking_bounce_alike_through_resonance(paper_runs):
    a, b = paper_runs[0.5], paper_runs[1.0]
    through = a.t <= 25.0  # the passage through the 2 Hz resonance, Fig. 6
    assert np.abs(a.u1 - b.u1)[through].max() < 0.05 * np.abs(a.u1).max()


def test_free_swivel_exact(paper_runs):
    r = paper_runs[0.0]
    assert np.all(r.theta1 == 0.0)
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.multipliers))
    assert np.all(r.multipliers[:, 1] == 0.0) or np.abs(r.multipliers[:, 1]).max() < 1e-9
    # lam = 1e-5 is the paper's stand-in and is continuous with lam = 0
    near = paper_runs[1e-5]
    assert np.abs(near.u1 - r.u1).max() < 1e-4 * np.abs(r.u1).max()


def test_peaks_match_the_independent_implementation(paper_runs):
    """Issue table: paper basis, n = 10: max|u1| 0.1025 m, max|theta1| 0.188 rad (lam 0.5),
    max|u1| 0.170 m and max|theta(l)| 31.3 rad (lam 0)."""
    assert np.abs(paper_runs[0.5].u1).max() == pytest.approx(0.1025, rel=0.01)
    assert np.abs(paper_runs[0.5].theta1).max() == pytest.approx(0.188, rel=0.01)
    assert np.abs(paper_runs[0.0].u1).max() == pytest.approx(0.170, rel=0.01)
    assert np.abs(paper_runs[0.0].theta_end).max() == pytest.approx(31.3, rel=0.01)


@pytest.mark.parametrize("method", ["idas", "nullspace", "fixed"])
def test_static_equilibrium_at_rest(method):
    """Held still without excitation, q = 0 stays put and the cable carries the bucket: mu = (m g, 0, 0, 0)."""
    p = ho.load_model("paper", n=4, e_amp=0.0)
    r = ho.simulate(p, ho.profiles.constant_profile(80.0, 1.0), t_end=1.0, dt_out=0.1, method=method)
    assert np.abs(r.q).max() < 1e-12
    np.testing.assert_allclose(r.multipliers[:, 0], p.m * p.g, rtol=1e-10)
    np.testing.assert_allclose(r.multipliers[:, 1:], 0.0, atol=1e-8)
    assert r.constraint_residual.max() < 1e-14


def test_constraints_hold_along_the_trip(paper_runs):
    for r in paper_runs.values():
        assert r.constraint_residual.max() < 1e-12


@pytest.fixture(scope="module")
def stretch():
    """A 5 s stretch from rest at l = 100 m (S-curve), where the three paths can be compared tightly."""
    p = ho.load_model("paper", l0=100.0, l_end=200.0, n=6)
    prof = ho.scurve_profile(p, jerk_max=1.0)
    out = {m: ho.simulate(p, prof, t_end=5.0, method=m, rtol=1e-9, atol=1e-11) for m in ("idas", "nullspace")}
    out["fixed"] = ho.simulate(p, prof, t_end=5.0, method="fixed", dt=0.01)
    return out


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.slow
def test_idas_and_nullspace_agree(stretch):
    a, b = stretch["idas"], stretch["nullspace"]
    assert _rel(a.u1, b.u1) < 1e-6 and _rel(a.theta1, b.theta1) < 1e-6
    assert _rel(a.theta_end, b.theta_end) < 1e-6
    # multipliers: algebraic states of IDAS vs recovered from the reduced solution
    assert _rel(a.multipliers[:, 0], b.multipliers[:, 0]) < 1e-6
    assert np.abs(a.multipliers[:, 2] - b.multipliers[:, 2]).max() < 1e-5 * np.abs(b.multipliers[:, 2]).max()


def test_idas_constraint_residual(stretch):
    a = stretch["idas"]
    assert a.constraint_residual.max() < 1e-8 * np.abs(a.q).max()


def test_fixed_step_agrees_on_stretch(stretch):
    c, b = stretch["fixed"], stretch["nullspace"]
    assert _rel(c.u1, b.u1) < 1e-4 and _rel(c.theta1, b.theta1) < 1e-4


@pytest.mark.parametrize("method", ["idas", "nullspace", "fixed"])
def test_free_swivel_every_path(method):
    p = ho.load_model("paper", lam=0.0, n=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = ho.simulate(p, ho.trapezoid_profile(p, l0=120.0, l_end=200.0), t_end=1.0, method=method, rtol=1e-6)
    assert np.all(np.isfinite(r.q)) and np.abs(r.theta_end).max() > 1e-6
    if method == "idas":  # theta1 is a state there, held by the constraint to round-off
        assert np.abs(r.theta1).max() < 1e-15
    else:  # eliminated: theta1 = lam * theta(l) = 0 exactly
        assert np.all(r.theta1 == 0.0)


def test_fixed_step_converged_over_full_trip(paper_runs):
    """dt = 0.01 s against dt = 0.0025 s (Radau IIA is fifth order: the latter is converged):
    whole u1(t) trace, phase included, within 2 % of its peak; peaks within 1 %."""
    p = ho.load_model("paper", lam=0.5, basis="paper")
    fine = ho.simulate(p, ho.trapezoid_profile(p), method="fixed", dt=0.0025)
    coarse = paper_runs[0.5]
    assert _rel(coarse.u1, fine.u1) < 0.02
    assert np.abs(coarse.u1).max() == pytest.approx(np.abs(fine.u1).max(), rel=0.01)
    assert np.abs(coarse.theta1).max() == pytest.approx(np.abs(fine.theta1).max(), rel=0.01)


def test_raising(paper_runs):
    """Raising 244 -> 4 m: while the bucket is accelerated upwards (the first 3 s, a = -2 m/s^2 in l) it
    bounces about its quasi-static stretch, so u1's mean over those ~4 bounce periods is the mean of
    the model's quasi-static u1(l, a) (a static solve, not the integration)."""
    p = ho.load_model("paper")
    prof = ho.trapezoid_profile(p, l0=244.0, l_end=4.0)
    r = ho.simulate(p, prof, t_end=45.0, method="fixed")
    assert r.l[0] == 244.0 and r.l[-1] == pytest.approx(4.0) and r.v.min() == pytest.approx(-6.0)
    accelerating = (r.t > 0.0) & (r.t < prof.breaks[1])
    qs = ho.quasi_static_u1(p, r.l[accelerating][::5], r.a[accelerating][::5])
    assert abs(r.u1[accelerating].mean() - qs.mean()) <= 0.03 * abs(qs.mean())


def test_save_load_and_fields(tmp_path, paper_runs):
    r = paper_runs[0.5]
    path = tmp_path / "run.npz"
    r.save(path)
    back = ho.SimResult.load(path)
    assert back.params == r.params and back.method == "fixed"
    np.testing.assert_array_equal(back.u1, r.u1)
    np.testing.assert_array_equal(back.multipliers, r.multipliers)
    np.testing.assert_allclose(r.field("u", [1.0])[:, 0], r.u1, atol=1e-12)
    np.testing.assert_allclose(r.field("theta", [0.0]), 0.0)
    y1 = r.field("y1", r.l / r.params.L)  # all eta at every t; the diagonal is the sleeve
    np.testing.assert_allclose(np.diag(y1), r.params.a * r.theta1, atol=1e-12)
    csv_path = tmp_path / "run.csv"
    r.save(csv_path)
    header = csv_path.read_text().splitlines()[0].split(",")
    assert header[:8] == ["t", "l", "v", "a", "u1", "theta1", "theta_end", "constraint_residual"]
    data = np.loadtxt(csv_path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 4], r.u1)
    with pytest.raises(ValueError, match="suffix"):
        r.save(tmp_path / "run.txt")


def test_bad_inputs():
    p = ho.load_model("paper")
    prof = ho.trapezoid_profile(p)
    with pytest.raises(ValueError, match="method = 'rk4'"):
        ho.simulate(p, prof, method="rk4")
    with pytest.raises(ho.ProfileError, match="within"):
        ho.simulate(p.replace(L=240.0, l_end=239.0), prof, method="fixed")
    with pytest.raises(ValueError, match="constraints"):
        n_q = ho.model_for(p.replace(n=2)).n_q
        ho.simulate(p.replace(n=2), prof, t_end=0.1, method="fixed", initial=(np.ones(n_q), np.zeros(n_q)))


def test_rayleigh_damping_ratio_and_decay():
    from hoist_ocp.analysis import modal_analysis, rayleigh_damping
    from hoist_ocp.model import model_for, physical_vector

    p = rayleigh_damping(ho.load_model("paper", n=4, e_amp=0.0), 0.01)
    assert p.rayleigh_alpha > 0 and p.rayleigh_beta > 0
    l = 60.0
    # modal damping ratio of the frozen system: zeta_k = (alpha + beta w_k^2) / (2 w_k)
    freqs, shapes, _ = modal_analysis(p, l)
    w = 2 * np.pi * freqs[freqs > 2.0][0]
    assert (p.rayleigh_alpha + p.rayleigh_beta * w**2) / (2 * w) <= 0.0101
    q0 = 0.01 * shapes[:, 0] / np.abs(shapes[:, 0]).max()
    r = ho.simulate(p, ho.profiles.constant_profile(l, 5.0), t_end=5.0, dt_out=0.01, method="fixed",
                    initial=(q0, np.zeros_like(q0)))
    model = model_for(p)
    energy = model.energy.map(r.t.size)
    T, V = (np.asarray(x).ravel() for x in energy(r.q.T, r.qd.T, l, 0.0, 0.0, physical_vector(p)))
    E = T + V
    assert E[-1] < 0.95 * E[0] and np.all(np.diff(E) < 1e-9 * E[0])  # monotone decay


@pytest.mark.slow
def test_frozen_matrix_radau_matches_exact_stages():
    """The decoupled step (MG, CG, KG frozen at the step midpoint) against the coupled stage system
    with the matrices at every stage time, over the most strongly varying stretch (l = 4..64 m);
    and the default blocks of frozen matrices: their error against a 10x finer solution is that
    of the exact-stage step (the freezing costs less than the step's own discretisation error)."""
    import importlib

    from hoist_ocp.simulation import radau as _radau
    from hoist_ocp.model import physical_vector

    sim = importlib.import_module("hoist_ocp.simulation.core")
    p = ho.load_model("paper", n=6)
    m = ho.model_for(p)
    phys = physical_vector(p)
    grid = sim.TimeGrid.build(ho.trapezoid_profile(p), 12.0, 0.01)
    z = np.zeros(m.n_reduced)
    per_step = _radau.integrate_radau(m, p, phys, grid, z, z, 0.01, freeze_steps=1)
    blocks = _radau.integrate_radau(m, p, phys, grid, z, z, 0.01)
    exact = integrate_radau_exact(m, p, phys, grid, z, z, 0.01)
    fine = _radau.integrate_radau(m, p, phys, grid, z, z, 0.001, freeze_steps=1)
    assert blocks[2]["freeze_steps"] == _radau.FREEZE_STEPS > 1
    assert blocks[2]["factorizations"] < per_step[2]["factorizations"] / 3
    iu = list(m.layout.independent).index(m.layout.blocks["u"].start)
    for a, b, c, ref in zip(per_step[:2], exact[:2], blocks[:2], fine[:2]):  # coordinates and velocities
        scale = np.abs(b[:, iu]).max()
        assert np.abs(a[:, iu] - b[:, iu]).max() < 1e-3 * scale
        exact_error = np.abs(b[:, iu] - ref[:, iu]).max()
        assert np.abs(c[:, iu] - ref[:, iu]).max() < 1.25 * exact_error


def test_freeze_steps_is_validated():
    p = ho.load_model("paper", n=2)
    prof = ho.trapezoid_profile(p)
    with pytest.raises(ValueError, match="freeze_steps = 0"):
        ho.simulate(p, prof, t_end=1.0, method="fixed", freeze_steps=0)
    with pytest.raises(ValueError, match="only the 'fixed' method"):
        ho.simulate(p, prof, t_end=1.0, method="idas", freeze_steps=4)


def test_output_multipliers_from_the_full_model_equal_eq19():
    """reduced_to_full takes mu from the full saddle-point system; on consistent states it must be
    Eq. (19)'s answer (recover with qidd from MG qidd = FG - CG qid - KG qi), for both swivels."""
    import importlib

    from hoist_ocp.model import physical_vector

    sim = importlib.import_module("hoist_ocp.simulation.common")
    rng = np.random.default_rng(3)
    for lam in (0.0, 0.5):
        p = ho.load_model("paper", n=4, lam=lam)
        m, phys = ho.model_for(p), physical_vector(p)
        prof = ho.trapezoid_profile(p)
        grid = sim.TimeGrid.build(prof, 20.0, 0.5)
        k = grid.output.size
        qi, qid = 1e-2 * rng.standard_normal((k, m.n_reduced)), 1e-2 * rng.standard_normal((k, m.n_reduced))
        q, qd, mu = sim.reduced_to_full(m, p, phys, grid, qi, qid)
        drive = sim.grid_drive(p, grid, grid.output)
        for i in range(k):
            d = [x[i] for x in drive]
            MG, CG, KG = (np.asarray(x) for x in m.reduced(*d, phys))
            FG = np.asarray(m.forcing(*d, phys)).ravel()
            qidd = np.linalg.solve(MG, FG - CG @ qid[i] - KG @ qi[i])
            q_r, qd_r, mu_r, _ = (np.asarray(x).ravel() for x in m.recover(qi[i], qid[i], qidd, *d, phys))
            np.testing.assert_allclose(q[i], q_r, rtol=0, atol=1e-12 * np.abs(q_r).max())
            np.testing.assert_allclose(qd[i], qd_r, rtol=0, atol=1e-12 * np.abs(qd_r).max())
            np.testing.assert_allclose(mu[i], mu_r, rtol=0, atol=1e-9 * np.abs(mu_r).max())


@pytest.mark.slow
@pytest.mark.skipif(shutil.which(os.environ.get("CC", "cc")) is None, reason="no C compiler (cc or $CC)")
def test_compiled_functions_give_the_same_simulation(tmp_path, monkeypatch):
    """simulate(..., compiled=True) runs the fixed path's step loop in C (the C export's step) and
    evaluates the model's other Functions compiled: the same numbers to rounding (the C loop solves
    the stage systems by LU where numpy multiplies by their inverses), one compilation per
    discretisation (cached on disk, reused by the next call), and refused for the paths that
    differentiate the model."""
    from hoist_ocp.simulation import compiled as _compiled

    monkeypatch.setenv("HOIST_OCP_CACHE", str(tmp_path / "cache"))
    p = ho.load_model("paper", n=2, n_guide=2, l_end=30.0, t_end=3.0)
    prof = ho.trapezoid_profile(p)
    vm = ho.simulate(p, prof, method="fixed", compiled=False)
    fast = ho.simulate(p, prof, method="fixed", compiled=True)
    assert fast.stats["compiled"] is True and fast.stats["step_loop"] == "C" and vm.stats["step_loop"] == "numpy"
    objects = sorted((tmp_path / "cache").glob("*.so"))
    assert sorted(o.name.rsplit("_", 1)[0] for o in objects) == sorted([*_compiled.COMPILED_FUNCTIONS, "hoist_fixed_run"])
    for name in ("u1", "theta1", "multipliers", "q", "qd"):
        a, b = getattr(fast, name), getattr(vm, name)
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), name
    assert np.abs(fast.u1 - vm.u1).max() > 0  # the C loop did run (LU rounds differently)
    mtimes = [o.stat().st_mtime_ns for o in objects]
    again = ho.simulate(p.replace(m=p.m * 1.5), prof, method="fixed", compiled=True)  # other parameters, same build
    assert [o.stat().st_mtime_ns for o in objects] == mtimes
    assert again.stats["compiled"] and np.abs(again.u1).max() > np.abs(vm.u1).max()
    # idas: the DAE and its Jacobian compiled, handed to IDAS: the same steps and numbers
    short = p.replace(t_end=1.0)
    idas_vm = ho.simulate(short, prof, method="idas")
    idas_c = ho.simulate(short, prof, method="idas", compiled=True)
    assert idas_c.stats["compiled"] is True and idas_c.stats["nsteps"] == idas_vm.stats["nsteps"]
    for name in ("u1", "theta1", "multipliers"):
        a, b = getattr(idas_c, name), getattr(idas_vm, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    assert any(o.name.startswith("hoist_dae_") for o in (tmp_path / "cache").glob("*.so"))
    with pytest.raises(ValueError, match="compiled = True: for the 'fixed' and 'idas' methods only"):
        ho.simulate(p, prof, method="nullspace", compiled=True)
    loop = _compiled.compiled_step_loop(ho.model_for(p))
    xi = np.zeros(2 * ho.model_for(p).n_reduced)
    with pytest.raises(ValueError, match="inconsistent array shapes"):  # the C side trusts the sizes
        loop.run([0, 2], [0.01], np.zeros((1, 5)), np.zeros((3, 3, 5)), np.zeros(17), xi, [-1, -1],
                 np.zeros((1, xi.size)), loop.new_work())
    monkeypatch.setenv("HOIST_OCP_CACHE", str(tmp_path / "other"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.warns(_compiled.CompileWarning, match="not found"):
        fallback = ho.simulate(p, prof, method="fixed", compiled=True)
    assert fallback.stats["compiled"] is False and fallback.stats["step_loop"] == "numpy"
    assert np.array_equal(fallback.u1, vm.u1)
    with pytest.warns(_compiled.CompileWarning, match="not found"):
        assert ho.simulate(short, prof, method="idas", compiled=True).stats["compiled"] is False
    assert not list((tmp_path / "other").glob("**/*.so"))


def test_idas_order_default_follows_damping_and_is_validated():
    """BDF order 5 for an undamped model (its rope modes sit on the imaginary axis), 3 with
    stiffness-proportional damping of at least IDAS_ORDER3_BETA; both paths agree with each other."""
    from hoist_ocp.analysis import rayleigh_damping
    from hoist_ocp.simulation.core import IDAS_ORDER3_BETA

    p = ho.load_model("paper", n=2, n_guide=2, l_end=30.0, t_end=1.0)
    prof = ho.trapezoid_profile(p)
    damped = rayleigh_damping(p, 0.01)
    assert damped.rayleigh_beta >= IDAS_ORDER3_BETA > rayleigh_damping(p, 0.0001).rayleigh_beta
    r5 = ho.simulate(p, prof, method="idas")
    r3 = ho.simulate(damped, prof, method="idas")
    assert r5.stats["max_order"] == 5 and r3.stats["max_order"] == 3
    r3_at5 = ho.simulate(damped, prof, method="idas", max_order=5)
    assert r3_at5.stats["max_order"] == 5
    assert np.abs(r3.u1 - r3_at5.u1).max() <= 1e-3 * np.abs(r3_at5.u1).max()
    for bad, method in ((6, "idas"), (0, "idas"), (2.5, "idas"), (3, "fixed")):
        with pytest.raises(ValueError, match="max_order"):
            ho.simulate(p, prof, method=method, max_order=bad)


def test_velocity_tolerance_lets_bdf2_damp_the_undamped_high_modes():
    """Undamped, the acceleration step at t = 0 excites rope modes up to ~1e4 rad/s with velocities
    of ~1e-5 m/s: at the default tolerances IDAS resolves them. With a velocity tolerance above
    them and BDF order 2, they are damped instead (as by the fixed path's L-stable step), in a
    fraction of the steps, and the slow response stays that of a converged fixed-step run."""
    p = ho.load_model("paper", n=4, n_guide=2, basis="paper", t_end=0.5)
    prof = ho.trapezoid_profile(p)
    ref = ho.simulate(p, prof, method="fixed", dt=0.0005)
    resolved = ho.simulate(p, prof, method="idas")
    damped = ho.simulate(p, prof, method="idas", rtol=2e-7, atol_velocity=1e-3, max_order=2)
    assert damped.stats["nsteps"] < resolved.stats["nsteps"] / 2  # measured 24,015 against 70,092
    for r in (resolved, damped):
        assert np.abs(r.u1 - ref.u1).max() <= 1e-3 * np.abs(ref.u1).max()          # damped: 1.5e-5
        assert np.abs(r.theta1 - ref.theta1).max() <= 1e-3 * np.abs(ref.theta1).max()  # damped: 3.4e-7
    for bad, method in ((-1e-3, "idas"), (0.0, "idas"), (float("nan"), "idas"), (True, "idas"),
                        (1e-3, "fixed"), (1e-3, "nullspace")):
        with pytest.raises(ValueError, match="atol_velocity"):
            ho.simulate(p, prof, method=method, atol_velocity=bad)


@pytest.mark.filterwarnings("ignore::hoist_ocp.simulation.AccuracyWarning")
def test_frozen_blocks_stay_below_twice_the_bounce_frequency(monkeypatch):
    """The frozen matrices jump at every block boundary; a block rate near twice the bucket's
    bounce frequency excites the bounce parametrically. From l0 = 2 m (f_b = 15 Hz) 4 steps of
    0.01 s (25 Hz) would do so: the blocks are cut to 2 steps while the cable is short, and the
    error stays that of freezing per step."""
    from hoist_ocp.simulation import radau as _radau
    from hoist_ocp.analysis import natural_frequencies

    p = ho.load_model("paper", n=4, n_guide=2, l0=2.0, t_end=3.0)
    for length in (4.0, 8.0, 13.0):  # the one-degree-of-freedom estimate against the model's mode
        f = natural_frequencies(ho.load_model("paper"), length=length)
        fb = float(_radau.bounce_frequency(p, length))
        assert np.abs(f - fb).min() <= 0.03 * fb
    assert 0.02 < _radau.max_block_duration(p, 2.0) < 0.03 < 0.04 < _radau.max_block_duration(p, 4.0)
    prof = ho.trapezoid_profile(p)
    ref = ho.simulate(p, prof, method="fixed", dt=0.001, freeze_steps=1)
    peak = np.abs(ref.u1).max()

    def error(r):
        return np.abs(r.u1 - ref.u1).max() / peak

    # the step of 0.01 s (the default output step), longer than the default step there: the
    # blocks' rule is what is tested
    per_step = ho.simulate(p, prof, method="fixed", freeze_steps=1, dt=0.01)
    capped = ho.simulate(p, prof, method="fixed", dt=0.01)
    assert capped.stats["factorizations"] == 2 * 150  # 300 steps of the acceleration, 2 per block
    assert error(capped) <= 1.1 * error(per_step)  # measured 1.34e-3 against 1.35e-3
    monkeypatch.setattr(_radau, "BLOCK_RATE_MARGIN", 1e-9)  # no bounce limit: 4-step blocks
    uncapped = ho.simulate(p, prof, method="fixed", dt=0.01)
    assert uncapped.stats["factorizations"] == 2 * 75
    assert error(uncapped) >= 3 * error(per_step)  # measured 9.9e-3
