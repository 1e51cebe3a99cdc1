"""The tension-only rope: a closed-form snap, energy through slack and re-tension, the linear model
while taut, the two integration paths against each other, and the slack intervals' bookkeeping."""

import math
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

import hoist_ocp as ho
from hoist_ocp.analysis import rope_design
from hoist_ocp.model.hoist import model_for, physical_vector
from hoist_ocp.model.modes import Basis
from hoist_ocp.model.rope import tension_only
from hoist_ocp.profiles import constant_profile
from hoist_ocp.simulation.diagnostics import slack_intervals

LENGTH, DROP = 100.0, 0.05  # m: the rope's length and how far the bucket is raised above taut


def released(n=10, rho1=0.01, t_end=0.5, **changes):
    """A bucket at rest, raised DROP above where the rope goes taut (the rope uniformly compressed, slack
    everywhere), at a fixed length LENGTH without excitation and torsion coupling: (p, q0, qd0)."""
    p = ho.load_model("paper", basis="elements", n=n, rope="tension_only", rho1=rho1, Q23=0.0, e_amp=0.0,
                      l0=LENGTH, l_end=LENGTH + 1.0, t_end=t_end, dt_out=1e-3, **changes)
    model = model_for(p)
    blocks = model.layout.blocks
    u1 = -p.m * p.g * LENGTH / p.Q1 - DROP  # the static stretch taken out, and DROP more
    q0 = np.zeros(model.n_q)
    q0[blocks["u"]] = np.arange(1, n + 1) / n * u1  # the hats' nodal values of u = xi u1
    q0[model.layout.index("u1")] = u1
    return p, q0, np.zeros(model.n_q)


def catch(p):
    """The closed form of a light rope (a spring k = Q1 / l): free flight for sqrt(2 h / g), then the peak
    force m g + sqrt((m g)^2 + 2 m g h k) a time (pi - atan(v0 omega / g)) / omega after, v0 = sqrt(2 g h)."""
    mg, k = p.m * p.g, p.Q1 / LENGTH
    omega, v0 = math.sqrt(k / p.m), math.sqrt(2 * p.g * DROP)
    flight = math.sqrt(2 * DROP / p.g)
    return mg + math.sqrt(mg**2 + 2 * mg * DROP * k), flight + (math.pi - math.atan(v0 * omega / p.g)) / omega


def test_snap_of_a_released_bucket_matches_the_closed_form():
    p, q0, qd0 = released()
    res = ho.simulate(p, constant_profile(LENGTH, p.t_end), initial=(q0, qd0))
    peak, when = catch(p)
    force = res.multipliers[:, 0]  # the rope's force on the bucket
    assert force.max() == pytest.approx(peak, rel=0.01)
    assert res.t[np.argmax(force)] == pytest.approx(when, rel=0.01)
    free = res.t < 0.9 * math.sqrt(2 * DROP / p.g)  # in free flight the bucket falls at g
    assert np.allclose(res.u1[free], q0[model_for(p).layout.index("u1")] + 0.5 * p.g * res.t[free] ** 2, atol=2e-4)
    design = rope_design(res)
    assert design["slack_time"] > 0.09 and design["snap_force"] == pytest.approx(res.field("axial_force", np.linspace(0, 1, 41)).max())


def test_energy_is_conserved_through_slack_and_retension():
    """Undamped at a fixed length, T + V (the linear model's) + V_s (the tension-only correction) is
    constant; the IDAS path at a tight tolerance (the fixed path's L-stability damps on purpose)."""
    p, q0, qd0 = released(n=6, rho1=0.4, t_end=0.5)
    res = ho.simulate(p, constant_profile(LENGTH, p.t_end), method="idas", rtol=1e-9, initial=(q0, qd0))
    model, phys = model_for(p), physical_vector(p)
    energy = [float(sum(model.energy(q, qd, LENGTH, 0.0, 0.0, phys))) + float(model.slack(LENGTH, q, qd, phys)[1])
              for q, qd in zip(res.q, res.qd)]
    kinetic = [float(model.energy(q, qd, LENGTH, 0.0, 0.0, phys)[0]) for q, qd in zip(res.q, res.qd)]
    slack = [float(model.slack(LENGTH, q, qd, phys)[2]) < 0 for q in res.q for qd in res.qd[:1]]
    assert any(slack) and not all(slack)  # it went slack and taut again
    assert np.ptp(energy) < 1e-6 * max(kinetic)


@pytest.mark.slow
def test_fixed_and_idas_paths_agree_on_the_snap():
    p, q0, qd0 = released(n=6, rho1=0.4, t_end=0.4)
    runs = [ho.simulate(p, constant_profile(LENGTH, p.t_end), method=m, initial=(q0, qd0), **kw)
            for m, kw in (("fixed", {"dt": 2e-4}), ("idas", {"rtol": 1e-8}))]
    # the bucket's motion is the slow part both resolve; the rope's ringing the fixed path damps
    u1 = [r.u1 for r in runs]
    assert np.max(np.abs(u1[0] - u1[1])) < 0.01 * np.ptp(u1[1])


@pytest.mark.slow
def test_taut_it_is_the_linear_model():
    """On a trip that never goes slack (the trapezoid at e_amp = 0.3 mm) the tension-only rope on 20 finite
    elements matches the default linear model to 0.5 % of the peaks in the bounce and the rope force; the
    torsion's peaks to 2 % (hats converge in the torsion more slowly than the enriched sines: 1.5 % at n = 20)."""
    base = ho.load_model("paper", e_amp=3e-4, t_end=30.0)
    rope = base.replace(rope="tension_only", basis="elements", n=20)
    prof = ho.trapezoid_profile(base)
    ref, res = ho.simulate(base, prof), ho.simulate(rope, prof)
    assert rope_design(res)["slack_time"] == 0.0
    for name in ("u1", "sheave_force"):
        a, b = getattr(ref, name), getattr(res, name)
        assert np.max(np.abs(a - b)) <= 0.005 * np.max(np.abs(a)), name
    for name in ("theta1", "theta_end"):
        assert np.max(np.abs(getattr(res, name))) == pytest.approx(np.max(np.abs(getattr(ref, name))), rel=0.02), name


def test_taut_the_correction_vanishes_exactly():
    """The same basis, linear and tension-only, give the same run while no node is slack."""
    base = ho.load_model("paper", basis="elements", n=6, e_amp=3e-4, t_end=3.0)
    prof = ho.trapezoid_profile(base)
    a = ho.simulate(base, prof, dt=2e-3, compiled=False)  # the linear path's numpy loop, the same blocks
    b = ho.simulate(base.replace(rope="tension_only"), prof)
    assert b.stats["slack_steps"] == 0 and b.stats["dt_max"] == pytest.approx(2e-3)
    for name in ("u1", "theta1", "sheave_force"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.max(np.abs(x - y)) < 1e-9 * np.max(np.abs(x)), name


def test_the_law_and_the_hat_basis():
    N, M = tension_only(np.array([-3.0, 0.0, 2.0]), np.array([1.0, 1.0, 1.0]), 10.0, 2.0, np)
    assert N.tolist() == [0.0, 0.0, 2.0] and M.tolist() == [1.6, 1.0, 1.0]  # slack: M - (Q23 / Q1) N
    hats = Basis("hat", 4)
    x, w = hats.quadrature()
    assert np.allclose((hats.values(x) ** 2 * w[:, None]).sum(0), [2 / 12, 2 / 12, 2 / 12, 1 / 12])
    assert np.allclose(hats.values([0.0, 0.125, 1.0]), [[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0, 0, 1]])
    assert np.allclose(hats.slopes([0.1, 0.3])[1], [-4, 4, 0, 0])


def test_slack_intervals_from_a_known_force():
    t = np.arange(10) * 0.1
    N = np.full((10, 5), 100.0)
    N[2:4, 1:3] = 0.0     # slack 0.2-0.3 s, 2 of 4 spacings of l = 8 m
    N[5, 4] = 250.0       # the snap
    N[7, 0] = 0.0         # a second interval, then 120 N
    N[8, 2] = 120.0
    out = slack_intervals(t, np.full(10, 8.0), N, tension_only=True)
    assert [(r["start"], r["end"]) for r in out] == [(0.2, 0.30000000000000004), (0.7000000000000001, 0.7000000000000001)]
    assert out[0]["max_slack_length"] == 4.0 and out[0]["snap_force"] == 250.0 and out[0]["snap_force_t"] == 0.5
    assert (out[0]["x_top"], out[0]["x_bottom"]) == (2.0, 4.0) and (out[1]["x_top"], out[1]["x_bottom"]) == (0.0, 0.0)
    assert out[1]["max_slack_length"] == 1.0  # the sheave's point stands for half a spacing
    assert out[1]["snap_force"] == 120.0 and out[0]["duration"] == pytest.approx(0.2)
    assert slack_intervals(t, np.full(10, 8.0), N, tension_only=False) == []  # the linear rope: only N < 0


def test_paths_and_exports_that_carry_the_linear_rope_refuse_it(tmp_path):
    p = ho.load_model("paper", rope="tension_only", basis="elements", n=4)
    with pytest.raises(ValueError, match="method = 'nullspace' integrates the linear rope only"):
        ho.simulate(p, ho.trapezoid_profile(p), method="nullspace", t_end=1.0)
    with pytest.raises(ValueError, match="rope = 'tension_only': the C export carries the linear rope only"):
        ho.export_c(p, tmp_path / "c")
    with pytest.raises(ho.ParameterError, match="rope"):
        ho.load_model("paper", rope="elastic")


@pytest.mark.slow
def test_paper_case_goes_slack_and_reports_it():
    """The paper's trapezoid on 8 elements: slack from about 21 s (where the linear rope pushes), a snap
    above the linear model's peak force."""
    p = ho.load_model("paper", rope="tension_only", basis="elements", n=8, t_end=30.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ho.analysis.SlackRopeWarning)  # no "outside the validity" for this rope
        design = rope_design(ho.simulate(p, ho.trapezoid_profile(p)))
    first = design["slack_intervals"][0]
    assert 20.5 < first["start"] < 21.5 and design["max_slack_length"] > 10.0
    assert design["snap_force"] > 40e3 and design["min_rope_force"] == 0.0


@pytest.mark.slow
def test_cli_prints_the_slack_and_saves_it(tmp_path):
    out = tmp_path / "slack.npz"
    cli = [sys.executable, "-m", "hoist_ocp.cli", "simulate", "--set", "rope=tension_only", "--set", "basis=elements",
           "--modes", "6", "--t-end", "24", "--out", str(out), "--plot", str(tmp_path / "slack.png")]
    r = subprocess.run(cli, capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg"), timeout=600)
    assert r.returncode == 0, r.stderr
    assert "tension-only" in r.stderr and "snap force" in r.stderr and "outside the model's validity" not in r.stderr
    saved = ho.SimResult.load(out)
    assert saved.params.rope == "tension_only" and saved.stats["rope"]["slack_intervals"][0]["start"] > 20.5
