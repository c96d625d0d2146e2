"""Calibration machinery (predictor/calibrate.py): parameter recovery from data made with known values.

The "measurements" here are predictions at planted parameter values; a calibration that starts
elsewhere must find the planted values again. The published gangue data are fitted by
`make calibrate`, and their residuals are reported in docs/validation.md, not asserted here."""
from __future__ import annotations

import warnings
from dataclasses import replace

import pytest

from predictor.calibrate import DP_PARAMS, RIG_PARAM_BOUNDS, _rig_with, fit_breakage, fit_pressure_drop, predict_dp_kpa, predict_scheme
from predictor.machine_functions import load_machine_functions
from predictor.material import load_material
from predictor.rigs import gangue_rig, read_schemes
from predictor.validation import InputError


@pytest.fixture(scope="module")
def rig_inputs(repo_root=None):
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    schemes = read_schemes(root / "data/validation/gangue_elbow/schemes.csv")
    material = load_material(root / "data/materials/gangue.toml")
    mf = load_machine_functions(root / "data/machine_functions/gangue_elbow.json")
    return schemes, material, mf


def test_pressure_drop_parameters_recovered(rig_inputs):
    schemes, material, mf = rig_inputs
    planted = {"solids_friction_factor": 2.0, "feed_velocity_ratio": 0.35, "line_gauge_fraction_of_pa": 0.3}
    rp = replace(gangue_rig(), feed_velocity_ratio=0.35, line_gauge_fraction_of_pa=0.3)
    synth = [replace(s, dp_kpa=predict_dp_kpa("gangue_elbow", s, material, 2.0, rp, mf)) for s in schemes]
    got = fit_pressure_drop("gangue_elbow", synth, material, mf, names=DP_PARAMS)   # all three, friction too
    for k, v in planted.items():
        assert got[k] == pytest.approx(v, rel=0.02), k


def test_pressure_drop_rises_with_line_pressure(rig_inputs):
    """Denser gas at the same velocity: more gas friction and drag, so a higher pressure drop."""
    schemes, material, mf = rig_inputs
    s = schemes[0]
    dps = [predict_dp_kpa("gangue_elbow", s, material, 1.0, replace(gangue_rig(), line_gauge_fraction_of_pa=b), mf)
           for b in (0.0, 0.5, 1.0)]
    assert dps[0] < dps[1] < dps[2]


@pytest.mark.parametrize("name, factor", [("strength_F50_N", 0.7), ("outlet_impact_velocity_ratio", 1.5)])
def test_breakage_parameter_recovered(rig_inputs, name, factor):
    """A strength or rig parameter from breakage rates made with a planted value (same seed: common
    random numbers, so the planted value gives zero residual)."""
    schemes, material, mf = rig_inputs
    train = [schemes[i] for i in (0, 3, 8, 11)]  # all four elbow angles and sizes
    # the cyclone ratio acts only above about 0.25 (weaker impacts stay below the strength): start there
    rig = replace(gangue_rig(), outlet_impact_velocity_ratio=0.4)
    if name in RIG_PARAM_BOUNDS:
        v = getattr(rig, name) * factor
        mat, rp = material, replace(rig, **{name: v})
    else:
        v = getattr(material.comminution.kalman, name) * factor
        mat, rp = material.with_comminution(**{name: v}), rig
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synth = [replace(s, pbr_pct=predict_scheme("gangue_elbow", s, mat, mf, n_particles=1500, seeds=[3],
                                                   solids_friction_factor=material.solids_friction_factor,
                                                   rig_params=rp)["pred_pbr_pct"]) for s in train]
        got = fit_breakage("gangue_elbow", synth, material, mf, [name], n_particles=1500, seed=3,
                           sff=material.solids_friction_factor, rig_params=rig)
    assert got[name] == pytest.approx(v, rel=0.03)


def test_cyclone_impact_ratio_raises_breakage(rig_inputs):
    """A harder impact on the cyclone body at the line end breaks more."""
    schemes, material, mf = rig_inputs
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = [predict_scheme("gangue_elbow", schemes[0], material, mf, n_particles=1000, seeds=[1],
                            rig_params=replace(gangue_rig(), outlet_impact_velocity_ratio=r))["pred_pbr_pct"]
             for r in (0.0, 0.5, 1.0)]
    assert p[0] < p[1] < p[2]


def test_unknown_parameter_is_refused(rig_inputs):
    schemes, material, mf = rig_inputs
    with pytest.raises(InputError) as e:
        fit_breakage("gangue_elbow", schemes[:1], material, mf, ["strength_F50"], n_particles=10, seed=0)
    assert "--params" in str(e.value) and "strength_F50_N" in str(e.value)


def test_rig_parameter_bounds_are_physical():
    assert RIG_PARAM_BOUNDS["line_gauge_fraction_of_pa"] == (0.0, 1.0)
    lo, hi = RIG_PARAM_BOUNDS["feed_velocity_ratio"]
    assert 0.0 < lo < hi < 1.0  # particles never enter at or above gas speed
    assert _rig_with(None, {"feed_velocity_ratio": 0.3, "strength_F50_N": 1.0}).feed_velocity_ratio == 0.3


def test_start_values_are_validated():
    from predictor.calibrate import parse_start

    names = ["strength_F50_N", "strength_shape"]
    assert parse_start("strength_F50_N=1.4e4, strength_shape=0.5", names) == {"strength_F50_N": 1.4e4, "strength_shape": 0.5}
    assert parse_start("", names) == {}
    for bad, field in (("strength_size_exponent=1.2", "--start"), ("strength_F50_N=abc", "--start strength_F50_N"),
                       ("strength_shape=100", "--start strength_shape"), ("strength_F50_N", "--start")):
        with pytest.raises(InputError) as e:
            parse_start(bad, names)
        assert e.value.field == field


def test_pressure_drop_fit_does_not_depend_on_the_current_values(rig_inputs):
    """Fixed starts: a repeated calibration (whose inputs are the last one's outputs) gives the same values."""
    schemes, material, mf = rig_inputs
    a = fit_pressure_drop("gangue_elbow", schemes[:6], material, mf, names=DP_PARAMS)
    b = fit_pressure_drop("gangue_elbow", schemes[:6], replace(material, solids_friction_factor=0.3), mf,
                          names=DP_PARAMS,
                          rig_params=replace(gangue_rig(), feed_velocity_ratio=0.1, line_gauge_fraction_of_pa=0.9))
    assert a == b


def test_parameters_that_cannot_act_are_refused(rig_inputs):
    """A strength parameter of a model the material does not use (or of model "none") would come back
    unchanged and be reported as calibrated; nothing to fit at all is refused too."""
    from predictor.calibrate import check_params_act

    schemes, material, mf = rig_inputs
    check_params_act(material, ["strength_F50_N"], ())                      # the shipped kalman material
    none = replace(material, comminution=replace(material.comminution, model="none"))
    with pytest.raises(InputError) as e:
        check_params_act(none, ["strength_F50_N"], ())
    assert e.value.field == "comminution.model" and "does not act" in str(e.value)
    with pytest.raises(InputError, match="nothing to calibrate"):
        check_params_act(material, [], ())
    check_params_act(none, [], ("feed_velocity_ratio",))                  # pressure drops only: fine
