"""Case TOML loader: the shipped cases load, bad files give one clear InputError / exit 2."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from cfd_dem_cases.case import load_case
from cfd_dem_cases.cli import main
from predictor.validation import InputError

CASES = Path(__file__).resolve().parents[2] / "cfd_dem_cases" / "cases"


def write_case(tmp_path: Path, body: str, layout: str | None = None) -> Path:
    if layout is not None:
        (tmp_path / "layout.toml").write_text(layout)
    else:
        shutil.copy(CASES / "layouts" / "smoke.toml", tmp_path / "layout.toml")
        text = (tmp_path / "layout.toml").read_text().replace('material = "../../../data/materials/gangue.toml"\n', "")
        (tmp_path / "layout.toml").write_text(text)
    p = tmp_path / "case.toml"
    p.write_text(body)
    return p


@pytest.mark.parametrize("name", ["smoke", "straight_pipe", "bend90"])
def test_shipped_cases_load(name):
    case = load_case(CASES / f"{name}.toml")
    assert case.diameter_m == pytest.approx(0.05)
    assert case.u_gas_mps == pytest.approx(20.0)
    assert case.material_path is not None and case.material_path.is_file()
    assert 0 < case.feed_fraction <= 1
    assert case.to_dict()["layout"]["pipe"]["diameter_m"] == pytest.approx(0.05)


def test_smoke_case_is_small():
    case = load_case(CASES / "smoke.toml")
    assert case.dem.max_particles <= 1000
    assert [g.kind for g in case.centreline.segments] == ["straight", "bend", "straight"]
    # air at 20 m/s in a 50 mm pipe: Re = rho U D / mu ~ 6.6e4
    assert case.reynolds == pytest.approx(1.204 * 20 * 0.05 / 1.813e-5, rel=0.01)


def test_defaults(tmp_path):
    p = write_case(tmp_path, 'format_version = 1\nlayout = "layout.toml"\n')
    case = load_case(p)
    assert case.mesh.min_cell_to_particle_volume == 3.0
    assert case.gas.turbulence_model == "realizableKE"
    assert case.feed_fraction == 1.0
    assert case.material_path is None


@pytest.mark.parametrize("body, field", [
    ('format_version = 2\nlayout = "layout.toml"\n', "format_version"),
    ('format_version = 1\n', "layout"),
    ('format_version = 1\nlayout = "nowhere.toml"\n', "layout"),
    ('format_version = 1\nlayout = "layout.toml"\nfeed_fraction = 0.0\n', "feed_fraction"),
    ('format_version = 1\nlayout = "layout.toml"\nfeed_fraction = 1.5\n', "feed_fraction"),
    ('format_version = 1\nlayout = "layout.toml"\nmaterial = "no.toml"\n', "material"),
    ('format_version = 1\nlayout = "layout.toml"\ncolour = "red"\n', "colour"),
    ('format_version = 1\nlayout = "layout.toml"\n[mesh]\ncells_across = 1\n', "mesh.cells_across"),
    ('format_version = 1\nlayout = "layout.toml"\n[mesh]\naxial_cells = 3\n', "mesh.axial_cells"),
    ('format_version = 1\nlayout = "layout.toml"\n[mesh]\ny_plus_min = 300\ny_plus_max = 30\n', "mesh.y_plus_max"),
    ('format_version = 1\nlayout = "layout.toml"\n[gas]\nturbulence_model = "laminar"\n', "gas.turbulence_model"),
    ('format_version = 1\nlayout = "layout.toml"\n[gas]\nconsistent = "yes"\n', "gas.consistent"),
    ('format_version = 1\nlayout = "layout.toml"\n[dem]\nduration_s = 0.1\nlog_start_s = 0.2\n', "dem.log_start_s"),
    ('format_version = 1\nlayout = "layout.toml"\n[dem]\nmax_particles = -5\n', "dem.max_particles"),
    ('format_version = 1\nlayout = "layout.toml"\n[dem]\ntwo_way_coupling = 1\n', "dem.two_way_coupling"),
    ('format_version = 1\nlayout = "layout.toml"\nlayout_x = [\n', "<syntax>"),
    ('format_version = 1\nlayout = "layout.toml"\n[gas]\nmin_iterations = 500\nmax_iterations = 100\n', "gas.min_iterations"),
    # dem.extra is checked when the case is read, so `cfd-dem mesh` and `gas` refuse it before any work
    ('format_version = 1\nlayout = "layout.toml"\n[dem.extra]\nwall_roughnes_deg = 4.0\n', "dem.extra.wall_roughnes_deg"),
    ('format_version = 1\nlayout = "layout.toml"\n[dem.extra]\nsoftening = 0.5\n', "dem.softening"),
    ('format_version = 1\nlayout = "layout.toml"\n[dem.extra]\nwall_roughness_deg = 40.0\n', "dem.wall_roughness_deg"),
])
def test_bad_case_files(tmp_path, body, field):
    p = write_case(tmp_path, body)
    with pytest.raises(InputError) as exc:
        load_case(p)
    assert exc.value.field == field
    assert str(p.name) in str(exc.value) or "nowhere" in str(exc.value) or "no.toml" in str(exc.value)


def test_bad_layout_is_reported_with_the_layout_file(tmp_path):
    layout = (CASES / "layouts" / "smoke.toml").read_text().replace("radius_over_D = 1.5", "radius_over_D = 0.5")
    p = write_case(tmp_path, 'format_version = 1\nlayout = "layout.toml"\n', layout=layout.replace(
        'material = "../../../data/materials/gangue.toml"\n', ""))
    with pytest.raises(InputError) as exc:
        load_case(p)
    assert exc.value.file.endswith("layout.toml")
    assert "radius_over_D" in exc.value.field


@pytest.mark.parametrize("command", ["mesh", "gas", "run"])
def test_cli_bad_input_exit_2_nothing_written(tmp_path, capsys, command):
    p = write_case(tmp_path, 'format_version = 1\nlayout = "layout.toml"\nfeed_fraction = -1\n')
    out = tmp_path / "out"
    assert main([command, str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "feed_fraction" in err[0]
    assert not out.exists()
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".out")]


def test_cli_help_explains_units(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "SI" in text and "_mps" in text and "deg" in text
    with pytest.raises(SystemExit):
        main(["--version"])
    assert "0.1.0" in capsys.readouterr().out


def test_cli_impossible_geometry_exit_2(tmp_path, capsys):
    """A line that folds back into itself is refused by the layout check, before any mesh."""
    seg = ('\n[[segments]]\nkind = "straight"\nlength_m = {L}\n', '\n[[segments]]\nkind = "bend"\ndeflection_deg = 90.0\n'
           'radius_over_D = 1.5\nplane = "horizontal"\n')
    body = seg[0].format(L=0.3) + seg[1] + seg[0].format(L=0.05) + seg[1] + seg[0].format(L=0.05) + seg[1] + seg[0].format(L=0.3)
    layout = (CASES / "layouts" / "smoke.toml").read_text().split("[[segments]]")[0].replace(
        'material = "../../../data/materials/gangue.toml"\n', "") + body
    p = write_case(tmp_path, 'format_version = 1\nlayout = "layout.toml"\n', layout=layout)
    out = tmp_path / "out"
    assert main(["mesh", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "folds back" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
