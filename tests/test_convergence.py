"""The modal-convergence check."""

import warnings

import pytest

import hoist_ocp as ho


def test_paper_basis_warns_and_names_output():
    p = ho.load_model("paper", n=4, basis="paper")
    prof = ho.trapezoid_profile(p)
    with pytest.warns(ho.ConvergenceWarning, match=r"max\|u1\| moved by .* from n = 4"):
        report = ho.check_convergence(p, prof, t_end=15.0)
    assert report["n"] == [4, 6, 8]
    assert report["change"]["u1"] > 0.02
    assert any("enriched" in w for w in report["warnings"])


def test_enriched_basis_bounce_settles():
    p = ho.load_model("paper", n=6, basis="enriched", lam=0.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = ho.check_convergence(p, ho.trapezoid_profile(p), t_end=15.0)
    assert report["change"]["u1"] < 0.02
    assert not any("max|u1|" in str(w.message) for w in caught)
    assert report["peaks"]["theta1"] == [0.0, 0.0, 0.0]  # free swivel: the bucket does not turn


# --- issue: converged answers by default -----------------------------------------------------

def _peak(p, profile, name, **options):
    r = ho.simulate(p, profile, method="fixed", **options)
    return float(abs(getattr(r, name)).max())


@pytest.mark.slow
def test_enriched_bounce_settles_between_n10_and_n20():
    """max|u1| for lam = 0.5, trapezoid: < 0.5 % apart at n = 10 and n = 20 (paper basis: 18 %)."""
    p = ho.load_model("paper", lam=0.5)
    prof = ho.trapezoid_profile(p)
    u10, u20 = _peak(p, prof, "u1"), _peak(p.replace(n=20), prof, "u1")
    assert abs(u10 / u20 - 1) < 0.005
    assert u10 == pytest.approx(0.1435, rel=0.005)  # the independent implementation's 0.1436


@pytest.mark.slow
def test_bucket_torsion_settles_when_every_mode_count_is_doubled():
    """theta1, lam = 0.5, S-curve (1 m/s^3, 45 s): the default model within 1 % of the one with
    every mode count doubled, where the guides' plain sines creep by O(1/n)."""
    p = ho.load_model("paper", lam=0.5)
    prof = ho.scurve_profile(p, jerk_max=1.0, duration=45.0)
    t10 = _peak(p, prof, "theta1")
    t20 = _peak(p.replace(n=20), prof, "theta1")
    assert abs(t10 / t20 - 1) < 0.01
    sines = _peak(p.replace(guide_basis="sine"), prof, "theta1")
    assert sines < 0.85 * t20  # the guides' sines alone under-state it (0.180 vs 0.26 rad)
