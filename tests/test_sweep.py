"""Design sweeps: parsing, the three execution back-ends agree bit for bit, resume after a kill,
failed points, plots, and the CLI."""

import math
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

import hoist_ocp as ho
from hoist_ocp.cli import main
from hoist_ocp.sweeps import (METRIC_NAMES, Axis, SweepError, SweepSpec, check_points, evaluate_point, parse_vary,
                             read_sweep, sweep)

# small and quick: 2 modes, a 36 m trip (9 s) and 7 s after it
SMALL = (("l_end", 40.0), ("n", 2))
SMALL_SET = ["--set", "n=2", "--set", "l_end=40"]


def six_points():
    # lam = 1.5 is out of range: those two points must fail, the four others complete
    return SweepSpec(axes=(parse_vary("lam=0,0.5,1.5"), parse_vary("m=1500:2500:2")), overrides=SMALL)


def numbers(rows):
    return [(r["point"], r["lam"], r["m"], r["status"], r["message"], *(r[m] for m in METRIC_NAMES)) for r in rows]


def same(a, b):
    """Row lists equal, NaN == NaN (the failed points)."""
    assert len(a) == len(b)
    for x, y in zip(numbers(a), numbers(b)):
        assert len(x) == len(y)
        for u, v in zip(x, y):
            assert u == v or (isinstance(u, float) and math.isnan(u) and math.isnan(v)), (x, y)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "serial.csv"
    return sweep(six_points(), out), out


def test_parse_vary():
    assert parse_vary("lam=0, 0.25,1").values == (0.0, 0.25, 1.0)
    assert parse_vary("m=1500:2500:5").values == (1500.0, 1750.0, 2000.0, 2250.0, 2500.0)
    assert parse_vary("v_max=4:6:3").values == (4.0, 5.0, 6.0)
    n = parse_vary("n=4,6")
    assert n.values == (4, 6) and all(isinstance(v, int) for v in n.values)
    assert parse_vary("basis=paper,enriched").values == ("paper", "enriched")
    with pytest.raises(SweepError, match="unknown model field"):
        parse_vary("mass=1,2")
    with pytest.raises(SweepError, match="START:STOP:COUNT"):
        parse_vary("m=1:2")
    with pytest.raises(SweepError, match="must be an integer"):
        parse_vary("n=2.5,3")
    with pytest.raises(SweepError, match="must be a number"):
        parse_vary("lam=low")
    with pytest.raises(SweepError, match="repeated"):
        parse_vary("lam=0,0")
    with pytest.raises(SweepError, match="varied twice"):
        SweepSpec(axes=(parse_vary("lam=0"), parse_vary("lam=1")))
    with pytest.raises(SweepError, match="allowed values"):
        SweepSpec(axes=(parse_vary("lam=0"),), profile="bang-bang")


def test_serial_sweep_and_failed_points(serial_run):
    res, out = serial_run
    assert res.computed == 6 and res.skipped == 0
    assert [r["point"] for r in res.rows] == list(range(6))
    # row-major: the last axis varies fastest
    assert [(r["lam"], r["m"]) for r in res.rows][:3] == [(0.0, 1500.0), (0.0, 2500.0), (0.5, 1500.0)]
    bad = [r for r in res.rows if r["lam"] == 1.5]
    assert len(bad) == 2 and all(r["status"] == "failed" for r in bad)
    assert all("lam = 1.5: must lie in [0, 1]" in r["message"] for r in bad)
    assert all(math.isnan(r["peak_theta1"]) for r in bad)
    good = [r for r in res.rows if r["lam"] != 1.5]
    assert all(r["status"] == "ok" and r["message"] == "" for r in good)
    assert all(math.isfinite(r[m]) for r in good for m in METRIC_NAMES)
    # the file holds exactly what was returned, bit for bit
    same(read_sweep(out), res.rows)
    # heavier bucket: more static stretch to ring with, more bounce
    by = {(r["lam"], r["m"]): r for r in good}
    assert by[0.5, 2500.0]["peak_u1_dyn"] > by[0.5, 1500.0]["peak_u1_dyn"]
    # free-spinning swivel: no bucket torsion, but the cable end twists
    assert by[0.0, 1500.0]["peak_theta1"] == 0.0 and by[0.0, 1500.0]["peak_theta_end"] > 0.1


def test_point_matches_a_direct_simulation(serial_run):
    """Independent path: the same point through load_model + simulate + profile_metrics."""
    res, _ = serial_run
    p = ho.load_model("paper", n=2, l_end=40.0, lam=0.5, m=2500.0)
    prof = ho.trapezoid_profile(p)
    direct = ho.profile_metrics(p, ho.simulate(p, prof, t_end=prof.arrival + 7.0, method="fixed"), prof.arrival)
    row = next(r for r in res.rows if (r["lam"], r["m"]) == (0.5, 2500.0))
    for m in METRIC_NAMES:
        assert row[m] == direct[m], m


@pytest.mark.skipif(shutil.which(os.environ.get("CC", "cc")) is None, reason="no C compiler (cc or $CC)")
def test_compiled_sweep_matches(serial_run, tmp_path, monkeypatch):
    """compiled=True: the same metrics to rounding (the C step loop's LU), the compiled path taken;
    refused for nullspace with the option named."""
    monkeypatch.setenv("HOIST_OCP_CACHE", str(tmp_path / "cache"))
    res, _ = serial_run
    spec = SweepSpec(axes=(parse_vary("lam=0,0.5"),), overrides=SMALL + (("m", 2500.0),), compiled=True)
    fast = sweep(spec)
    assert list((tmp_path / "cache").glob("hoist_fixed_run_*.so"))
    for row in fast.rows:
        ref = next(r for r in res.rows if (r["lam"], r["m"]) == (row["lam"], 2500.0))
        assert row["status"] == "ok"
        for m in METRIC_NAMES:
            assert row[m] == pytest.approx(ref[m], rel=1e-9, abs=1e-12), m
    with pytest.raises(SweepError, match="compiled = True"):
        SweepSpec(axes=(parse_vary("lam=0,0.5"),), method="nullspace", compiled=True)


def test_two_local_processes_identical(serial_run, tmp_path):
    res = sweep(six_points(), tmp_path / "pool.csv", workers=2)
    assert res.computed == 6 and "2 local processes" in res.workers
    same(res.rows, serial_run[0].rows)
    same(read_sweep(tmp_path / "pool.csv"), serial_run[0].rows)


def test_dask_local_cluster_identical(serial_run, tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is the optional extra [distributed]")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        res = sweep(six_points(), tmp_path / "dask.csv", scheduler=cl.scheduler_address)
    assert res.computed == 6
    same(res.rows, serial_run[0].rows)


def test_existing_output_refused_and_wrong_resume(serial_run, tmp_path):
    _, out = serial_run
    with pytest.raises(SweepError, match="resume=True continues it"):
        sweep(six_points(), out)
    other = SweepSpec(axes=(parse_vary("lam=0,0.5,1.5"), parse_vary("m=1000:2500:2")), overrides=SMALL)
    with pytest.raises(SweepError, match="another sweep"):
        sweep(other, out, resume=True)
    renamed = SweepSpec(axes=(parse_vary("lam=0,0.5,1.5"), parse_vary("J=1500:2500:2")), overrides=SMALL)
    with pytest.raises(SweepError, match="columns"):
        sweep(renamed, out, resume=True)
    # nothing left to do: a resume computes nothing and returns every row
    again = sweep(six_points(), out, resume=True)
    assert again.computed == 0 and again.skipped == 6
    same(again.rows, serial_run[0].rows)


def test_resume_after_torn_write(serial_run, tmp_path):
    """A kill in the middle of a write leaves a torn last line: readers skip it, resume redoes it."""
    _, out = serial_run
    lines = out.read_text().splitlines(keepends=True)
    torn = tmp_path / "torn.csv"
    torn.write_text("".join(lines[:5]) + lines[5][:17])  # definition, header, points 0-2, half of point 3
    assert [r["point"] for r in read_sweep(torn)] == [0, 1, 2]
    res = sweep(six_points(), torn, resume=True)
    assert res.computed == 3 and res.skipped == 3
    same(read_sweep(torn), serial_run[0].rows)
    assert len(torn.read_text().splitlines()) == 8


def test_resume_after_kill(tmp_path):
    """Kill a CLI sweep part-way (SIGKILL), resume it: every point once, none missing, none twice."""
    out = tmp_path / "killed.csv"
    cmd = [sys.executable, "-m", "hoist_ocp.cli", "sweep", "--vary", "lam=0.25,0.5,0.75,1", "--vary", "m=1500,2500",
           *SMALL_SET, "--out", str(out)]
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if out.exists() and len(out.read_text().splitlines()) >= 4:  # definition, header + 2 points
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    before = read_sweep(out)
    assert 2 <= len(before) < 8
    run = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    assert f"({8 - len(before)} computed now, {len(before)} already there)" in run.stderr
    after = read_sweep(out)
    points = [r["point"] for r in after]
    assert points == list(range(8))
    body = out.read_text().splitlines()[2:]
    assert sorted(int(line.split(",")[0]) for line in body) == list(range(8))  # no row twice
    assert all(r["status"] == "ok" for r in after)
    # the rows written before the kill are kept as they were
    same(before, [r for r in after if r["point"] in {b["point"] for b in before}])


def test_evaluate_point_never_raises():
    spec = SweepSpec(axes=(parse_vary("l_end=40"),), overrides=(("n", 2), ("L", 30.0)))  # l_end outside (0, L)
    row = evaluate_point(spec, 0, {"l_end": 40.0})
    assert row["status"] == "failed" and "l_end" in row["message"]


def test_cli_sweep_plot_and_errors(tmp_path, capsys):
    out, png = tmp_path / "s.csv", tmp_path / "s.png"
    rc = main(["sweep", "--vary", "lam=0.5,1", "--vary", "m=1500,2500", *SMALL_SET, "--out", str(out),
               "--plot", str(png), "--metric", "peak_u1_dyn"])
    err = capsys.readouterr().err
    assert rc == 0 and "[4/4]" in err and "4 points (4 computed now, 0 already there), 0 failed" in err
    assert png.stat().st_size > 10_000
    lines = tmp_path / "l.png"
    assert main(["sweep", "--vary", "lam=0.5,1", *SMALL_SET, "--out", str(tmp_path / "l.csv"),
                 "--plot", str(lines), "--quiet"]) == 0
    assert lines.stat().st_size > 10_000
    assert capsys.readouterr().err == ""
    # bad input: exit 2, one line naming the problem, nothing written
    for argv, msg in [(["--vary", "lam=0:1"], "START:STOP:COUNT"), (["--vary", "zeta=1,2"], "unknown model field"),
                      (["--vary", "lam=0,1", "--metric", "peak"], "allowed values"),
                      (["--vary", "lam=0,1", "--swivel", "0.5"], "both varied and set"),
                      (["--vary", "lam=0,1", "--set", "m=-1"], "m = -1.0")]:
        target = tmp_path / "bad.csv"
        assert main(["sweep", *argv, *SMALL_SET, "--out", str(target)]) == 2, argv
        assert msg in capsys.readouterr().err, argv
        assert not target.exists()
    # a value out of range is bad input: exit 2, nothing written
    assert main(["sweep", "--vary", "lam=1.5,2", *SMALL_SET, "--out", str(tmp_path / "f.csv"), "--quiet"]) == 2
    assert "lam = 1.5: must lie in [0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "f.csv").exists()


def test_model_built_once_per_discretisation():
    """A sweep over 3 swivels and 2 masses at one mode count builds (at most) one model."""
    from hoist_ocp.model import build_model

    before = build_model.cache_info()
    spec = SweepSpec.build("paper", {"lam": [0.25, 0.5, 1.0], "m": [1500, 2500]}, {"n": 3, "l_end": 40.0})
    res = sweep(spec)
    after = build_model.cache_info()
    assert all(r["status"] == "ok" for r in res.rows) and res.computed == 6
    assert after.misses - before.misses <= 1
    assert after.hits - before.hits >= 6


def test_sweep_over_the_excitation_model_and_sheave_diameter(tmp_path):
    """The excitation is a model field like any other: a sweep over excitation x sheave_diameter, each
    point equal to its direct simulation (a fixed point is the same whatever the diameter); a sheave
    point without a diameter fails with the field named, and check_points (the CLI's check before
    anything runs) refuses it, naming the point."""
    spec = SweepSpec(axes=(parse_vary("excitation=fixed,sheave"), parse_vary("sheave_diameter=0.5,0.955")),
                     overrides=SMALL)
    res = sweep(spec, tmp_path / "exc.csv")
    assert [r["status"] for r in res.rows] == ["ok"] * 4
    for row in res.rows:
        p = ho.load_model("paper", n=2, l_end=40.0, excitation=row["excitation"],
                          sheave_diameter=row["sheave_diameter"])
        prof = ho.trapezoid_profile(p)
        direct = ho.profile_metrics(p, ho.simulate(p, prof, t_end=prof.arrival + 7.0, method="fixed"), prof.arrival)
        assert all(row[m] == direct[m] for m in METRIC_NAMES), row
    fixed = [r for r in res.rows if r["excitation"] == "fixed"]
    turning = [r for r in res.rows if r["excitation"] == "sheave"]
    assert all(fixed[0][m] == fixed[1][m] for m in METRIC_NAMES)
    assert turning[0]["residual_u1"] != turning[1]["residual_u1"]
    bad = SweepSpec(axes=(parse_vary("excitation=sheave"), parse_vary("sheave_diameter=0,0.5")), overrides=SMALL)
    rows = sweep(bad).rows
    assert [r["status"] for r in rows] == ["failed", "ok"] and "sheave_diameter = 0.0 m" in rows[0]["message"]
    with pytest.raises(SweepError, match=r"point \d+ \(excitation=sheave, sheave_diameter=0.0\): sheave_diameter"):
        check_points(bad)
    # the command line: the fixed part (excitation=sheave) is completed by the varied diameter
    out = tmp_path / "cli.csv"
    assert main(["sweep", *SMALL_SET, "--set", "excitation=sheave", "--vary", "sheave_diameter=0.5,0.955",
                 "--quiet", "--out", str(out)]) == 0
    assert [r["residual_u1"] for r in read_sweep(out)] == [r["residual_u1"] for r in turning]


def test_optimized_points_start_from_their_nearest_solved_neighbour(monkeypatch):
    """In-process, a sweep with profile = "optimize" plans each point from the optimum of the nearest
    point already solved (grid steps along the axes); the first from the S-curve."""
    import hoist_ocp.sweeps as sweeps

    spec = SweepSpec(axes=(parse_vary("m=1500,2000,2500"), parse_vary("lam=0,1")), overrides=SMALL,
                     profile="optimize", duration=12.0)
    starts = []

    class Planned:
        def __init__(self, p):
            self.profile, self.m, self.lam = ho.trapezoid_profile(p), p.m, p.lam

    def fake_optimize(p, duration, warm_start=None, **options):
        starts.append(None if warm_start is None else (warm_start.m, warm_start.lam))
        return Planned(p)

    monkeypatch.setattr(sweeps, "optimize_profile", fake_optimize)
    res = sweep(spec)
    assert [r["status"] for r in res.rows] == ["ok"] * 6 and "solution" not in res.rows[0]
    # points in order (m, lam): (1500, 0), (1500, 1), (2000, 0), (2000, 1), (2500, 0), (2500, 1)
    assert starts == [None, (1500.0, 0.0), (1500.0, 0.0), (2000.0, 0.0), (2000.0, 0.0), (2500.0, 0.0)]


def test_a_sweep_takes_a_hoist_params_as_every_entry_point():
    """SweepSpec(model=HoistParams) is the sweep of that model: the same points' models and the same
    definition as the model's name with the same fields set."""
    named = SweepSpec(model="paper", axes=(Axis("lam", (0.0, 1.0)),), overrides=(("m", 1500.0),))
    given_p = SweepSpec(model=ho.load_model("paper", m=1500.0), axes=(Axis("lam", (0.0, 1.0)),))
    assert given_p.model_at({"lam": 1.0}) == named.model_at({"lam": 1.0})
    assert given_p.definition() == named.definition()
    with pytest.raises(TypeError, match="model"):
        SweepSpec(model=3, axes=(Axis("lam", (0.0,)),))
