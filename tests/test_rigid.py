"""The separate rigid-rail model: converged in its own n, and the limit of the cable-guided model
with stiff guides (both with the static shape xi in the u basis)."""

import numpy as np
import pytest

import hoist_ocp as ho
from hoist_ocp.model.rigid import build_rigid_rail_model
from hoist_ocp.simulation.rigid_rail import simulate_rigid_rail


def mid_torsion(p, basis="enriched"):
    t, q, model = simulate_rigid_rail(p, ho.trapezoid_profile(p), basis=basis)
    return t, q[:, model.theta_slice] @ model.theta_basis.values([0.5])[0]


@pytest.mark.slow
def test_rigid_rail_converges_in_n():
    """Peaks of theta(l/2, t) move by < 0.5 % from n to 2 n in the enriched basis; in the paper's
    quarter sines they do not (their zero slope at the bucket leaves the end strain out)."""
    peaks = {basis: [np.abs(mid_torsion(ho.load_model("rigid_rail", n=n), basis)[1]).max() for n in (6, 12)]
             for basis in ("enriched", "paper")}
    enriched, paper = peaks["enriched"], peaks["paper"]
    assert abs(enriched[0] / enriched[1] - 1) < 0.005
    assert abs(paper[0] / paper[1] - 1) > 0.1


@pytest.mark.slow
def test_cable_guided_model_with_stiff_guides_is_the_rigid_rail_model():
    """Tb = 1e8 N: theta(l/2, t) of the default model and of the rigid-rail model, both n = 8, within 1 %
    of the peak over the whole 50 s; the bucket's torsion theta1 is negligible there."""
    p = ho.load_model("rigid_rail", basis="enriched", n=8, guide_basis="auto")
    res = ho.simulate(p, ho.trapezoid_profile(p))
    t, rigid = mid_torsion(p)
    np.testing.assert_allclose(t, res.t)
    cable = res.field("theta", 0.5)[:, 0]
    assert np.abs(cable - rigid).max() <= 0.01 * np.abs(rigid).max()
    assert np.abs(res.theta1).max() < 1e-3 * np.abs(cable).max()


def test_rigid_rail_bases():
    """What the bases mean at the bucket (xi = 1): the paper's quarter sines have no strain there, the
    enriched u basis has (it holds the static stretch, linear in xi); theta of a torque-transmitting swivel
    is held at the bucket (sines vanish there), of a free one it is free (its strain is not forced to zero)."""
    enriched, paper = build_rigid_rail_model(3), build_rigid_rail_model(3, basis="paper")
    assert np.allclose(paper.u_basis.slopes([1.0]), 0.0) and np.abs(enriched.u_basis.slopes([1.0])).max() > 0.1
    xi = np.linspace(0.0, 1.0, 11)
    static = np.linalg.lstsq(enriched.u_basis.values(xi), xi, rcond=None)[0]
    assert np.allclose(enriched.u_basis.values(xi) @ static, xi, atol=1e-12)  # the stretch, exactly
    assert np.allclose(enriched.theta_basis.values([1.0]), 0.0)
    free = build_rigid_rail_model(3, torque_transmitting=False)
    assert np.abs(free.theta_basis.values([1.0])).max() > 0.1
    with pytest.raises(ValueError, match="basis = 'sines'"):
        build_rigid_rail_model(3, basis="sines")
