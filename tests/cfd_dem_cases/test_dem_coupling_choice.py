"""Which coupling a case gets: one-way unless the momentum coupling parameter Z/(1+St) exceeds 0.1."""
from __future__ import annotations

from pathlib import Path

from cfd_dem_cases.case import load_case
from cfd_dem_cases.dem import choose_coupling

CASES = Path(__file__).resolve().parents[2] / "cfd_dem_cases" / "cases"


def _case(tmp_path, layout_edits: dict, dem_line: str = "") -> Path:
    lay = (CASES / "layouts/smoke.toml").read_text().replace('"../../../data/', f'"{CASES.parents[1]}/data/')
    for old, new in layout_edits.items():
        assert old in lay
        lay = lay.replace(old, new)
    (tmp_path / "layout.toml").write_text(lay)
    case = (CASES / "smoke.toml").read_text().replace('layout = "layouts/smoke.toml"', 'layout = "layout.toml"')
    if dem_line:
        case = case.replace("[dem]\n", f"[dem]\n{dem_line}\n", 1)
    (tmp_path / "case.toml").write_text(case)
    return tmp_path / "case.toml"


def test_coarse_dilute_smoke_case_is_one_way():
    c = choose_coupling(load_case(CASES / "smoke.toml"))
    assert not c["two_way"] and c["momentum_coupling_parameter"] < 0.1
    assert c["stokes_number"] > 10 and "below" in c["reason"]


def test_fine_powder_at_high_loading_is_two_way(tmp_path):
    """50 um particles (St ~ 1.5 at a slip of the gas velocity) at a loading of ~5: Z/(1+St) ~ 2 > 0.1."""
    p = _case(tmp_path, {"mass_flow_kgps = 0.05": "mass_flow_kgps = 0.5",
                         "edges_m = [0.002, 0.0025, 0.003]": "edges_m = [4.0e-5, 5.0e-5, 6.0e-5]"})
    c = choose_coupling(load_case(p))
    assert c["two_way"] and c["momentum_coupling_parameter"] > 0.1
    assert 0.5 < c["stokes_number"] < 20.0


def test_explicit_setting_overrides(tmp_path):
    p = _case(tmp_path, {}, "two_way_coupling = true")
    c = choose_coupling(load_case(p))
    assert c["two_way"] and "set in the case file" in c["reason"]
