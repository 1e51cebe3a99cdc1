"""The turning head sheave (excitation = "sheave"): its formula, its validation, and the physics it
must give — no forcing at rest, the fixed sinusoid at constant speed, the resonance passage where
the sheave's frequency crosses the bounce frequency of the frozen system."""

import math
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hoist_ocp as ho
from hoist_ocp.cli import main
from hoist_ocp.excitation import (excitation_at, excitation_frequency, frequency_along, peak_angular_frequency,
                                  sheave_terms)
from hoist_ocp.model.modal import quasi_static_u1
from hoist_ocp.params import ParameterError
from hoist_ocp.profiles import Profile
from hoist_ocp.simulation.radau import bounce_frequency


def sheave(p, diameter, phase=0.0):
    return p.replace(excitation="sheave", sheave_diameter=diameter, sheave_phase=phase)


def ramp(p, acc, duration):
    """l = l0 + acc t^2 / 2 (lowering from rest at a constant acceleration)."""
    return Profile(breaks=np.array([0.0, duration]), coeffs=np.array([[p.l0, 0.0, acc / 2, 0.0, 0.0, 0.0]]),
                   name="ramp")


def test_defaults_and_refusals():
    p = ho.load_model("paper")
    assert (p.excitation, p.sheave_diameter, p.sheave_phase) == ("fixed", 0.0, 0.0)
    for bad, match in (({"excitation": "wobble"}, "excitation = 'wobble': allowed values are 'fixed', 'sheave'"),
                       ({"excitation": "sheave"}, "sheave_diameter = 0.0 m: must be > 0 for excitation = 'sheave'"),
                       ({"excitation": "sheave", "sheave_diameter": -0.5}, "sheave_diameter = -0.5 m: must be > 0 for excitation"),
                       ({"sheave_diameter": -1.0}, "sheave_diameter"),
                       ({"sheave_phase": float("nan")}, "sheave_phase = nan: must be a finite number")):
        with pytest.raises(ParameterError, match=match):
            p.replace(**bad)
    names = {name: (unit, meaning) for name, unit, meaning in ho.describe()}
    assert names["sheave_diameter"][0] == "m" and names["sheave_phase"][0] == "rad"
    assert "|v|/(pi*sheave_diameter)" in names["excitation"][1]


@settings(max_examples=40, deadline=None)
@given(diameter=st.floats(allow_nan=True, allow_infinity=True, width=64))
def test_any_sheave_diameter_is_accepted_or_refused_by_name(diameter):
    p = ho.load_model("paper")
    try:
        q = sheave(p, diameter)
    except ParameterError as exc:
        assert str(exc).startswith("sheave_diameter = ")
        assert not (math.isfinite(diameter) and diameter > 0)
    else:
        assert math.isfinite(diameter) and diameter > 0 and q.sheave_diameter == diameter


@pytest.mark.parametrize("args", [["--set", "excitation=spin"], ["--set", "excitation=sheave"],
                                  ["--set", "excitation=sheave", "--set", "sheave_diameter=0"],
                                  ["--set", "sheave_diameter=-2"]])
def test_cli_refuses_bad_excitation_in_one_line(tmp_path, capsys, args):
    out = tmp_path / "r.csv"
    code = main(["simulate", *args, "--modes", "2", "--t-end", "0.2", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and ("excitation" in err[0] or "sheave_diameter" in err[0]), err
    assert not out.exists()


def test_formula_is_the_derivative_of_the_sheave_angle_along_a_profile():
    """e(t) = e_amp sin(2 (l(t) - l0) / D + phi0): ed and edd against central differences of e along an
    S-curve, for raising and lowering; the frequency |v| / (pi D)."""
    for l0, l_end in ((4.0, 244.0), (244.0, 4.0)):
        p = sheave(ho.load_model("paper", l0=l0, l_end=l_end), 0.7, 1.1)
        prof = ho.scurve_profile(p, 1.0)
        t = np.linspace(0.5, prof.arrival - 0.5, 2001)
        h = 1e-4
        e = [excitation_at(p, s, *prof.evaluate(s)[:3])[0] for s in (t - h, t, t + h)]
        _, ed, edd = excitation_at(p, t, *prof.evaluate(t)[:3])
        scale = p.e_amp * peak_angular_frequency(p)
        assert np.abs(ed - (e[2] - e[0]) / (2 * h)).max() < 1e-6 * scale
        assert np.abs(edd - (e[2] - 2 * e[1] + e[0]) / h**2).max() < 1e-4 * scale * peak_angular_frequency(p)
        # the frequency, against the half periods e(t) itself counts over the cruise (its zero crossings)
        tc = np.arange(0.0, prof.arrival, 1e-3)
        vc = prof.evaluate(tc)[1]
        cruise = tc[np.abs(np.abs(vc) - p.v_max) < 1e-9]
        ec = excitation_at(p, cruise, *prof.evaluate(cruise)[:3])[0]
        crossings = np.count_nonzero(np.sign(ec[1:]) != np.sign(ec[:-1]))
        f = float(excitation_frequency(p, p.v_max))
        assert abs(crossings - 2 * f * (cruise[-1] - cruise[0])) <= 1.0, (crossings, f)
    # D = 0.955 m turns at the paper's 2 Hz at 6 m/s
    assert excitation_frequency(sheave(p, 0.955), 6.0) == pytest.approx(2.0, rel=1e-3)


@pytest.mark.slow
def test_no_excitation_at_rest():
    """At rest (v = a = 0) ed and edd are exactly zero whatever the sheave's angle, so after arrival
    nothing forces the hoist: with Rayleigh damping the residual bounce decays at the bounce mode's
    own modal rate (free vibration), where the fixed excitation keeps forcing it."""
    p = ho.load_model("paper", n=4, l_end=60.0, t_end=100.0)
    ps = sheave(p, 0.3, 0.7)
    _, ed, edd = excitation_at(ps, np.linspace(0, 100, 7), np.linspace(4, 244, 7), np.zeros(7), np.zeros(7))
    assert np.all(ed == 0.0) and np.all(edd == 0.0)
    zeta = 0.01
    prof = ho.trapezoid_profile(p)
    tails = {}
    for name, q in (("sheave", ps), ("fixed", p)):
        q = ho.rayleigh_damping(q, zeta, f1=1.0, f2=20.0)
        r = ho.simulate(q, prof, method="fixed")
        u = r.u1 - quasi_static_u1(q, r.l, r.a)
        after = r.t > prof.arrival + 1.0
        # the envelope: the peaks of |u| over each second after arrival
        secs = np.floor(r.t[after] - r.t[after][0]).astype(int)
        peaks = np.array([np.abs(u[after][secs == k]).max() for k in range(secs.max())])
        tails[name] = peaks
    f_b = ho.natural_frequencies(ps, 60.0)
    f_b = f_b[np.argmin(np.abs(f_b - bounce_frequency(ps, 60.0)))]
    w = 2 * np.pi * f_b
    q = ho.rayleigh_damping(ps, zeta, f1=1.0, f2=20.0)
    rate = 0.5 * (q.rayleigh_alpha + q.rayleigh_beta * w**2)  # zeta(w) w of the Rayleigh model
    peaks = tails["sheave"][:30]
    slope = -np.polyfit(np.arange(peaks.size), np.log(peaks), 1)[0]
    assert slope == pytest.approx(rate, rel=0.1)
    # 85 s after arrival the free vibration has decayed (the bounce by exp(-rate 85) ~ 1e-4, the
    # slower modes less: 1.2e-3 measured); the fixed excitation's tail stays at its forced level
    assert tails["sheave"][-1] < 1e-2 * tails["sheave"][0]
    assert tails["fixed"][-1] > 0.1 * tails["fixed"][0]


@pytest.mark.parametrize("method", ["fixed", pytest.param("idas", marks=pytest.mark.slow),
                                    pytest.param("nullspace", marks=pytest.mark.slow)])
def test_sheave_is_the_fixed_excitation_at_constant_speed(method):
    """With v held constant from t = 0 and D = v / (pi f), phi0 = 0, the sheave's angle is 2 pi f t:
    the same run as the fixed excitation of frequency f: on the fixed-step path to round-off of the
    two formulas, on the variable-step ones (whose steps round-off may change) within their tolerance."""
    v, f = 5.0, 2.3
    p = ho.load_model("paper", n=3, e_omega=2 * np.pi * f, t_end=5.0)
    prof = Profile(breaks=np.array([0.0, 5.0]), coeffs=np.array([[p.l0, v, 0.0, 0.0, 0.0, 0.0]]), name="cruise")
    options, tol = ({}, 1e-10) if method == "fixed" else ({"rtol": 1e-9}, 1e-6)
    fixed = ho.simulate(p, prof, method=method, **options)
    turning = ho.simulate(sheave(p, v / (np.pi * f)), prof, method=method, **options)
    for name in ("u1", "theta1"):
        a, b = getattr(fixed, name), getattr(turning, name)
        assert np.abs(a - b).max() <= tol * np.abs(a).max(), name


def bounce_along(p, lengths):
    """The bounce frequency of the frozen system (Hz) at each length: the natural frequency nearest
    the one-degree-of-freedom estimate."""
    out = []
    for length in lengths:
        f = ho.natural_frequencies(p, float(length))
        out.append(f[np.argmin(np.abs(f - bounce_frequency(p, length)))])
    return np.array(out)


def passage_time(r, lengths, f_b):
    """The time of the bounce's resonance passage, by demodulation: c(t) = (u' + i w u) exp(-i Phi_b),
    Phi_b = int w dt, w = 2 pi f_b(l(t)), u the dynamic bounce, is constant in free vibration and
    makes a Fresnel jump through a passage, half of it at the stationary point (the crossing); the
    time where c, smoothed over 2 s, has made half its jump (projected on the jump)."""
    u = r.u1 - quasi_static_u1(r.params, r.l, r.a)
    w = 2 * np.pi * np.interp(r.l, lengths, f_b)
    phase = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(r.t))])
    c = (np.gradient(u, r.t) + 1j * w * u) * np.exp(-1j * phase)
    k = int(round(2.0 / (r.t[1] - r.t[0])))
    c = np.convolve(c, np.ones(k) / k, mode="same")
    return r.t, c


@pytest.mark.parametrize("direction, t_cross", [("lowering", 12.0), ("lowering", 25.0), ("raising", 12.0)])
def test_resonance_passage_where_the_sheave_frequency_crosses_the_bounce(direction, t_cross):
    """From rest at 0.25 m/s^2, lowering from 4 m or raising from 244 m: the sheave's frequency
    |a| t / (pi D) rises, the bounce frequency falls with l (lowering) or rises (raising). D is chosen so
    that they cross at ``t_cross`` (from natural_frequencies of the frozen system); the demodulated
    passage (:func:`passage_time`) is there to within a tenth of the passage's width
    sqrt(2 pi / |d(w_s - w_b)/dt|) (measured: 2.5 % and 1.7 % lowering, 8.1 % raising)."""
    acc = 0.25 if direction == "lowering" else -0.25
    p = ho.load_model("paper", n=4, v_max=12.0, **({} if direction == "lowering" else {"l0": 244.0, "l_end": 4.0}))
    duration = math.sqrt(2 * abs(p.l_end - p.l0) / abs(acc))
    prof = ramp(p, acc, duration)
    lengths = np.linspace(p.l0, 140.0, 60) if direction == "lowering" else np.linspace(100.0, p.l0, 60)
    f_b = bounce_along(p, lengths)
    l_c, v_c = prof.evaluate(t_cross)[:2]
    ps = sheave(p, float(abs(v_c) / (np.pi * np.interp(l_c, lengths, f_b))))
    # the crossing from the frozen frequencies, and the passage's width there
    t = np.linspace(1.0, 35.0, 3401)
    lt, vt = prof.evaluate(t)[:2]
    gap = 2 * np.pi * (np.abs(vt) / (np.pi * ps.sheave_diameter) - np.interp(lt, lengths, f_b))
    k = np.nonzero((gap[:-1] < 0) != (gap[1:] < 0))[0]
    assert k.size == 1
    t_star = float(t[k[0]] - gap[k[0]] * (t[1] - t[0]) / (gap[k[0] + 1] - gap[k[0]]))
    assert t_star == pytest.approx(t_cross, abs=0.01)
    width = math.sqrt(2 * np.pi / abs(np.gradient(gap, t)[k[0]]))
    r = ho.simulate(ps.replace(t_end=min(duration, t_star + 5 * width)), prof, method="fixed")
    tt, c = passage_time(r, lengths, f_b)
    before = c[(tt > max(1.5, t_star - 4 * width)) & (tt < t_star - 2 * width)].mean()
    after = c[(tt > t_star + 2 * width) & (tt < t_star + 4 * width)].mean()
    jump = after - before
    progress = np.real((c - before) * np.conj(jump)) / abs(jump) ** 2
    inside = np.nonzero((tt > t_star - 2 * width) & (tt < t_star + 2 * width) & (progress >= 0.5))[0]
    assert abs(tt[inside[0]] - t_star) < 0.1 * width
    # and the jump is the resonance: far larger than the bounce before it
    assert abs(jump) > 5 * abs(before)


def test_campbell_curve_follows_the_profile():
    """The excitation curve of the Campbell diagram: a turning sheave's |v| / (pi D) where the
    trapezoid first reaches each length (0 at the start and at arrival, 2 Hz at cruise for D = 0.955 m),
    the fixed excitation's constant 2 Hz."""
    p = ho.load_model("paper")
    prof = ho.trapezoid_profile(p)
    lengths = np.array([4.0, 5.0, 13.0, 100.0, 243.0, 244.0])
    curve = frequency_along(sheave(p, 0.955), prof, lengths)
    v = np.array([0.0, math.sqrt(2 * 2.0 * 1.0), 6.0, 6.0, math.sqrt(2 * 2.0 * 1.0), 0.0])
    np.testing.assert_allclose(curve, v / (np.pi * 0.955), atol=2e-3)
    np.testing.assert_allclose(frequency_along(p, prof, lengths), 2.0)
    assert np.isnan(frequency_along(sheave(p, 0.955), prof, [300.0]))[0]


def test_sheave_terms_are_casadi_and_numpy_alike():
    import casadi as ca

    args = (0.003, 0.8, 0.4, 4.0, 57.0, 3.2, -1.1)
    num = sheave_terms(*args)
    sym = sheave_terms(*args, sin=ca.sin, cos=ca.cos)
    for a, b in zip(num, sym):
        assert float(b) == pytest.approx(float(a), rel=1e-15)


def test_results_keep_the_excitation_and_older_files_load(tmp_path):
    """A saved result keeps the excitation model (its rope forces' static correction uses it); a
    file written before the excitation fields existed loads with their defaults (the fixed one)."""
    import json

    from hoist_ocp.simulation.results import CSV_META_PREFIX, SimResult

    p = sheave(ho.load_model("paper", n=2, l_end=40.0, t_end=2.0), 0.7, 0.2)
    r = ho.simulate(p, ho.trapezoid_profile(p), method="fixed")
    for name in ("r.npz", "r.csv"):
        r.save(tmp_path / name)
        back = SimResult.load(tmp_path / name)
        assert back.params == p
        np.testing.assert_array_equal(back.field("axial_force", [0.0]), r.field("axial_force", [0.0]))
    lines = (tmp_path / "r.csv").read_text().splitlines()
    meta = json.loads(lines[-1][len(CSV_META_PREFIX):])
    for key in ("excitation", "sheave_diameter", "sheave_phase"):
        del meta["params"][key]
    lines[-1] = CSV_META_PREFIX + json.dumps(meta)
    (tmp_path / "old.csv").write_text("\n".join(lines) + "\n")
    assert SimResult.load(tmp_path / "old.csv").params == p.replace(excitation="fixed", sheave_diameter=0.0,
                                                                   sheave_phase=0.0)


def test_frequencies_cli_marks_the_sheave_crossings(tmp_path, capsys):
    """hoist-ocp frequencies with a turning sheave: the bounce crosses the sheave's 2 Hz of the cruise
    and, near arrival, its falling frequency (below 2 Hz); the Campbell plot is written."""
    out, plot = tmp_path / "f.csv", tmp_path / "c.png"
    code = main(["frequencies", "--modes", "4", "--set", "excitation=sheave", "--set", "sheave_diameter=0.955",
                 "--lengths", "4:244:25", "--out", str(out), "--plot", str(plot)])
    err = capsys.readouterr().err
    assert code == 0 and out.is_file() and plot.stat().st_size > 0
    crossings = [line for line in err.splitlines() if "longitudinal mode 1 crosses" in line]
    assert any("crosses 2 Hz" in line for line in crossings)
    assert any(float(line.split("crosses ")[1].split(" Hz")[0]) < 1.9 for line in crossings)


def test_sheave_phase_scenarios_ship_and_apply():
    """models/sheave_phase_scenarios.toml: four phases a quarter turn apart, applied to a sheave model."""
    from hoist_ocp.scenarios import load_scenarios

    sc = load_scenarios("sheave_phase_scenarios")
    p = sheave(ho.load_model("paper"), 0.955)
    phases = [s.apply(p).sheave_phase for s in sc]
    np.testing.assert_allclose(phases, np.arange(4) * np.pi / 2)
    assert all(s.apply(p).excitation == "sheave" for s in sc)
