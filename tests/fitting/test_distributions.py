"""Candidate families, MLE, AIC choice and bootstrap intervals on samples of known law."""
import numpy as np
import pytest
from scipy import stats

from fitting import distributions as dist


def _sample(family, n, seed):
    rng = np.random.default_rng(seed)
    if family == "lognormal":
        return stats.lognorm(s=0.5, scale=3.0).rvs(n, random_state=rng), {"median_mps": 3.0, "sigma_ln": 0.5}
    if family == "weibull":
        return stats.weibull_min(c=2.5, scale=4.0).rvs(n, random_state=rng), {"scale_mps": 4.0, "shape": 2.5}
    return stats.gamma(a=4.0, scale=0.8).rvs(n, random_state=rng), {"shape": 4.0, "scale_mps": 0.8}


@pytest.mark.parametrize("family", dist.IMPACT_FAMILIES)
def test_right_family_is_chosen_and_parameters_recovered(family):
    x, truth = _sample(family, 5000, 11)
    fits = dist.fit_candidates(x)
    best = min(fits, key=lambda f: fits[f].aic)
    assert best == family
    reps = dist.bootstrap_family(np.random.default_rng(1), family, x, None, 200)
    for i, name in enumerate(dist.IMPACT_PARAMS[family]):
        lo, hi = dist.ci95(reps[:, i])
        assert lo <= truth[name] <= hi, (name, lo, hi)
    assert fits[family].ks < 0.03


@pytest.mark.parametrize("family,scipy_dist", [("weibull", stats.weibull_min), ("gamma", stats.gamma)])
def test_closed_form_mle_matches_scipy_fit(family, scipy_dist):
    x, _ = _sample(family, 3000, 5)
    mine = dist.fit_family(family, x).params
    shape, _, scale = scipy_dist.fit(x, floc=0)
    assert mine["shape"] == pytest.approx(shape, rel=1e-4)
    assert mine["scale_mps"] == pytest.approx(scale, rel=1e-4)


def _renewal_in_windows(rng, draw, n_windows, t_lo, t_hi):
    """Spells of a renewal process observed in windows of random length: last one censored."""
    spells, observed = [], []
    for T in rng.uniform(t_lo, t_hi, n_windows):
        t = 0.0
        while True:
            w = draw()
            if t + w > T:
                spells.append(T - t)
                observed.append(False)
                break
            spells.append(w)
            observed.append(True)
            t += w
    return np.array(spells), np.array(observed)


def test_censored_exponential_rate_equals_events_over_exposure():
    rng = np.random.default_rng(2)
    t, e = _renewal_in_windows(rng, lambda: rng.exponential(1 / 20.0), 4000, 0.05, 0.2)
    fit = dist.fit_family("exponential", t, e)
    assert fit.params["rate_per_s"] == pytest.approx(e.sum() / t.sum())
    reps = dist.bootstrap_family(np.random.default_rng(3), "exponential", t, e, 200)
    lo, hi = dist.ci95(reps[:, 0])
    assert lo <= 20.0 <= hi


def test_censored_weibull_waits_pick_weibull_and_recover_shape():
    # short windows truncate long waits; the censored likelihood must still see shape 2
    rng = np.random.default_rng(4)
    t, e = _renewal_in_windows(rng, lambda: 0.05 * rng.weibull(2.0), 6000, 0.05, 0.15)
    fits = dist.fit_candidates(t, e)
    assert min(fits, key=lambda f: fits[f].aic) in ("weibull", "gamma")
    assert fits["weibull"].aic < fits["exponential"].aic - 10
    reps = dist.bootstrap_family(np.random.default_rng(5), "weibull", t, e, 200)
    assert dist.ci95(reps[:, 1])[0] <= 2.0 <= dist.ci95(reps[:, 1])[1]
    assert dist.ci95(reps[:, 0])[0] <= 0.05 <= dist.ci95(reps[:, 0])[1]


def test_censored_gamma_mle_close_to_truth():
    rng = np.random.default_rng(6)
    t, e = _renewal_in_windows(rng, lambda: rng.gamma(3.0, 0.02), 3000, 0.1, 0.3)
    fit = dist.fit_family("gamma", t, e)
    assert fit.params["shape"] == pytest.approx(3.0, rel=0.1)
    assert fit.params["scale_s"] == pytest.approx(0.02, rel=0.1)
    reps = dist.bootstrap_family(np.random.default_rng(7), "gamma", t, e, 200, point=fit.params)
    assert reps.shape == (200, 2)
    assert dist.ci95(reps[:, 0])[0] < fit.params["shape"] < dist.ci95(reps[:, 0])[1]


def test_ks_of_kaplan_meier_small_for_true_law():
    rng = np.random.default_rng(8)
    t, e = _renewal_in_windows(rng, lambda: rng.exponential(0.05), 3000, 0.1, 0.4)
    ks = dist.ks_distance("exponential", {"rate_per_s": 20.0}, t, e)
    ks_wrong = dist.ks_distance("exponential", {"rate_per_s": 30.0}, t, e)
    assert ks < 0.03 < ks_wrong


def test_m_out_of_n_bootstrap_matches_analytic_standard_error():
    # n above BOOT_MAX_N: the rescaled m-out-of-n replicates must give se(mu_ln) = sigma / sqrt(n)
    n = 4 * dist.BOOT_MAX_N
    x = np.exp(0.3 + 0.5 * np.random.default_rng(9).standard_normal(n))
    reps = dist.bootstrap_family(np.random.default_rng(10), "lognormal", x, None, 400)
    se = np.log(reps[:, 0]).std()
    assert se == pytest.approx(0.5 / np.sqrt(n), rel=0.15)
    se_sigma = reps[:, 1].std()
    assert se_sigma == pytest.approx(0.5 / np.sqrt(2 * n), rel=0.15)


def test_renewal_rate_is_one_over_the_mean_wait():
    """Long-run rate of a renewal process = 1 / E[wait]: Weibull E = scale Gamma(1 + 1/shape), gamma E = shape scale."""
    import math

    from fitting.distributions import renewal_rate_per_s

    assert renewal_rate_per_s("exponential", {"rate_per_s": 7.0}) == 7.0
    assert renewal_rate_per_s("weibull", {"scale_s": 0.1, "shape": 1.0}) == pytest.approx(10.0)
    assert renewal_rate_per_s("weibull", {"scale_s": 0.1, "shape": 2.0}) == pytest.approx(1 / (0.1 * math.sqrt(math.pi) / 2))
    assert renewal_rate_per_s("gamma", {"shape": 4.0, "scale_s": 0.05}) == pytest.approx(5.0)
