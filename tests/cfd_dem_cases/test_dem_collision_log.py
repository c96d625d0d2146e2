"""Raw fix records -> Parquet (cfd_dem_cases.collision_log), without LIGGGHTS."""
from __future__ import annotations

import numpy as np
import pytest

from cfd_dem_cases import collision_log
from predictor.layout import parse_layout
from predictor.validation import InputError

LAYOUT = {"format_version": 1, "name": "t", "pipe": {"diameter_m": 0.05, "roughness_m": 1e-6},
          "gas": {"superficial_velocity_mps": 20.0, "pressure_Pa": 101325.0, "pressure_at": "outlet",
                  "temperature_K": 293.15},
          "solids": {"mass_flow_kgps": 1.0, "psd": {"edges_m": [0.004, 0.005], "mass_fractions": [1.0]}},
          "segments": [{"kind": "straight", "length_m": 0.3, "inclination_deg": 0.0},
                       {"kind": "bend", "deflection_deg": 90.0, "radius_over_D": 1.5, "plane": "horizontal"},
                       {"kind": "straight", "length_m": 0.2}]}


def write_raw(prefix, events, residence, status):
    np.asarray(events, "<f8").tofile(f"{prefix}.events.0.bin")
    np.asarray(residence, "<f8").tofile(f"{prefix}.residence.0.bin")
    with open(f"{prefix}.status.0.txt", "w") as fh:
        for k, v in status.items():
            fh.write(f"{k} {v}\n")


@pytest.fixture
def cl():
    return parse_layout(LAYOUT).centreline()


def test_convert_roundtrip(tmp_path, cl):
    p = cl.point(np.array([0.1, 0.35]))
    wall_pt = p[0] + np.array([0, 0, -0.025])
    ev = [[0.5, 0, 7, -1, 0.0045, np.nan, 0, *wall_pt, 3.0, 1.0, 10, 0, -3, 0],
          [0.6, 1, 7, 9, 0.0045, 0.0042, 1, *p[1], 2.0, 0.5, 9, 1, 0, 1],
          [0.1, 0, 8, -1, 0.0041, np.nan, 0, *wall_pt, 1.0, 0.0, 1, 0, 0, 1]]  # before log start
    res = [[7, 0.0045, 0, 0.05, 0.4, 10.0, 12.0], [7, 0.0045, 1, 0.4, np.nan, 12.0, np.nan],
           [8, 0.0041, 0, 0.0, 0.1, 10.0, 11.0]]
    write_raw(tmp_path / "attr", np.array(ev).ravel(), np.array(res).ravel(),
              {"finished": 1, "lost": 0, "t_s": 1.0, "inserted": 2, "left": 0})
    out = collision_log.convert(tmp_path / "attr", cl, tmp_path, {"u_gas_mps": 20.0}, t_log_start_s=0.2)
    assert out["complete"] and out["events_wall"] == 1 and out["events_particle"] == 1
    df, meta = collision_log.read_collision_log(tmp_path / "collisions.parquet", require_complete=True)
    assert list(df.columns) == list(collision_log.COLUMNS)
    assert df["kind"].tolist() == ["wall", "particle"]
    assert df["id_j"].tolist() == [-1, 9] and np.isnan(df["d_j_m"].iloc[0])
    assert df["segment_kind"].tolist() == ["straight", "bend"]
    assert df["s_m"].to_numpy() == pytest.approx([0.1, 0.35], abs=1e-9)
    assert df["crosses_junction"].tolist() == [False, True]
    assert meta["format_version"] == 1 and meta["units"]["vn_mps"] == "m/s" and meta["u_gas_mps"] == 20.0
    assert meta["t_log_start_s"] == 0.2 and meta["t_log_end_s"] == 1.0
    r, _ = collision_log.read_collision_log(tmp_path / "residence.parquet")
    assert len(r) == 2 and np.isnan(r["t_exit_s"].iloc[1])   # the passage that ended before 0.2 s is dropped
    assert r["v_enter_mps"].tolist() == [10.0, 12.0] and r["v_exit_mps"].iloc[0] == 12.0


def test_unfinished_run_is_marked_incomplete(tmp_path, cl):
    rec = np.array([0.5, 0, 1, -1, 0.0045, np.nan, 0, 0.1, 0, -0.025, 3, 1, 10, 0, -3, 0])
    # a crash may cut the last record: the partial one is dropped
    write_raw(tmp_path / "attr", np.concatenate([rec, rec[:5]]), np.zeros(0),
              {"finished": 0, "lost": 1, "message": "particle 3 escaped the pipe wall"})
    out = collision_log.convert(tmp_path / "attr", cl, tmp_path, {}, t_log_start_s=0.0)
    assert not out["complete"] and out["events_wall"] == 1
    df, meta = collision_log.read_collision_log(tmp_path / "collisions.parquet")
    assert meta["complete"] is False and "escaped" in meta["messages"][0]
    with pytest.raises(InputError, match="did not finish"):
        collision_log.read_collision_log(tmp_path / "collisions.parquet", require_complete=True)
