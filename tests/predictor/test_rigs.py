"""Rig descriptions (predictor/rigs.py): the rig file, the scheme CSV, and the layout of a scheme."""
from __future__ import annotations

import pytest

from predictor.rigs import P_ATM_PA, gangue_elbow_layout, load_rig, read_schemes
from predictor.validation import InputError

RIG_TEXT = """format_version = 1
diameter_m = 0.05
straight_before_m = 1.5
straight_after_m = 1.5
bend_radius_over_D = 1.5
solids_mass_flow_kgps = 1.0
"""


def _rig(tmp_path, extra: str):
    p = tmp_path / "rig.toml"
    p.write_text(RIG_TEXT + extra)
    return load_rig(p)


@pytest.mark.parametrize("extra, beta", [("line_gauge_fraction_of_pa = 0.25\n", 0.25),
                                         ("line_pressure_is_gauge_at_feed = true\n", 1.0),
                                         ("line_pressure_is_gauge_at_feed = false\n", 0.0),
                                         ("", 1.0)])
def test_line_pressure_fraction(tmp_path, extra, beta):
    rig = _rig(tmp_path, extra)
    assert rig.line_gauge_fraction_of_pa == beta
    lay = gangue_elbow_layout(90.0, 9.0, 11.0, 25.0, 0.6, rig=rig)
    # absolute inlet pressure = beta * Pa (gauge) + one standard atmosphere
    assert lay.gas.pressure_Pa == pytest.approx(beta * 0.6e6 + P_ATM_PA)
    assert lay.gas.pressure_at == "inlet"


@pytest.mark.parametrize("extra, field", [("line_gauge_fraction_of_pa = 1.5\n", "line_gauge_fraction_of_pa"),
                                          ("line_pressure_is_gauge_at_feed = 1\n", "line_pressure_is_gauge_at_feed"),
                                          ("line_pressure_is_gauge_at_feed = true\nline_gauge_fraction_of_pa = 0.5\n",
                                           "line_pressure_is_gauge_at_feed"),
                                          ("bend_radius_over_D_typo = 2\n", "bend_radius_over_D_typo")])
def test_bad_rig_file_names_the_field(tmp_path, extra, field):
    with pytest.raises(InputError) as e:
        _rig(tmp_path, extra)
    assert field in str(e.value) and "rig.toml" in str(e.value)


def test_scheme_layout_is_the_published_rig(tmp_path):
    rig = _rig(tmp_path, "")
    lay = gangue_elbow_layout(120.0, 7.0, 9.0, 25.0, 0.8, rig=rig)
    kinds = [s.kind for s in lay.segments]
    assert kinds == ["straight", "bend", "straight"]
    bend = lay.segments[1]
    assert bend.deflection_deg == pytest.approx(60.0)  # elbow angle 120 deg between the legs turns the flow by 60
    assert sum(s.length_m for s in lay.segments if s.kind == "straight") == pytest.approx(3.0)  # 60 D
    assert lay.solids.mass_flow_kgps == 1.0


def test_schemes_csv_measured_columns_may_be_empty(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("scheme,alpha_deg,d_lo_mm,d_hi_mm,va_mps,pa_mpa,pbr_pct,dp_kpa\nA,90,9,11,25,0.6,,\n")
    (s,) = read_schemes(p)
    assert s.pbr_pct is None and s.dp_kpa is None and s.va_mps == 25.0


@pytest.mark.parametrize("row, field", [("A,90,11,9,25,0.6,,", "row 2.d_hi_mm"), ("A,90,9,11,fast,0.6,,", "row 2.va_mps"),
                                        ("A,190,9,11,25,0.6,,", "row 2.alpha_deg")])
def test_bad_scheme_row_names_row_and_column(tmp_path, row, field):
    p = tmp_path / "s.csv"
    p.write_text("scheme,alpha_deg,d_lo_mm,d_hi_mm,va_mps,pa_mpa,pbr_pct,dp_kpa\n" + row + "\n")
    with pytest.raises(InputError) as e:
        read_schemes(p)
    assert field in str(e.value)


def test_demo_is_scheme_5_of_the_shipped_rig():
    """examples/demo_elbow.toml must stay the rig's scheme 5 as calibrated (line pressure, feed, cyclone)."""
    from pathlib import Path

    from predictor.layout import load_layout
    from predictor.rigs import gangue_rig

    root = Path(__file__).resolve().parents[2]
    demo = load_layout(root / "examples/demo_elbow.toml")
    ref = gangue_elbow_layout(120.0, 7.0, 9.0, 25.0, 0.8, rig=gangue_rig())
    assert demo.gas.pressure_Pa == pytest.approx(ref.gas.pressure_Pa, rel=1e-4)
    assert demo.gas.superficial_velocity_mps == ref.gas.superficial_velocity_mps
    assert demo.solids.feed_velocity_ratio == pytest.approx(ref.solids.feed_velocity_ratio, rel=1e-3)
    assert demo.outlet.impact_velocity_ratio == pytest.approx(ref.outlet.impact_velocity_ratio, rel=1e-3)
    assert [s.kind for s in demo.segments] == [s.kind for s in ref.segments]


HEADER = "scheme,alpha_deg,d_lo_mm,d_hi_mm,va_mps,pa_mpa,pbr_pct,dp_kpa\n"


@pytest.mark.parametrize("body, field, words", [
    ("2,90,9,11,25,0.6,13.67,4.68,1,2\n", "row 2", "more values than the header's 8 columns"),
    ("2,90,9,11,25,0.6,13.67,4.68\n2,90,9,11,25,0.6,13.67,4.68\n", "row 3.scheme", "unique"),
    (",90,9,11,25,0.6,13.67,4.68\n", "row 2.scheme", "not empty"),
    ("2,90,9,11,25,0.0,13.67,4.68\n", "row 2.dp_kpa", "cannot lose more pressure than its supply"),
])
def test_schemes_csv_rows_must_be_whole_and_named_once(tmp_path, body, field, words):
    p = tmp_path / "s.csv"
    p.write_text(HEADER + body)
    with pytest.raises(InputError) as e:
        read_schemes(p)
    assert e.value.field == field and words in str(e.value) and str(p) in str(e.value)


def test_schemes_file_that_is_not_text_or_a_folder(tmp_path):
    p = tmp_path / "s.csv"
    p.write_bytes(b"\xff\xfe\x00binary")
    for path in (p, tmp_path):
        with pytest.raises(InputError, match="cannot be read as a UTF-8 CSV"):
            read_schemes(path)
