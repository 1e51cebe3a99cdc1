"""Hostile but realistic input: one line and exit 2 for bad input, never a traceback, never a file
left behind, nothing of the user's deleted; and the rules behind it (outputs, limits, accuracy)."""

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hoist_ocp as ho
from hoist_ocp.cli import main
from hoist_ocp.export import EXPORT_FILES
from hoist_ocp.sweeps import read_sweep
from hoist_ocp.outputs import OutputError, check_directory, check_file, commit
from hoist_ocp.params import FIELD_NAMES, ParameterError
from hoist_ocp.profiles import ProfileError, ProfileWarning, profile_from_csv
from hoist_ocp.simulation import AccuracyWarning

FAST = ["--modes", "2", "--t-end", "0.2", "--quiet"]


def run_cli(args, tmp_path):
    """The CLI in a subprocess: (exit status, stderr)."""
    env = dict(os.environ, MPLBACKEND="Agg", HOIST_OCP_COMPILED="0")
    proc = subprocess.run([sys.executable, "-m", "hoist_ocp.cli", *args], cwd=tmp_path, capture_output=True,
                          text=True, env=env, timeout=300)
    return proc.returncode, proc.stderr


def one_line_exit(args, capsys, status=2):
    """main(args) in-process: the exit status is ``status`` and stderr is one line."""
    code = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == status, err
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


# ---- data loss -----------------------------------------------------------------------------------

def test_codegen_force_never_deletes_the_users_files(tmp_path):
    user = tmp_path / "mydata.txt"
    user.write_text("precious")
    (tmp_path / "sub").mkdir()
    code, err = run_cli(["codegen", "--out", ".", "--force", "--modes", "2"], tmp_path)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "did not write" in err
    assert user.read_text() == "precious" and (tmp_path / "sub").is_dir()
    assert sorted(os.listdir(tmp_path)) == ["mydata.txt", "sub"]


def test_codegen_into_the_current_directory_and_replacing_its_own_files(tmp_path, capsys):
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["codegen", "--out", ".", "--modes", "2", "--quiet"]) == 0
        first = sorted(os.listdir("."))
        assert first == sorted(EXPORT_FILES)
        (tmp_path / "example").write_text("a build product")  # the Makefile's: allowed
        assert "not empty" in one_line_exit(["codegen", "--out", ".", "--modes", "2"], capsys)
        before = (tmp_path / "hoist_model.c").read_text()
        assert main(["codegen", "--out", ".", "--modes", "3", "--force", "--quiet"]) == 0
        assert (tmp_path / "hoist_model.c").read_text() != before
        assert sorted(os.listdir(".")) == sorted(first + ["example"])
    finally:
        os.chdir(cwd)


def test_check_directory_rules(tmp_path):
    own = ("a.txt",)
    assert check_directory(tmp_path / "new", own) == tmp_path / "new"
    with pytest.raises(OutputError, match="does not exist"):
        check_directory(tmp_path / "missing" / "new", own)
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(OutputError, match="not empty") as info:
        check_directory(tmp_path, own)
    assert info.value.needs_force
    assert check_directory(tmp_path, own, force=True) == tmp_path
    (tmp_path / "b.txt").write_text("x")
    with pytest.raises(OutputError, match="did not write"):
        check_directory(tmp_path, own, force=True)
    with pytest.raises(OutputError, match="not a directory"):
        check_directory(tmp_path / "a.txt", own)


def test_check_file_and_commit_leave_nothing_on_failure(tmp_path):
    out = tmp_path / "r.csv"
    with pytest.raises(OutputError, match="suffix"):
        check_file(tmp_path / "r.txt", (".csv",))
    with pytest.raises(OutputError, match="is a directory"):
        check_file(tmp_path, (".csv",))
    out.write_text("old")
    with pytest.raises(OutputError, match="replaced only when forced"):
        check_file(out, (".csv",))
    assert check_file(out, (".csv",), force=True) == out

    def boom(fh):
        raise RuntimeError("plot failed")

    with pytest.raises(RuntimeError):
        commit([(tmp_path / "new.csv", lambda fh: fh.write("x"), "w"), (tmp_path / "p.png", boom, "wb")])
    assert sorted(os.listdir(tmp_path)) == ["r.csv"] and out.read_text() == "old"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_read_only_directory_refused_before_the_work(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        for cmd in (["simulate", *FAST], ["frequencies", "--lengths", "4:8:2", "--modes", "2"]):
            assert "not writable" in one_line_exit([*cmd, "--out", str(ro / "x.csv")], capsys)
    finally:
        ro.chmod(0o755)


def test_every_command_refuses_an_existing_output_without_force(tmp_path, capsys):
    out = tmp_path / "r.csv"
    out.write_text("user data")
    for cmd in (["simulate", *FAST], ["frequencies", "--lengths", "4:8:2", "--modes", "2", "--quiet"],
                ["optimize", "--quiet"], ["sweep", "--vary", "lam=0.5", "--quiet"]):
        line = one_line_exit([*cmd, "--out", str(out)], capsys)
        assert "--force" in line or "force" in line
        assert out.read_text() == "user data"
    assert main(["simulate", *FAST, "--out", str(out), "--force"]) == 0
    assert out.read_text() != "user data"


def test_a_failed_command_leaves_no_output(tmp_path, capsys):
    out, plot = tmp_path / "r.npz", tmp_path / "missing" / "p.png"
    line = one_line_exit(["simulate", *FAST, "--out", str(out), "--plot", str(plot)], capsys)
    assert "does not exist" in line and not out.exists()
    line = one_line_exit(["simulate", *FAST, "--out", str(out), "--plot", str(out)], capsys)
    assert not out.exists()


# ---- one line, exit 2 --------------------------------------------------------------------------

BAD = [
    (["simulate", "--t-end", "inf"], "t_end"),
    (["simulate", "--t-end", "1e-12", "--method", "idas", "--modes", "2"], "t_end"),
    (["simulate", "--t-end", "1e-12", "--method", "fixed", "--modes", "2"], "t_end"),
    (["simulate", "--method", "idas", "--rtol", "-1", "--modes", "2"], "rtol"),
    (["simulate", "--method", "nullspace", "--rtol", "0", "--modes", "2"], "rtol"),
    (["simulate", "--method", "idas", "--max-steps", "-5", "--modes", "2"], "max_steps"),
    (["simulate", "--modes", "500", "--t-end", "2"], "n = 500"),
    (["simulate", "--modes", "2", "--method", "idas", "--freeze-steps", "2"], "freeze_steps"),
    (["simulate", "--dt", "1e-9", "--modes", "2"], "dt_out"),
    (["simulate", "--dt", "1e-5", "--modes", "2"], "samples"),
    (["simulate", "--set", "e_amp=1e6", "--modes", "2"], "e_amp"),
    (["simulate", "--swivel", "0.2", "--set", "lam=0.9", "--modes", "2"], "lam once"),
    (["simulate", "--set", "n=inf"], "n = 'inf'"),
    (["simulate", "--set", "a_max=10", "--modes", "2"], "a_max"),
    (["frequencies", "--lengths", "4:244:1000000000"], "COUNT"),
    (["optimize", "--intervals", "1"], "intervals"),
    (["optimize", "--duration", "inf"], "duration"),
    (["optimize", "--jerk-max", "-1"], "jerk"),
    (["sweep", "--vary", "m=1000:2000:100000000"], "COUNT"),
    (["sweep", "--vary", "lam=1.5,2"], "lam = 1.5"),
    (["sweep", "--vary", "lam=nan,0.5"], "finite"),
    (["sweep", "--vary", "lam=0.5", "--resume", "--force"], "exclude"),
]


@pytest.mark.parametrize("args,words", BAD)
def test_bad_input_is_one_line_exit_2_and_no_file(tmp_path, capsys, args, words):
    out = tmp_path / ("o.csv" if args[0] in ("frequencies", "optimize", "sweep") else "r.npz")
    line = one_line_exit([*args, "--out", str(out)], capsys)
    assert words in line
    assert os.listdir(tmp_path) == []


def test_usage_errors_are_one_line(tmp_path):
    code, err = run_cli(["simulate", "--bogus"], tmp_path)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--help" in err


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line_exit_1_and_no_file(tmp_path):
    pytest.importorskip("distributed")
    code, err = run_cli(["sweep", "--vary", "lam=0.5", "--modes", "2", "--scheduler", "tcp://127.0.0.1:9",
                         "--out", "s.csv", "--quiet"], tmp_path)
    assert code == 1 and "Traceback" not in err and "cannot reach" in err
    assert not (tmp_path / "s.csv").exists()


# ---- profile files --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def p():
    return ho.load_model("paper", n=2)


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


def test_profile_file_quirks_are_read(tmp_path, p):
    plain = profile_from_csv(write(tmp_path, "a.csv", "t,l\n0,4\n1,5\n2,6\n"), p)
    comma = profile_from_csv(write(tmp_path, "b.csv", "t,l\n0,4,\n1,5,\n2,6,\n"), p)
    bom = profile_from_csv(write(tmp_path, "c.csv", b"\xef\xbb\xbft,l\r\n0,4\r\n1,5\r\n2,6\r\n"), p)
    for prof in (comma, bom):
        np.testing.assert_array_equal(prof.coeffs, plain.coeffs)


@pytest.mark.parametrize("data,words", [
    ("t,l\n0,4\n0.01,240\n1,240\n", "profile"),           # a jump: far beyond v_max
    ("t,l,v\n0,4,3\n1,4,3\n2,4,3\n", "contradicts"),       # v against dl/dt
    ("t,l,v\n0,4,3\n100,4,3\n", "bad.csv"),
    ("t,l,v,a\n0,4,0,5\n0.5,4.625,2.5,5\n1,6.5,5,5\n", "|a| reaches 5"),    # a beyond a_max
    (b"\x00\xff\xfe binary", "UTF-8"),
    ("t,l\n0,4\n1,x\n", "row 3"),
    ("t,l\n0,4\n1,inf\n", "not finite"),
    ("", "empty"),
])
def test_bad_profile_files(tmp_path, p, data, words):
    with pytest.raises(ProfileError) as info:
        profile_from_csv(write(tmp_path, "bad.csv", data), p)
    assert words in str(info.value) and "bad.csv" in str(info.value)


def test_profile_start_shift_and_length_are_said(tmp_path, p):
    with pytest.warns(ProfileWarning) as record:
        prof = profile_from_csv(write(tmp_path, "s.csv", "t,l\n1,5\n2,6\n3,7\n"), p)
    text = " ".join(str(w.message) for w in record)
    assert "shifted" in text and "l0" in text and prof.breaks[0] == 0.0
    with pytest.raises(ProfileError, match="directory"):
        profile_from_csv(tmp_path, p)


# ---- the API -------------------------------------------------------------------------------------

def test_simulate_options_are_checked(p):
    prof = ho.trapezoid_profile(p)
    for kw, words in ((dict(t_end=float("inf")), "t_end"), (dict(dt=0.0), "dt"), (dict(method="idas", rtol=0), "rtol"),
                      (dict(method="idas", dt=0.01), "only the 'fixed' method"), (dict(compiled="yes"), "compiled"),
                      (dict(method="idas", max_steps=0), "max_steps")):
        with pytest.raises(ValueError, match=words):
            ho.simulate(p, prof, **kw)


def test_the_fixed_step_follows_accuracy_not_the_output_spacing():
    p = ho.load_model("paper", n=4)
    prof = ho.trapezoid_profile(p)
    fine = ho.simulate(p, prof, t_end=10, dt_out=0.01, compiled=False)
    coarse = ho.simulate(p, prof, t_end=10, dt_out=0.5, compiled=False)
    at = np.searchsorted(fine.t, coarse.t - 1e-9)
    assert np.max(np.abs(coarse.u1 - fine.u1[at])) < 2e-3 * np.max(np.abs(fine.u1))
    assert coarse.stats["dt_max"] <= 1.0 / (8 * 10.4)
    with pytest.warns(AccuracyWarning):
        ho.simulate(p, prof, t_end=1, dt_out=0.5, dt=0.5, compiled=False)


def test_result_load_reads_csv_and_never_suggests_pickle(tmp_path, p):
    res = ho.simulate(p, ho.trapezoid_profile(p), t_end=0.5, compiled=False)
    res.save(tmp_path / "r.csv")
    back = ho.SimResult.load(tmp_path / "r.csv")
    np.testing.assert_allclose(back.q, res.q, rtol=1e-15, atol=0)
    np.testing.assert_allclose(back.multipliers, res.multipliers, rtol=1e-15)
    assert back.params == res.params and back.method == res.method
    for name, data in (("x.npz", "not a zip"), ("y.csv", "t,l\n0,4\n"), ("z.npz", b"\x00" * 50)):
        with pytest.raises(ValueError) as info:
            ho.SimResult.load(write(tmp_path, name, data))
        assert "pickle" not in str(info.value) and name in str(info.value)


# ---- sweeps -------------------------------------------------------------------------------------

def test_sweep_resume_refuses_another_definition_and_drops_duplicates(tmp_path, capsys):
    out = tmp_path / "s.csv"
    base = ["sweep", "--vary", "lam=0.5,1", "--modes", "2", "--after", "0", "--set", "l_end=6", "--quiet",
            "--out", str(out)]
    assert main(base) == 0
    text = out.read_text()
    for change in (["--set", "m=1500"], ["--method", "nullspace"], ["--profile", "scurve"]):
        line = one_line_exit(base + change + ["--resume"], capsys)
        assert "another sweep" in line
        assert out.read_text() == text
    lines = text.splitlines(keepends=True)
    out.write_text("".join(lines[:3] + lines[2:3]))  # point 0 twice, point 1 missing
    assert main(base + ["--resume"]) == 0
    rows = read_sweep(out)
    body = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")]
    assert [r["point"] for r in rows] == [0, 1] and len(body) == 3


# ---- property-based: parsers and the CLI never trace back ------------------------------------------

NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                    st.sampled_from(["", "x", "1e400", "-0", "nan", "1,5", " 3 ", "0x10", "true"]))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(FIELD_NAMES), value=NUMBERS)
def test_any_field_value_is_valid_or_a_named_parameter_error(name, value):
    try:
        p = ho.load_model("paper", **{name: value})
    except ParameterError as exc:
        assert name in str(exc) and "\n" not in str(exc)
    else:
        assert isinstance(p, ho.HoistParams)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=200),
                      st.lists(st.lists(st.sampled_from(["t", "l", "v", "a", "0", "1", "4", "5", "-1", "1e9", "nan",
                                                         "", "x", "2.5"]), max_size=5), max_size=6)
                      .map(lambda rows: "\n".join(",".join(r) for r in rows).encode())))
def test_any_profile_bytes_give_a_profile_or_a_profile_error(tmp_path, p, data):
    path = tmp_path / "h.csv"
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProfileWarning)
        try:
            prof = profile_from_csv(path, p)
        except ProfileError as exc:
            assert "h.csv" in str(exc) and "\n" not in str(exc)
        else:
            prof.check_within(p)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=300))
def test_any_toml_bytes_give_a_model_or_a_parameter_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("toml") / "m.toml"
    path.write_bytes(data)
    with pytest.raises(ParameterError):
        ho.load_model(path)


OPTIONS = st.sampled_from(["--t-end", "--dt", "--rtol", "--max-steps", "--freeze-steps", "--max-order",
                           "--atol-velocity", "--damping-ratio", "--swivel", "--jerk-max"])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(option=OPTIONS, value=st.sampled_from(["0", "-1", "1e-12", "inf", "nan", "1e300", "0.05", "3", "x", "1e9"]),
       method=st.sampled_from(["fixed", "idas", "nullspace"]))
@pytest.mark.slow
def test_cli_options_give_exit_2_one_line_or_a_result(tmp_path_factory, capsys, option, value, method):
    tmp = tmp_path_factory.mktemp("cli")
    out = tmp / "r.npz"
    argv = ["simulate", "--modes", "2", "--set", "l_end=5", "--t-end", "0.05", "--method", method,
            "--out", str(out), "--quiet"]
    argv = [*argv, option, value] if option != "--t-end" else [*argv[:5], "--t-end", value, *argv[7:]]
    if option == "--t-end" and value in ("1e300", "1e9", "3"):
        return  # long runs: the limits of the other options are what is tried here
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: a value of the wrong type
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err)
    if code == 0:
        assert ho.SimResult.load(out).t.size >= 2
    elif code == 1:  # a solver failure (e.g. too few --max-steps): the solver's own words, then one line
        assert err[-1].startswith("hoist-ocp: solver failed"), err
        assert not out.exists()
    else:
        assert code == 2 and len([ln for ln in err if "warning" not in ln]) == 1, err
        assert not out.exists()


@pytest.mark.slow
def test_ctrl_c_inside_the_solver_is_an_interruption_not_a_failure(tmp_path):
    import signal
    import time

    env = dict(os.environ, MPLBACKEND="Agg", HOIST_OCP_COMPILED="0", HOIST_OCP_PROGRESS_AFTER="0")
    proc = subprocess.Popen([sys.executable, "-m", "hoist_ocp.cli", "simulate", "--method", "nullspace", "--modes", "4",
                             "--out", "n.npz"], cwd=tmp_path, stderr=subprocess.PIPE, text=True, env=env)
    seen = ""
    deadline = time.time() + 120
    while "simulated" not in seen and time.time() < deadline:  # the progress line: CVODES is running
        seen += proc.stderr.read(1)
    proc.send_signal(signal.SIGINT)
    rest = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, rest
    assert "interrupted" in rest and "solver failed" not in rest and "Traceback" not in rest
    assert not (tmp_path / "n.npz").exists()


def test_one_progress_signature_for_every_long_call():
    """simulate, evaluate_profile and sweep call progress(done, total, item): the simulated time with no
    item; the scenarios done with the scenario's record; (the sweep's rows: tests/test_sweep.py)."""
    from hoist_ocp.planning import evaluate_profile

    p = ho.load_model("paper", n=2)
    calls = []
    ho.simulate(p, ho.trapezoid_profile(p), t_end=1.0, progress=lambda *args: calls.append(args))
    assert calls and all(len(c) == 3 and c[2] is None and c[1] == 1.0 for c in calls)
    assert calls[-1][0] == pytest.approx(1.0)
    seen = []
    evaluate_profile(p, ho.trapezoid_profile(p), progress=lambda *args: seen.append(args), after=0.5)
    assert len(seen) == 1 and seen[0][:2] == (1, 1) and seen[0][2]["scenario"] and seen[0][2]["wall_time"] > 0
