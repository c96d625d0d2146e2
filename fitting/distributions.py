"""Candidate distribution families, maximum-likelihood fits, AIC/KS and a vectorised bootstrap.

Impact velocities are fitted as complete samples (lognormal, Weibull, gamma, all with the
location fixed at 0, i.e. scipy ``floc=0``). Waiting times are fitted as right-censored
samples: each particle passage of a segment kind contributes the spells entry -> first
collision -> ... -> last collision (observed) and last collision -> exit (censored), so that
the exponential MLE is exactly (number of collisions) / (residence time) and the long waits
cut off by a short segment do not bias the family choice.

The estimators work on the last axis of 2-D arrays so that a bootstrap evaluates many
resamples at once. Closed forms / Newton iterations are used where they exist (lognormal,
exponential, Weibull, complete-sample gamma); the censored gamma uses a numerical optimiser.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from scipy import optimize, special, stats

IMPACT_FAMILIES = ("lognormal", "weibull", "gamma")
WAIT_FAMILIES = ("exponential", "weibull", "gamma")

# parameter names per family (docs/formats.md section 3)
IMPACT_PARAMS = {"lognormal": ("median_mps", "sigma_ln"), "weibull": ("scale_mps", "shape"),
                 "gamma": ("shape", "scale_mps")}
WAIT_PARAMS = {"exponential": ("rate_per_s",), "weibull": ("scale_s", "shape"),
               "gamma": ("shape", "scale_s")}

_NEWTON_ITER = 40


def frozen(family: str, params: dict) -> stats.rv_continuous:
    """scipy frozen distribution for a family and its named parameters (formats.md section 3)."""
    if family == "lognormal":
        return stats.lognorm(s=params["sigma_ln"], scale=params["median_mps"])
    if family == "weibull":
        return stats.weibull_min(c=params["shape"], scale=params.get("scale_mps", params.get("scale_s")))
    if family == "gamma":
        return stats.gamma(a=params["shape"], scale=params.get("scale_mps", params.get("scale_s")))
    if family == "exponential":
        return stats.expon(scale=1.0 / params["rate_per_s"])
    raise ValueError(f"unknown family {family!r}")


# --------------------------------------------------------------------------- estimators
def _weibull_shape(ly: np.ndarray, event: np.ndarray | None, k0: np.ndarray) -> np.ndarray:
    """Newton solution of the (censored) Weibull profile equation for the shape k.

    ``ly`` = ln(t / g) with g the geometric mean of the observed times (so the observed ln
    terms sum to 0); the equation is sum(y^k ln y) / sum(y^k) = 1/k over all (also censored)
    times. Works row-wise on 2-D arrays.
    """
    k = np.asarray(k0, dtype=float).copy()
    for _ in range(_NEWTON_ITER):
        z = k[:, None] * ly
        zmax = z.max(axis=1, keepdims=True)
        w = np.exp(z - zmax)
        b = w.sum(axis=1)
        a = (w * ly).sum(axis=1)
        c = (w * ly * ly).sum(axis=1)
        f = a / b - 1.0 / k
        fp = (c * b - a * a) / (b * b) + 1.0 / (k * k)
        step = f / fp
        k_new = np.where(k - step > 0, k - step, 0.5 * k)
        if np.all(np.abs(k_new - k) <= 1e-10 * k_new):
            k = k_new
            break
        k = k_new
    return k


def fit_rows(family: str, x: np.ndarray, event: np.ndarray | None = None) -> np.ndarray:
    """MLE of ``family`` for every row of ``x`` (shape (B, n)); returns (B, n_params) in the
    order of IMPACT_PARAMS / WAIT_PARAMS. ``event`` (same shape, bool) marks observed times;
    None means a complete sample. Censored gamma is not supported here (see fit_gamma_censored).
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    lx = np.log(x)
    if event is None:
        r = np.full(x.shape[0], x.shape[1], dtype=float)
        mean_l_obs = lx.mean(axis=1)
    else:
        event = np.atleast_2d(event)
        r = event.sum(axis=1).astype(float)
        mean_l_obs = np.where(event, lx, 0.0).sum(axis=1) / np.maximum(r, 1.0)
    if family == "lognormal":
        if event is not None:
            raise ValueError("censored lognormal is not a candidate")
        mu = mean_l_obs
        sigma = lx.std(axis=1)
        return np.column_stack([np.exp(mu), sigma])
    if family == "exponential":
        return (r / x.sum(axis=1))[:, None]
    if family == "weibull":
        ly = lx - mean_l_obs[:, None]
        sd = np.sqrt(np.maximum(np.where(event, ly * ly, 0.0).sum(axis=1) / np.maximum(r, 1.0), 1e-12)) \
            if event is not None else ly.std(axis=1)
        k0 = np.clip(np.pi / (np.sqrt(6.0) * np.maximum(sd, 1e-6)), 0.05, 50.0)
        k = _weibull_shape(ly, event, k0)
        z = k[:, None] * ly
        zmax = z.max(axis=1)
        b = np.exp(z - zmax[:, None]).sum(axis=1)
        # lambda = g (sum y^k / r)^(1/k)
        scale = np.exp(mean_l_obs + (np.log(b) + zmax - np.log(r)) / k)
        return np.column_stack([scale, k])
    if family == "gamma":
        if event is not None:
            raise ValueError("use fit_gamma_censored for censored gamma fits")
        m = x.mean(axis=1)
        s = np.log(m) - mean_l_obs
        s = np.maximum(s, 1e-12)
        k = (3.0 - s + np.sqrt((s - 3.0) ** 2 + 24.0 * s)) / (12.0 * s)
        for _ in range(_NEWTON_ITER):
            f = np.log(k) - special.digamma(k) - s
            fp = 1.0 / k - special.polygamma(1, k)
            k_new = k - f / fp
            k_new = np.where(k_new > 0, k_new, 0.5 * k)
            if np.all(np.abs(k_new - k) <= 1e-12 * k_new):
                k = k_new
                break
            k = k_new
        return np.column_stack([k, m / k])
    raise ValueError(f"unknown family {family!r}")


def fit_gamma_censored(t: np.ndarray, event: np.ndarray, start: tuple[float, float] | None = None,
                       xatol: float = 1e-7) -> np.ndarray:
    """Right-censored gamma MLE (shape, scale) by Nelder-Mead on the log parameters."""
    t = np.asarray(t, dtype=float)
    obs = t[event]
    cen = np.sort(t[~event])
    cen_w = np.ones(cen.size)
    if cen.size > 4000:
        # collapse the censored times to 2000 equal-count bins (bin means): log S is smooth,
        # the error is second order in the bin width and keeps the optimiser fast
        parts = np.array_split(cen, 2000)
        cen = np.array([p.mean() for p in parts])
        cen_w = np.array([p.size for p in parts], float)
    lo = np.log(obs)
    s_obs, s_lo = obs.sum(), lo.sum()
    n = obs.size
    if start is None:
        rate = n / t.sum()
        start = (1.0, 1.0 / rate)

    def nll(p):
        k, th = np.exp(p)
        ll = (k - 1.0) * s_lo - s_obs / th - n * (special.gammaln(k) + k * np.log(th))
        if cen.size:
            sf = special.gammaincc(k, cen / th)
            ll += (cen_w * np.log(np.maximum(sf, 1e-300))).sum()
        return -ll

    res = optimize.minimize(nll, np.log(start), method="Nelder-Mead",
                            options={"xatol": xatol, "fatol": 1e-9 if xatol < 1e-5 else 1e-5, "maxiter": 2000})
    return np.exp(res.x)


# --------------------------------------------------------------------------- goodness of fit
def log_likelihood(family: str, params: dict, x: np.ndarray, event: np.ndarray | None = None) -> float:
    dist = frozen(family, params)
    if event is None:
        return float(dist.logpdf(x).sum())
    return float(dist.logpdf(x[event]).sum() + dist.logsf(x[~event]).sum())


def ks_distance(family: str, params: dict, x: np.ndarray, event: np.ndarray | None = None) -> float:
    """Kolmogorov-Smirnov distance between the fitted CDF and the empirical CDF (complete
    sample) or the Kaplan-Meier estimate (censored sample)."""
    dist = frozen(family, params)
    if event is None:
        f = dist.cdf(np.sort(x))
        n = f.size
        i = np.arange(1, n + 1)
        return float(max((i / n - f).max(), (f - (i - 1) / n).max()))
    order = np.argsort(x, kind="stable")
    xs, es = x[order], event[order]
    n = xs.size
    at_risk = n - np.arange(n)
    log_s = np.cumsum(np.where(es, np.log(np.maximum(1.0 - 1.0 / at_risk, 1e-300)), 0.0))
    s_after = np.exp(log_s)
    s_before = np.concatenate([[1.0], s_after[:-1]])
    f = dist.cdf(xs[es])
    d1 = np.abs((1.0 - s_after[es]) - f)
    d2 = np.abs((1.0 - s_before[es]) - f)
    return float(max(d1.max(initial=0.0), d2.max(initial=0.0)))


@dataclass
class FamilyFit:
    family: str
    params: dict
    aic: float
    ks: float
    loglik: float


def renewal_rate_per_s(family: str, params: dict) -> float:
    """Long-run collision rate of a renewal process with these waiting times: 1 / mean wait
    (exponential: rate; Weibull: 1 / (scale Gamma(1 + 1/shape)); gamma: 1 / (shape scale))."""
    if family == "exponential":
        return float(params["rate_per_s"])
    if family == "weibull":
        return 1.0 / (params["scale_s"] * math.gamma(1.0 + 1.0 / params["shape"]))
    return 1.0 / (params["shape"] * params["scale_s"])


def fit_family(family: str, x: np.ndarray, event: np.ndarray | None = None) -> FamilyFit:
    names = (IMPACT_PARAMS if event is None else WAIT_PARAMS)[family]
    if family == "gamma" and event is not None:
        if event.all():
            vals = fit_rows("gamma", x)[0]
        else:
            start = tuple(fit_rows("gamma", x[event])[0]) if event.sum() >= 2 else None
            vals = fit_gamma_censored(x, event, start)
    else:
        vals = fit_rows(family, x[None, :], None if event is None else event[None, :])[0]
    params = {n: float(v) for n, v in zip(names, vals)}
    ll = log_likelihood(family, params, x, event)
    return FamilyFit(family, params, 2.0 * len(names) - 2.0 * ll, ks_distance(family, params, x, event), ll)


def fit_candidates(x: np.ndarray, event: np.ndarray | None = None) -> dict[str, FamilyFit]:
    """Fit every candidate family (impact velocities if ``event`` is None, else waiting times)."""
    fams = IMPACT_FAMILIES if event is None else WAIT_FAMILIES
    return {f: fit_family(f, x, event) for f in fams}


# --------------------------------------------------------------------------- bootstrap
BOOT_MAX_N = 20_000


def _m_of_n(n: int) -> tuple[int, float]:
    """Resample size m and the factor sqrt(m/n) that rescales replicate deviations: samples
    larger than BOOT_MAX_N use an m-out-of-n bootstrap (valid for the smooth, root-n
    estimators here; keeps a 1e6-row fit fast)."""
    m = min(n, BOOT_MAX_N)
    return m, float(np.sqrt(m / n))


def _rescale(reps: np.ndarray, centre: np.ndarray, f: float) -> np.ndarray:
    return reps if f == 1.0 else centre + (reps - centre) * f


def _chunks(n: int, n_boot: int, max_elems: int = 4_000_000):
    per = max(1, min(n_boot, max_elems // max(n, 1)))
    done = 0
    while done < n_boot:
        m = min(per, n_boot - done)
        yield m
        done += m


def bootstrap_family(rng: np.random.Generator, family: str, x: np.ndarray, event: np.ndarray | None,
                     n_boot: int, point: dict | None = None) -> np.ndarray:
    """(n_boot, n_params) bootstrap replicates of the MLE, resampling the sample with
    replacement (m-out-of-n above BOOT_MAX_N, see ``_m_of_n``). The censored gamma (no vectorised estimator) uses 40 m-out-of-n resamples
    (m <= 1000), rescales their log-parameter covariance by m/n and draws the ``n_boot``
    replicates from that normal approximation."""
    n = x.size
    if family == "gamma" and event is not None and not event.all():
        m = min(n, 1000)
        centre = np.array([point["shape"], point["scale_s"]])
        reps = []
        for _ in range(min(n_boot, 40)):
            idx = rng.integers(0, n, size=m)
            e = event[idx]
            if e.sum() < 2:
                continue
            reps.append(fit_gamma_censored(x[idx], e, tuple(centre), xatol=1e-4))
        if len(reps) < 3:
            return np.tile(centre, (n_boot, 1))
        lr = np.log(np.array(reps)) - np.log(centre)
        cov = np.cov(lr.T) * (m / n)
        return centre * np.exp(rng.multivariate_normal(np.zeros(2), cov, size=n_boot))
    m, f = _m_of_n(n)
    out = []
    for b in _chunks(m, n_boot):
        idx = rng.integers(0, n, size=(b, m), dtype=np.int32 if n < 2 ** 31 else np.int64)
        ev = None if event is None else event[idx]
        if ev is not None and family == "gamma":
            ev = None  # all observed (checked above)
        out.append(fit_rows(family, x[idx], ev))
    reps = np.concatenate(out, axis=0)
    if f != 1.0:
        centre = fit_rows(family, x[None, :], None if event is None or family == "gamma" else event[None, :])[0]
        reps = _rescale(reps, centre, f)
    return reps


def bootstrap_ratio(rng: np.random.Generator, num: np.ndarray, den: np.ndarray, n_boot: int) -> np.ndarray:
    """Bootstrap of sum(num)/sum(den) resampling the (num, den) pairs (e.g. passages)."""
    n = num.size
    m, f = _m_of_n(n)
    out = []
    for b in _chunks(m, n_boot):
        idx = rng.integers(0, n, size=(b, m), dtype=np.int32)
        out.append(num[idx].sum(axis=1) / den[idx].sum(axis=1))
    return _rescale(np.concatenate(out), num.sum() / den.sum(), f)


def bootstrap_mean(rng: np.random.Generator, x: np.ndarray, n_boot: int) -> np.ndarray:
    n = x.size
    m, f = _m_of_n(n)
    out = []
    for b in _chunks(m, n_boot):
        idx = rng.integers(0, n, size=(b, m), dtype=np.int32)
        out.append(x[idx].mean(axis=1))
    return _rescale(np.concatenate(out), x.mean(), f)


def bootstrap_statistic(rng: np.random.Generator, x: np.ndarray, stat, n_boot: int) -> np.ndarray:
    """Replicates of a scalar statistic ``stat(sample)`` (m-out-of-n above BOOT_MAX_N, as the others)."""
    n = x.size
    m, f = _m_of_n(n)
    reps = np.array([stat(x[rng.integers(0, n, size=m)]) for _ in range(n_boot)])
    return _rescale(reps, stat(x), f)


def ci95(reps: np.ndarray) -> list[float]:
    lo, hi = np.nanpercentile(reps, [2.5, 97.5])
    return [float(lo), float(hi)]


def moment_params(family: str, mean, var) -> dict:
    """The named parameters of an impact-velocity family with this mean and variance (method of
    moments; formats.md section 3 names): lognormal sigma_ln^2 = ln(1 + cv^2), median = mean
    exp(-sigma_ln^2 / 2); gamma shape = mean^2 / var, scale = var / mean; Weibull shape k from
    Gamma(1 + 2/k) / Gamma(1 + 1/k)^2 - 1 = cv^2 (cv^2 clipped to [1e-4, 50]), scale = mean /
    Gamma(1 + 1/k). Arrays broadcast; mean and var must be positive."""
    mean = np.asarray(mean, float)
    cv2 = np.asarray(var, float) / mean ** 2
    if family == "lognormal":
        s2 = np.log1p(cv2)
        return {"median_mps": mean * np.exp(-0.5 * s2), "sigma_ln": np.sqrt(s2)}
    if family == "gamma":
        return {"shape": 1.0 / cv2, "scale_mps": mean * cv2}
    if family != "weibull":
        raise ValueError(f"unknown impact-velocity family {family!r}")

    def k_of(c2):
        return optimize.brentq(lambda k: special.gamma(1 + 2 / k) / special.gamma(1 + 1 / k) ** 2 - 1 - c2,
                               0.11, 99.0)

    k = np.vectorize(k_of)(np.clip(cv2, 1e-4, 50.0))
    return {"scale_mps": mean / special.gamma(1 + 1 / k), "shape": k}


def excess_moments(x: np.ndarray, known_fraction: float, known_m1: float, known_m2: float) -> tuple[float, float]:
    """Mean and variance of the unknown component of a two-component mixture whose other component
    (share ``known_fraction`` of the sample, raw moments known_m1, known_m2) is known:
    m_k = (M_k - w m_k,known) / (1 - w) for the sample's raw moments M_k; (nan, nan) when the
    result is not a distribution (mean or variance not positive)."""
    x = np.asarray(x, float)
    w = float(known_fraction)
    if x.size == 0 or not 0.0 <= w < 1.0:
        return float("nan"), float("nan")
    m1 = (x.mean() - w * known_m1) / (1.0 - w)
    m2 = ((x * x).mean() - w * known_m2) / (1.0 - w)
    var = m2 - m1 * m1
    if not (m1 > 0.0 and var > 0.0):
        return float("nan"), float("nan")
    return float(m1), float(var)
