"""The hoist-ocp command line, driven as a user would (subprocess)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import hoist_ocp as ho

CLI = [sys.executable, "-m", "hoist_ocp.cli"]


def run(*args, cwd=None, **extra_env):
    env = dict(os.environ, MPLBACKEND="Agg", **extra_env)
    return subprocess.run(CLI + list(args), capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


@pytest.mark.slow
def test_simulate_npz_csv_and_plot(tmp_path):
    out, csv, png = tmp_path / "run.npz", tmp_path / "run.csv", tmp_path / "run.png"
    r = run("simulate", "--model", "paper", "--swivel", "0.5", "--modes", "4", "--t-end", "5",
            "--out", str(out), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    data = np.load(out)
    for name in ("t", "l", "v", "a", "u1", "theta1", "theta_end", "constraint_residual"):
        assert data[name].shape == (501,)
    assert png.stat().st_size > 10_000
    r = run("simulate", "--modes", "4", "--t-end", "2", "--set", "m=1500", "--set", "Q23=0", "--quiet",
            "--profile", "scurve", "--jerk-max", "2", "--out", str(csv))
    assert r.returncode == 0 and r.stderr == ""
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:8] == ["t", "l", "v", "a", "u1", "theta1", "theta_end", "constraint_residual"]


@pytest.mark.slow
def test_simulate_profile_file_and_progress(tmp_path):
    prof = tmp_path / "p.csv"
    t = np.linspace(0, 30, 301)
    l = 4 + 240 * (10 * (t / 30) ** 3 - 15 * (t / 30) ** 4 + 6 * (t / 30) ** 5)
    np.savetxt(prof, np.column_stack([t, l]), delimiter=",", header="t,l", comments="")
    # 15 m/s at mid-trip: above the paper winder's v_max, which the model must then allow
    r = run("simulate", "--modes", "10", "--set", "v_max=16", "--profile", str(prof), "--t-end", "30",
            "--out", str(tmp_path / "r.npz"),
            HOIST_OCP_PROGRESS_AFTER="0")  # progress from the start instead of after ~2 s
    assert r.returncode == 0, r.stderr
    assert "simulated" in r.stderr and "of 30.00 s" in r.stderr
    quiet = run("simulate", "--modes", "4", "--t-end", "2", "--quiet", "--out", str(tmp_path / "q.npz"),
                HOIST_OCP_PROGRESS_AFTER="0")
    assert quiet.returncode == 0 and quiet.stderr == ""


@pytest.mark.slow
def test_frequencies_csv_and_campbell(tmp_path):
    out, png = tmp_path / "f.csv", tmp_path / "f.png"
    r = run("frequencies", "--model", "paper", "--swivel", "1", "--lengths", "4:244:41", "--out", str(out),
            "--plot", str(png))
    assert r.returncode == 0, r.stderr
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert out.read_text().startswith("l,f1,f2,")
    assert data.shape[0] == 41 and np.all(np.diff(data[:, 1:], axis=1) >= 0)
    assert "longitudinal mode 1 crosses 2 Hz" in r.stderr and "t = " in r.stderr
    assert png.stat().st_size > 10_000


def test_help_lists_options_with_units():
    r = run("--help")
    assert r.returncode == 0 and "simulate" in r.stdout and "frequencies" in r.stdout and "reproduce" in r.stdout
    r = run("simulate", "--help")
    for word in ("--swivel", "--modes", "--method", "(s)", "(m/s^3)", "default"):
        assert word in r.stdout


@pytest.mark.parametrize("args, words", [
    (["simulate", "--model", "nosuch"], ["unknown model 'nosuch'"]),
    (["simulate", "--set", "foo=1"], ["foo", "unknown"]),
    (["simulate", "--swivel", "1.5"], ["lam = 1.5", "[0, 1]"]),
    (["simulate", "--set", "l0=-4"], ["l0", "> 0"]),
    (["simulate", "--set", "l_end=260"], ["l_end", "(0, L)"]),
    (["simulate", "--modes", "0"], ["n = 0", ">= 1"]),
    (["simulate", "--method", "idas", "--atol-velocity", "-1"], ["atol_velocity = -1.0", "positive"]),
    (["frequencies", "--lengths", "4:244"], ["--lengths", "START:STOP:COUNT"]),
    (["frequencies", "--lengths", "4:300:5"], ["outside (0, L)"]),
])
def test_bad_input_one_line_exit_2_no_file(tmp_path, args, words):
    target = tmp_path / ("f.csv" if args[0] == "frequencies" else "run.npz")
    r = run(*args, "--out", str(target))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("text, words", [
    ("t,v\n0,0\n1,1\n", ["missing column"]),
    ("t,l\n0,4\n1,5\n1,6\n", ["not increasing"]),
    ("t,l\n0,4\n10,251\n", ["within (0, L)"]),
])
def test_bad_profile_file(tmp_path, text, words):
    prof = tmp_path / "p.csv"
    prof.write_text(text)
    out = tmp_path / "run.npz"
    r = run("simulate", "--profile", str(prof), "--out", str(out))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    for w in words:
        assert w in r.stderr
    assert not out.exists()


def test_missing_output_directory(tmp_path):
    r = run("simulate", "--out", str(tmp_path / "nodir" / "run.npz"))
    assert r.returncode == 2 and "does not exist" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_solver_failure_exit_1_no_file(tmp_path):
    out = tmp_path / "run.npz"
    r = run("simulate", "--method", "idas", "--max-steps", "20", "--t-end", "2", "--out", str(out))
    assert r.returncode == 1
    assert "IDA_TOO_MUCH_WORK" in r.stderr and "simulated time t = " in r.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    r = run("reproduce", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.slow
def test_reproduce_writes_figures_and_summary(reproduced):
    for k in range(2, 8):
        assert (reproduced / f"fig{k}.png").stat().st_size > 10_000
    text = (reproduced / "summary.md").read_text()
    numbers = json.loads((reproduced / "summary.json").read_text())
    # the summary shows the numbers the reproduction computed
    for lam in ("1e-05", "0", "0.5", "1"):
        assert f"| {lam} | {numbers['paper_basis'][lam]['resonance']:.2f} |" in text
    assert "rigid-rail" in text and "Converged answers" in text
    # each resonance of the simulated u1 follows, by a passage's lag of a few seconds, the time at which the
    # trapezoid brings the bounce mode of the frozen-length modal analysis (another computation) to 2 Hz
    from hoist_ocp.analysis import excitation_crossings, family_frequencies

    for lam in ("1e-05", "0", "0.5", "1"):
        p = ho.load_model("paper", basis="paper", lam=float(lam))
        lengths = np.linspace(p.l0, p.l_end, 41)
        bounce = family_frequencies(p, lengths)[1]["longitudinal"]
        crossing = excitation_crossings(lengths, bounce, p.e_omega / (2 * np.pi), ho.trapezoid_profile(p))[0][2]
        assert crossing < numbers["paper_basis"][lam]["resonance"] < crossing + 5.0, lam


@pytest.mark.slow
def test_reproduce_fig7_converged_pair_agrees_and_the_csv_has_every_curve(reproduced):
    """Fig. 7 converged: the default model with stiff guides and the rigid-rail model, both with xi in
    the u basis, agree within 1 % of the peak over the whole 50 s; fig7.csv has t and one named column
    per curve, equal to what the summary reports."""
    from hoist_ocp.reproduce import FIG7_CURVES

    numbers = json.loads((reproduced / "summary.json").read_text())
    assert numbers["fig7_largest_difference_of_peak"] < 0.01
    with open(reproduced / "fig7.csv") as fh:
        header = fh.readline().strip().split(",")
    table = np.loadtxt(reproduced / "fig7.csv", delimiter=",", skiprows=1)
    assert header == ["t", *FIG7_CURVES] and table.shape[1] == len(header) and table[-1, 0] == pytest.approx(50.0)
    for k, name in enumerate(FIG7_CURVES, 1):
        assert np.abs(table[:, k]).max() == pytest.approx(numbers["fig7_peaks"][name], rel=1e-8)


@pytest.mark.slow
def test_reproduce_agrees_with_the_papers_statements(reproduced):
    """Section 3's statements, with the tolerance of how they are printed: the u1 resonance at
    "10 s" (λ = 0, 1e-5) and "23 s" (λ = 0.5, 1), to half a second; θ(l,t) of the free swivel "much
    larger" than λ = 0.5's (over 10×); u1 of λ = 0.5 and 1 showing "no difference" through the
    resonance (under 10 % of the peak); λ = 1e-5 the λ = 0 limit."""
    k = json.loads((reproduced / "summary.json").read_text())
    for lam, printed in (("1e-05", 10.0), ("0", 10.0), ("0.5", 23.0), ("1", 23.0)):
        assert abs(k["paper_basis"][lam]["resonance"] - printed) <= 0.5, (lam, k["paper_basis"][lam])
    assert k["free_over_proportional_theta_end"] > 10
    assert k["u1_lam05_vs_lam1_through_resonance_pct"] < 10
    assert k["u1_lam1e-5_vs_lam0_relative"] < 1e-4
    # the converged model resonates at the same passage (the bounce mode's crossing of 2 Hz)
    for lam in ("0.5", "1"):
        assert abs(k["converged"][lam]["resonance"] - k["paper_basis"][lam]["resonance"]) <= 1.0


@pytest.mark.slow
def test_check_convergence_warning_is_not_fatal(tmp_path):
    """The paper's basis at its n = 10 warns (stderr, exit 0); the default model does not."""
    out = tmp_path / "run.npz"
    r = run("simulate", "--set", "basis=paper", "--modes", "10", "--t-end", "30", "--check-convergence",
            "--out", str(out))
    assert r.returncode == 0 and out.exists()
    assert "warning: not converged in modes: max|u1| moved by" in r.stderr
    assert "enriched" in r.stderr
    r = run("simulate", "--t-end", "30", "--check-convergence", "--out", str(out), "--force")
    assert r.returncode == 0 and "not converged" not in r.stderr, r.stderr
