"""The regression yardstick of `make validate` (workflows/validate.py)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from workflows.validate import measured_ranges, regression_yardstick

SCHEMES = Path(__file__).resolve().parents[2] / "data" / "validation" / "gangue_elbow" / "schemes.csv"  # the 12 published schemes


def _rows(y_fn, noise=None, n=12, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        r = {"alpha_deg": [90.0, 120.0, 135.0, 150.0][i % 4], "d_lo_mm": [7.0, 9.0, 11.0, 13.0][(i // 4 + i) % 4],
             "va_mps": [20.0, 25.0, 30.0, 35.0][(i * 3) % 4], "pa_mpa": [0.4, 0.6, 0.8, 1.0][(i * 7 + i // 4) % 4]}
        r["d_hi_mm"] = r["d_lo_mm"] + 2.0
        y = y_fn(r)
        r["dp_kpa"] = y * (1.0 + (noise * rng.standard_normal() if noise else 0.0))
        rows.append(r)
    return rows


def test_exact_main_effects_are_recovered_with_no_deviation():
    true = [1.0, -0.01, 0.2, 0.1, 3.0]
    rows = _rows(lambda r: true[0] + true[1] * r["alpha_deg"] + true[2] * (r["d_lo_mm"] + 1) + true[3] * r["va_mps"]
                 + true[4] * r["pa_mpa"])
    y = regression_yardstick(rows, "dp_kpa")
    assert np.allclose(y["coefficients"], true, atol=1e-9)
    assert y["mean_rel_dev_pct"] < 1e-9 and y["loo_mean_rel_dev_pct"] < 1e-9


def test_leave_one_out_residuals_follow_the_hat_matrix_identity():
    """For least squares the held-out residual is e_i / (1 - h_ii) (h = hat matrix): never smaller than the fitted one."""
    rows = _rows(lambda r: 2.0 + 0.05 * r["va_mps"] + 2.0 * r["pa_mpa"], noise=0.1, seed=3)
    y = regression_yardstick(rows, "dp_kpa")
    X = np.array([[1.0, r["alpha_deg"], r["d_lo_mm"] + 1, r["va_mps"], r["pa_mpa"]] for r in rows])
    t = np.array([r["dp_kpa"] for r in rows])
    H = X @ np.linalg.pinv(X)
    e = t - H @ t
    loo = np.mean(np.abs(e / (1.0 - np.diag(H))) / t) * 100
    assert y["loo_mean_rel_dev_pct"] == pytest.approx(loo, rel=1e-9)
    assert y["loo_mean_rel_dev_pct"] > y["mean_rel_dev_pct"]


def test_too_few_measured_rows_give_no_yardstick():
    rows = _rows(lambda r: 5.0)[:6] + [{**_rows(lambda r: 5.0)[0], "dp_kpa": None}]
    assert regression_yardstick(rows, "dp_kpa") is None


def test_published_schemes_show_the_papers_main_effects():
    """Zhang, Chen & Ji (2025): breakage rises with air velocity and falls as the elbow opens; air pressure acts
    most on the pressure drop. The regression of their 12 schemes has those signs."""
    with SCHEMES.open() as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    b, p = regression_yardstick(rows, "pbr_pct"), regression_yardstick(rows, "dp_kpa")
    terms = b["terms"]
    assert b["coefficients"][terms.index("va_mps")] > 0
    assert b["coefficients"][terms.index("alpha_deg")] < 0
    assert p["coefficients"][terms.index("pa_mpa")] > 0
    # the scatter: even this regression does not predict unseen pressure drops within 10 %
    assert p["loo_mean_rel_dev_pct"] > 10.0


def test_measured_ranges_are_main_effects_over_the_design_levels():
    """A linear effect b x over levels spanning Dx has range |b| Dx in a balanced design."""
    true = [1.0, -0.01, 0.2, 0.1, 3.0]
    rows = _rows(lambda r: true[0] + true[1] * r["alpha_deg"] + true[2] * (r["d_lo_mm"] + 1) + true[3] * r["va_mps"]
                 + true[4] * r["pa_mpa"])
    m = measured_ranges(regression_yardstick(rows, "dp_kpa"))
    assert m["factors"]["alpha_deg"]["range"] == pytest.approx(0.01 * 60) and m["factors"]["alpha_deg"]["sign"] == -1
    assert m["factors"]["d_lo_mm"]["range"] == pytest.approx(0.2 * 6)
    assert m["factors"]["va_mps"]["range"] == pytest.approx(0.1 * 15)
    assert m["factors"]["pa_mpa"]["range"] == pytest.approx(3.0 * 0.6)
    assert m["ranking"] == ["pa_mpa", "va_mps", "d_lo_mm", "alpha_deg"]
    assert measured_ranges(None) is None


def test_published_schemes_rank_the_factors_as_the_paper():
    """The paper's range analysis: air velocity matters most for breakage, air pressure most for the
    pressure drop; the regression of the 12 published schemes ranks them the same way."""
    with SCHEMES.open() as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    assert measured_ranges(regression_yardstick(rows, "pbr_pct"))["ranking"][0] == "va_mps"
    assert measured_ranges(regression_yardstick(rows, "dp_kpa"))["ranking"][0] == "pa_mpa"


def test_help_explains_the_options(capsys):
    """`python -m workflows.validate --help` prints the options (a bare % in a help text once broke it)."""
    from workflows.validate import main

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "--particles" in capsys.readouterr().out
