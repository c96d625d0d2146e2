"""Fit of a real CFD-DEM log (the smoke case of cfd_dem_cases)."""
import pytest


@pytest.mark.slow
def test_fit_cfd_dem_smoke_log(tmp_path):
    try:
        from cfd_dem_cases import collision_log, dem  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"cfd_dem_cases.dem is not importable ({exc}): no CFD-DEM stage to produce a real log")
    from fitting.logs import EVENT_COLUMNS, RESIDENCE_COLUMNS

    # the writer's schema and units are what the reader requires
    assert set(EVENT_COLUMNS) <= set(collision_log.COLUMNS)
    for col, unit in EVENT_COLUMNS.items():
        if unit is not None:
            assert collision_log.UNITS[col] == unit, col
    assert set(RESIDENCE_COLUMNS) - {"segment_kind"} <= set(collision_log.RESIDENCE_FIELDS)
    # TODO(lead): run the smoke case (cfd_dem_cases/cases/smoke.toml: gas stage, then
    # dem.run_particles) into tmp_path, then
    #   doc = fitting.fit_logs([tmp_path / "collisions.parquet"], options=FitOptions(n_boot=50))
    # and assert: no error, every fitted group has n_samples >= 30, impact velocities below the
    # gas velocity, bend wall median above straight wall median, velocity_ratio in (0, 1].


def test_log_written_by_the_cfd_dem_writer_is_read(tmp_path):
    """A log passed through cfd_dem_cases.collision_log.write_parquet_atomic (pandas ->
    Arrow, the CFD-DEM stage's writer) fits like the original."""
    try:
        from cfd_dem_cases import collision_log
    except ImportError as exc:
        pytest.skip(f"cfd_dem_cases.collision_log is not importable ({exc})")
    import json

    import pyarrow.parquet as pq

    from fitting.machine_functions import FitOptions, fit_logs
    from fitting.synthetic import SyntheticCase, write_case

    src = write_case(tmp_path / "src", SyntheticCase(name="w", u_gas_mps=20.0, particles_per_class=300), seed=3)
    meta = json.loads(pq.read_schema(src).metadata[b"attrition"])
    meta["units"] = collision_log.UNITS
    dst = tmp_path / "dst"
    collision_log.write_parquet_atomic(pq.read_table(src).to_pandas(), dst / "collisions.parquet", meta)
    collision_log.write_parquet_atomic(pq.read_table(src.with_name("residence.parquet")).to_pandas(),
                                       dst / "residence.parquet", {**meta, "units": collision_log.RESIDENCE_UNITS})
    opts = FitOptions(n_boot=20, deterministic=True)
    a = fit_logs([src], options=opts, warn=lambda m: None)
    b = fit_logs([dst / "collisions.parquet"], options=opts, warn=lambda m: None)
    assert a["correlations"] == b["correlations"]
