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
