"""Post-bend wall impacts: the truncated-exponential decay length and the recovery of known
post-bend laws from synthetic logs (fitting.synthetic with truth["post_bend"])."""
from __future__ import annotations

import numpy as np
import pytest

from fitting.machine_functions import FitOptions, fit_logs, truncated_exponential_decay_length_m
from fitting.synthetic import SyntheticCase, default_truth, write_case


def within(ci, value):
    return ci[0] <= value <= ci[1]


@pytest.mark.parametrize("lam_over_L", [0.1, 0.3, 1.0, 3.0])
def test_decay_length_mle_recovers_a_truncated_exponential(lam_over_L):
    rng = np.random.default_rng(7)
    L, lam = 1.0, lam_over_L
    x = -lam * np.log1p(rng.uniform(0, 1, 20000) * np.expm1(-L / lam))   # inverse CDF on [0, L]
    assert x.max() <= L
    est = truncated_exponential_decay_length_m(x, L)
    # asymptotic relative error of the MLE grows as the density flattens (lam >> L)
    assert est == pytest.approx(lam, rel=0.03 if lam_over_L <= 1 else 0.15)


def test_uniform_positions_give_no_decay():
    x = np.linspace(0.0, 2.0, 1001)
    assert truncated_exponential_decay_length_m(x, 2.0) == np.inf


@pytest.fixture(scope="module")
def post_bend_fit(tmp_path_factory):
    root = tmp_path_factory.mktemp("post_bend")
    truth = default_truth()
    truth["post_bend"] = {"impacts_per_passage": (40.0, -0.5, 0.3, -0.4), "decay_length_m": (0.3, 0.0, 0.0, 0.0)}
    logs = []
    for i, (u, th) in enumerate([(15.0, 45.0), (30.0, 45.0), (15.0, 135.0), (30.0, 135.0)]):
        logs.append(write_case(root / f"c{i}", SyntheticCase(name=f"c{i}", u_gas_mps=u, deflection_deg=th,
                                                             particles_per_class=600, truth=truth), seed=20 + i))
    doc = fit_logs(logs, options=FitOptions(n_boot=100, seed=2, deterministic=True), warn=lambda m: None)
    return doc, truth


def test_post_bend_laws_recovered(post_bend_fit):
    doc, truth = post_bend_fit
    pb = doc["correlations"]["straight"]["post_bend"]
    n_true = truth["post_bend"]["impacts_per_passage"]
    n = pb["impacts_per_passage"]
    for k, true in zip(("exp_u", "exp_d", "exp_theta"), n_true[1:]):
        assert abs(n[k] - true) < 0.1, (k, n[k])
    # per record: N_inf and lambda against the truth at the record's conditions
    for r in doc["post_bend"]:
        d = r["d_rep_m"]
        expect = n_true[0] * r["u_gas_mps"] ** n_true[1] * (d / 1e-3) ** n_true[2] * (r["deflection_deg"] / 90) ** n_true[3]
        assert r["impacts_per_passage"] == pytest.approx(expect, rel=0.1)
        assert r["decay_length_m"] == pytest.approx(0.3, rel=0.15)
    assert pb["decay_length_m"]["coef"] == pytest.approx(0.3, rel=0.1)


def test_straight_rate_comes_from_the_upstream_straight(post_bend_fit):
    """The excess post-bend impacts must not leak into the straight wall rate."""
    doc, truth = post_bend_fit
    rate = doc["correlations"]["straight"]["wall"]["rate_per_s"]
    c, eu, ed, _ = truth["straight"]["wall"]["rate_per_s"]
    assert within(rate["ci95"]["exp_u"], eu)
    assert rate["coef"] == pytest.approx(c, rel=0.2)


def test_decay_length_mle_with_a_known_uniform_share():
    rng = np.random.default_rng(8)
    L, lam, n = 2.0, 0.3, 20000
    x_exp = -lam * np.log1p(rng.uniform(0, 1, n) * np.expm1(-L / lam))
    x = np.concatenate([x_exp, rng.uniform(0, L, n // 3)])     # uniform share 0.25
    assert truncated_exponential_decay_length_m(x, L) > 1.3 * lam   # ignoring it biases lambda up
    assert truncated_exponential_decay_length_m(x, L, 0.25) == pytest.approx(lam, rel=0.04)


def test_straight_laws_carry_the_lengths_they_were_measured_on(post_bend_fit):
    """fitted_length_m of the straight wall law: the upstream straights only (2 m in the synthetic cases);
    the predictor notes straights longer than that."""
    doc, _ = post_bend_fit
    assert doc["correlations"]["straight"]["wall"]["fitted_length_m"] == [2.0, 2.0]
    assert doc["correlations"]["straight"]["post_bend"]["fitted_length_m"] == [2.0, 2.0]


def test_post_bend_particle_laws_are_fitted_apart(tmp_path):
    """Synthetic logs whose straight after the bend has its own pp laws (rate 4 x u^1 (theta/90)^-0.5,
    impact median 3x the upstream one): the fit gives them back as segment kind post_bend, with the
    deflection of the bend upstream, and the straight pp law from the upstream straight alone."""
    truth = default_truth()
    up = truth["straight"]["particle"]
    truth["post_bend_particle"] = {"family": "lognormal",
                                   "params": {"median_mps": (0.15, 1.0, 0.0, 0.0), "sigma_ln": (0.8, 0.0, 0.0, 0.0)},
                                   "rate_per_s": (2.0, 1.0, 0.0, -0.5)}
    # logging from 0.8 s, once the line has filled (as the CFD-DEM logs do): the pp rates follow the
    # local solids fraction, which is lower in the downstream straight while it fills
    logs = [write_case(tmp_path / f"c{i}", SyntheticCase(name=f"c{i}", u_gas_mps=u, deflection_deg=th,
                                                         particles_per_class=600, truth=truth, feed_time_s=3.0,
                                                         log_start_s=0.8), seed=40 + i)
            for i, (u, th) in enumerate([(15.0, 45.0), (30.0, 45.0), (15.0, 135.0), (30.0, 135.0)])]
    doc = fit_logs(logs, options=FitOptions(n_boot=100, seed=2, deterministic=True, post_bend_particle=True),
                   warn=lambda m: None)
    pb = doc["correlations"]["post_bend"]["particle"]["rate_per_s"]
    assert pb["coef"] == pytest.approx(2.0, rel=0.15)
    assert abs(pb["exp_u"] - 1.0) < 0.1 and abs(pb["exp_theta"] + 0.5) < 0.1
    med = doc["correlations"]["post_bend"]["particle"]["impact_velocity"]["params"]["median_mps"]
    assert med["coef"] == pytest.approx(0.15, rel=0.1)
    st = doc["correlations"]["straight"]["particle"]["rate_per_s"]
    assert st["coef"] == pytest.approx(up["rate_per_s"][0], rel=0.15)   # not mixed with the post-bend rate
    assert doc["correlations"]["post_bend"]["particle"]["fitted_length_m"] == [2.0, 2.0]
    assert doc["format_version"] == 3
    # the axial speed there (the predictor's residence correction): slip u x the bend velocity ratio
    for g in (g for g in doc["groups"] if g["segment_kind"] == "post_bend"):
        eta = truth["velocity_ratio"][0] * (g["deflection_deg"] / 90.0) ** truth["velocity_ratio"][3]
        assert g["axial_speed_mps"] == pytest.approx(SyntheticCase("x", 1.0).slip * g["u_gas_mps"] * eta, rel=1e-6)
    sp = doc["correlations"]["post_bend"]["particle"]["axial_speed_mps"]
    assert abs(sp["exp_u"] - 1.0) < 1e-3 and abs(sp["exp_theta"] + 0.3) < 1e-3
    # by default (the shipped rig) one straight pp law over both straights, format 2
    plain = fit_logs(logs, options=FitOptions(n_boot=50, seed=2, deterministic=True), warn=lambda m: None)
    assert "post_bend" not in plain["correlations"] and plain["format_version"] == 2
    assert plain["correlations"]["straight"]["particle"]["rate_per_s"]["coef"] > 1.5 * st["coef"]


@pytest.fixture(scope="module")
def excess_velocity_fit(tmp_path_factory):
    """Post-bend excess impacts twice as fast as the straight's own (and more spread), on top of the
    straight's uniform impacts."""
    root = tmp_path_factory.mktemp("post_bend_velocity")
    truth = default_truth()
    truth["post_bend"] = {"impacts_per_passage": (30.0, -0.5, 0.0, 0.0), "decay_length_m": (0.3, 0.0, 0.0, 0.0),
                          "impact_velocity": {"family": "lognormal",
                                              "params": {"median_mps": (0.3, 1.0, 0.0, 0.0),
                                                         "sigma_ln": (0.4, 0.0, 0.0, 0.0)}}}
    logs = [write_case(root / f"c{i}", SyntheticCase(name=f"c{i}", u_gas_mps=u, deflection_deg=90.0,
                                                     particles_per_class=600, truth=truth), seed=40 + i)
            for i, u in enumerate((15.0, 30.0))]
    doc = fit_logs(logs, options=FitOptions(n_boot=60, seed=2, deterministic=True), warn=lambda m: None)
    return doc, truth


def test_excess_impacts_velocity_law_recovered(excess_velocity_fit):
    """The mixture moments give the excess impacts' mean normal velocity of the truth (lognormal:
    median exp(sigma^2 / 2)) in every record, within its bootstrap interval widened by 10 %, although
    the straight's own impacts (about a third of them) are slower; the file is format 6."""
    doc, truth = excess_velocity_fit
    assert doc["format_version"] == 6
    p = truth["post_bend"]["impact_velocity"]["params"]
    for r in doc["post_bend"]:
        d = r["d_rep_m"]
        median = p["median_mps"][0] * r["u_gas_mps"] * (d / 1e-3) ** p["median_mps"][2]
        expect = median * np.exp(0.5 * p["sigma_ln"][0] ** 2)
        lo, hi = r["excess_vn_mean_ci95_mps"]
        assert 0.9 * lo <= expect <= 1.1 * hi, (r["case"], r["excess_vn_mean_mps"], expect)
        assert r["upstream_vn_mean_mps"] < 0.6 * expect
    law = doc["correlations"]["straight"]["post_bend"]["impact_velocity"]
    assert law["family"] == doc["correlations"]["straight"]["wall"]["impact_velocity"]["family"]
    scale = "median_mps" if law["family"] == "lognormal" else "scale_mps"   # linear in u_gas in the truth
    assert law["params"][scale]["exp_u"] == pytest.approx(1.0, abs=0.1)


def test_excess_moments_of_a_known_mixture():
    """excess_moments inverts a mixture: 30 % of a known gamma, 70 % of another; the unknown one's mean
    and variance come back within sampling error (n = 2e5)."""
    from fitting.distributions import excess_moments, moment_params

    rng = np.random.default_rng(3)
    n = 200_000
    known = rng.gamma(4.0, 0.1, int(0.3 * n))          # mean 0.4, var 0.04
    other = rng.gamma(2.0, 0.6, n - known.size)          # mean 1.2, var 0.72
    m, v = excess_moments(np.concatenate([known, other]), 0.3, 0.4, 0.04 + 0.16)
    assert m == pytest.approx(1.2, rel=0.01)
    assert v == pytest.approx(0.72, rel=0.03)
    for fam in ("lognormal", "weibull", "gamma"):   # the matched family has that mean and variance
        from fitting.distributions import frozen
        dist = frozen(fam, {k: float(x) for k, x in moment_params(fam, 1.2, 0.72).items()})
        assert dist.mean() == pytest.approx(1.2, rel=1e-6)
        assert dist.var() == pytest.approx(0.72, rel=1e-4)
    assert np.isnan(excess_moments(known, 0.3, 1.0, 2.0)[0])   # no positive remainder: not a distribution
