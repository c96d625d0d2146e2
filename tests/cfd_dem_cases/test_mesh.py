"""Mesh stage: real blockMesh/checkMesh over a grid of bends, and the cell-size rules."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cfd_dem_cases.case import load_case
from cfd_dem_cases.cli import main
from cfd_dem_cases.mesh import build_mesh, cell_size_rules, friction_velocity_mps, parse_checkmesh
from ofcase_helpers import bend, straight

TINY = "cells_across = 4\ncells_radial = 2\naxial_cell_m = 0.05\nbend_cell_deg = 10.0"

CHECKMESH_LOG = """
Mesh stats
    points:           1938
    faces:            5064
    internal faces:   4440
    cells:            1584
    faces per cell:   6
Overall number of cells of each type:
    hexahedra:     1584
Checking geometry...
    Mesh non-orthogonality Max: 16.0843664801 average: 5.23936712957
    Non-orthogonality check OK.
    Max skewness = 0.488564189701 OK.
    Min volume = 2.77859581189e-07. Max volume = 1.54450969724e-06.  Total volume = 0.0013723267443.  Cell volumes OK.
Mesh OK.
"""


def test_parse_checkmesh():
    s = parse_checkmesh(CHECKMESH_LOG)
    assert s["cells"] == 1584 and s["hexahedra"] == 1584 and s["points"] == 1938
    assert s["non_orthogonality_max_deg"] == pytest.approx(16.0843664801)
    assert s["volume_min_m3"] == pytest.approx(2.77859581189e-07)
    assert s["volume_total_m3"] == pytest.approx(0.0013723267443)
    assert s["mesh_ok"] and s["failed_checks"] == 0
    bad = parse_checkmesh(CHECKMESH_LOG.replace("Mesh OK.", "Failed 2 mesh checks."))
    assert not bad["mesh_ok"] and bad["failed_checks"] == 2


def test_friction_velocity_matches_blasius_order():
    """u_tau = U sqrt(f/8); Blasius f = 0.316 Re^-0.25 is within a few % at Re ~ 6.6e4."""
    from pathlib import Path

    case = load_case(Path(__file__).resolve().parents[2] / "cfd_dem_cases" / "cases" / "smoke.toml")
    f_blasius = 0.316 * case.reynolds ** -0.25
    assert friction_velocity_mps(case) == pytest.approx(case.u_gas_mps * math.sqrt(f_blasius / 8), rel=0.03)


def test_rules_reject_small_cells_and_bad_y_plus(foam_case):
    case = load_case(foam_case(straight(0.5)))
    V = np.full(10, 1e-6)
    ok = cell_size_rules(case, V, np.full(5, 2e-3))
    assert ok["cell_to_particle_volume"] == pytest.approx(1e-6 / (math.pi / 6 * 0.003 ** 3))
    from predictor.validation import InputError

    with pytest.raises(InputError, match="particle volumes"):
        cell_size_rules(case, np.full(10, 2e-8), np.full(5, 2e-3))
    with pytest.raises(InputError, match="below the wall-function range"):
        cell_size_rules(case, V, np.full(5, 1e-4))
    with pytest.raises(InputError, match="above the wall-function range"):
        cell_size_rules(case, V, np.full(5, 1e-2))


@pytest.mark.slow
@pytest.mark.parametrize("deflection", [5, 30, 90, 150, 180])
@pytest.mark.parametrize("r_over_d", [1.0, 1.5, 3.0])
def test_bend_grid_passes_checkmesh(foam_case, tmp_path, deflection, r_over_d):
    case = load_case(foam_case(straight(0.1) + bend(deflection, r_over_d) + straight(0.1), mesh=TINY))
    res = build_mesh(case, tmp_path / "of", enforce_rules=False)
    cm = res.checkmesh
    assert cm["mesh_ok"] and cm["hexahedra"] == cm["cells"] == res.grid.n_cells
    assert cm["non_orthogonality_max_deg"] < 40.0
    # volume: polygonal cross-section (4 * cells_across sides) times the centreline length (Pappus)
    n = 4 * case.mesh.cells_across
    area = 0.5 * n * (case.diameter_m / 2) ** 2 * math.sin(2 * math.pi / n)
    assert cm["volume_total_m3"] == pytest.approx(area * case.centreline.length_m, rel=0.01)
    # OpenFOAM's own cell centres: every cell is inside the pipe, all segments are present
    s, seg, r = case.centreline.project(res.centres_m)
    assert r.max() < case.diameter_m / 2
    assert set(np.unique(seg)) == {0, 1, 2}


@pytest.mark.slow
def test_mixed_vertical_and_horizontal_legs(foam_case, tmp_path):
    segs = (straight(0.2, 0.0) + bend(90, 1.5, "up") + straight(0.2) + bend(90, 2.0, "down") + straight(0.1)
            + bend(45, 1.0, "horizontal", 'turn = "right"\n') + straight(0.1))
    case = load_case(foam_case(segs, mesh=TINY))
    res = build_mesh(case, tmp_path / "of", enforce_rules=False)
    assert res.checkmesh["mesh_ok"]
    assert len(res.wall_stls) == 7
    assert res.centres_m[:, 2].max() > 0.2  # the riser goes up


@pytest.mark.slow
@pytest.mark.parametrize("mesh, layout_kw, message", [
    ("cells_across = 8\ncells_radial = 6\naxial_cell_m = 0.01", {"edges": "[0.008, 0.012]"}, "particle volumes"),
    ("cells_radial = 16\nwall_grading = 0.3", {"edges": "[0.0005, 0.001]"}, "below the wall-function range"),
    ("cells_across = 2\ncells_radial = 1\ncore_fraction = 0.3", {"u_mps": 40.0}, "above the wall-function range"),
])
def test_cli_refuses_case_violating_cell_rules(foam_case, tmp_path, capsys, mesh, layout_kw, message):
    p = foam_case(straight(0.3), mesh=mesh, **layout_kw)
    out = tmp_path / "out_mesh"
    assert main(["mesh", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".out_mesh")]


@pytest.mark.slow
def test_cli_mesh_writes_everything(tmp_path):
    from pathlib import Path

    case_file = Path(__file__).resolve().parents[2] / "cfd_dem_cases" / "cases" / "smoke.toml"
    out = tmp_path / "mesh"
    assert main(["mesh", str(case_file), "--out", str(out)]) == 0
    s = json.loads((out / "mesh_summary.json").read_text())
    assert s["checkmesh"]["mesh_ok"] and s["cells"] == s["checkmesh"]["cells"]
    assert s["rules"]["cell_to_particle_volume"] >= 3.0
    assert 30 <= s["rules"]["y_plus_estimate_min"] <= s["rules"]["y_plus_estimate_max"] <= 300
    assert (out / "geometry.png").stat().st_size > 10_000
    assert sorted(p.name for p in (out / "stl").iterdir()) == ["wall_0.stl", "wall_1.stl", "wall_2.stl"]
    assert (out / "openfoam" / "constant" / "polyMesh" / "points").exists()
    assert "provenance" in s
