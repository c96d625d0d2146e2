"""Fit of a real CFD-DEM log (the smoke case of cfd_dem_cases)."""
import pytest


@pytest.mark.slow
def test_fit_cfd_dem_smoke_log(tmp_path, smoke_cfd_dem_run):
    """The real log of the tiny CFD-DEM smoke case fits without error, and the fit is physical."""
    from cfd_dem_cases import collision_log
    from fitting.logs import EVENT_COLUMNS, RESIDENCE_COLUMNS
    from fitting.machine_functions import FitOptions, fit_logs
    from predictor.machine_functions import parse_machine_functions

    # the writer's schema and units are what the reader requires
    assert set(EVENT_COLUMNS) <= set(collision_log.COLUMNS)
    for col, unit in EVENT_COLUMNS.items():
        if unit is not None:
            assert collision_log.UNITS[col] == unit, col
    assert set(RESIDENCE_COLUMNS) - {"segment_kind"} <= set(collision_log.RESIDENCE_FIELDS)

    doc = fit_logs([smoke_cfd_dem_run / "collisions.parquet"], options=FitOptions(n_boot=30), warn=lambda m: None)
    mf = parse_machine_functions(doc, "smoke fit")
    assert not mf.synthetic
    u = 20.0  # smoke layout gas velocity
    assert all(g["n_samples"] >= 30 for g in doc["groups"])
    d = 2.5e-3
    assert mf.has("straight", "wall") and mf.has("bend", "wall")
    v_s = float(mf.impact_velocity("straight", "wall", d, u).median())
    v_b = float(mf.impact_velocity("bend", "wall", d, u, 90.0).median())
    assert 0.0 < v_s < u and 0.0 < v_b < u
    assert v_b > v_s, "bend wall impacts must be harder than straight-pipe wall impacts"
    if mf.velocity_ratio_law is not None:
        assert 0.0 < float(mf.velocity_ratio(d, u, 90.0)) <= 1.0


def rewritten_synthetic_log(tmp_path, name: str, edit_meta=None):
    """A synthetic log (``tmp_path/src``) and the same log passed through the CFD-DEM stage's
    writer (cfd_dem_cases.collision_log.write_parquet_atomic) into ``tmp_path/dst``, its metadata
    changed by ``edit_meta``; returns both collision-log paths."""
    import json

    import pyarrow.parquet as pq

    from cfd_dem_cases import collision_log
    from fitting.synthetic import SyntheticCase, write_case

    src = write_case(tmp_path / "src", SyntheticCase(name=name, u_gas_mps=20.0, particles_per_class=300), seed=3)
    meta = json.loads(pq.read_schema(src).metadata[b"attrition"])
    meta["units"] = collision_log.UNITS
    if edit_meta is not None:
        edit_meta(meta)
    dst = tmp_path / "dst"
    collision_log.write_parquet_atomic(pq.read_table(src).to_pandas(), dst / "collisions.parquet", meta)
    collision_log.write_parquet_atomic(pq.read_table(src.with_name("residence.parquet")).to_pandas(),
                                       dst / "residence.parquet", {**meta, "units": collision_log.RESIDENCE_UNITS})
    return src, dst / "collisions.parquet"


def test_log_written_by_the_cfd_dem_writer_is_read(tmp_path):
    """A log passed through cfd_dem_cases.collision_log.write_parquet_atomic (pandas ->
    Arrow, the CFD-DEM stage's writer) fits like the original."""
    pytest.importorskip("cfd_dem_cases.collision_log")
    from fitting.machine_functions import FitOptions, fit_logs

    src, dst = rewritten_synthetic_log(tmp_path, "w")
    opts = FitOptions(n_boot=20, deterministic=True)
    a = fit_logs([src], options=opts, warn=lambda m: None)
    b = fit_logs([dst], options=opts, warn=lambda m: None)
    assert a["correlations"] == b["correlations"]


def test_bend_velocity_ratio_from_passage_speeds(tmp_path):
    """With v_enter_mps / v_exit_mps in residence.parquet, the bend velocity ratio is the mean
    exit over mean entry speed of all passages (here set to exactly 0.6)."""
    import json

    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from fitting.machine_functions import FitOptions, fit_logs
    from fitting.synthetic import SyntheticCase, write_case

    src = write_case(tmp_path / "c", SyntheticCase(name="vr", u_gas_mps=20.0, particles_per_class=300), seed=5)
    rpath = src.with_name("residence.parquet")
    t = pq.read_table(rpath)
    n = t.num_rows
    v_in = np.random.default_rng(0).uniform(8.0, 12.0, n)
    t = t.append_column("v_enter_mps", pa.array(v_in)).append_column("v_exit_mps", pa.array(0.6 * v_in))
    pq.write_table(t.replace_schema_metadata(pq.read_schema(rpath).metadata), rpath)
    doc = fit_logs([src], options=FitOptions(n_boot=20, deterministic=True), warn=lambda m: None)
    ratios = doc["velocity_ratios"]
    assert ratios and all(abs(r["velocity_ratio"] - 0.6) < 1e-9 for r in ratios)
    assert all("passages" in r["estimator"] for r in ratios)
    json.dumps(doc)  # still serialisable


def test_wall_roughness_of_the_cases_is_recorded(tmp_path):
    """The DEM wall roughness in a log's case metadata (case.dem.extra.wall_roughness_deg) is kept in
    the fitted file's cases; a log without it counts as smooth (0)."""
    from fitting.machine_functions import FitOptions, fit_logs
    from predictor.machine_functions import parse_machine_functions

    def rough_walls(meta):
        meta["case"] = {**(meta.get("case") or {}), "dem": {"extra": {"wall_roughness_deg": 4.0}}}

    src, dst = rewritten_synthetic_log(tmp_path, "r", rough_walls)
    opts = FitOptions(n_boot=20, deterministic=True)
    rough = fit_logs([dst], options=opts, warn=lambda m: None)
    smooth = fit_logs([src], options=opts, warn=lambda m: None)
    assert [c["wall_roughness_deg"] for c in rough["cases"]] == [4.0]
    assert [c["wall_roughness_deg"] for c in smooth["cases"]] == [0.0]
    assert parse_machine_functions(rough, "rough").wall_roughness_deg == 4.0
