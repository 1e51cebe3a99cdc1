"""The speed benchmark runs on a tiny case and computes its accuracy columns (no timing asserted)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_bench_simulate_tiny(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_simulate.py"), "--modes", "2", "--t-end", "2",
                           "--repeat", "1", "--scaling", "--skip-slow", "--json", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "| fixed dt=0.01 |" in proc.stdout and "numpy trapezoid" in proc.stdout
    rows = json.loads(out.read_text())["rows"]
    assert {r["name"] for r in rows} >= {"fixed dt=0.01", "fixed dt=0.005", "idas 1% Rayleigh", "numpy trapezoid dt=2ms"}
    for r in rows:
        assert "error" not in r, r
        for key in ("u1_peak_err", "theta1_peak_err", "u1_trace_err", "median_s", "build_s", "peak_rss_MB"):
            assert np.isfinite(r[key]) and r[key] >= 0
    fixed = {r["name"]: r for r in rows}
    # the finer step is the more accurate one: the accuracy columns measure something
    assert fixed["fixed dt=0.005"]["u1_trace_err"] < fixed["fixed dt=0.01"]["u1_trace_err"]


@pytest.mark.slow
def test_bench_sweep_tiny(tmp_path):
    """The benchmark's sweeps compute what an independent in-process evaluation of each point gives,
    with one worker and with two."""
    from hoist_ocp.sweeps import METRIC_NAMES, SweepSpec, evaluate_point, parse_vary, read_sweep

    out = tmp_path / "sweep.json"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_sweep.py"), "--lam", "0.5,1", "--m", "1500,2500",
                           "--set", "n=2", "--set", "l_end=40", "--json", str(out), "--keep", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "| workers | points |" in proc.stdout
    rows = json.loads(out.read_text())["rows"]
    assert [r["workers"] for r in rows] == [1, 2] and all(r["points"] == 4 for r in rows)
    spec = SweepSpec(axes=(parse_vary("lam=0.5,1"), parse_vary("m=1500,2500")), overrides=(("n", "2"), ("l_end", "40")))
    direct = [evaluate_point(spec, i, v) for i, v in spec.points()]
    for workers in (1, 2):
        got = read_sweep(tmp_path / f"s_w{workers}.csv")
        assert [r["point"] for r in got] == [0, 1, 2, 3]
        for mine, theirs in zip(got, direct):
            assert theirs["status"] == "ok" and all(mine[m] == theirs[m] for m in METRIC_NAMES), (workers, mine)
