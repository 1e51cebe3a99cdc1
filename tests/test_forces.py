"""Rope force and torque: statics in closed form, consistency with the constraint multipliers, a
suddenly applied load on a tip-mass bar, and the slack-rope warning."""

import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

import hoist_ocp as ho
from hoist_ocp.analysis import SlackRopeWarning, rope_design
from hoist_ocp.cli import main
from hoist_ocp.model import model_for
from hoist_ocp.model.forces import BucketEndWarning, rope_fields
from hoist_ocp.model.modal import quasi_static_state
from hoist_ocp.profiles import from_jerk_segments


def quasi_static_force(p, length, a, xi, corrected=True):
    model = model_for(p)
    q = quasi_static_state(p, length, a)
    blocks = model.layout.blocks
    return rope_fields(p, model.cable_basis, q[None, blocks["u"]], q[None, blocks["theta"]], [length], xi,
                       acceleration=[a] if corrected else None)


@pytest.mark.parametrize("length", [20.0, 100.0, 240.0])
def test_statics_at_rest_and_under_constant_acceleration(length):
    """At rest N(x) = [m + rho1 (l - x)] g exactly; under a constant acceleration a (lowering: a > 0
    downward) the quasi-static N(x) = [m + rho1 (l - x)] (g - a), to 1e-6 relative on the default
    model with the static correction. Without it the Ritz strain carries the rope weight's linear
    variation as a truncated series: an error of order 1e-4 that falls with n (n = 10 against 20)."""
    xi = np.linspace(0.0, 1.0, 21)
    raw = []
    for n in (10, 20):
        p = ho.load_model("paper", n=n)
        rest = quasi_static_force(p, length, 0.0, xi)["axial_force"][0]
        exact_rest = (p.m + p.rho1 * length * (1 - xi)) * p.g
        assert np.abs(rest - exact_rest).max() <= 1e-12 * exact_rest.max()
        for a in (1.5, -2.0):
            exact = (p.m + p.rho1 * length * (1 - xi)) * (p.g - a)
            got = quasi_static_force(p, length, a, xi)["axial_force"][0]
            assert np.abs(got - exact).max() <= 1e-6 * exact.max()
            ritz = quasi_static_force(p, length, a, xi, corrected=False)["axial_force"][0]
            raw.append(np.abs(ritz - exact).max() / exact.max())
    assert max(raw[2:]) < 0.6 * max(raw[:2]) and max(raw) < 2e-4


def test_static_correction_at_other_lengths_is_interpolated_exactly():
    """The correction tabulated on Chebyshev points in l and interpolated: at lengths between the
    points it equals the correction computed there directly (to 1e-9 of the bucket weight)."""
    from hoist_ocp.model.forces import static_correction

    p = ho.load_model("paper", n=6)
    basis = model_for(p).cable_basis
    lengths = np.array([4.0, 37.3, 121.0, 244.0])
    xi = np.array([0.0, 0.5, 1.0])
    table = static_correction(p, basis, np.linspace(4.0, 244.0, 50), xi)
    direct = np.vstack([static_correction(p, basis, [x], xi) for x in lengths])
    between = static_correction(p, basis, np.concatenate([[4.0, 244.0], lengths]), xi)[2:]
    assert np.abs(between - direct).max() <= 1e-9 * p.m * p.g
    assert table.shape == (50, 3)


@pytest.fixture(scope="module")
def paper_case():
    p = ho.load_model("paper", n=6)
    return p, ho.simulate(p, ho.trapezoid_profile(p), t_end=30.0)


def test_bucket_end_force_and_torque_equal_the_multipliers(paper_case):
    """N(l, t) is the axial force the cable exerts on the bucket (multiplier 0), M(l, t) lam times
    the swivel torque (multiplier 1): two independent computations of the same force."""
    p, res = paper_case
    dynamic = res.multipliers[:, 0] - p.m * p.g
    assert np.abs(res.bucket_force - res.multipliers[:, 0]).max() <= 0.02 * np.abs(dynamic).max()
    torque = res.field("torque", 1.0)[:, 0]
    assert np.abs(torque - p.lam * res.multipliers[:, 1]).max() <= 0.02 * np.abs(torque).max()


def test_suddenly_applied_load_on_a_tip_mass_bar():
    """The bucket at rest on l = 100 m, then a constant lowering acceleration a = 0.5 m/s^2 for 1 s,
    no excitation. Quasi-statically the sheave force drops by (m + rho1 l) a. Suddenly applied, a
    single degree of freedom departs by twice that; the rope's own mass (rho1 l / m = 0.02) puts a
    share of order rho1 l / m of the load into the higher modes, so the ratio lies within 0.02 of 2.
    The force oscillates at the tip-mass bar's frequency, beta tan beta = rho1 l / m,
    omega = beta sqrt(Q1 / rho1) / l (within 0.5 %: l grows by 0.25 m in the second)."""
    p = ho.load_model("paper", l0=100.0, l_end=150.0, e_amp=0.0, n=10)
    res = ho.simulate(p, from_jerk_segments(100.0, [(1.0, 0.5, 0.0)], "step"), t_end=1.0, dt_out=0.001)
    static = (p.m + p.rho1 * 100.0) * p.g
    change = (p.m + p.rho1 * 100.0) * 0.5
    departure = static - res.sheave_force
    mass_ratio = p.rho1 * 100.0 / p.m
    assert abs(departure.max() / change - 2.0) < mass_ratio
    around = departure - change
    crossings = res.t[np.nonzero(np.sign(around[:-1]) != np.sign(around[1:]))[0]]
    assert crossings.size >= 4
    frequency = 1.0 / (2.0 * np.mean(np.diff(crossings)))
    beta = brentq(lambda b: b * np.tan(b) - mass_ratio, 1e-9, 1.5)
    expected = beta * np.sqrt(p.Q1 / p.rho1) / 100.0 / (2 * np.pi)
    assert abs(frequency / expected - 1.0) < 5e-3


def test_design_quantities_against_the_quasi_static_rope():
    """A gentle S-curve (a_max = 0.5 m/s^2, jerk 0.2 m/s^3: each ramp 2.5 s, longer than the bounce's
    period) without excitation is quasi-static: the sheave force peaks at (m + rho1 l_end)(g + a_max)
    decelerating at the bottom, the dynamic load factor at 1 + a_max / g, the smallest rope force is the
    bucket's m (g - a_max) accelerating at the top (each within 1 %); the safety factor is the breaking
    force over the peak."""
    p = ho.load_model("paper", n=4, e_amp=0.0, a_max=0.5)
    prof = ho.scurve_profile(p, 0.2)
    res = ho.simulate(p, prof, t_end=prof.arrival + 1.0)
    q = rope_design(res)
    assert q["peak_sheave_force"] == pytest.approx((p.m + p.rho1 * p.l_end) * (p.g + p.a_max), rel=0.01)
    assert q["dynamic_load_factor"] == pytest.approx(1 + p.a_max / p.g, rel=0.01)
    assert q["min_rope_force"] == pytest.approx(p.m * (p.g - p.a_max), rel=0.01)
    assert q["min_rope_force_t"] < prof.breaks[2] and q["min_rope_force_x"] > 0.9 * res.l[0]
    assert np.isnan(q["safety_factor"])
    res.params = p.replace(rope_breaking_force=8e5)
    assert rope_design(res)["safety_factor"] == pytest.approx(8e5 / q["peak_sheave_force"])


def test_slack_rope_is_reported_loudly(tmp_path, capsys):
    """Lowering at nearly g: the rope force goes below zero; the Python call warns, the CLI exits 0
    and says so on stderr."""
    p = ho.load_model("paper", n=4, a_max=9.0)
    res = ho.simulate(p, ho.trapezoid_profile(p), t_end=5.0)
    with pytest.warns(SlackRopeWarning, match="slack"):
        q = rope_design(res)
    assert q["min_rope_force"] < 0
    code = main(["simulate", "--modes", "4", "--set", "a_max=9", "--t-end", "5", "--out", str(tmp_path / "r.npz")])
    err = capsys.readouterr().err
    assert code == 0 and "slack" in err and "outside the model's validity" in err


def test_paper_basis_warns_at_the_bucket():
    p = ho.load_model("paper", n=4, basis="paper")
    res = ho.simulate(p, ho.trapezoid_profile(p), t_end=2.0)
    with pytest.warns(BucketEndWarning):
        end = res.field("axial_force", [0.5, 1.0])[:, 1]
    rigid = res.a + p.e_amp * -p.e_omega**2 * np.sin(p.e_omega * res.t)
    np.testing.assert_allclose(end, p.m * (p.g - rigid))  # zero slope at xi = 1: the static correction alone
    with warnings.catch_warnings():
        warnings.simplefilter("error", BucketEndWarning)
        res.field("axial_force", [0.0, 0.5])  # away from the bucket: no warning


@pytest.mark.slow
def test_optimizer_bounds_the_sheave_force():
    """force_max on the internal model's sheave force: the unbounded optimum of a short trip exceeds
    the bound, the bounded one keeps it at every collocation point, and re-simulating the internal
    model along the bounded profile keeps it too (to the collocation error, 1 %)."""
    from hoist_ocp.planning import ocp

    p = ho.load_model("paper", l_end=40.0, e_amp=0.0, n=4)
    kw = dict(intervals=40, jerk_max=5.0, verbose=False, mu_strategy="monotone", ocp_modes=2, degree=3, w_u=1.0)
    free = ocp.collocation_check(ocp.optimize_profile(p, 12.0, **kw))["peak_sheave_force"]
    static = (p.m + p.rho1 * p.l_end) * p.g
    bound = static + 0.85 * (free - static)  # decelerating at <= ~0.9 m/s^2: feasible in 12 s
    sol = ocp.optimize_profile(p, 12.0, force_max=bound, **kw)
    bounded = ocp.collocation_check(sol)["peak_sheave_force"]
    assert free > bound * 1.01 and bounded <= bound * 1.01
    with pytest.raises(ValueError, match="force_min"):
        ocp.OcpOptions(force_max=1e4, force_min=2e4)
