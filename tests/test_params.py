"""Loading and validation of model parameters."""

import math

import pytest

import hoist_ocp as ho
from hoist_ocp.params import MODELS_DIR


def test_paper_values():
    p = ho.load_model("paper")
    assert (p.rho1, p.J1, p.Q1, p.Q23, p.Q4) == (0.4, 2e-5, 3.46e7, 1.2e5, 660.0)
    assert (p.m, p.J, p.l0, p.l_end, p.L, p.rho2) == (2000.0, 50.0, 4.0, 244.0, 250.0, 0.2)
    assert (p.Tb1, p.Tb2, p.e_amp, p.v_max, p.a_max) == (1.5e4, 1.5e4, 0.003, 6.0, 2.0)
    assert math.isclose(p.e_omega, 4 * math.pi)
    assert (p.t_end, p.dt_out, p.n, p.g, p.lam, p.a, p.b) == (50.0, 0.01, 10, 9.81, 0.5, 1.0, 1.0)


def test_rigid_rail_differs_only_in_preload_modes_and_basis():
    p, r = ho.load_model("paper"), ho.load_model("rigid_rail")
    assert (r.Tb1, r.Tb2, r.n, r.basis) == (1e8, 1e8, 30, "paper")  # the paper's Fig. 7 set-up
    assert p.replace(Tb1=1e8, Tb2=1e8, n=30, basis="paper") == r


def test_overrides_and_path(tmp_path):
    p = ho.load_model("paper", lam=0.0, n=6)
    assert p.lam == 0.0 and p.n == 6
    path = tmp_path / "mine.toml"
    path.write_text((MODELS_DIR / "paper.toml").read_text().replace("m = 2000.0", "m = 1500.0"))
    assert ho.load_model(path).m == 1500.0


@pytest.mark.parametrize("field, value, words", [
    ("m", -1.0, ["m", "-1.0", "> 0"]),
    ("lam", 1.5, ["lam", "1.5", "[0, 1]"]),
    ("l_end", 250.0, ["l_end", "250.0", "(0, L)"]),
    ("l0", -4.0, ["l0", "-4.0", "> 0"]),
    ("n", 0, ["n", "0", ">= 1"]),
    ("n", 2.5, ["n", "2.5", "integer"]),
    ("Q23", 2e5, ["Q23", "200000.0", "Q1*Q4"]),
    ("Tb1", 0.0, ["Tb1", "0.0", "> 0"]),
    ("basis", "fourier", ["basis", "fourier", "'paper'", "'enriched'"]),
])
def test_bad_values_name_field_value_and_range(field, value, words):
    with pytest.raises(ho.ParameterError) as err:
        ho.load_model("paper", **{field: value})
    for w in words:
        assert w in str(err.value)


def test_unknown_key_and_model(tmp_path):
    with pytest.raises(ho.ParameterError, match="unknown model field 'mass'"):
        ho.load_model("paper", mass=3.0)
    with pytest.raises(ho.ParameterError, match="unknown model 'nosuch'"):
        ho.load_model("nosuch")
    bad = tmp_path / "bad.toml"
    bad.write_text((MODELS_DIR / "paper.toml").read_text() + "\nfoo = 1\n")
    with pytest.raises(ho.ParameterError, match="'foo'"):
        ho.load_model(bad)


def test_describe_has_unit_for_every_field():
    rows = ho.describe()
    assert {r[0] for r in rows} == set(ho.HoistParams.__dataclass_fields__)
    assert all(r[1] and r[2] for r in rows)


def test_deep_shaft_model_resolves_its_guides_like_the_paper():
    """models/deep_shaft.toml: 4 -> 1000 m on guides of 1010 m, the paper's rope, bucket and winder; its
    guide modes reach as far above the excitation as the paper's n_guide = 10 on 250 m do."""
    import math

    paper, deep = ho.load_model("paper"), ho.load_model("deep_shaft")
    assert (deep.l0, deep.l_end, deep.L) == (4.0, 1000.0, 1010.0)
    for name in ("rho1", "Q1", "Q23", "Q4", "m", "J", "lam", "v_max", "a_max", "Tb1", "rho2", "e_amp", "e_omega"):
        assert getattr(deep, name) == getattr(paper, name)

    def top_guide_mode(p):  # Hz: the highest sine mode of a guide under its lower-end preload
        return p.guide_modes * math.sqrt(p.Tb1 / p.rho2) / (2 * p.L)

    f_exc = paper.e_omega / (2 * math.pi)
    assert top_guide_mode(deep) >= 0.95 * top_guide_mode(paper) >= 2.5 * f_exc
    assert ho.trapezoid_profile(deep).arrival < deep.t_end
