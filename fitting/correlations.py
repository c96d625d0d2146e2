"""Power-law correlations of machine-function parameters across cases and size classes.

    p = coef * (u_gas / 1 m/s)^exp_u * (d / 1 mm)^exp_d * (deflection / 90 deg)^(exp_theta + exp_theta2 ln(deflection / 90 deg))

fitted by weighted least squares in log space (weights = sample counts of the groups). The
curvature term exp_theta2 (a quadratic in ln deflection) is tried only when the data hold at
least three deflections: two cannot tell a power law from any other dependence, and the
CFD-DEM bends are not power laws in deflection (a 60 deg bend has fewer sliding contacts than
a 90 deg one, but more energetic impacts after it; bench part ``interpolation``).
An exponent whose variable takes a single value in the data (one gas velocity, one size
class, one deflection), varies by less than 5 %, is collinear with the others or comes out
beyond +-10 is not identifiable: it is fixed to 0 and listed under ``fixed`` with the reason. Bootstrap intervals come from refitting the law to the
bootstrap replicates of the group parameters (one replicate of every group per resample);
when the groups scatter about the law more than their sampling noise explains (Birge ratio
chi2/dof > 1, ``chi2_dof``), the intervals are widened by sqrt(chi2/dof) (``ci_inflation``).
"""
from __future__ import annotations

import numpy as np

TERMS = ("exp_u", "exp_d", "exp_theta", "exp_theta2")
MIN_DEFLECTIONS_FOR_CURVATURE = 3
MIN_SPREAD = 1.05          # a variable must vary by at least 5 % (max/min) to identify its exponent
MAX_ABS_EXPONENT = 10.0    # larger fitted exponents are artefacts of near-degenerate data


def fit_power_law(u_mps: np.ndarray, d_m: np.ndarray, deflection_deg: np.ndarray | None,
                  y: np.ndarray, weights: np.ndarray, boot: np.ndarray | None = None) -> dict | None:
    """Fit the power law; ``boot`` is (n_groups, n_boot) replicates of ``y``. ``deflection_deg``
    None means straights (exp_theta fixed to 0 by definition). Returns the JSON entry or None
    if no group has a positive finite value."""
    u = np.asarray(u_mps, float)
    d = np.asarray(d_m, float)
    y = np.asarray(y, float)
    w = np.asarray(weights, float)
    ok = np.isfinite(y) & (y > 0) & (w > 0)
    if not ok.any():
        return None
    th = np.full(u.shape, 90.0) if deflection_deg is None else np.asarray(deflection_deg, float)
    u, d, th, y, w = u[ok], d[ok], th[ok], y[ok], w[ok]
    bt = None if boot is None else np.asarray(boot, float)[ok]
    cols = {"exp_u": np.log(u), "exp_d": np.log(d / 1e-3), "exp_theta": np.log(th / 90.0),
            "exp_theta2": np.log(th / 90.0) ** 2}
    X = [np.ones_like(u)]
    free, fixed = [], {}
    if deflection_deg is None:
        fixed["exp_theta"] = "straight (no deflection)"
    # the curvature in deflection is a candidate only with >= 3 deflections (and then listed
    # under ``fixed`` if not identifiable); with fewer it is not part of the law at all
    curvature = deflection_deg is not None and np.unique(np.round(th, 9)).size >= MIN_DEFLECTIONS_FOR_CURVATURE
    sw_ = np.sqrt(w / w.sum())
    for term in TERMS:
        if term in fixed or (term == "exp_theta2" and not curvature):
            continue
        c = cols[term]
        if np.ptp(c) < np.log(MIN_SPREAD):
            fixed[term] = (f"not identifiable: varies by less than {100 * (MIN_SPREAD - 1):.0f} % in the data"
                           if np.ptp(c) > 0 else "not identifiable: one value in the data")
            continue
        if len(X) + 1 > len(y):
            fixed[term] = "not identifiable: too few points"
            continue
        # collinear: the column is (nearly) explained by the terms already in the law
        A0 = np.column_stack(X) * sw_[:, None]
        cw = c * sw_
        res = cw - A0 @ np.linalg.lstsq(A0, cw, rcond=None)[0]
        if np.linalg.norm(res) < 0.05 * np.linalg.norm(cw - sw_ * (sw_ @ cw) / (sw_ @ sw_)):
            fixed[term] = "not identifiable: collinear with another variable"
            continue
        X.append(c)
        free.append(term)
    while True:
        Xm = np.column_stack(X)
        beta = np.linalg.lstsq(Xm * sw_[:, None], np.log(y) * sw_, rcond=None)[0]
        wild = [(abs(b), t) for t, b in zip(free, beta[1:]) if abs(b) > MAX_ABS_EXPONENT]
        if not wild:
            break
        _, t = max(wild)
        i = free.index(t)
        fixed[t] = f"not identifiable: fitted exponent {beta[i + 1]:.3g} beyond +-{MAX_ABS_EXPONENT:g}"
        del free[i], X[i + 1]
    X = Xm
    sw = np.sqrt(w / w.sum())
    A = X * sw[:, None]
    ly = np.log(y)
    beta = np.linalg.lstsq(A, ly * sw, rcond=None)[0]
    resid = ly - X @ beta
    wn = w / w.sum()
    ss_res = float((wn * resid ** 2).sum())
    ss_tot = float((wn * (ly - (wn * ly).sum()) ** 2).sum())
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 1e-300 else (1.0 if ss_res < 1e-24 else 0.0)
    entry = {"coef": float(np.exp(beta[0])), "exp_u": 0.0, "exp_d": 0.0, "exp_theta": 0.0}
    if curvature:
        entry["exp_theta2"] = 0.0
    for term, b in zip(free, beta[1:]):
        entry[term] = float(b)
    entry["r2"] = float(r2)
    entry["n_points"] = int(len(y))
    entry["dof"] = int(len(y) - X.shape[1])
    if fixed:
        entry["fixed"] = dict(sorted(fixed.items()))
    if bt is not None and bt.size:
        good = np.all(np.isfinite(bt) & (bt > 0), axis=0)
        if good.any():
            lb = np.log(bt[:, good])
            B = np.linalg.lstsq(A, lb * sw[:, None], rcond=None)[0]  # (n_terms, n_boot)
            # lack of fit: if the groups scatter about the law more than their sampling noise
            # (Birge ratio chi2/dof > 1), widen the intervals by sqrt(chi2/dof)
            var_g = lb.var(axis=1)
            inflation = 1.0
            if entry["dof"] > 0 and np.all(var_g > 0):
                chi2_dof = float((resid ** 2 / var_g).sum() / entry["dof"])
                entry["chi2_dof"] = chi2_dof
                inflation = max(1.0, np.sqrt(chi2_dof))
            if inflation > 1.0:
                B = beta[:, None] + (B - B.mean(axis=1, keepdims=True)) * inflation
                entry["ci_inflation"] = float(inflation)
            ci = {"coef": [float(v) for v in np.exp(np.percentile(B[0], [2.5, 97.5]))]}
            for term, row in zip(free, B[1:]):
                ci[term] = [float(v) for v in np.percentile(row, [2.5, 97.5])]
            entry["ci95"] = ci
    return entry


def deflection_factor(entry: dict, deflection_deg):
    """(deflection / 90 deg)^(exp_theta + exp_theta2 ln(deflection / 90 deg)) of a correlation entry, as the
    predictor evaluates it (predictor.machine_functions.PowerLaw, formats.md section 3)."""
    from predictor.machine_functions import PowerLaw

    return PowerLaw(1.0, exp_theta=entry.get("exp_theta", 0.0),
                    exp_theta2=entry.get("exp_theta2", 0.0)).deflection_factor(deflection_deg)


def evaluate(entry: dict, u_mps: float, d_m: float, deflection_deg: float = 90.0) -> float:
    """Value of a correlation entry (formats.md section 3)."""
    return entry["coef"] * u_mps ** entry.get("exp_u", 0.0) * (d_m / 1e-3) ** entry.get("exp_d", 0.0) \
        * float(deflection_factor(entry, deflection_deg))
