"""Hostile input, round two: the planner, scenarios, result files, the outputs and the public API.

Each rule is tested as a rule (its family of cases), with a property-based test where the inputs
are open-ended: one line naming what is wrong and exit 2 (a TypeError/ValueError in the library),
or a valid answer; never an input overwritten, never gigabytes allocated for a small file."""

import json
import math
import os
import signal
import stat
import subprocess
import sys
import time
import tracemalloc
import warnings
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hoist_ocp as ho
from hoist_ocp.cli import join_negative_numbers, main
from hoist_ocp.outputs import OutputError, check_file, check_outputs, commit
from hoist_ocp.params import InertFieldWarning
from hoist_ocp.planning import check_evaluation, evaluate_profile
from hoist_ocp.planning.metrics import force_bound_check
from hoist_ocp.planning.problem import OcpOptions, check_problem, nlp_size, options_for
from hoist_ocp.scenarios import ScenarioError, load_scenarios, parse_scenario
from test_inputs import one_line_exit as one_line

SMALL = ["--modes", "2", "--quiet"]


@pytest.fixture(scope="module")
def small_result(tmp_path_factory):
    """A short saved result (n = 2): its .npz and .csv."""
    p = ho.load_model("paper", n=2)
    res = ho.simulate(p, ho.trapezoid_profile(p), t_end=1.0)
    d = tmp_path_factory.mktemp("result")
    res.save(d / "r.npz")
    res.save(d / "r.csv")
    return res, d / "r.npz", d / "r.csv"


# ---- an input is never an output -----------------------------------------------------------------

def _profile_file(tmp_path):
    p = ho.load_model("paper")
    prof = ho.scurve_profile(p, 1.0)
    t = np.union1d(np.linspace(0.0, prof.arrival, 400), prof.breaks)
    lv, vv, av, _ = prof.evaluate(t)
    path = tmp_path / "p.csv"
    np.savetxt(path, np.column_stack([t, lv, vv, av]), delimiter=",", header="t,l,v,a", comments="")
    return path


@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_the_input_profile_is_never_overwritten(tmp_path, capsys, command):
    profile = _profile_file(tmp_path)
    before = profile.read_bytes()
    os.link(profile, tmp_path / "hard.csv")
    (tmp_path / "soft.csv").symlink_to(profile)
    for out in (profile, tmp_path / "hard.csv", tmp_path / "soft.csv", tmp_path / "sub" / ".." / "p.csv"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        line = one_line([command, *SMALL, "--profile", str(profile), "--out", str(out), "--force"], capsys)
        assert "the input --profile" in line
    assert profile.read_bytes() == before


def test_model_and_scenario_files_are_inputs(tmp_path):
    model = tmp_path / "m.toml"
    model.write_text("x = 1\n")
    scen = tmp_path / "s.toml"
    for outputs in ({"--out": model}, {"--report": scen}):
        with pytest.raises(OutputError, match="is the input"):
            check_outputs(outputs, {"--model": model, "--scenarios": scen})
    with pytest.raises(OutputError, match="the outputs must differ"):
        check_outputs({"--out": tmp_path / "a.csv", "--plot": tmp_path / "." / "a.csv"}, {})


# ---- the outputs' mode, links and the file system ------------------------------------------------

def test_outputs_keep_the_umask_and_an_existing_files_mode(tmp_path):
    old = os.umask(0o022)
    try:
        new = tmp_path / "new.csv"
        commit([(new, lambda fh: fh.write("a"), "w")])
        assert stat.S_IMODE(new.stat().st_mode) == 0o644
        existing = tmp_path / "old.csv"
        existing.write_text("x")
        existing.chmod(0o640)
        commit([(existing, lambda fh: fh.write("b"), "w")])
        assert stat.S_IMODE(existing.stat().st_mode) == 0o640 and existing.read_text() == "b"
    finally:
        os.umask(old)


def test_a_dangling_link_is_an_existing_output(tmp_path):
    link = tmp_path / "out.csv"
    link.symlink_to(tmp_path / "nowhere.csv")
    with pytest.raises(OutputError, match="exists") as exc:
        check_file(link, (".csv",))
    assert exc.value.needs_force
    assert check_file(link, (".csv",), force=True) == link


@pytest.mark.skipif(not os.path.isdir("/sys/kernel"), reason="needs /sys")
def test_an_unwritable_file_system_is_refused_before_the_work(capsys):
    started = time.perf_counter()
    line = one_line(["simulate", *SMALL, "--out", "/sys/t.csv"], capsys)
    assert "no file can be created" in line and time.perf_counter() - started < 5


# ---- the planner's sizes, bounds and options -----------------------------------------------------

def test_nlp_size_estimate_matches_the_built_problem():
    """The estimate against the variable count the transcription reports (the default problem:
    27,815 variables, docs/planner.md) and a small one built here."""
    p = ho.load_model("paper")
    assert abs(nlp_size(p, OcpOptions()) - 27815) < 0.01 * 27815
    small = dict(intervals=20, degree=3, hold=0.0, max_iter=1, verbose=False)
    try:
        stats = ho.optimize_profile(p, 45.0, **small).stats
    except ho.OcpError as exc:
        stats = exc.stats
    assert abs(nlp_size(p, OcpOptions(**small)) - stats["variables"]) < 0.02 * stats["variables"]


@pytest.mark.parametrize("args, words", [
    (["--intervals", "100000000"], "variables"),
    (["--hold", "1e9"], "variables"),
    (["--duration", "1e5", "--intervals", "3", "--hold", "0"], "samples"),
    (["--scenario", "m=1500", "--intervals", "40000"], "variables"),
    (["--intervals", "2"], "intervals = 2"),
    (["--hold", "0.05"], "hold = 0.05"),
    (["--force-min", "1e9"], "force_min"),
    (["--force-max", "1000"], "force_max"),
    (["--scenario", "m=5000", "--force-max", "40000"], "m = 5000"),
    (["--solver", "fatrop", "--mu-strategy", "monotone"], "mu_strategy"),
    (["--solver", "fatrop", "--line-search", "filter"], "line_search"),
    (["--robust", "mean"], "--robust"),
    (["--robust-start", "scurve"], "--robust-start"),
    (["--time-weight", "2"], "time_weight"),
    (["--tol", "0"], "tol = 0"),
    (["--tol", "-1e-6"], "tol = -1e-06"),
    (["--warm-max-iter", "-1"], "--warm-max-iter -1: must be >= 1, or 0"),
    (["--jerk-max", "1e20"], "jerk_max = 1e+20 m/s^3: must be > 0 and at most 1e+06"),
    (["--w-u", "1e300"], "w_u = 1e+300: must be between 0 and 1e+06"),
    (["--w-hold", "-1"], "w_hold = -1.0: must be between 0 and 1e+06"),
])
def test_planner_refuses_before_it_builds(tmp_path, capsys, args, words):
    started = time.perf_counter()
    line = one_line(["optimize", *SMALL, "--out", str(tmp_path / "o.csv"), *args], capsys)
    assert words in line
    assert time.perf_counter() - started < 10 and not (tmp_path / "o.csv").exists()


def test_force_bounds_at_rest_and_per_scenario():
    p = ho.load_model("paper")
    rest = (p.m + p.rho1 * np.array([p.l0, p.l_end])) * p.g
    check_problem(p, OcpOptions(force_min=0.99 * rest.min(), force_max=1.01 * rest.max()))
    with pytest.raises(ValueError, match="force_min"):
        check_problem(p, OcpOptions(force_min=1.01 * rest.min()))
    heavy = parse_scenario("m=3000").apply(p)
    with pytest.raises(ValueError, match="m = 3000"):
        check_problem(p, OcpOptions(force_max=1.01 * rest.max()), [p, heavy])
    line, warned = force_bound_check(None, 3e4, {"a": (1e4, 2.9e4), "b": (1e4, 3.1e4)})
    assert "'a'" not in " ".join(warned) and len(warned) == 1 and "'b'" in warned[0]
    assert "a: 10000 to 29000 N" in line and "b: 10000 to 31000 N" in line
    assert force_bound_check(None, None, {"a": (0, 1)}) == ("", [])


# ---- scenarios ----------------------------------------------------------------------------------

@pytest.mark.parametrize("text", ["dt_out=2", "t_end=10", "basis=paper"])
def test_a_scenario_changes_the_hoist_not_the_measurement(text):
    with pytest.raises(ScenarioError, match="cannot vary"):
        parse_scenario(text)


def test_scenario_names_read_back_to_their_values():
    a, b = parse_scenario("m=1500.0001"), parse_scenario("m=1500.0002")
    assert a.name != b.name and parse_scenario(a.name).overrides == a.overrides
    assert parse_scenario("m=1500").name == "m=1500"


def test_scenario_sets_that_are_not_files(tmp_path, capsys):
    for where in (str(tmp_path), "/dev/null"):
        with pytest.raises(ScenarioError, match="is not a regular file"):
            load_scenarios(where)
    assert "scenario set ''" in one_line(["evaluate", *SMALL, "--scenarios", "", "--out", str(tmp_path / "e.csv")],
                                         capsys)


def test_huge_and_tiny_values_are_bad_input(capsys, tmp_path):
    for text in ("m=1e300", "J=1e300", "Tb1=1e300", "rho2=1e300", "a=1e300", "L=1e300"):
        line = one_line(["evaluate", *SMALL, "--scenario", text, "--out", str(tmp_path / "e.csv")], capsys)
        assert text.split("=")[0] in line


def test_the_sheave_phase_is_an_angle():
    p = ho.load_model("paper", n=2, excitation="sheave", sheave_diameter=0.955)
    far, near = p.replace(sheave_phase=1e17), p.replace(sheave_phase=1e17 % (2 * math.pi))
    assert abs(far.sheave_phase - near.sheave_phase) < 1e-12
    prof = ho.trapezoid_profile(p)
    a, b = (ho.simulate(q, prof, t_end=4.0) for q in (far, near))
    assert np.abs(a.u1 - b.u1).max() <= 1e-9 * np.abs(b.u1).max()
    assert p.replace(sheave_phase=-1.5).sheave_phase == -1.5  # a phase within one turn is kept as given


def test_fields_without_effect_are_said_once(tmp_path, capsys):
    with pytest.warns(InertFieldWarning, match="sheave_diameter has no effect with excitation = 'fixed'"):
        ho.load_model("paper", sheave_diameter=0.9)
    with warnings.catch_warnings():
        warnings.simplefilter("error", InertFieldWarning)
        ho.load_model("paper", excitation="sheave", sheave_diameter=0.9)  # in effect: no warning
    p = ho.load_model("paper", n=2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_evaluation(p, ho.trapezoid_profile(p), load_scenarios("sheave_phase_scenarios"))
    said = [str(w.message) for w in caught if issubclass(w.category, InertFieldWarning)]
    assert said == ["scenarios: sheave_phase has no effect with excitation = 'fixed' (set excitation = 'sheave' for "
                    "a turning sheave)"]
    code = main(["sweep", *SMALL, "--vary", "sheave_diameter=0.5,0.9", "--out", str(tmp_path / "s.csv")])
    err = capsys.readouterr().err.splitlines()
    assert code == 0 and sum("sheave_diameter has no effect" in line for line in err) == 1, err


# ---- the evaluation ------------------------------------------------------------------------------

@pytest.mark.parametrize("trip", [(4.0, 124.0), (244.0, 4.0)])
def test_evaluation_compares_with_the_profiles_own_trip(trip):
    p = ho.load_model("paper", n=2)
    prof = ho.scurve_profile(p, 1.0, l0=trip[0], l_end=trip[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ev = evaluate_profile(p, prof, after=1.0)
    trap = ho.trapezoid_profile(p, l0=trip[0], l_end=trip[1])
    direct = ho.profile_metrics(p, ho.simulate(p, trap, t_end=trap.arrival + 1.0), trap.arrival)
    assert ev.metrics["nominal"]["trapezoid"] == direct


def test_evaluation_errors_are_one_line_before_any_header(tmp_path, capsys):
    profile = _profile_file(tmp_path)
    line = one_line(["evaluate", "--modes", "2", "--profile", str(profile), "--scenario", "v_max=3",
                     "--out", str(tmp_path / "e.csv")], capsys)
    assert "v_max" in line and "np.float64" not in line
    line = one_line(["evaluate", "--modes", "2", "--scheduler", "junk", "--out", str(tmp_path / "e.csv")], capsys)
    assert "scheduler = 'junk'" in line
    line = one_line(["evaluate", "--modes", "2", "--after", "1e9", "--out", str(tmp_path / "e.csv")], capsys)
    assert "allowed" in line


def test_names_that_break_plots_and_tables(tmp_path):
    p = ho.load_model("paper", n=2)
    scenarios = [ho.Scenario("$x^$", ()), ho.Scenario("a | b\nc", (("m", 2500.0),))]
    ev = evaluate_profile(p, ho.scurve_profile(p, 1.0), scenarios, after=1.0)
    table = [line for line in ev.markdown().splitlines() if line.startswith("|")]
    assert len(table) == 4 and all(line.replace("\\|", "").count("|") == table[0].count("|") for line in table)
    from hoist_ocp.plots import plot_evaluation

    plot_evaluation(tmp_path / "e.png", ev)
    assert (tmp_path / "e.png").stat().st_size > 0


# ---- result files --------------------------------------------------------------------------------

def _edited(path, tmp_path, name, array):
    data = dict(np.load(path))
    data[name] = array
    out = tmp_path / f"edited_{name}.npz"
    np.savez(out, **data)
    return out


def test_result_files_that_contradict_themselves(small_result, tmp_path):
    res, npz, _ = small_result
    meta = json.loads(str(np.load(npz)["meta"]))
    meta["params"]["n"] = 5
    cases = [_edited(npz, tmp_path, "meta", np.array(json.dumps(meta))),
             _edited(npz, tmp_path, "l", res.l[:-3]),
             _edited(npz, tmp_path, "q", res.q[:, :-1]),
             _edited(npz, tmp_path, "t", res.t.astype(np.float32))]
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    for path in cases + [trunc]:
        with pytest.raises(ValueError) as exc:
            ho.SimResult.load(path)
        text = str(exc.value)
        assert str(path) in text and "\n" not in text, text


def _huge_member(tmp_path, compressed):
    """A .npz whose q declares 10^9 x 18 floats: in 100 bytes, or as compressed zeros."""
    path = tmp_path / ("zeros.npz" if compressed else "header.npz")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED if compressed else zipfile.ZIP_STORED) as zf:
        for name in ("t", "l", "v", "a", "multipliers", "constraint_residual", "qd"):
            with zf.open(f"{name}.npy", "w") as fh:
                np.lib.format.write_array(fh, np.zeros(3))
        with zf.open("meta.npy", "w") as fh:
            np.lib.format.write_array(fh, np.array(json.dumps({"params": ho.load_model("paper", n=2).as_dict(),
                                                                "method": "fixed", "stats": {}})))
        with zf.open("q.npy", "w", force_zip64=True) as fh:
            header = {"descr": "<f8", "fortran_order": False, "shape": (10**9, 18)}
            np.lib.format.write_array_header_2_0(fh, header)
            chunk = bytes(1 << 20)
            for _ in range(64 if compressed else 0):
                fh.write(chunk)
    return path


@pytest.mark.parametrize("compressed", [False, True])
def test_declared_shapes_are_checked_before_anything_is_read(tmp_path, compressed):
    path = _huge_member(tmp_path, compressed)
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=str(path)):
            ho.SimResult.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, peak


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=4))
def test_any_damaged_result_is_one_line_or_a_consistent_result(small_result, tmp_path_factory, cut, flips):
    res, npz, csv_path = small_result
    for source in (npz, csv_path):
        data = bytearray(source.read_bytes())
        for where, value in flips:
            data[int(where * (len(data) - 1))] = value
        data = data[: max(1, int(cut * len(data)))] if cut < 1.0 else data
        path = tmp_path_factory.mktemp("damaged") / source.name
        path.write_bytes(bytes(data))
        tracemalloc.start()
        try:
            loaded = ho.SimResult.load(path)
        except ValueError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
        else:
            n = loaded.t.size
            assert loaded.q.shape == (n, loaded.layout.size) and loaded.multipliers.shape == (n, 4)
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak < 40 * len(data) + 16 * 2**20


def test_field_points_must_be_numbers_in_the_unit_interval(small_result):
    res = small_result[0]
    for bad in ([np.nan], None, "abc", [0.5, 1.5], [[0.2]]):
        with pytest.raises(ValueError, match="field: x"):
            res.field("axial_force", bad)


def test_a_result_csv_is_a_profile(small_result, tmp_path, capsys):
    _, _, csv_path = small_result
    prof = ho.profile_from_csv(csv_path)
    assert prof.arrival == pytest.approx(1.0)
    assert main(["simulate", *SMALL, "--t-end", "1", "--profile", str(csv_path), "--out", str(tmp_path / "x.npz")]) == 0


# ---- the public API's argument types -------------------------------------------------------------

P = ho.load_model("paper", n=2)
PROFILE = ho.trapezoid_profile(P)
CALLS = {
    "simulate(p)": lambda x: ho.simulate(x, PROFILE, t_end=0.1),
    "simulate(profile)": lambda x: ho.simulate(P, x, t_end=0.1),
    "evaluate_profile(p)": lambda x: ho.evaluate_profile(x, PROFILE),
    "evaluate_profile(profile)": lambda x: ho.evaluate_profile(P, x),
    "evaluate_profile(scenarios)": lambda x: ho.evaluate_profile(P, PROFILE, x),
    "optimize_profile(p)": lambda x: ho.optimize_profile(x, 45.0),
    "optimize_robust(p)": lambda x: ho.optimize_robust(x, [parse_scenario("")]),
    "optimize_robust(scenarios)": lambda x: ho.optimize_robust(P, x),
    "load_model": lambda x: ho.load_model(x),
    "load_scenarios": lambda x: ho.load_scenarios(x),
    "parse_scenario": lambda x: ho.parse_scenario(x),
    "trapezoid_profile": lambda x: ho.trapezoid_profile(x),
    "scurve_profile": lambda x: ho.scurve_profile(x),
    "profile_from_csv": lambda x: ho.profile_from_csv(x),
    "natural_frequencies(p)": lambda x: ho.natural_frequencies(x, 100.0),
    "natural_frequencies(length)": lambda x: ho.natural_frequencies(P, x),
    "rayleigh_damping": lambda x: ho.rayleigh_damping(x, 0.01),
    "quasi_static_u1": lambda x: ho.quasi_static_u1(x, 100.0, 0.0),
    "check_convergence": lambda x: ho.check_convergence(x, PROFILE),
    "profile_metrics": lambda x: ho.profile_metrics(x, None, 1.0),
    "export_c": lambda x: ho.export_c(x, "/nonexistent/dir"),
    "model_for": lambda x: ho.model_for(x),
    "SimResult.load": lambda x: ho.SimResult.load(x),
    "sweep": lambda x: ho.sweep(x),
}
WRONG = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True), st.text(max_size=5),
                  st.lists(st.floats(0, 1), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                  st.just(object()), st.just(b"bytes"))


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(CALLS)), value=WRONG)
def test_wrong_argument_types_are_one_line_naming_the_argument(name, value):
    """Every public function, given a wrong type in one argument: a TypeError or ValueError in one
    line (naming the argument for a TypeError), or a valid answer — never an error from deep inside."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            CALLS[name](value)
        except (TypeError, ValueError, FileNotFoundError) as exc:
            text = str(exc)
            assert text and "\n" not in text.strip(), (name, value, text)
            if isinstance(exc, TypeError):
                assert ":" in text and "expected" in text, (name, value, text)
        except ho.OcpError:
            pass


# ---- the command line ----------------------------------------------------------------------------

def test_negative_numbers_are_option_values():
    assert join_negative_numbers(["--force-min", "-1e9", "--swivel", "-.5", "--quiet"]) == \
        ["--force-min=-1e9", "--swivel=-.5", "--quiet"]
    assert join_negative_numbers(["--set", "x=-1", "--out", "-"]) == ["--set", "x=-1", "--out", "-"]


def test_a_negative_force_bound_parses(tmp_path, capsys):
    line = one_line(["optimize", *SMALL, "--force-min", "-1e9", "--force-max", "-2e9", "--out",
                     str(tmp_path / "o.csv")], capsys)
    assert "force_min" in line or "force_max" in line


@pytest.mark.slow
def test_ctrl_c_during_the_solve_is_an_interrupt(tmp_path):
    """SIGINT while IPOPT iterates (plain and robust): exit 130, one line, no output written."""
    env = dict(os.environ, MPLBACKEND="Agg")
    for extra in ([], ["--scenario", "m=1500", "--scenario", "m=2500"]):
        out = tmp_path / "o.csv"
        cmd = [sys.executable, "-m", "hoist_ocp.cli", "optimize", "--modes", "3", "--out", str(out), *extra]
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env)
        seen, deadline = "", time.time() + 120
        while "iteration" not in seen and time.time() < deadline:  # the progress line: IPOPT is iterating
            seen += proc.stderr.read(1)
        proc.send_signal(signal.SIGINT)
        err = seen + proc.stderr.read()  # (communicate would bypass the text buffer read from)
        proc.wait(timeout=120)
        lines = err.strip().splitlines()
        assert proc.returncode == 130, err[-2000:]
        assert lines[-1] == "hoist-ocp: interrupted; no output written", lines
        assert not any("KeyboardInterruptException" in line or "Traceback" in line for line in lines)
        assert not out.exists() and not list(tmp_path.glob(".o.csv*"))


def test_the_line_search_follows_the_excitation_unless_given():
    """None: the Chen-Goldfarb penalty where a turning sheave excites any of the problem's models, IPOPT's
    filter elsewhere; a given value is kept; FATROP has none; a bad value names the option."""
    fixed = ho.load_model("paper")
    sheave = fixed.replace(excitation="sheave", sheave_diameter=0.955)
    assert options_for(OcpOptions(), [fixed]).line_search == "filter"
    assert options_for(OcpOptions(), [fixed, sheave]).line_search == "cg-penalty"
    assert options_for(OcpOptions(line_search="filter"), [sheave]).line_search == "filter"
    assert options_for(OcpOptions(solver="fatrop"), [sheave]).line_search is None
    with pytest.raises(ValueError, match="line_search = 'wolfe'"):
        OcpOptions(line_search="wolfe")
