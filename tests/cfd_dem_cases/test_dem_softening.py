"""How much stiffness softening changes the logged impact statistics of a pipe run.

The gangue elbow rig (D = 50 mm, 1.5 m + 90 deg bend R/D = 1.5 + 1.5 m, 9-11 mm, 25 m/s,
1 kg/s, analytic plug flow) with Young's moduli divided by 10 and by 100 (dt x sqrt(10)
per step). Measured on this rig (0.3-0.5 s logged, ~170 bend passages):

| softening | bend vn median | bend vn p90 | bend impacts / passage | pp vn median |
|---|---|---|---|---|
| 1   | 1.14 m/s | 2.50 m/s | 10.3 | 1.19 m/s |
| 10  | 1.15 m/s | 2.36 m/s | 10.4 | 0.98 m/s |
| 100 | 1.04 m/s | 2.22 m/s | 10.3 | 1.03 m/s |

Softening by 10 leaves the statistics within the sampling noise (~5 %); by 100 the bend
impact velocities drop by ~10 %. The test pins softening 10 against 100 at 20 %.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from cfd_dem_cases import collision_log, dem
from cfd_dem_cases.case import parse_case

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def rig_run(tmp: Path, softening: float):
    # the demo layout at the line pressure these numbers were measured at (0.6 MPa gauge)
    text = (REPO / "examples/demo_elbow.toml").read_text().replace('"../data/', f'"{REPO}/data/')
    layout = tmp / "layout.toml"
    layout.write_text(re.sub(r"(?m)^pressure_Pa = .*$", "pressure_Pa = 701325.0", text))
    case = parse_case({"format_version": 1, "name": "rig", "layout": str(layout),
                       "dem": {"duration_s": 0.5, "log_start_s": 0.3, "extra": {"softening": softening}}},
                      str(tmp / "case.toml"), tmp)
    out = tmp / f"soft{softening:g}"
    stls = dem._write_pipe_wall_stls(case.centreline, case.diameter_m, out / "stl")
    gas = dem.write_analytic_gas_field(out / "gas_field.npz", case.centreline, case.diameter_m, case.u_gas_mps,
                                       case.rho_gas_kgpm3, case.mu_gas_Pas)
    s = dem.run_particles(case, gas, stls, out / "run", progress=False)
    df, _ = collision_log.read_collision_log(out / "run" / "collisions.parquet", require_complete=True)
    res, _ = collision_log.read_collision_log(out / "run" / "residence.parquet")
    w = df[(df["kind"] == "wall") & ~df["crosses_junction"]]
    bend = w[w["segment_kind"] == "bend"]["vn_mps"]
    passages = ((res["segment_kind"] == "bend") & res["t_exit_s"].notna()).sum()
    straight = w[w["segment_kind"] == "straight"]["vn_mps"]
    return {"summary": s, "bend_median": bend.median(), "straight_median": straight.median(), "bend_p90": bend.quantile(0.9),
            "per_passage": len(bend) / passages, "passages": passages}


def test_softening_10_vs_100_changes_bend_impacts_by_less_than_20_percent(tmp_path):
    a, b = rig_run(tmp_path, 10.0), rig_run(tmp_path, 100.0)
    assert a["summary"]["steady_state_note"] == "" and b["summary"]["steady_state_note"] == ""
    assert a["passages"] > 100 and b["passages"] > 100
    assert b["bend_median"] == pytest.approx(a["bend_median"], rel=0.2)
    assert b["bend_p90"] == pytest.approx(a["bend_p90"], rel=0.2)
    assert b["per_passage"] == pytest.approx(a["per_passage"], rel=0.2)
    # bend impacts are the strong ones of the line (measured: 4x the straight median)
    assert a["bend_median"] > 2.0 * a["straight_median"]
