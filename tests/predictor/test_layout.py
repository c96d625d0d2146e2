"""Layout parsing, validation and 3D centreline geometry."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from predictor.layout import load_layout, parse_layout, air_viscosity_Pas
from predictor.validation import InputError

BASE = {
    "format_version": 1,
    "pipe": {"diameter_m": 0.05, "roughness_m": 1e-6},
    "gas": {"superficial_velocity_mps": 25.0, "pressure_Pa": 101325.0, "pressure_at": "outlet"},
    "solids": {"mass_flow_kgps": 1.0, "psd": {"edges_m": [0.009, 0.011], "mass_fractions": [1.0]}},
    "segments": [
        {"kind": "straight", "length_m": 1.5},
        {"kind": "bend", "deflection_deg": 90.0, "radius_over_D": 1.5, "plane": "horizontal"},
        {"kind": "straight", "length_m": 1.5},
    ],
}


def layout_with(**changes):
    t = copy.deepcopy(BASE)
    for path, value in changes.items():
        node = t
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        if value is None:
            del node[last]
        else:
            node[int(last) if last.isdigit() else last] = value
    return t


def test_demo_example_loads(repo):
    lay = load_layout(repo / "examples/demo_elbow.toml")
    cl = lay.centreline()
    assert [g.kind for g in cl.segments] == ["straight", "bend", "straight"]
    # elbow angle 120 deg = deflection 60 deg; R/D 1 in a 50 mm pipe: arc 0.05 m x pi/3
    t = cl.segments[-1].t_end
    assert abs(float(np.dot(t, [1.0, 0.0, 0.0]))) == pytest.approx(0.5, abs=1e-12)
    assert cl.length_m == pytest.approx(3.0 + 0.05 * math.pi / 3)


def test_elbow_angle_convention():
    lay = parse_layout(layout_with(segments__1__deflection_deg=None, segments__1__elbow_angle_deg=150.0))
    assert lay.segments[1].deflection_deg == pytest.approx(30.0)


def test_elbow_and_deflection_together_is_an_error():
    t = layout_with(segments__1__elbow_angle_deg=90.0)
    with pytest.raises(InputError, match="elbow_angle_deg"):
        parse_layout(t)


@pytest.mark.parametrize("path,value,field", [
    ("segments__1__radius_over_D", 0.9, "segments[1].radius_over_D"),
    ("segments__0__length_m", 0.0, "segments[0].length_m"),
    ("pipe__diameter_m", -1.0, "pipe.diameter_m"),
    ("gas__pressure_Pa", 0.0, "gas.pressure_Pa"),
    ("solids__psd__mass_fractions", [0.5], "solids.psd.mass_fractions"),
    ("segments__1__plane", "sideways", "segments[1].plane"),
    ("segments__1__deflection_deg", 190.0, "segments[1].deflection_deg"),
])
def test_bad_values_name_the_field(path, value, field):
    with pytest.raises(InputError) as exc:
        parse_layout(layout_with(**{path: value}), "line.toml")
    assert exc.value.field == field
    assert "line.toml" in str(exc.value)


def test_unknown_key_is_rejected():
    t = layout_with(pipe__diamter_m=0.05)
    with pytest.raises(InputError, match="unknown field"):
        parse_layout(t)


def test_riser_geometry_and_vertical_bends():
    t = copy.deepcopy(BASE)
    t["segments"] = [
        {"kind": "straight", "length_m": 2.0},
        {"kind": "bend", "deflection_deg": 90.0, "radius_over_D": 2.0, "plane": "up"},
        {"kind": "straight", "length_m": 5.0, "inclination_deg": 90.0},
        {"kind": "bend", "deflection_deg": 90.0, "radius_over_D": 2.0, "plane": "down"},
        {"kind": "straight", "length_m": 1.0, "inclination_deg": 0.0},
    ]
    cl = parse_layout(t).centreline()
    np.testing.assert_allclose(cl.segments[2].t_start, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(cl.segments[4].t_start, [1, 0, 0], atol=1e-12)
    R = 0.1
    np.testing.assert_allclose(cl.segments[4].end_m, [2 + 2 * R + 1.0, 0, 2 * R + 5.0], atol=1e-12)


def test_inconsistent_inclination_is_an_error():
    t = copy.deepcopy(BASE)
    t["segments"][2]["inclination_deg"] = 90.0
    with pytest.raises(InputError, match="must agree"):
        parse_layout(t)


def test_fold_back_is_detected():
    t = copy.deepcopy(BASE)
    t["segments"] = [
        {"kind": "straight", "length_m": 1.0},
        {"kind": "bend", "deflection_deg": 180.0, "radius_over_D": 1.0, "plane": "horizontal"},
        {"kind": "straight", "length_m": 1.0},
        {"kind": "bend", "deflection_deg": 180.0, "radius_over_D": 1.0, "plane": "horizontal"},
        {"kind": "straight", "length_m": 1.0},
    ]
    with pytest.raises(InputError, match="folds back"):
        parse_layout(t)


def test_project_recovers_arc_length():
    cl = parse_layout(BASE).centreline()
    s = np.linspace(0.01, cl.length_m - 0.01, 200)
    t, n1, n2 = cl.frame(s)
    pts = cl.point(s) + 0.01 * n1  # 10 mm off the centreline
    s2, k, r = cl.project(pts)
    np.testing.assert_allclose(s2, s, atol=1e-9)
    np.testing.assert_allclose(r, 0.01, atol=1e-9)
    np.testing.assert_array_equal(k, cl.segment_index(s))
    # frames are orthonormal
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, n1), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n2, axis=1), 1, atol=1e-12)


def test_named_distribution_mass_fractions():
    t = layout_with(solids__psd={"distribution": "lognormal", "d50_m": 2e-3, "geometric_std": 1.5,
                                 "edges_m": [5e-4, 1e-3, 2e-3, 4e-3, 8e-3]})
    psd = parse_layout(t).solids.psd
    assert sum(psd.mass_fractions) == pytest.approx(1.0, abs=1e-15)
    # symmetric classes about d50 on a log scale carry equal mass
    assert psd.mass_fractions[1] == pytest.approx(psd.mass_fractions[2], rel=1e-9)


def test_sutherland_air_viscosity():
    # 1.81e-5 Pa s at 20 degC (standard tables)
    assert air_viscosity_Pas(293.15) == pytest.approx(1.81e-5, rel=0.01)


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=8), children, max_size=3),
    max_leaves=10,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(["pipe__diameter_m", "gas__pressure_Pa", "gas__superficial_velocity_mps",
                             "solids__psd__edges_m", "segments__1__radius_over_D", "segments__1__plane",
                             "segments__0__length_m", "segments", "solids", "format_version",
                             "segments__0__inclination_deg", "gas__temperature_K"]),
       value=json_values)
def test_fuzz_layout_parser_gives_clear_errors_only(path, value):
    """Any value in any field: either a valid layout or an InputError, never a crash."""
    try:
        parse_layout(layout_with(**{path: value if value is not None else 0}))
    except InputError as exc:
        assert exc.field and str(exc)
