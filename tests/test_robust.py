"""Robustness: scenarios parsed and checked, a profile evaluated over scenarios (against direct
simulations), and the robust NLP (worst case no worse than either single-scenario optimum)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hoist_ocp as ho
from hoist_ocp.cli import main
from hoist_ocp.planning import ocp
from hoist_ocp.planning.evaluation import evaluate_profile, read_evaluation
from hoist_ocp.planning.problem import OcpOptions
from hoist_ocp.planning.robust import optimize_robust, robust_start, scenario_objectives
from hoist_ocp.scenarios import (FIXED_FIELDS, ScenarioError, check_scenarios, load_scenarios, make_scenario,
                                 parse_scenario)


def test_parse_scenario_and_the_default_set():
    s = parse_scenario(" m=1500 , lam=0.25")
    assert s.overrides == (("lam", 0.25), ("m", 1500.0)) and s.name == "lam=0.25,m=1500"
    assert parse_scenario("").overrides == () and parse_scenario("").name == "nominal"
    paper = load_scenarios("paper_scenarios")
    assert len(paper) == 7 and paper[0].overrides == ()
    p = ho.load_model("paper")
    omegas = sorted(s.apply(p).e_omega for s in paper)
    assert omegas[0] == pytest.approx(0.9 * p.e_omega) and omegas[-1] == pytest.approx(1.1 * p.e_omega)


@pytest.mark.parametrize("text, match", [("m", "not KEY=VALUE"), ("m=", "not KEY=VALUE"), ("foo=1", "unknown"),
                                         ("m=1,m=2", "twice"), ("m=abc", "must be a number"),
                                         ("l_end=100", "cannot vary"), ("n=4", "cannot vary")])
def test_bad_scenarios_are_refused(text, match):
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(text)


def test_out_of_range_value_names_the_scenario():
    with pytest.raises(ScenarioError, match="scenario 'lam=2'.*lam"):
        parse_scenario("lam=2").apply(ho.load_model("paper"))
    with pytest.raises(ScenarioError, match="twice"):
        check_scenarios([make_scenario({}, "a"), make_scenario({"m": 3.0}, "a")])


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.sampled_from(["m", "lam", "e_omega", "Tb1", "J", "Q23"]),
                       st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=3))
def test_any_scenario_is_applied_or_refused_by_name(values):
    """Whatever the numbers, a scenario either gives a valid model or a ScenarioError naming a field."""
    p = ho.load_model("paper", n=2)
    text = ",".join(f"{k}={v!r}" for k, v in values.items())
    try:
        q = parse_scenario(text).apply(p)
    except ScenarioError as exc:
        assert any(k in str(exc) for k in values)
    else:
        for k, v in values.items():
            assert getattr(q, k) == pytest.approx(float(v))


@pytest.mark.parametrize("content, match", [("[[scenario]]\nname = 'x'\nm = -3.0\n", "scenario 'x'.*m = -3"),
                                            ("[[scenario]]\nfoo = 1\n", "unknown model field 'foo'"),
                                            ("[[scenario]]\nl0 = 5.0\n", "cannot vary"),
                                            ("title = 'x'\n", "unknown top-level key"),
                                            ("description = 'x'\n", r"needs one or more \[\[scenario\]\]"),
                                            ("[[scenario\n", "not valid TOML")])
def test_bad_scenario_file_is_one_line_exit_2(tmp_path, capsys, content, match):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    code = main(["evaluate", "--modes", "2", "--scenarios", str(path), "--out", str(tmp_path / "t.csv")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    import re
    assert re.search(match, err)
    assert not (tmp_path / "t.csv").exists()


def test_scenario_files_are_not_models():
    with pytest.raises(ho.ParameterError, match="scenario set"):
        ho.load_model("paper_scenarios")
    with pytest.raises(ho.ParameterError) as exc:
        ho.load_model("no_such_model")
    assert "paper_scenarios" not in str(exc.value)
    assert set(FIXED_FIELDS) >= {"l0", "l_end"}


def test_evaluation_equals_direct_simulations(tmp_path):
    """Every number of the table is profile_metrics of a direct simulation of that scenario's model,
    and the percentages and the worst case follow from them; the CSV reads back the same."""
    p = ho.load_model("paper", n=3, n_guide=2)
    profile = ho.scurve_profile(p, 1.0, duration=46.0)
    scenarios = [make_scenario({}, "nominal"), parse_scenario("m=3000,lam=0.25")]
    ev = evaluate_profile(p, profile, scenarios, after=2.0, comparison_jerk=0.8)
    for s in scenarios:
        ps = s.apply(p)
        refs = {"profile": profile, "trapezoid": ho.trapezoid_profile(ps),
                "scurve": ho.scurve_profile(ps, 0.8, duration=float(profile.arrival))}
        for label, prof in refs.items():
            T = float(prof.arrival)
            direct = ocp.profile_metrics(ps, ho.simulate(ps, prof, t_end=T + 2.0), T)
            assert ev.metrics[s.name][label] == direct
        assert ev.percent(s.name, "profile", "peak_u1_dyn") == pytest.approx(
            100 * ev.metrics[s.name]["profile"]["peak_u1_dyn"] / ev.metrics[s.name]["trapezoid"]["peak_u1_dyn"])
    worst, scenario = ev.worst()["peak_theta1"]
    assert worst == max(ev.percent(s.name, "profile", "peak_theta1") for s in scenarios)
    path = tmp_path / "t.csv"
    path.write_text("")
    with open(path, "w") as fh:
        ev.csv_writer()(fh)
    back = read_evaluation(path)
    assert [s.overrides for s in back.scenarios] == [s.overrides for s in scenarios]
    for s in scenarios:
        for label in ("profile", "trapezoid"):
            for name, value in ev.metrics[s.name][label].items():
                assert back.metrics[s.name][label][name] == pytest.approx(value, rel=1e-9)


SMALL = dict(intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone", ocp_modes=2, degree=3, w_u=1.0)


@pytest.fixture(scope="module")
def two_scenarios():
    p = ho.load_model("paper", l_end=40.0, n=4)
    a, b = make_scenario({}, "a"), make_scenario({"m": 3000.0, "e_omega": 11.3}, "b")
    robust = optimize_robust(p, [a, b], 12.0, theta_max=0.03, **SMALL)
    singles = {s.name: optimize_robust(p, [s], 12.0, theta_max=0.03, **SMALL) for s in (a, b)}
    return p, (a, b), robust, singles


@pytest.mark.slow
def test_robust_worst_case_no_worse_than_either_single_optimum(two_scenarios):
    """min_P max_s J_s(P) <= max_s J_s(P_a) and <= max_s J_s(P_b), each single optimum evaluated
    on both scenarios by the same NLP (its jerk pinned); the robust J_s are what the NLP reports."""
    p, scenarios, robust, singles = two_scenarios
    assert robust.stats["success"]
    worst = max(robust.stats["scenario_objectives"])
    assert robust.stats["objective"] == pytest.approx(worst + 0.0, rel=0.05)  # plus the small jerk term
    pinned = scenario_objectives(p, list(scenarios), robust.profile, theta_max=0.03, **SMALL)
    np.testing.assert_allclose(list(pinned.values()), robust.stats["scenario_objectives"], rtol=1e-4)
    for name, single in singles.items():
        other = scenario_objectives(p, list(scenarios), single.profile, **SMALL)
        assert other[name] == pytest.approx(single.stats["scenario_objectives"][0], rel=1e-4)
        assert worst <= max(other.values()) * (1 + 1e-6)
    # the robust optimum trades: each scenario is worse than its own optimum, never better
    for k, (name, single) in enumerate(singles.items()):
        assert robust.stats["scenario_objectives"][k] >= single.stats["scenario_objectives"][0] * (1 - 1e-6)


@pytest.mark.slow
def test_robust_constraints_hold_in_both_scenarios(two_scenarios):
    p, scenarios, robust, _ = two_scenarios
    table = ocp.profile_table(robust.profile, 0.01)
    t, l, v, a, jerk = table.T
    assert l[0] == pytest.approx(p.l0) and l[-1] == pytest.approx(p.l_end, abs=1e-6)
    assert v.min() >= -1e-6 and v.max() <= p.v_max + 1e-6
    assert np.abs(a).max() <= p.a_max + 1e-6 and np.abs(jerk).max() <= 5.0 + 1e-6
    assert set(robust.scenarios) == {"a", "b"}
    for name, predicted in robust.scenarios.items():
        assert np.abs(predicted["theta1"]).max() <= 0.03 * (1 + 1e-6)
        assert np.abs(predicted["hold"]["theta1"]).max() <= 0.03 * (1 + 1e-6)
    # the two scenarios' predictions differ (their models do), the profile is one
    assert np.abs(robust.scenarios["a"]["u1"] - robust.scenarios["b"]["u1"]).max() > 1e-4


@pytest.mark.slow
def test_robust_plan_warm_starts(two_scenarios, tmp_path):
    """A robust re-solve from its own optimum (every scenario's states and the multipliers) takes at
    most 3 iterations to the same objective; started from a single scenario's profile (in both
    scenarios) it reaches the cold optimum; the mean of the J_s is at most the worst one's optimum."""
    p, scenarios, robust, singles = two_scenarios
    again = optimize_robust(p, list(scenarios), 12.0, warm_start=robust, theta_max=0.03, **SMALL)
    assert again.stats["iterations"] <= 3
    assert again.stats["objective"] == pytest.approx(robust.stats["objective"], rel=1e-6)
    # the same from the solution saved and read back (every scenario's states and predictions)
    ocp.write_solution(tmp_path / "robust.npz", robust)
    back = ocp.read_solution(tmp_path / "robust.npz")
    assert list(back.scenarios) == ["a", "b"] and len(back.iterate["scenario_values"]) == 2
    assert np.array_equal(back.scenarios["b"]["u1"], robust.scenarios["b"]["u1"])
    reloaded = optimize_robust(p, list(scenarios), 12.0, warm_start=back, theta_max=0.03, **SMALL)
    assert reloaded.stats["iterations"] <= 3
    from_single = optimize_robust(p, list(scenarios), 12.0, warm_start=singles["a"].profile, theta_max=0.03, **SMALL)
    assert from_single.stats["objective"] == pytest.approx(robust.stats["objective"], rel=1e-4)
    # the single scenario's solution has other sizes: its profile, not its multipliers, is the start
    from_solution = optimize_robust(p, list(scenarios), 12.0, warm_start=singles["a"], theta_max=0.03, **SMALL)
    assert from_solution.stats["objective"] == pytest.approx(robust.stats["objective"], rel=1e-4)
    mean = optimize_robust(p, list(scenarios), 12.0, robust="mean", theta_max=0.03, **SMALL)
    assert mean.stats["robust"] == "mean"
    assert np.mean(mean.stats["scenario_objectives"]) <= np.mean(robust.stats["scenario_objectives"]) * (1 + 1e-6)
    assert max(mean.stats["scenario_objectives"]) >= max(robust.stats["scenario_objectives"]) * (1 - 1e-6)


@pytest.mark.slow
def test_robust_plan_from_the_nominal_optimum(two_scenarios):
    """The nominal start plans scenario a alone first (the same iterations and objective as its own
    plan), and here the robust NLP reaches from it the optimum of the default S-curve start."""
    p, scenarios, robust, _ = two_scenarios
    assert robust.stats["start"] == "scurve" and "start_plan" not in robust.stats
    nominal = ocp.optimize_profile(p, 12.0, theta_max=0.03, **SMALL)
    homotopy = optimize_robust(p, list(scenarios), 12.0, warm_start="nominal", theta_max=0.03, **SMALL)
    assert homotopy.stats["start"] == "nominal"
    assert homotopy.stats["start_plan"]["iterations"] == nominal.stats["iterations"]
    assert homotopy.stats["start_plan"]["objective"] == pytest.approx(nominal.stats["objective"], rel=1e-9)
    assert homotopy.stats["objective"] == pytest.approx(robust.stats["objective"], rel=1e-4)


def test_robust_start_rule():
    """None is the S-curve (no solve), as is a nominal start of one scenario (nothing to start from);
    a plan is the start as given; other values are refused by name."""
    p = ho.load_model("paper", l_end=40.0, n=4)
    a, b = make_scenario({}, "a"), make_scenario({"m": 3000.0}, "b")
    opt = OcpOptions(duration=12.0, **SMALL)
    assert robust_start([p, p], [a, b], opt, None) == (None, {"start": "scurve"})
    assert robust_start([p], [a], opt, "nominal") == (None, {"start": "scurve"})
    assert robust_start([p, p], [a, b], opt, "scurve") == (None, {"start": "scurve"})
    prof = ho.scurve_profile(p, 5.0, duration=12.0)
    assert robust_start([p, p], [a, b], opt, prof) == (prof, {"start": "given plan"})
    for bad in ("cold", 3, ["nominal"]):
        with pytest.raises(ValueError, match="warm_start = .*allowed values are 'nominal', 'scurve'"):
            robust_start([p, p], [a, b], opt, bad)


def test_warm_start_multipliers_of_another_nlp_are_dropped():
    """A warm start from a solution whose NLP has other constraints (here: without the torsion bound)
    starts from its primal point only and solves to the cold optimum; one of another trip is refused."""
    p = ho.load_model("paper", l_end=40.0, n=4)
    kw = dict(SMALL, intervals=20)
    free = ocp.optimize_profile(p, 12.0, **kw)
    bounded = ocp.optimize_profile(p, 12.0, theta_max=0.03, **kw)
    warm = ocp.optimize_profile(p, 12.0, theta_max=0.03, warm_start=free, **kw)
    assert warm.stats["objective"] == pytest.approx(bounded.stats["objective"], rel=1e-5)
    # a solution of another trip is refused as its profile is, whatever the sizes
    with pytest.raises(ValueError, match="arrives at 12 s"):
        ocp.optimize_profile(p, 13.0, warm_start=free, **kw)
    with pytest.raises(ValueError, match="l_end = 40 m, the model's 30 m"):
        ocp.optimize_profile(p.replace(l_end=30.0), 12.0, warm_start=free, **kw)


def test_robust_options_are_checked():
    p = ho.load_model("paper", l_end=40.0, n=4)
    with pytest.raises(ValueError, match="robust = 'best'"):
        optimize_robust(p, [make_scenario({}, "a")], 12.0, robust="best", **SMALL)
    with pytest.raises(ValueError, match="solver = 'fatrop'"):
        optimize_robust(p, [make_scenario({}, "a")], 12.0, **dict(SMALL, solver="fatrop"))
    with pytest.raises(ValueError, match="at least 4"):
        scenario_objectives(p, [make_scenario({}, "a")], ho.scurve_profile(p, 5.0, duration=12.0), **dict(SMALL, intervals=3))
    with pytest.raises(ScenarioError, match="v_max cannot vary"):
        optimize_robust(p, [make_scenario({}, "a"), make_scenario({"v_max": 5.0}, "b")], 12.0, **SMALL)


@pytest.mark.slow
def test_cli_robust_optimize_and_evaluate(tmp_path, capsys):
    """optimize --scenario ... writes the profile and the per-scenario report; evaluate reads the
    profile back and gives the same table (the same simulations); a re-plan starts from the file."""
    common = ["--set", "l_end=40", "--modes", "4", "--quiet"]
    out, report = tmp_path / "r.csv", tmp_path / "r.md"
    plan = ["optimize", *common, "--duration", "12", "--intervals", "40", "--ocp-modes", "2", "--degree", "3",
            "--jerk-max", "5", "--scenario", "m=3000", "--scenario", "e_omega=11.3", "--force-max", "1e6"]
    code = main([*plan, "--out", str(out), "--report", str(report)])
    assert code == 0, capsys.readouterr().err
    text = report.read_text()
    assert "m=3000" in text and "e_omega=11.3" in text and "Worst case" in text
    # the verified sheave force of every scenario against the bound, as a single plan reports its own
    forces = text.split("Sheave force on the verified runs")[1]
    assert "m=3000:" in forces and "e_omega=11.3:" in forces
    table = tmp_path / "t.csv"
    assert main(["evaluate", *common, "--profile", str(out), "--scenario", "m=3000", "--scenario", "e_omega=11.3",
                 "--out", str(table), "--workers", "2"]) == 0
    ev = read_evaluation(table)
    assert [s.name for s in ev.scenarios] == ["m=3000", "e_omega=11.3"]
    assert ev.worst_target()[0] < 100.0  # the robust profile beats the trapezoid in both scenarios
    assert main([*plan, "--warm-start", str(out), "--out", str(tmp_path / "again.csv")]) == 0
    # the start: the S-curve by default (the report says so), the nominal optimum on request
    assert "Started from the S-curve." in text
    nominal = tmp_path / "nominal.md"
    assert main([*plan, "--robust-start", "nominal", "--out", str(tmp_path / "n.csv"), "--report", str(nominal)]) == 0
    assert "Started from the first scenario's own optimum" in nominal.read_text()


def test_the_worst_case_of_a_lower_bound_is_its_smallest_value():
    """For a margin (the smallest rope force) the worst case is the scenario where it is least: the
    worst-case row gives that value and that scenario's percentage, not the largest percentage."""
    from hoist_ocp.planning.evaluation import LABELS, METRICS, Evaluation
    from hoist_ocp.scenarios import Scenario

    def metrics(rope, trapezoid_rope):
        base = {m: 1.0 for m in METRICS}
        return {label: dict(base, min_rope_force=rope if label != "trapezoid" else trapezoid_rope) for label in LABELS}

    ev = Evaluation(scenarios=[Scenario("a"), Scenario("b")],
                    metrics={"a": metrics(1000.0, 500.0), "b": metrics(2000.0, 100.0)}, options={"lam": 0.5})
    worst = [r for r in ev.rows() if r["scenario"] == "worst case" and r["profile"] == "profile"][0]
    assert worst["min_rope_force"] == 1000.0 and ev.worst()["min_rope_force"] == (1000.0, "a")
    assert worst["min_rope_force_pct"] == pytest.approx(200.0)  # scenario a's, not b's 2000 %


@pytest.mark.slow
def test_one_scenario_robust_plan_is_the_nominal_plan():
    """The robust problem over the nominal scenario alone (epigraph t >= J) has the nominal problem's
    optimum: the same profile (to 1e-6 m and m/s^2) and the same verified metrics (to 1e-6 relative)."""
    p = ho.load_model("paper", l_end=40.0, n=4)
    kw = dict(intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone", ocp_modes=2, degree=3, w_u=1.0)
    nominal = ocp.optimize_profile(p, 12.0, **kw)
    robust = optimize_robust(p, [make_scenario({}, "nominal")], 12.0, **kw)
    assert robust.stats["objective"] == pytest.approx(nominal.stats["objective"], rel=1e-6)
    t = np.linspace(0.0, 12.0, 241)
    for k in (0, 2):
        assert np.abs(nominal.profile.evaluate(t)[k] - robust.profile.evaluate(t)[k]).max() < 1e-6
    runs = ocp.verify(p, {"nominal": nominal.profile, "robust": robust.profile}, after=3.0)
    for name in ("peak_theta1", "peak_u1_dyn", "residual_u1", "residual_theta1"):
        assert runs["robust"]["metrics"][name] == pytest.approx(runs["nominal"]["metrics"][name], rel=1e-6)


@pytest.mark.parametrize("hold", [0.0, 1.0])
def test_robust_plan_condensed_in_chained_blocks_equals_the_full_space_plan(hold):
    """Three scenarios (a free-spinning swivel among them, whose intervals split into blocks of two
    sizes) on 41 intervals, with and without a hold: the condensed solve in blocks of three intervals
    (the default with several scenarios) reaches the full-space optimum."""
    p = ho.load_model("paper", l_end=40.0, e_amp=0.0, n=4)
    kw = dict(intervals=41, jerk_max=5.0, verbose=False, mu_strategy="monotone", ocp_modes=2, degree=3, w_u=1.0,
              hold=hold)
    scenarios = [make_scenario({}, "a"), make_scenario({"lam": 0.0}, "free"), make_scenario({"m": 3000.0}, "heavy")]
    chained = optimize_robust(p, scenarios, 12.0, **kw)
    full = optimize_robust(p, scenarios, 12.0, condensed=False, **kw)
    assert chained.stats["objective"] == pytest.approx(full.stats["objective"], rel=1e-6)  # (IPOPT's tolerance)
    t = np.linspace(0.0, 12.0, 121)
    assert np.abs(chained.profile.evaluate(t)[2] - full.profile.evaluate(t)[2]).max() < 1e-4
