"""Hoisting profiles: limits, breakpoints, raising, CSV input."""

import numpy as np
import pytest

import hoist_ocp as ho
from hoist_ocp.profiles import constant_profile


@pytest.fixture(scope="module")
def paper():
    return ho.load_model("paper")


def test_trapezoid_is_the_papers_profile(paper):
    prof = ho.trapezoid_profile(paper)
    np.testing.assert_allclose(prof.breaks, [0, 3, 40, 43])
    t = np.linspace(0, 50, 5001)
    l, v, a, _ = prof.evaluate(t)
    assert l[0] == 4.0 and prof.l_final == pytest.approx(244.0)
    assert v.max() == pytest.approx(6.0) and np.abs(a).max() == pytest.approx(2.0)
    assert np.all(np.diff(l) >= -1e-12) and l[-1] == pytest.approx(244.0)
    np.testing.assert_allclose(np.gradient(l, t)[100:-100], v[100:-100], atol=0.02)


def test_raising_and_triangular(paper):
    up = ho.trapezoid_profile(paper, l0=200.0, l_end=10.0)
    l, v, a, _ = up.evaluate(np.linspace(0, up.arrival, 1000))
    assert l[0] == 200.0 and up.l_final == pytest.approx(10.0) and v.max() <= 1e-12 and v.min() == pytest.approx(-6.0)
    short = ho.trapezoid_profile(paper, l0=10.0, l_end=14.0)  # 4 m: v_max never reached
    assert short.evaluate(np.linspace(0, short.arrival, 1001))[1].max() == pytest.approx(np.sqrt(4 * 2.0), rel=1e-3)


@pytest.mark.parametrize("jerk", [0.5, 1.0, 20.0])
def test_scurve_respects_limits(paper, jerk):
    prof = ho.scurve_profile(paper, jerk_max=jerk)
    t = np.linspace(0, prof.arrival, 20001)
    l, v, a, j = prof.evaluate(t)
    assert prof.l_final == pytest.approx(244.0, abs=1e-9)
    assert v.max() <= 6.0 + 1e-9 and np.abs(a).max() <= 2.0 + 1e-9 and np.abs(j).max() <= jerk + 1e-9
    assert np.all(np.isfinite(l))
    # continuous acceleration: no jump at any breakpoint
    for tb in prof.breaks[1:-1]:
        assert prof.evaluate(tb - 1e-9)[2] == pytest.approx(prof.evaluate(tb + 1e-9)[2], abs=1e-6)


def test_scurve_duration(paper):
    prof = ho.scurve_profile(paper, jerk_max=1.0, duration=45.0)
    assert prof.arrival == pytest.approx(45.0, abs=1e-6) and prof.l_final == pytest.approx(244.0)
    with pytest.raises(ho.ProfileError, match="shortest S-curve") as refused:
        ho.scurve_profile(paper, jerk_max=0.7, duration=30.0)  # the shortest 45 + 6/7 s
    shortest = float(str(refused.value).split("takes ")[1].split(" s")[0])
    assert ho.scurve_profile(paper, jerk_max=0.7, duration=shortest).arrival == pytest.approx(shortest)  # rounded up


@pytest.mark.parametrize("columns", [("t", "l"), ("t", "l", "v"), ("t", "l", "v", "a")])
def test_csv_roundtrip(tmp_path, paper, columns):
    ref = ho.scurve_profile(paper, jerk_max=1.0)
    t = np.linspace(0, ref.arrival, 461)
    values = dict(zip(("l", "v", "a"), ref.evaluate(t)[:3]), t=t)
    path = tmp_path / "prof.csv"
    np.savetxt(path, np.column_stack([values[c] for c in columns]), delimiter=",", header=",".join(columns), comments="")
    prof = ho.profile_from_csv(path, paper)
    tt = np.linspace(0, ref.arrival, 3001)
    tol = {2: 2e-3, 3: 1e-4, 4: 1e-6}[len(columns)]
    np.testing.assert_allclose(prof.evaluate(tt)[0], ref.evaluate(tt)[0], atol=tol)


@pytest.mark.parametrize("text, match", [
    ("t,v\n0,0\n1,1\n", "missing column"),
    ("t,l\n0,4\n0,5\n", "not increasing"),
    ("t,l\n0,4\n1,x\n", "non-numeric"),
    ("t,l\n0,4\n1,260\n", r"within \(0, L\)"),
])
def test_csv_errors(tmp_path, paper, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ho.ProfileError, match=match):
        ho.profile_from_csv(path, paper)


def test_constant_profile():
    prof = constant_profile(50.0, 3.0)
    l, v, a, _ = prof.evaluate([0.0, 1.0, 5.0])
    np.testing.assert_allclose(l, 50.0)
    np.testing.assert_allclose(v, 0.0)
