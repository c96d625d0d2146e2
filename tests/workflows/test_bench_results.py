"""workflows/bench.py: a failing part never replaces a measured result; the predictor part measures what it claims."""
import json

import pytest

from workflows.bench import _run_part


def _boom():
    raise RuntimeError("cfd-dem run ... failed with exit code 143")


def test_a_failed_part_keeps_the_measured_result_and_writes_the_failure_beside_it(tmp_path):
    good = {"format_version": 1, "layouts": [{"name": "defl45"}], "targets": []}
    (tmp_path / "generalization.json").write_text(json.dumps(good))
    results = {"machine": {"cores": 2}}
    _run_part("generalization", _boom, results, tmp_path)
    assert json.loads((tmp_path / "generalization.json").read_text()) == good
    failed = json.loads((tmp_path / "generalization.failed.json").read_text())
    assert "exit code 143" in failed["skipped"] and "provenance" in failed
    assert results["generalization"] == good          # the targets table keeps the measured figures
    assert "targets" not in failed
    from workflows.targets import collect

    assert all(not f.endswith(".failed.json") for f, _ in collect(tmp_path))
    _run_part("generalization", lambda: {"layouts": []}, results, tmp_path)   # a later success
    assert not (tmp_path / "generalization.failed.json").exists()


def test_a_failed_part_without_a_result_records_the_failure(tmp_path):
    results = {"machine": {"cores": 2}}
    _run_part("generalization", _boom, results, tmp_path)
    assert "skipped" in json.loads((tmp_path / "generalization.json").read_text())
    assert not (tmp_path / "generalization.failed.json").exists()


def test_a_successful_part_replaces_the_result(tmp_path):
    (tmp_path / "gas.json").write_text(json.dumps({"format_version": 1, "old": True}))
    results = {"machine": {"cores": 2}}
    _run_part("gas", lambda: {"new": 1}, results, tmp_path)
    assert json.loads((tmp_path / "gas.json").read_text())["new"] == 1


def test_length_series_has_one_composition_at_every_length():
    """The linearity series repeats one 13 m straight + bend unit: n units are n x 13 m with n bends,
    so the events per metre (without breakage) are the same at every length."""
    import tomllib

    from predictor.layout import Bend
    from workflows import bench

    table = tomllib.loads((bench.REPO / "examples/long_line_1km.toml").read_text())
    for n in (1, 8, 77):
        lay = bench._unit_line(table, n, 13.0)
        assert lay.centreline().length_m == pytest.approx(13.0 * n, rel=1e-9)
        assert sum(isinstance(s, Bend) for s in lay.segments) == n


def test_cost_floor_loop_draws_the_lognormal_it_claims():
    """The floor loop's velocity sum is that of a lognormal (median 8 m/s, sigma 0.35): mean
    median exp(sigma^2 / 2), within 5 standard errors."""
    import math

    from bench.predictor_floor import _floor_loop
    from predictor.rng_streams import new_streams

    n = 200_000
    t, v_sum, broke = _floor_loop(new_streams(0, 1), n, math.log(8.0), 0.35, math.log(300.0), 2.0e4, 40.0)
    mean, sd = 8.0 * math.exp(0.35 ** 2 / 2), 8.0 * math.sqrt((math.exp(0.35 ** 2) - 1) * math.exp(0.35 ** 2))
    assert v_sum / n == pytest.approx(mean, abs=5 * sd / math.sqrt(n))
    assert t == pytest.approx(n / 40.0, rel=5 / math.sqrt(n))   # exponential waits of rate 40/s
    assert 0 < broke < n
