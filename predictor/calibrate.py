"""Calibration of comminution parameters and solids friction on measured rig data, and validation.

- Breakage: least squares (scipy.optimize.least_squares) on the relative deviation of the
  predicted breakage rate from each measured scheme, over log-parameters, with common random
  numbers (the same seeds for every evaluation) so the objective is smooth enough to
  difference.
- Pressure drop: the rig parameters that only the pressure drop sees (feed velocity ratio, line
  pressure fraction beta), fitted the same way on the measured pressure drops (flow model only,
  no Monte Carlo), before the breakage fit. The solids friction multiplier can join them
  (``--pressure-drop-params``), but by default stays at the material's value: the published
  Konno-Saito friction (1), which gives the CFD-DEM particle speed the machine functions'
  per-second rates need (data/validation/gangue_elbow/README.md, "Solids friction").
- Rig parameters that act on breakage only (the cyclone impact ratio) can join the breakage fit.
- Leave-one-out: every scheme predicted by a calibration that did not see it, the honest
  figure of merit.
"""
from __future__ import annotations

import csv
import math
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .flow1d import FlowError
from .forecast import map_threads
from .machine_functions import MachineFunctions
from .material import Material
from .rigs import Scheme, read_schemes, scheme_layout
from .validation import InputError

SOLIDS_FRICTION_BOUNDS = (0.1, 10.0)
# A fit "moved" when its result differs from its start by more than this in log p (ratios on their
# own scale); a result at its start is an optimiser that never left it (e.g. a leave-one-out fold
# started at the all-data solution whose finite differences saw no slope), i.e. an in-sample value.
MOVED_LOG_STEP = 1e-9
# Leave-one-out: starts per fold, the all-data solution and LOO_STARTS - 1 seeded Latin-hypercube
# points within a factor LOO_START_FACTOR of it in every parameter (clipped to the bounds).
LOO_STARTS = 3
LOO_START_FACTOR = 2.0
# Rig parameters (fields of rigs.ElbowRig) a calibration may fit, with physical bounds:
# - feed_velocity_ratio: particle / gas velocity at the upstream pressure transmitter; particles
#   picked up from a feed pile are still accelerating there, never at gas speed;
# - line_gauge_fraction_of_pa: beta, line gauge pressure at the feed / air pressure Pa
#   (0 = line open to the atmosphere, 1 = line at the supply pressure);
# - outlet_impact_velocity_ratio: normal impact speed on the cyclone body / outlet particle speed.
RIG_PARAM_BOUNDS = {"feed_velocity_ratio": (0.02, 0.8), "line_gauge_fraction_of_pa": (0.0, 1.0),
                    "outlet_impact_velocity_ratio": (0.05, 1.0)}
DP_PARAMS = ("solids_friction_factor", "feed_velocity_ratio", "line_gauge_fraction_of_pa")  # may be fitted
DP_PARAMS_DEFAULT = ("feed_velocity_ratio", "line_gauge_fraction_of_pa")                 # fitted by default
PARAM_BOUNDS = {
    "strength_F50_N": (1e-2, 1e6), "strength_shape": (0.3, 30.0), "strength_size_exponent": (0.5, 3.5),
    "equivalence_prefactor": (1e-3, 10.0), "fatigue_coefficient": (1e-6, 1.0), "t10_max": (0.01, 1.0),
    "f_mat_kg_per_Jm": (1e-4, 1e3), "x_w_min_Jm_per_kg": (1e-5, 1e2),
}


BREAKAGE_DEFINITION = "breakage_rate_sieve"   # summary.json key compared with the rigs' breakage rates
SCHEME_SEED_STRIDE = 1000


def scheme_seeds(s: Scheme, seeds: list[int]) -> list[int]:
    """The Monte Carlo seeds of one scheme: ``seeds`` shifted by 1000 x the scheme's number (its row
    number for a non-numeric name), so every scheme has its own random streams and their Monte Carlo
    errors are independent. With one stream for all, the schemes share one draw of their particles'
    sizes and strengths, and a calibration fits that draw: at the same parameters the mean deviation
    over the 12 gangue schemes was -0.2 % with seed 0 and +6.4 % with seed 5 (8000 particles), as large
    as the 5 % aim. Common random numbers across parameter values (the same seeds at every
    evaluation) are kept."""
    try:
        k = int(s.scheme)
    except ValueError:
        k = zlib.crc32(s.scheme.encode()) % 997
    return [int(sd) + SCHEME_SEED_STRIDE * k for sd in seeds]


def predict_scheme(rig: str, s: Scheme, material: Material, mf: MachineFunctions, *, n_particles: int,
                   seeds: list[int], solids_friction_factor: float = 1.0, breakage: bool = True,
                   rig_params=None) -> dict:
    """Predicted breakage rate (%) and pressure drop (kPa) of one scheme."""
    from .forecast import forecast

    layout = scheme_layout(rig, s, rig_params)
    # quiet: out-of-range sizes are the rig's known extrapolation, and single-seed calibration runs have
    # no band; no warnings also because schemes run in threads (map_threads), hence one thread each
    fc = forecast(layout, material, mf, n_particles=n_particles, seeds=seeds, breakage=breakage,
                  override_regime=True, solids_friction_factor=solids_friction_factor, quiet=True, threads=1)
    r = fc.summary["result"]
    # the rig's breakage rate is the mass that left the feed size class (sieved): breakage_rate_sieve
    return {"pred_pbr_pct": 100.0 * r[BREAKAGE_DEFINITION]["mean"], "pred_dp_kpa": r["pressure_drop_Pa"] / 1e3,
            "regime_failures": [c["name"] for c in fc.summary["regime"] if not c["ok"]],
            "u_over_pickup": fc.summary["pickup_margin"]["u_over_pickup"]}


def _bend_model_of(mf_path) -> str:
    """The bend model the forecasts of a calibration use (forecast's default, auto, resolved)."""
    from .bend_laws import resolve_bend_model
    from .machine_functions import load_machine_functions

    return resolve_bend_model(load_machine_functions(mf_path))


def predict_dp_kpa(rig: str, s: Scheme, material: Material, solids_friction_factor: float, rig_params=None,
                   mf: MachineFunctions | None = None) -> float:
    """Pressure drop of one scheme from the 1D flow model alone, kPa."""
    from . import flow1d
    from .forecast import post_bend_impacts_of

    layout = scheme_layout(rig, s, rig_params)
    vr = mf.velocity_ratio if mf is not None and mf.velocity_ratio_law is not None else None
    flow = flow1d.solve_flow(layout, material, solids_friction_factor=solids_friction_factor, bend_velocity_ratio=vr,
                             post_bend_impacts=post_bend_impacts_of(mf) if mf is not None else None)
    return flow.pressure_drop_Pa / 1e3


@dataclass
class Calibration:
    params: dict                  # calibrated comminution parameters
    solids_friction_factor: float
    rig: object                   # rigs.ElbowRig with the calibrated rig parameters
    values: dict                  # every calibrated value by name (comminution, friction, rig)
    residuals: list  # per scheme dicts
    mean_rel_dev_pbr: float
    mean_rel_dev_dp: float | None
    loo: list | None = None
    loo_mean_rel_dev_pbr: float | None = None
    loo_mean_rel_dev_dp: float | None = None
    eval_particles: int | None = None   # residuals and leave-one-out predictions: particles per seed
    eval_seeds: list | None = None
    loo_folds: list | None = None       # per fold: scheme, values, objective, n_starts, best_start, moved, ...
    loo_unmoved: list | None = None     # schemes whose fold never left its start (in-sample): should be []


def _rig_with(rig_params, values: dict):
    """The rig with some of its fields replaced (rig parameters being calibrated)."""
    from dataclasses import replace

    from .rigs import gangue_rig

    rig_values = {k: float(v) for k, v in values.items() if k in RIG_PARAM_BOUNDS}
    base = rig_params or gangue_rig()
    return replace(base, **rig_values) if rig_values else base


def fit_breakage(rig: str, schemes: list[Scheme], material: Material, mf: MachineFunctions, names: list[str],
                 *, n_particles: int, seed: int, sff: float = 1.0, rig_params=None, starts: int = 2,
                 start_points: list[dict] | None = None, info: dict | None = None) -> dict:
    """Least squares on the relative breakage-rate deviations over log-parameters; ``names`` may mix
    comminution parameters (PARAM_BOUNDS) and rig parameters (RIG_PARAM_BOUNDS).

    ``start_points`` (dicts by name) replace the default starts; the best result wins. ``info``, if
    given, is filled with the search record: ``n_starts``, ``objective`` (the best sum of squared
    relative deviations), ``best_start`` (its index), ``moved`` (whether the best result differs
    from the start it came from) and ``max_step`` (its largest change of log p)."""
    from scipy.optimize import least_squares

    meas = [s for s in schemes if s.pbr_pct is not None]
    if not meas:
        raise InputError("<schemes>", "pbr_pct", None, "calibration needs at least one measured breakage rate")
    bounds = {**PARAM_BOUNDS, **RIG_PARAM_BOUNDS}
    x0 = []
    for n in names:
        if n not in bounds:
            raise InputError("<command line>", "--params", n, "known parameters: " + ", ".join(bounds))
        lo, hi = bounds[n]
        cur = getattr(rig_params, n) if n in RIG_PARAM_BOUNDS and rig_params is not None else _current(material, n)
        x0.append(math.log(min(max(cur, lo * 1.0001), hi / 1.0001)))
    lb = [math.log(bounds[n][0]) for n in names]
    ub = [math.log(bounds[n][1]) for n in names]

    def split(x):
        vals = {n: float(math.exp(v)) for n, v in zip(names, x)}
        return ({k: v for k, v in vals.items() if k not in RIG_PARAM_BOUNDS}, _rig_with(rig_params, vals))

    def residual(x):
        comm, rp = split(x)
        mat = material.with_comminution(**comm) if comm else material
        pred = map_threads(lambda s: predict_scheme(rig, s, mat, mf, n_particles=n_particles, seeds=scheme_seeds(s, [seed]),
                                                    solids_friction_factor=sff, rig_params=rp)["pred_pbr_pct"], meas)
        return np.array([(p - s.pbr_pct) / s.pbr_pct for p, s in zip(pred, meas)])

    # Search in z = log p - log p_start + 1, so that least_squares' relative step test (xtol) is not
    # met at once by the size of log p itself. Two starts (the Monte Carlo objective with common
    # random numbers is rough on small scales): the current values, and all 30 % lower.
    if start_points is not None:
        v_starts = [{n: min(max(float(sp[n]), bounds[n][0] * 1.0001), bounds[n][1] / 1.0001) for n in names}
                    for sp in start_points]
        x_starts = [np.array([math.log(v[n]) for n in names]) for v in v_starts]
    else:
        x_starts = [np.array(x0) + shift for shift in (0.0, math.log(0.7))[:starts]]
    best = None
    for i, x_s in enumerate(x_starts):
        xs = np.clip(x_s, np.array(lb) + 1e-6, np.array(ub) - 1e-6)
        off = xs - 1.0  # z starts at 1: finite-difference steps of 0.2 in log p, xtol relative to 1
        res = least_squares(lambda z, off=off: residual(off + z), np.ones(len(xs)), bounds=(np.array(lb) - off, np.array(ub) - off),
                            diff_step=0.2, xtol=1e-4, ftol=1e-6, max_nfev=80)
        if best is None or res.cost < best[0]:
            best = (res.cost, off + res.x, i, float(np.max(np.abs(res.x - 1.0))))
    moved = bool(best[3] > MOVED_LOG_STEP)
    if info is not None:
        info.update(n_starts=len(x_starts), objective=float(2.0 * best[0]), best_start=best[2], moved=moved,
                    max_step=best[3])
    if not moved and start_points is not None:
        return dict(v_starts[best[2]])   # the start itself, bit for bit (no log-exp round trip)
    return {n: float(math.exp(v)) for n, v in zip(names, best[1])}


def fit_pressure_drop(rig: str, schemes: list[Scheme], material: Material, mf: MachineFunctions | None = None,
                      names: tuple[str, ...] = DP_PARAMS_DEFAULT, rig_params=None, info: dict | None = None) -> dict:
    """Fit the rig parameters (feed velocity ratio, line pressure fraction beta) and, if named,
    the solids friction multiplier to the measured pressure drops: least squares on the relative
    deviations, flow model only. Returns {} when no pressure drop is measured. ``info`` as in
    fit_breakage (``n_starts``, ``objective``, ``best_start``, ``moved``)."""
    from scipy.optimize import least_squares

    meas = [s for s in schemes if s.dp_kpa is not None]
    if not meas:
        return {}
    bounds = {"solids_friction_factor": SOLIDS_FRICTION_BOUNDS, **RIG_PARAM_BOUNDS}
    for n in names:
        if n not in bounds:
            raise InputError("<command line>", "pressure-drop parameter", n, "known: " + ", ".join(bounds))
    base = _rig_with(rig_params, {})
    # the multiplier in log space; the ratios on their own scale (beta may sit at 0, an open line)
    logs = [n == "solids_friction_factor" for n in names]

    def unpack(x):
        return {n: (math.exp(v) if lg else float(v)) for n, v, lg in zip(names, x, logs)}

    def residual(x):
        v = unpack(x)
        rp = _rig_with(base, v)
        k = v.get("solids_friction_factor", material.solids_friction_factor)
        try:
            return np.array([(predict_dp_kpa(rig, s, material, k, rp, mf) - s.dp_kpa) / s.dp_kpa for s in meas])
        except FlowError:  # a trial state outside dilute flow: steer away from it
            return np.full(len(meas), 10.0)

    lb = [math.log(bounds[n][0]) if lg else bounds[n][0] for n, lg in zip(names, logs)]
    ub = [math.log(bounds[n][1]) if lg else bounds[n][1] for n, lg in zip(names, logs)]
    best = None
    # two fixed starts, the middle and the lower quarter of the box (the objective has shallow
    # valleys); not the current values, so that a repeated calibration gives the same result
    for i, q in enumerate((0.5, 0.25)):
        x0 = [lo + q * (hi - lo) for lo, hi in zip(lb, ub)]
        res = least_squares(residual, np.array(x0), bounds=(lb, ub), diff_step=1e-3, xtol=1e-6, max_nfev=200)
        if best is None or res.cost < best[0].cost:
            best = (res, i, float(np.max(np.abs(res.x - np.array(x0)))))
    if info is not None:
        info.update(n_starts=2, objective=float(2.0 * best[0].cost), best_start=best[1],
                    moved=bool(best[2] > MOVED_LOG_STEP), max_step=best[2])
    return unpack(best[0].x)


def _active_tables(material: Material) -> tuple:
    """The comminution tables the material's model uses: its strength model and the breakage function."""
    c = material.comminution
    strength = {"kalman": c.kalman, "vogel_peukert": c.vogel_peukert}.get(c.model)
    return () if strength is None else (strength, c.breakage)


def _current(material: Material, name: str) -> float:
    c = material.comminution
    for obj in _active_tables(material):
        if obj is not None and hasattr(obj, name):
            return float(getattr(obj, name))
    raise InputError(material.source, name, None, f"not a parameter of comminution model {c.model!r}")


def check_params_act(material: Material, names: list[str], dp_names: tuple[str, ...]) -> None:
    """The values to fit must exist and act: pressure-drop names from DP_PARAMS, breakage names in the
    material's comminution model (a parameter of an unused table, or of model "none", would come back
    unchanged as 'calibrated'); and something must be fitted."""
    unknown = [n for n in dp_names if n not in DP_PARAMS]
    if unknown:
        raise InputError("<command line>", "--pressure-drop-params", unknown[0], "known: " + ", ".join(DP_PARAMS))
    if not names and not dp_names:
        raise InputError("<command line>", "--params", "", "nothing to calibrate: give --params and/or --pressure-drop-params")
    for n in names:
        if n in RIG_PARAM_BOUNDS:
            continue
        if n not in PARAM_BOUNDS:
            raise InputError("<command line>", "--params", n, "known parameters: " + ", ".join({**PARAM_BOUNDS, **RIG_PARAM_BOUNDS}))
        try:
            _current(material, n)
        except InputError:
            raise InputError(material.source, "comminution.model", material.comminution.model,
                             f"--params {n} does not act in this model; it needs model 'kalman' or 'vogel_peukert' "
                             "with the table that holds it") from None


def calibrate(rig: str, schemes: list[Scheme], material: Material, mf: MachineFunctions, names: list[str], *,
              n_particles: int = 2000, seed: int = 0, loo: bool = False, progress: bool = False,
              dp_names: tuple[str, ...] = DP_PARAMS_DEFAULT, eval_particles: int | None = None,
              start: dict | None = None, loo_starts: int = LOO_STARTS) -> Calibration:
    """Pressure-drop parameters first (flow model only), then the breakage parameters ``names``
    in the calibrated flow; with ``loo`` every scheme is also predicted by a calibration without it.

    The fits run ``n_particles`` with ``seed`` (common random numbers); the reported residuals and
    leave-one-out predictions are independent runs with ``eval_particles`` (default 4 x
    n_particles) on seeds seed + 1 and seed + 2, so that they carry no fitted noise and about a
    third of the Monte Carlo error of one fitting run (8x the particles). ``start`` replaces the
    starting values of breakage parameters (comminution or rig) taken from the files.

    Each leave-one-out fold fits its breakage parameters from ``loo_starts`` starts (loo_start_points)
    and keeps the best; ``loo_folds`` records each fold (values, objective, starts, ``moved``), and a
    fold whose optimiser never left its start is listed in ``loo_unmoved`` with a CalibrationWarning."""
    check_params_act(material, names, dp_names)
    n_eval = int(eval_particles or 4 * n_particles)
    eval_seeds = [seed + 1, seed + 2]
    start = start or {}
    comm_start = {k: v for k, v in start.items() if k not in RIG_PARAM_BOUNDS}
    material = material.with_comminution(**comm_start) if comm_start else material

    def one(train: list[Scheme], warm: dict | None = None, record: dict | None = None):
        dp_info, br_info = {}, {}
        dp = fit_pressure_drop(rig, train, material, mf, dp_names, info=dp_info) if dp_names else {}
        sff = dp.get("solids_friction_factor", material.solids_friction_factor)
        rp = _rig_with(None, {**start, **dp})
        points = None
        if warm:  # leave-one-out refits: the all-data solution and seeded Latin-hypercube points around it
            points = loo_start_points({n: warm[n] for n in names}, loo_starts, seed)
        params = fit_breakage(rig, train, material, mf, names, n_particles=n_particles, seed=seed, sff=sff,
                              rig_params=rp, start_points=points, info=br_info) if names else {}
        rp = _rig_with(rp, params)
        if record is not None:
            main = br_info or dp_info
            record.update(values={**dp, **params}, objective=main.get("objective"), n_starts=main.get("n_starts"),
                          best_start=main.get("best_start"), moved=all(i["moved"] for i in (br_info, dp_info) if i),
                          breakage=br_info or None, pressure_drop=dp_info or None)
        return {k: v for k, v in params.items() if k not in RIG_PARAM_BOUNDS}, sff, rp, {**dp, **params}

    def predict(s, params, sff, rp):
        mat = material.with_comminution(**params) if params else material
        return predict_scheme(rig, s, mat, mf, n_particles=n_eval, seeds=scheme_seeds(s, eval_seeds),
                              solids_friction_factor=sff, rig_params=rp)

    params, sff, rp, values = one(schemes)
    rows = map_threads(lambda s: _row(s, predict(s, params, sff, rp)), schemes)
    cal = Calibration(params, sff, rp, values, rows, _mrd(rows, "pbr"), _mrd(rows, "dp"),
                      eval_particles=n_eval, eval_seeds=eval_seeds)
    if loo:
        loo_rows = []
        it = [s for s in schemes if s.pbr_pct is not None or s.dp_kpa is not None]
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc="leave-one-out", unit="scheme")
        folds = []
        for s in it:
            fold = {"scheme": s.scheme}
            p_i, sff_i, rp_i, values_i = one([t for t in schemes if t is not s], warm=values, record=fold)
            loo_rows.append({**_row(s, predict(s, p_i, sff_i, rp_i)), "calibrated": values_i})
            folds.append(fold)
        cal.loo = loo_rows
        cal.loo_mean_rel_dev_pbr = _mrd(loo_rows, "pbr")
        cal.loo_mean_rel_dev_dp = _mrd(loo_rows, "dp")
        cal.loo_folds = folds
        cal.loo_unmoved = [f["scheme"] for f in folds if not f["moved"]]
        if cal.loo_unmoved:
            import warnings

            warnings.warn(f"leave-one-out folds {', '.join(cal.loo_unmoved)}: the optimiser did not move off its "
                          "start, so their predictions are in-sample, not out-of-sample", CalibrationWarning, stacklevel=2)
    return cal


class CalibrationWarning(UserWarning):
    """A calibration result that is not what it claims (e.g. a leave-one-out fold that never left its start)."""


def loo_start_points(best: dict, n: int, seed: int) -> list[dict]:
    """Starts of a leave-one-out fold: the all-data solution ``best`` and n - 1 Latin-hypercube points
    (scipy.stats.qmc, seeded, so deterministic) within a factor LOO_START_FACTOR of it in log p,
    clipped to the parameter bounds."""
    points = [dict(best)]
    if n > 1 and best:
        from scipy.stats import qmc

        bounds = {**PARAM_BOUNDS, **RIG_PARAM_BOUNDS}
        u = qmc.LatinHypercube(d=len(best), seed=seed).random(n - 1)
        for row in u:
            pt = {}
            for (k, v), q in zip(best.items(), row):
                lo, hi = bounds[k]
                pt[k] = float(min(max(v * LOO_START_FACTOR ** (2.0 * q - 1.0), lo * 1.0001), hi / 1.0001))
            points.append(pt)
    return points


def _row(s: Scheme, p: dict) -> dict:
    r = {"scheme": s.scheme, "alpha_deg": s.alpha_deg, "d_lo_mm": s.d_lo_mm, "d_hi_mm": s.d_hi_mm,
         "va_mps": s.va_mps, "pa_mpa": s.pa_mpa, "pbr_pct": s.pbr_pct, "dp_kpa": s.dp_kpa,
         "pred_pbr_pct": p["pred_pbr_pct"], "pred_dp_kpa": p["pred_dp_kpa"],
         "u_over_pickup": p.get("u_over_pickup"), "regime": ";".join(p.get("regime_failures", []))}
    r["dev_pbr_pct"] = None if s.pbr_pct is None else 100.0 * (p["pred_pbr_pct"] - s.pbr_pct) / s.pbr_pct
    r["dev_dp_pct"] = None if s.dp_kpa is None else 100.0 * (p["pred_dp_kpa"] - s.dp_kpa) / s.dp_kpa
    return r


def _mrd(rows: list[dict], key: str) -> float | None:
    v = [abs(r[f"dev_{key}_pct"]) for r in rows if r.get(f"dev_{key}_pct") is not None]
    return float(np.mean(v)) if v else None


def write_predictions_csv(path: Path, rows: list[dict]) -> None:
    cols = ["scheme", "alpha_deg", "d_lo_mm", "d_hi_mm", "va_mps", "pa_mpa", "pbr_pct", "dp_kpa",
            "pred_pbr_pct", "pred_dp_kpa", "dev_pbr_pct", "dev_dp_pct", "u_over_pickup", "regime"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k])) for k in cols})


def _set_toml_value(text: str, key: str, value: float) -> tuple[str, int]:
    """Replace the value of ``key = ...`` lines in TOML text, keeping comments; returns (text, count)."""
    import re

    return re.subn(rf"(?m)^(\s*{re.escape(key)}\s*=\s*)[^#\n]+", lambda m: f"{m.group(1)}{value:.6g}", text)


def _material_toml(material_path: Path, params: dict, sff: float | None) -> str:
    """The material file with calibrated values substituted, keeping the user's comments."""
    import re

    text = Path(material_path).read_text()
    for name, value in params.items():
        text, n = _set_toml_value(text, name, value)
        if n == 0:
            raise InputError(str(material_path), name, None, "parameter to calibrate is not written in the material file")
    if sff is not None:
        text, n = _set_toml_value(text, "solids_friction_factor", sff)
        if n == 0:
            text = re.sub(r"(?m)^(sphericity\s*=.*)$", lambda m: f"{m.group(1)}\nsolids_friction_factor = {sff:.6g}", text, count=1)
    note = f"# calibrated by `predictor calibrate`: {', '.join(f'{k} = {v:.6g}' for k, v in params.items())}"
    text = re.sub(r"(?m)^# calibrated by `predictor calibrate`:.*\n", "", text)  # one note, the latest
    return note + "\n" + text


def parse_start(text: str, names: list[str]) -> dict:
    """``NAME=VALUE,...`` starting values; each name must be one of ``names`` and inside its bounds."""
    bounds = {**PARAM_BOUNDS, **RIG_PARAM_BOUNDS}
    out = {}
    for item in (x.strip() for x in (text or "").split(",")):
        if not item:
            continue
        name, sep, raw = item.partition("=")
        name = name.strip()
        if not sep or name not in names:
            raise InputError("<command line>", "--start", item, "NAME=VALUE with NAME one of --params: " + ", ".join(names))
        try:
            v = float(raw)
        except ValueError:
            raise InputError("<command line>", f"--start {name}", raw, "must be a number") from None
        lo, hi = bounds[name]
        if not lo <= v <= hi:
            raise InputError("<command line>", f"--start {name}", v, f"allowed range [{lo:g}, {hi:g}]")
        out[name] = v
    return out


def calibrate_cli(args) -> int:
    from .machine_functions import load_machine_functions
    from .material import load_material
    from .provenance import atomic_output_dir, provenance, write_json_atomic

    t0 = time.perf_counter()
    schemes = read_schemes(args.schemes)
    material = load_material(args.material)
    mf = load_machine_functions(args.machine_functions)
    names = [n.strip() for n in args.params.split(",") if n.strip()]
    dp_names = tuple(n.strip() for n in args.pressure_drop_params.split(",") if n.strip())
    if names and not any(s.pbr_pct is not None for s in schemes):
        raise InputError(str(args.schemes), "pbr_pct", None, "calibrating --params needs at least one measured breakage rate")
    cal = calibrate(args.rig, schemes, material, mf, names, n_particles=args.particles, seed=args.seed,
                    loo=args.loo, progress=True, start=parse_start(args.start, names), dp_names=dp_names)
    rig_values = {k: v for k, v in cal.values.items() if k in RIG_PARAM_BOUNDS}
    with atomic_output_dir(Path(args.out)) as tmp:
        write_predictions_csv(tmp / "residuals.csv", cal.residuals)
        if cal.loo:
            write_predictions_csv(tmp / "loo.csv", cal.loo)
        (tmp / "material_calibrated.toml").write_text(_material_toml(Path(args.material), cal.params, cal.solids_friction_factor))
        if rig_values:
            from .rigs import RIG_DIR

            rig_path = RIG_DIR / args.rig / "rig.toml"
            rig_text = rig_path.read_text()
            for k, v in rig_values.items():
                rig_text, n = _set_toml_value(rig_text, k, v)
                if n == 0:
                    raise InputError(str(rig_path), k, None, "rig parameter to calibrate is not written in the rig file")
            (tmp / "rig_calibrated.toml").write_text(rig_text)
        write_json_atomic(tmp / "calibration.json", {
            "format_version": 2, "kind": "calibration", "rig": args.rig, "params": cal.params,
            "solids_friction_factor": cal.solids_friction_factor, "rig_params": rig_values, "values": cal.values,
            "bend_model": _bend_model_of(args.machine_functions), "breakage_definition": BREAKAGE_DEFINITION,
            "mean_rel_dev_pbr_pct": cal.mean_rel_dev_pbr,
            "mean_rel_dev_dp_pct": cal.mean_rel_dev_dp, "loo_mean_rel_dev_pbr_pct": cal.loo_mean_rel_dev_pbr,
            "loo_mean_rel_dev_dp_pct": cal.loo_mean_rel_dev_dp,
            "residuals": cal.residuals, "loo": cal.loo, "loo_folds": cal.loo_folds, "loo_unmoved_folds": cal.loo_unmoved,
            "n_particles": args.particles,
            "runtime_s": time.perf_counter() - t0,
            "eval_particles": cal.eval_particles, "eval_seeds": cal.eval_seeds,
            "provenance": provenance("predictor calibrate", inputs={"schemes": Path(args.schemes),
                                     "material": Path(args.material), "machine_functions": Path(args.machine_functions),
                                     **_rig_input(args.rig)}, seed=args.seed)})
    print("calibrated " + ", ".join(f"{k} = {v:.4g}" for k, v in cal.values.items()))
    print(f"mean relative deviation: breakage {cal.mean_rel_dev_pbr:.2f} %, pressure drop "
          f"{cal.mean_rel_dev_dp if cal.mean_rel_dev_dp is not None else float('nan'):.2f} %")
    if cal.loo_mean_rel_dev_pbr is not None:
        print(f"leave-one-out mean relative deviation: breakage {cal.loo_mean_rel_dev_pbr:.2f} %, pressure drop "
              f"{cal.loo_mean_rel_dev_dp if cal.loo_mean_rel_dev_dp is not None else float('nan'):.2f} %")
        if cal.loo_unmoved:
            print(f"WARNING: leave-one-out folds {', '.join(cal.loo_unmoved)} did not move off their starts: their "
                  "predictions are in-sample, and the leave-one-out figures above are not out-of-sample", file=sys.stderr)
    print(f"wrote {args.out}/calibration.json, residuals.csv, material_calibrated.toml")
    return 0


def _rig_input(rig: str) -> dict:
    """The rig file (feed velocity ratio, line pressure fraction, elbow position) as a provenance input."""
    from .rigs import rig_toml

    return {"rig": rig_toml(rig)} if rig_toml(rig).is_file() else {}


RIG_DEFAULTS = {"gangue_elbow": ("data/materials/gangue.toml", "data/machine_functions/gangue_elbow.json")}


def validate_cli(args) -> int:
    from .machine_functions import load_machine_functions
    from .material import load_material
    from .provenance import atomic_output_dir, provenance, write_json_atomic

    t0 = time.perf_counter()
    schemes = read_schemes(args.schemes)
    root = Path(__file__).resolve().parents[1]
    dm, dmf = RIG_DEFAULTS.get(args.rig, (None, None))
    mat_path = Path(args.material) if args.material else (root / dm if dm else None)
    mf_path = Path(args.machine_functions) if args.machine_functions else (root / dmf if dmf else None)
    if mat_path is None or mf_path is None:
        raise InputError("<command line>", "rig", args.rig, "known rigs: " + ", ".join(RIG_DEFAULTS))
    material = load_material(mat_path)
    mf = load_machine_functions(mf_path)
    sff = material.solids_friction_factor
    rows = map_threads(lambda s: _row(s, predict_scheme(args.rig, s, material, mf, n_particles=args.particles,
                                                        seeds=scheme_seeds(s, [args.seed, args.seed + 1]),
                                                        solids_friction_factor=sff)),
                       schemes)
    seeds = [args.seed, args.seed + 1]
    with atomic_output_dir(Path(args.out)) as tmp:
        write_predictions_csv(tmp / "predictions.csv", rows)
        # the same rows with the provenance of the run (a CSV has no place for it)
        write_json_atomic(tmp / "predictions.json", {
            "format_version": 1, "kind": "predictions", "rig": args.rig, "n_particles": args.particles, "seeds": seeds,
            "solids_friction_factor": sff, "mean_rel_dev_pbr_pct": _mrd(rows, "pbr"), "mean_rel_dev_dp_pct": _mrd(rows, "dp"),
            "rows": rows, "runtime_s": time.perf_counter() - t0,
            "provenance": provenance("predictor validate", inputs={"schemes": Path(args.schemes), "material": mat_path,
                                                                  "machine_functions": mf_path, **_rig_input(args.rig)},
                                     seed=args.seed)})
    outside = [r for r in rows if r["regime"]]
    if outside:
        print("warning: outside the dilute-phase regime the model holds for (predictions there are unreliable, "
              "column regime of predictions.csv): " + ", ".join(
                  f"scheme {r['scheme']} ({r['regime']}; gas / pick-up velocity {r['u_over_pickup']:.2f})"
                  if r["u_over_pickup"] is not None else f"scheme {r['scheme']} ({r['regime']})" for r in outside),
              file=sys.stderr)
    mrd_b, mrd_p = _mrd(rows, "pbr"), _mrd(rows, "dp")
    if mrd_b is not None:
        print(f"mean relative deviation of breakage rate: {mrd_b:.2f} %")
    if mrd_p is not None:
        print(f"mean relative deviation of pressure drop: {mrd_p:.2f} %")
    print(f"wrote {args.out}/predictions.csv")
    return 0
