"""The calibrated strength's uncertainty carried into a forecast (issue #18).

A calibration identifies the strength only up to its intervals (predictor/identifiability.py,
``python -m workflows.identifiability``: bench/results/identifiability.json): in log-parameters
x = log p the calibrated x_hat has the covariance

    C = diag(se) R diag(se)        se: the standard errors of log p, R: their correlation matrix

(Gauss-Newton, Bates & Watts 1988). A forecast with ``--strength-uncertainty FILE`` draws M
parameter sets x_k ~ N(x_hat, C) (fixed seed), runs the same forecast with each (the same particles
and seeds, so the Monte Carlo noise is common to all draws and the spread is the strength's), and
reports the 2.5, 50 and 97.5 % points of the breakage rates (lineage and sieve) over the draws. The intervals are local
(a linearisation at the optimum) and conditional on the machine functions the calibration used:
the file must name the same calibrated values the material carries, else it belongs to another
calibration and is refused.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .validation import InputError

FORMAT_VERSION = 1
DRAWS_DEFAULT = 8
# summary.json result quantities banded: the lineage rate (its old name) and the rig's own definition,
# the mass that left the feed class (what `predictor calibrate` fits)
BANDED = ("breakage_rate", "breakage_rate_sieve")


def load_identifiability(path: str | Path) -> dict:
    """The identifiability JSON (names, params with value and se_log, correlation), checked."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(str(path), "(file)", None, f"cannot read identifiability JSON: {exc}") from None
    names = d.get("names")
    if not isinstance(names, list) or not names:
        raise InputError(str(path), "names", names, "a non-empty list of calibrated parameter names")
    R = np.asarray(d.get("correlation"), float)
    if R.shape != (len(names), len(names)) or not np.allclose(R, R.T) or np.any(np.abs(np.diag(R) - 1) > 1e-9):
        raise InputError(str(path), "correlation", None, f"a symmetric {len(names)} x {len(names)} matrix with unit diagonal")
    for n in names:
        p = (d.get("params") or {}).get(n) or {}
        for key, lo in (("value", 0.0), ("se_log", 0.0)):
            v = p.get(key)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo or (key == "value" and v == 0):
                raise InputError(str(path), f"params.{n}.{key}", v, "a finite number > 0" if key == "value" else
                                 "a finite number >= 0")
    return {**d, "source": str(path)}


def check_matches(ident: dict, material) -> None:
    """The material must carry the calibrated values the intervals were computed at (relative 1e-5:
    `predictor calibrate` writes them to the material TOML with 6 significant digits)."""
    from .calibrate import _current

    for n in ident["names"]:
        v, cur = float(ident["params"][n]["value"]), _current(material, n)
        if abs(cur - v) > 1e-5 * abs(v):
            raise InputError(ident["source"], f"params.{n}.value", v,
                             f"the material {material.source} has {n} = {cur:g}: these intervals belong to another "
                             "calibration (rerun python -m workflows.identifiability on the material's calibration)")


def strength_draws(ident: dict, n_draws: int, seed: int) -> list[dict]:
    """``n_draws`` parameter sets exp(x), x ~ N(log values, diag(se) R diag(se)) (module docstring)."""
    names = ident["names"]
    x_hat = np.array([math.log(ident["params"][n]["value"]) for n in names])
    se = np.array([float(ident["params"][n]["se_log"]) for n in names])
    C = se[:, None] * np.asarray(ident["correlation"], float) * se[None, :]
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    L = V * np.sqrt(np.maximum(w, 0.0))        # C = L L^T, also for a (numerically) singular C
    z = np.random.default_rng(seed).standard_normal((n_draws, len(names)))
    return [{n: float(math.exp(v)) for n, v in zip(names, x_hat + L @ zk)} for zk in z]


def breakage_band(material, ident: dict, run_forecast, n_draws: int = DRAWS_DEFAULT, seed: int = 0) -> dict:
    """Run ``run_forecast(material)`` (returns a Forecast) once per draw of :func:`strength_draws`;
    the breakage rate's 2.5 / 50 / 97.5 % points over the draws and each draw's values."""
    check_matches(ident, material)
    rows = []
    for vals in strength_draws(ident, n_draws, seed):
        res = run_forecast(material.with_comminution(**vals)).summary["result"]
        rows.append({**vals, **{q: float(res[q]["mean"]) for q in BANDED if q in res}})
    out = {"format_version": FORMAT_VERSION, "source": ident["source"], "n_draws": n_draws, "seed": seed,
           "what": "breakage rates over strength parameter sets drawn from the calibration's local (Gauss-Newton) "
                   "covariance in log-parameters; same particles and seeds in every draw"}
    for q in BANDED:
        b = np.array([r[q] for r in rows if q in r])
        if b.size:
            out[q] = {"p2.5": float(np.percentile(b, 2.5)), "p50": float(np.percentile(b, 50.0)),
                      "p97.5": float(np.percentile(b, 97.5))}
    return {**out, "draws": rows}
