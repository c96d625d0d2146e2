"""The calibrated strength's uncertainty carried into a forecast (predictor/strength_uncertainty.py)."""
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from predictor.strength_uncertainty import breakage_band, check_matches, load_identifiability, strength_draws
from predictor.validation import InputError


def _ident(tmp_path, values=(9000.0, 0.46, 2.4), se=(0.23, 0.07, 0.12), rho=-0.99):
    names = ["strength_F50_N", "strength_shape", "strength_size_exponent"]
    R = [[1.0, rho, 0.2], [rho, 1.0, -0.25], [0.2, -0.25, 1.0]]
    d = {"names": names, "correlation": R,
         "params": {n: {"value": v, "se_log": s} for n, v, s in zip(names, values, se)}}
    p = tmp_path / "ident.json"
    p.write_text(json.dumps(d))
    return p


REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


def _material(values):
    from predictor.material import load_material

    m = load_material(REPO / "data" / "materials" / "gangue.toml")
    return m.with_comminution(**dict(zip(["strength_F50_N", "strength_shape", "strength_size_exponent"], values)))


def test_draws_have_the_calibrations_log_covariance(tmp_path):
    """x = log p of the draws: mean log(value), covariance diag(se) R diag(se), within the sampling
    error of 4000 draws (s.e. of a variance about sqrt(2/n) = 2 %, of a correlation (1 - rho^2)/sqrt(n))."""
    ident = load_identifiability(_ident(tmp_path))
    x = np.log([[d[n] for n in ident["names"]] for d in strength_draws(ident, 4000, seed=3)])
    se = np.array([0.23, 0.07, 0.12])
    assert np.allclose(x.mean(axis=0), np.log([9000.0, 0.46, 2.4]), atol=4 * se / math.sqrt(4000))
    assert np.allclose(x.std(axis=0, ddof=1), se, rtol=0.06)
    assert np.corrcoef(x.T)[0, 1] == pytest.approx(-0.99, abs=0.003)
    assert strength_draws(ident, 5, seed=3) == strength_draws(ident, 5, seed=3)    # same seed, same draws


def test_intervals_of_another_calibration_are_refused(tmp_path):
    """The material must carry the values the intervals were computed at."""
    ident = load_identifiability(_ident(tmp_path))
    check_matches(ident, _material((9000.0, 0.46, 2.4)))
    check_matches(ident, _material((9000.04, 0.460002, 2.400012)))     # the material TOML's 6 digits
    with pytest.raises(InputError, match="params.strength_F50_N.value"):
        check_matches(ident, _material((12000.0, 0.46, 2.4)))


@pytest.mark.parametrize("bad, field", [({"correlation": [[1.0, 0.5], [0.5, 1.0]]}, "correlation"),
                                        ({"names": []}, "names")])
def test_a_malformed_identifiability_file_is_refused(tmp_path, bad, field):
    p = _ident(tmp_path)
    d = {**json.loads(p.read_text()), **bad}
    p.write_text(json.dumps(d))
    with pytest.raises(InputError, match=field):
        load_identifiability(p)


def test_the_band_is_the_percentiles_of_the_draws_breakage(tmp_path):
    """With a forecast whose breakage rates are known functions of F50, the bands are those functions'
    2.5 / 50 / 97.5 % points over the draws (lineage and sieve rate), and every draw is recorded."""
    ident = load_identifiability(_ident(tmp_path))
    mat = _material((9000.0, 0.46, 2.4))

    def run(m):
        b = 1e3 / m.comminution.kalman.strength_F50_N
        return SimpleNamespace(summary={"result": {"breakage_rate": {"mean": b}, "breakage_rate_sieve": {"mean": 0.8 * b}}})

    band = breakage_band(mat, ident, run, n_draws=50, seed=1)
    rates = [1e3 / d["strength_F50_N"] for d in strength_draws(ident, 50, seed=1)]
    assert band["breakage_rate"]["p2.5"] == pytest.approx(np.percentile(rates, 2.5))
    assert band["breakage_rate"]["p97.5"] == pytest.approx(np.percentile(rates, 97.5))
    assert band["breakage_rate_sieve"]["p50"] == pytest.approx(0.8 * np.percentile(rates, 50.0))
    assert len(band["draws"]) == 50 and band["draws"][0]["breakage_rate"] == pytest.approx(rates[0])


def test_the_cli_refuses_it_without_breakage_and_writes_nothing(tmp_path, repo):
    from predictor.cli import main

    out = tmp_path / "out"
    rc = main(["run", str(repo / "examples" / "gangue_plant_line.toml"), "--out", str(out), "--no-breakage",
               "--strength-uncertainty", str(_ident(tmp_path)), "--quiet"])
    assert rc == 2 and not out.exists()


def test_the_shipped_intervals_belong_to_the_shipped_material_and_band_a_forecast(tmp_path, repo):
    """bench/results/identifiability.json is computed on the shipped calibration, whose values the
    material TOML carries to 6 digits: a forecast with it runs and writes both bands, each ordered."""
    from predictor.cli import main

    out = tmp_path / "out"
    rc = main(["run", str(repo / "examples" / "gangue_plant_line.toml"), "--out", str(out), "--particles", "300",
               "--seeds", "1", "--quiet", "--strength-uncertainty", str(repo / "bench" / "results" / "identifiability.json"),
               "--strength-draws", "3", "--no-interactive-3d"])
    assert rc == 0
    band = json.loads((out / "summary.json").read_text())["result"]["strength_uncertainty"]
    for q in ("breakage_rate", "breakage_rate_sieve"):
        assert 0.0 < band[q]["p2.5"] <= band[q]["p50"] <= band[q]["p97.5"] < 1.0
    assert len(band["draws"]) == 3
