"""Material parsing and validation."""
from __future__ import annotations

import copy

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from predictor.material import load_material, parse_material
from predictor.validation import InputError, read_toml


@pytest.fixture
def gangue_table(repo):
    return read_toml(repo / "data/materials/gangue.toml")


def test_gangue_loads(repo):
    m = load_material(repo / "data/materials/gangue.toml")
    # E = 2 G (1 + nu) from the rig's DEM shear modulus 1e10 Pa and nu = 0.25
    assert m.youngs_modulus_Pa == pytest.approx(2 * 1e10 * 1.25)
    assert m.wall.youngs_modulus_Pa == pytest.approx(2 * 7e10 * 1.3)
    assert m.comminution.model == "kalman"


@pytest.mark.parametrize("key,value", [("poisson_ratio", 0.5), ("density_kgpm3", 10.0), ("sphericity", 1.2),
                                       ("youngs_modulus_Pa", "hard")])
def test_bad_bulk_values(gangue_table, key, value):
    t = copy.deepcopy(gangue_table)
    t[key] = value
    with pytest.raises(InputError) as exc:
        parse_material(t, "m.toml")
    assert exc.value.field == key


def test_model_needs_its_table(gangue_table):
    t = copy.deepcopy(gangue_table)
    t["comminution"]["model"] = "vogel_peukert"
    del t["comminution"]["vogel_peukert"]
    with pytest.raises(InputError, match="vogel_peukert"):
        parse_material(t)


def test_with_comminution_changes_parameters(repo):
    m = load_material(repo / "data/materials/gangue.toml")
    m2 = m.with_comminution(strength_F50_N=10.0, t10_max=0.2)
    assert m2.comminution.kalman.strength_F50_N == 10.0
    assert m2.comminution.breakage.t10_max == 0.2
    assert m.comminution.kalman.strength_F50_N != 10.0


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["density_kgpm3", "poisson_ratio", "sphericity", "comminution", "wall", "dem", "name"]),
       value=st.none() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=4)
       | st.dictionaries(st.text(max_size=6), st.floats(), max_size=2))
def test_fuzz_material_parser(gangue_table, key, value):
    t = copy.deepcopy(gangue_table)
    t[key] = value
    try:
        parse_material(t)
    except InputError as exc:
        assert str(exc)
