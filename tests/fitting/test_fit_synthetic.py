"""Fits of synthetic logs drawn from known machine functions recover them."""
import numpy as np
import pytest

from fitting.machine_functions import FitOptions, fit_logs
from fitting.synthetic import SyntheticCase, default_truth, write_case



def within(ci, value, z=3.2):
    """``value`` lies within z bootstrap standard errors of the interval centre (se = 95 % width
    / 3.92). z = 3.2 is the two-sided 5 % level Bonferroni-corrected for the ~40 parameter
    comparisons of this module (each one alone is a 95 % interval check at z = 1.96)."""
    lo, hi = ci
    se = (hi - lo) / 3.92
    return abs(value - 0.5 * (lo + hi)) <= z * se

TRUTH = default_truth()
KINDS = [("straight", "wall"), ("straight", "particle"), ("bend", "wall"), ("bend", "particle")]


@pytest.mark.parametrize("sk,ck", KINDS)
def test_impact_velocity_power_law_recovered_within_bootstrap_interval(fitted, sk, ck):
    iv = fitted["correlations"][sk][ck]["impact_velocity"]
    assert iv["family"] == "lognormal"
    med = iv["params"]["median_mps"]
    coef, eu, ed, _ = TRUTH[sk][ck]["params"]["median_mps"]
    assert within(med["ci95"]["exp_u"], eu) and abs(med["exp_u"] - eu) < 0.08
    assert within(med["ci95"]["exp_d"], ed) and abs(med["exp_d"] - ed) < 0.1
    assert within(med["ci95"]["coef"], coef)
    sig = iv["params"]["sigma_ln"]
    assert within(sig["ci95"]["coef"], TRUTH[sk][ck]["params"]["sigma_ln"][0])
    assert med["r2"] > 0.98


@pytest.mark.parametrize("sk,ck", KINDS)
def test_collision_rate_power_law_and_exponential_waits(fitted, sk, ck):
    c = fitted["correlations"][sk][ck]
    assert c["waiting_time"]["family"] == "exponential"
    coef, eu, ed, _ = TRUTH[sk][ck]["rate_per_s"]
    for entry in (c["rate_per_s"], c["waiting_time"]["params"]["rate_per_s"]):
        assert within(entry["ci95"]["exp_u"], eu)
        assert within(entry["ci95"]["exp_d"], ed)
        assert within(entry["ci95"]["coef"], coef)


def test_bend_collisions_per_passage_and_velocity_ratio(fitted):
    case = SyntheticCase(name="x", u_gas_mps=20.0)
    lam = TRUTH["bend"]["wall"]["rate_per_s"]
    # Poisson mean = rate * bend residence time = coef u (arc / (slip u)), independent of u and d
    expected = lam[0] * case.bend_radius_m * np.pi / 2 / case.slip
    cpp = fitted["correlations"]["bend"]["wall"]["collisions_per_passage"]
    assert within(cpp["ci95"]["coef"], expected)
    vr = fitted["correlations"]["bend"]["velocity_ratio"]
    assert within(vr["ci95"]["coef"], TRUTH["velocity_ratio"][0])
    assert vr["fixed"]["exp_theta"].startswith("not identifiable")


def test_unidentifiable_exponents_fixed_and_flagged(fitted):
    med = fitted["correlations"]["bend"]["wall"]["impact_velocity"]["params"]["median_mps"]
    assert med["exp_theta"] == 0.0 and "exp_theta" in med["fixed"]          # one deflection only
    st = fitted["correlations"]["straight"]["wall"]["impact_velocity"]["params"]["median_mps"]
    assert st["fixed"]["exp_theta"].startswith("straight")
    assert fitted["fitted_range"] == {"u_gas_mps": [15.0, 30.0], "d_m": [0.0008, 0.0027],
                                      "deflection_deg": [90.0, 90.0]}


def test_slow_contacts_censored_and_threshold_recorded(fitted):
    st_wall = [g for g in fitted["groups"] if g["segment_kind"] == "straight" and g["collision_kind"] == "wall"]
    assert len(st_wall) == 9
    for g in st_wall:
        assert g["n_censored"] > 0.15 * g["n_samples"]          # 30 % slow contacts were added
        assert 0.001 < g["censor_threshold_mps"] < 0.05
        assert g["censor_threshold_source"] == "log metadata material"
        assert g["impact_velocity"]["family"] == "lognormal"


def test_provenance_and_reference_fraction(fitted, synthetic_logs):
    prov = fitted["provenance"]
    assert prov["synthetic"] is True           # fitted from synthetic logs: say so
    assert len(prov["inputs_sha256"]) == 6 and prov["seed"] == 3
    assert "created_utc" not in prov           # deterministic
    assert fitted["reference_solids_fraction"] == pytest.approx(0.004)
    pp = [g for g in fitted["groups"] if g["collision_kind"] == "particle"]
    assert all(g["partner_size"]["class_fractions"][[0.0008, 0.0012, 0.0018].index(g["d_lo_m"])] == 1.0 for g in pp)


def test_deflection_exponent_recovered_and_velocity_exponent_flagged(tmp_path):
    logs = [write_case(tmp_path / f"t{th:g}", SyntheticCase(name=f"t{th:g}", u_gas_mps=20.0, deflection_deg=th,
                                                            particles_per_class=800), seed=10 + i)
            for i, th in enumerate((45.0, 90.0, 150.0))]
    doc = fit_logs(logs, options=FitOptions(n_boot=100, deterministic=True), warn=lambda m: None)
    bw = doc["correlations"]["bend"]["wall"]
    med = bw["impact_velocity"]["params"]["median_mps"]
    assert within(med["ci95"]["exp_theta"], TRUTH["bend"]["wall"]["params"]["median_mps"][3])
    assert "exp_u" in med["fixed"] and med["exp_u"] == 0.0                    # one gas velocity
    assert within(bw["rate_per_s"]["ci95"]["exp_theta"], TRUTH["bend"]["wall"]["rate_per_s"][3])
    vr = doc["correlations"]["bend"]["velocity_ratio"]
    assert within(vr["ci95"]["exp_theta"], TRUTH["velocity_ratio"][3])
    assert doc["fitted_range"]["deflection_deg"] == [45.0, 150.0]


def test_weibull_generated_log_picks_weibull(tmp_path):
    truth = default_truth()
    truth["straight"]["wall"] = {"family": "weibull", "params": {"scale_mps": (0.15, 1.0, 0.0, 0.0),
                                                                 "shape": (2.2, 0.0, 0.0, 0.0)},
                                 "rate_per_s": (0.8, 1.0, 0.0, 0.0)}
    log = write_case(tmp_path / "w", SyntheticCase(name="w", u_gas_mps=20.0, particles_per_class=600, truth=truth))
    doc = fit_logs([log], options=FitOptions(n_boot=50), warn=lambda m: None)
    groups = [g for g in doc["groups"] if g["segment_kind"] == "straight" and g["collision_kind"] == "wall"]
    assert groups and all(g["impact_velocity"]["family"] == "weibull" for g in groups)
    c = doc["correlations"]["straight"]["wall"]["impact_velocity"]
    assert c["family"] == "weibull"
    assert within(c["params"]["shape"]["ci95"]["coef"], 2.2)


def test_pp_rows_written_once_or_twice_give_the_same_fit(tmp_path):
    docs = []
    for sym in (False, True):
        log = write_case(tmp_path / f"s{sym}", SyntheticCase(name="s", u_gas_mps=20.0, particles_per_class=300,
                                                             symmetric_pp_rows=sym), seed=4)
        docs.append(fit_logs([log], options=FitOptions(n_boot=20, deterministic=True), warn=lambda m: None))
    a = {(g["segment_kind"], g["d_lo_m"]): g for g in docs[0]["groups"] if g["collision_kind"] == "particle"}
    b = {(g["segment_kind"], g["d_lo_m"]): g for g in docs[1]["groups"] if g["collision_kind"] == "particle"}
    assert a.keys() == b.keys() and a
    for k in a:
        assert a[k]["n_impacts"] == b[k]["n_impacts"]
        assert a[k]["n_samples"] == b[k]["n_samples"]
        assert a[k]["rate_per_s"] == b[k]["rate_per_s"]
        assert a[k]["impact_velocity"]["params"] == b[k]["impact_velocity"]["params"]


def test_plain_95_percent_intervals_cover_the_truth_at_the_nominal_rate(fitted):
    """Calibration of the bootstrap: over all correlated parameters (coef and free exponents of
    median, sigma_ln and rate for the 4 kinds), the plain 95 % intervals must contain the truth
    in about 95 % of the cases (>= 85 %: about 3 binomial standard deviations below)."""
    inside = []
    for sk, ck in KINDS:
        c = fitted["correlations"][sk][ck]
        laws = [(c["impact_velocity"]["params"][n], TRUTH[sk][ck]["params"][n]) for n in ("median_mps", "sigma_ln")]
        laws.append((c["rate_per_s"], TRUTH[sk][ck]["rate_per_s"]))
        for est, true in laws:
            for i, term in enumerate(("coef", "exp_u", "exp_d")):
                lo, hi = est["ci95"][term]
                inside.append(lo <= true[i] <= hi)
    assert len(inside) == 36
    assert np.mean(inside) >= 0.85, np.mean(inside)


def test_bend_wall_threshold_uses_centripetal_pressing(fitted):
    for g in fitted["groups"]:
        if g["segment_kind"] == "bend" and g["collision_kind"] == "wall":
            assert "v^2/R" in g["censor_threshold_source"]
            straight = [s for s in fitted["groups"] if (s["case"], s["segment_kind"], s["collision_kind"], s["d_lo_m"])
                        == (g["case"], "straight", "wall", g["d_lo_m"])][0]
            assert g["censor_threshold_mps"] > 10 * straight["censor_threshold_mps"]
        else:
            assert "v^2/R" not in g["censor_threshold_source"]
