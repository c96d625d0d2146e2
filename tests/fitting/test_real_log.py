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
