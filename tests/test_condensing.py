"""The condensed solve (hoist_ocp.planning.condensing): a closed-form toy problem first, then the
planner's NLP condensed against finite differences and against the full-space solve."""

import warnings

import casadi as ca
import numpy as np
import pytest

import hoist_ocp as ho
from hoist_ocp.planning import ocp
from hoist_ocp.model.hoist import model_for, physical_vector
from hoist_ocp.planning import condensing
from hoist_ocp.planning.transcription import collocation_point
from hoist_ocp.planning.robust import optimize_robust
from hoist_ocp.scenarios import make_scenario
from hoist_ocp.simulation.compiled import CompileWarning


def toy_nlp():
    """min (y0 - 1)^2 + (y1 - 2)^2 + w0^2 + 0.1 w1^2 s.t. (2 + w0^2) y0 + w1 y1 = w0 + 1,
    3 y1 = w1 (the eliminated rows, linear in y), w0 + y0 >= 0.6: an Opti problem with its AD derivatives."""
    opti = ca.Opti()
    w, y = opti.variable(2), opti.variable(2)
    opti.minimize((y[0] - 1) ** 2 + (y[1] - 2) ** 2 + w[0] ** 2 + 0.1 * w[1] ** 2)
    first = opti.ng
    opti.subject_to((2 + w[0] ** 2) * y[0] + w[1] * y[1] == w[0] + 1)
    opti.subject_to(3 * y[1] == w[1])
    rows = range(first, opti.ng)
    opti.subject_to(w[0] + y[0] >= 0.6)
    opti.set_initial(w, [0.3, -0.2])
    x, p, lam_f, lam_g = opti.x, opti.p, ca.MX.sym("lam_f"), ca.MX.sym("lam_g", opti.ng)
    lag = lam_f * opti.f + ca.dot(lam_g, opti.g)
    derivatives = {"jac_g": ca.Function("jac_g", [x, p], [opti.g, ca.jacobian(opti.g, x)]),
                   "hess_lag": ca.Function("hess_lag", [x, p, lam_f, lam_g], [ca.triu(ca.hessian(lag, x)[0])])}
    return opti, w, y, derivatives, [([y], rows)]


def test_condensed_toy_problem_has_the_full_problems_optimum_and_multipliers():
    """The condensed NLP in w alone reaches the full NLP's optimum (IPOPT with AD on all of x), with
    the same multipliers on every row, the eliminated rows' included (the condensed solve's eta)."""
    opti, w, y, derivatives, eliminated = toy_nlp()
    solve = condensing.OptiCondensed(opti, derivatives, eliminated, {"print_level": 0, "sb": "yes", "tol": 1e-12})
    values, stats = solve.solve()
    assert stats["success"]
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-12})
    full = opti.solve()
    for expr in (w, y, opti.lam_g, opti.f):
        assert np.allclose(values.value(expr), full.value(expr), rtol=1e-7, atol=1e-9)
    assert abs(full.value(opti.lam_g)[2]) > 1e-3  # the inequality is active: its multiplier is compared too


def test_blocks_must_be_square_and_of_one_size():
    """Fewer rows than eliminated variables is refused, and so are rows that do not determine their
    variables block by block (here a row reading none of them, another two)."""
    opti, w, y, derivatives, _ = toy_nlp()
    with pytest.raises(ValueError, match="2 eliminated variables, 1 rows"):
        condensing.OptiCondensed(opti, derivatives, [([y], range(0, 1))], {})
    with pytest.raises(ValueError, match=r"not square: \(variables, rows\) \[\(0, 1\), \(2, 1\)\]"):
        condensing.OptiCondensed(opti, derivatives, [([y[0], w[0]], range(1, 3))], {})


def capture_condensed(monkeypatch, run):
    """The OptiCondensed a planner call sets up (its solve replaced by a failure, so nothing is solved)."""
    seen = {}

    def no_solve(self):
        seen["condensed"] = self
        raise RuntimeError("not solved: the test checks the derivatives")
    monkeypatch.setattr(condensing.OptiCondensed, "solve", no_solve)
    with pytest.raises(ocp.OcpError):
        run()
    return seen["condensed"].nlp


def lagrangian_gradient(cn, w, lam_f, lam_r):
    J = ca.DM(cn.jac_pattern.sparsity, cn.jacobian(w)).sparse()
    return lam_f * cn.gradient(w) + J.T @ lam_r


@pytest.mark.parametrize("case", ["nominal with force bounds", "free-spinning swivel", "robust sheave pair",
                                  "nominal, blocks of two intervals"])
def test_condensed_derivatives_match_finite_differences(monkeypatch, case):
    """The condensed NLP's gradient, Jacobian and reduced Hessian Z^T ∇²L Z (with eta from the
    adjoint) against central differences of its own values and gradients, at random points near the
    start, on a small problem with a hold and (robust) a turning sheave in one scenario; y(w)
    satisfies the eliminated rows there. The free-spinning swivel's intervals split into blocks of
    two sizes (its structure decouples coordinates), condensed group by group. The robust pair's
    blocks span three intervals (the default with several scenarios), factorised through them."""
    p = ho.load_model("paper", l_end=40.0, n=4)
    kw = dict(intervals=12, jerk_max=5.0, verbose=False, ocp_modes=2, degree=3, hold=1.0)
    if case.startswith("robust"):
        p = p.replace(excitation="sheave", sheave_diameter=0.5, sheave_phase=0.3)
        cn = capture_condensed(monkeypatch, lambda: optimize_robust(
            p, [make_scenario({}, "a"), make_scenario({"excitation": "fixed", "m": 3000.0}, "b")], 12.0, **kw))
        assert any(m.chain is not None for m in cn.maps)
    elif case.startswith("nominal, blocks"):
        cn = capture_condensed(monkeypatch, lambda: ocp.optimize_profile(p, 12.0, span=2, **kw))
        assert any(m.chain is not None for m in cn.maps)
    elif case == "free-spinning swivel":
        cn = capture_condensed(monkeypatch, lambda: ocp.optimize_profile(p.replace(lam=0.0), 12.0, **kw))
        assert len({g.y.shape[1] for g in cn.groups}) == 2
    else:
        cn = capture_condensed(monkeypatch, lambda: ocp.optimize_profile(p, 12.0, force_max=2.1e4, force_min=1e4, **kw))
    rng = np.random.default_rng(5)
    w0 = cn.x[cn.w_idx] + 0.02 * rng.standard_normal(cn.n_w)
    lam_r = rng.standard_normal(cn.n_r)
    f0, g0 = cn.values(w0)
    assert np.abs(cn.nlp.g(cn.full_x(w0), cn.p).full().ravel()[cn.c_idx]).max() < 1e-9
    grad, J = cn.gradient(w0), ca.DM(cn.jac_pattern.sparsity, cn.jacobian(w0)).sparse()
    Hu = ca.DM(cn.hess_pattern.sparsity, cn.hessian(w0, 0.8, lam_r)).sparse()
    H = Hu + Hu.T - np.diag(Hu.diagonal())
    direction = rng.standard_normal(cn.n_w)
    errors = {}
    for h in (1e-3, 1e-4, 1e-5):
        dw = h * direction
        (fa, ga), (fb, gb) = cn.values(w0 + dw), cn.values(w0 - dw)
        dl = (lagrangian_gradient(cn, w0 + dw, 0.8, lam_r) - lagrangian_gradient(cn, w0 - dw, 0.8, lam_r)) / 2
        errors[h] = np.array([abs((fa - fb) / 2 - grad @ dw) / abs(grad @ dw),
                              np.abs((ga - gb) / 2 - J @ dw).max() / np.abs(J @ dw).max(),
                              np.abs(dl - H @ dw).max() / np.abs(H @ dw).max()])
    # central differences: the error falls as h^2 (measured 1e-2 per decade) until the values' noise
    # (y(w) is exact to a residual of ~1e-10) takes over, at 1e-9 to 4e-6 here, at 3e-5 for the
    # robust pair's blocks of three intervals (their solves amplify the residual more); a wrong
    # derivative leaves an error of order one at every step
    best = np.min(np.stack(list(errors.values())), axis=0)
    assert np.all(best <= 1e-4), errors


def test_condensed_solve_reaches_the_full_space_optimum():
    """The planner condensed (the default) and in the full space: one NLP, one optimum (objective to
    1e-6, the profile to 1e-4 m and m/s^2, IPOPT's tolerance), and the condensed solve's multipliers
    of the eliminated rows warm-start the full-space solve, which accepts them at once."""
    p = ho.load_model("paper", l_end=40.0, e_amp=0.0, n=4)
    kw = dict(intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone", ocp_modes=2, degree=3, w_u=1.0)
    condensed = ocp.optimize_profile(p, 12.0, **kw)
    full = ocp.optimize_profile(p, 12.0, condensed=False, **kw)
    assert condensed.stats["condensed"] and not full.stats["condensed"]
    assert condensed.stats["objective"] == pytest.approx(full.stats["objective"], rel=1e-6)
    t = np.linspace(0.0, 12.0, 241)
    for k in (0, 2):
        assert np.abs(condensed.profile.evaluate(t)[k] - full.profile.evaluate(t)[k]).max() < 1e-4
    chained = ocp.optimize_profile(p, 12.0, span=3, **kw)  # (blocks of three intervals: the same NLP)
    assert chained.stats["objective"] == pytest.approx(full.stats["objective"], rel=1e-6)
    assert np.abs(chained.profile.evaluate(t)[2] - full.profile.evaluate(t)[2]).max() < 1e-4
    again = ocp.optimize_profile(p, 12.0, condensed=False, warm_start=condensed, **kw)
    assert again.stats["iterations"] <= 3
    assert again.stats["objective"] == pytest.approx(full.stats["objective"], rel=1e-6)


def test_condensed_option_is_validated():
    assert ocp.OcpOptions().condensed is True
    assert ocp.OcpOptions(solver="fatrop").condensed is True
    assert ocp.OcpOptions(solver="fatrop", derivatives="ad").condensed is False
    assert ocp.OcpOptions(declaration="stages").condensed is False
    assert ocp.OcpOptions(free_time=True).condensed is False
    with pytest.raises(ValueError, match="condensed = True: needs derivatives = 'chain_rule' and declaration = 'stages'"):
        ocp.OcpOptions(solver="fatrop", derivatives="ad", condensed=True)
    with pytest.raises(ValueError, match="condensed = 'yes': must be True, False or None"):
        ocp.OcpOptions(condensed="yes")
    assert ocp.OcpOptions(span=4).span == 4
    for bad in (0, 2.5, True, 226):
        with pytest.raises(ValueError, match=f"span = {bad!r}: must be an integer from 1 to intervals = 225"):
            ocp.OcpOptions(span=bad)
    with pytest.raises(ValueError, match="span = 3: only with the condensed solve of the block declaration"):
        ocp.OcpOptions(span=3, condensed=False)


@pytest.mark.parametrize("excitation", ["fixed", "sheave"])
def test_compiled_point_functions_give_the_virtual_machines_numbers(excitation):
    """The collocation point's residual, Jacobian and Hessian compiled to C (planning.compiled_points)
    against the same SX Functions in CasADi's virtual machine, at random points over the table's lengths:
    the same operations, so the same numbers to the last bits."""
    sheave = {"sheave_diameter": 0.955} if excitation == "sheave" else {}
    p_int = ocp.internal_model_params(ho.load_model("paper", excitation=excitation, **sheave), ocp.OcpOptions(ocp_modes=2))
    lo, hi = sorted((p_int.l0, p_int.l_end))
    model, phys = model_for(p_int), physical_vector(p_int)
    vm = collocation_point(p_int, model, phys, lo, hi, compiled=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CompileWarning)  # (a fallback to the virtual machine would compare it with itself)
        compiled = collocation_point(p_int, model, phys, lo, hi, compiled=True)
    Ni = model.n_reduced
    rng = np.random.default_rng(7)
    for _ in range(5):
        u = rng.standard_normal(4 * Ni + 5) * 0.1
        u[4 * Ni] = rng.uniform(lo, hi)
        mu = rng.standard_normal(Ni)
        pairs = [(vm.residual(u[:2 * Ni], u[2 * Ni:4 * Ni], u[4 * Ni:]),
                  compiled.residual(u[:2 * Ni], u[2 * Ni:4 * Ni], u[4 * Ni:])),
                 (vm.jacobian(u), compiled.jacobian(u)), (vm.hessian(u, mu), compiled.hessian(u, mu))]
        for a, b in pairs:
            a, b = np.asarray(ca.DM(a)), np.asarray(ca.DM(b))
            assert np.abs(a - b).max() <= 1e-13 * max(np.abs(a).max(), 1.0)


def test_compiled_option_is_validated():
    assert ocp.OcpOptions().compiled is None
    with pytest.raises(ValueError, match="compiled = True: only with the condensed solve"):
        ocp.OcpOptions(condensed=False, compiled=True)
    with pytest.raises(ValueError, match="compiled = 1: must be True, False or None"):
        ocp.OcpOptions(compiled=1)


def test_one_compilation_serves_every_payload_and_sheave_phase(tmp_path, monkeypatch):
    """The compiled point functions take the hoist's numbers as inputs: another payload or sheave phase
    of one discretisation finds the shared object already compiled (one file in the cache)."""
    monkeypatch.setenv("HOIST_OCP_CACHE", str(tmp_path))
    for m, phase in ((2000.0, 0.0), (3000.0, 1.5708)):
        p = ho.load_model("paper", excitation="sheave", sheave_diameter=0.955, m=m, sheave_phase=phase)
        p_int = ocp.internal_model_params(p, ocp.OcpOptions(ocp_modes=2))
        lo, hi = sorted((p_int.l0, p_int.l_end))
        with warnings.catch_warnings():
            warnings.simplefilter("error", CompileWarning)
            collocation_point(p_int, model_for(p_int), physical_vector(p_int), lo, hi, compiled=True)
    assert len(list(tmp_path.glob("hoist_collocation_point_*.so"))) == 1
