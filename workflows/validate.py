"""`make validate`: run the predictor on every shipped validation set and write docs/validation.md.

For the gangue elbow rig it predicts the 12 published schemes with the calibrated material
and the rig's machine functions, reports the deviations (and, when `make calibrate` has run,
the leave-one-out deviations), and reproduces the paper's range analysis from predictor runs
of a full L16 orthogonal design: which factor matters most for breakage and for pressure drop.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from predictor.regime import PICKUP_DESIGN_MARGIN

REPO = Path(__file__).resolve().parents[1]

# Standard L16(4^5) orthogonal array (levels 0-3), first four columns: every pair of factors
# meets every pair of levels exactly once.
L16 = np.array([[0, 0, 0, 0], [0, 1, 1, 1], [0, 2, 2, 2], [0, 3, 3, 3],
                [1, 0, 1, 2], [1, 1, 0, 3], [1, 2, 3, 0], [1, 3, 2, 1],
                [2, 0, 2, 3], [2, 1, 3, 2], [2, 2, 0, 1], [2, 3, 1, 0],
                [3, 0, 3, 1], [3, 1, 2, 0], [3, 2, 1, 3], [3, 3, 0, 2]])
GANGUE_LEVELS = {"alpha_deg": [90.0, 120.0, 135.0, 150.0],
                 "d_mm": [(7.0, 9.0), (9.0, 11.0), (11.0, 13.0), (13.0, 15.0)],
                 "va_mps": [20.0, 25.0, 30.0, 35.0], "pa_mpa": [0.4, 0.6, 0.8, 1.0]}


def range_analysis(rows: list[dict], response: str) -> dict:
    """Taguchi range analysis: mean response per level of each factor, range R = max - min."""
    out = {}
    for f in ("alpha_deg", "d_lo_mm", "va_mps", "pa_mpa"):
        levels = sorted({r[f] for r in rows})
        means = [float(np.mean([r[response] for r in rows if r[f] == lv])) for lv in levels]
        out[f] = {"levels": levels, "means": means, "range": max(means) - min(means)}
    order = sorted(out, key=lambda k: -out[k]["range"])
    return {"factors": out, "ranking": order}


def measured_ranges(yardstick: dict | None) -> dict | None:
    """Range of each factor's linear main effect over the design's levels, |b| (max level - min level),
    from the regression on the measured schemes: what the range analysis of a full L16 design would give
    if the data followed that regression (for a balanced design the range of the level means of a linear
    effect is exactly this), to set beside the predictor's range analysis."""
    if yardstick is None:
        return None
    span = {"alpha_deg": max(GANGUE_LEVELS["alpha_deg"]) - min(GANGUE_LEVELS["alpha_deg"]),
            "d_lo_mm": np.mean(GANGUE_LEVELS["d_mm"][-1]) - np.mean(GANGUE_LEVELS["d_mm"][0]),
            "va_mps": max(GANGUE_LEVELS["va_mps"]) - min(GANGUE_LEVELS["va_mps"]),
            "pa_mpa": max(GANGUE_LEVELS["pa_mpa"]) - min(GANGUE_LEVELS["pa_mpa"])}
    b = dict(zip(("alpha_deg", "d_lo_mm", "va_mps", "pa_mpa"), yardstick["coefficients"][1:]))
    ranges = {f: float(abs(b[f]) * span[f]) for f in span}
    out = {"factors": {f: {"range": ranges[f], "sign": float(np.sign(b[f]))} for f in span},
           "ranking": sorted(ranges, key=lambda k: -ranges[k])}
    if yardstick.get("standard_errors") is not None and yardstick.get("dof", 0) > 0:
        from scipy.stats import t as student_t

        q = float(student_t.ppf(0.975, yardstick["dof"]))
        se = dict(zip(("alpha_deg", "d_lo_mm", "va_mps", "pa_mpa"), yardstick["standard_errors"][1:]))
        for f in span:
            out["factors"][f]["ci95"] = range_interval(b[f] * span[f], q * se[f] * span[f])
    return out


def range_interval(effect: float, half_width: float) -> list[float]:
    """95 % interval of a range |e| from the interval e +- h of the signed effect e (Student t on the
    regression's degrees of freedom): [0, max(|e-h|, |e+h|)] when e +- h straddles 0 (the data cannot
    tell the effect from none), else [min(|e-h|, |e+h|), max(...)]."""
    lo, hi = effect - half_width, effect + half_width
    if lo <= 0.0 <= hi:
        return [0.0, float(max(-lo, hi))]
    return sorted([float(abs(lo)), float(abs(hi))])


def regression_yardstick(rows: list[dict], measured: str) -> dict | None:
    """Linear main-effects regression y = b0 + b1 alpha + b2 d + b3 va + b4 Pa on the measured rows (least squares),
    its mean relative deviation and its leave-one-out one: how well a linear description of the four factors
    predicts an unseen scheme, a measure of the data's scatter (a yardstick for the physics model, not a model of ours). None with fewer than 7 measured rows (2 degrees of freedom left)."""
    data = [r for r in rows if r.get(measured) is not None]
    if len(data) < 7:
        return None
    X = np.array([[1.0, r["alpha_deg"], 0.5 * (r["d_lo_mm"] + r["d_hi_mm"]), r["va_mps"], r["pa_mpa"]] for r in data])
    y = np.array([r[measured] for r in data], float)
    coef = np.linalg.lstsq(X, y, rcond=None)[0]
    # standard errors of the coefficients: s^2 (X^T X)^-1 with s^2 = RSS / (n - 5) (ordinary least squares)
    dof = len(y) - X.shape[1]
    s2 = float(np.sum((y - X @ coef) ** 2) / dof)
    se = np.sqrt(np.diag(s2 * np.linalg.pinv(X.T @ X)))
    loo = []
    for i in range(len(y)):
        keep = np.arange(len(y)) != i
        loo.append(float(X[i] @ np.linalg.lstsq(X[keep], y[keep], rcond=None)[0]))
    return {"terms": ["1", "alpha_deg", "d_mid_mm", "va_mps", "pa_mpa"], "coefficients": coef.tolist(),
            "standard_errors": se.tolist(), "dof": dof,
            "mean_rel_dev_pct": float(100.0 * np.mean(np.abs(X @ coef - y) / y)),
            "loo_mean_rel_dev_pct": float(100.0 * np.mean(np.abs(np.array(loo) - y) / y))}


def gangue_l16(material, mf, n_particles: int, seed: int) -> list[dict]:
    from predictor.calibrate import predict_scheme, scheme_seeds
    from predictor.rigs import Scheme

    from predictor.forecast import map_threads

    def one(s):
        pred = predict_scheme("gangue_elbow", s, material, mf, n_particles=n_particles,
                              seeds=scheme_seeds(s, [seed, seed + 1]),
                              solids_friction_factor=material.solids_friction_factor)
        return {"scheme": s.scheme, "alpha_deg": s.alpha_deg, "d_lo_mm": s.d_lo_mm, "va_mps": s.va_mps,
                "pa_mpa": s.pa_mpa, **{k: pred[k] for k in ("pred_pbr_pct", "pred_dp_kpa")}}
    return map_threads(one, [Scheme(f"L{i + 1}", GANGUE_LEVELS["alpha_deg"][a], *GANGUE_LEVELS["d_mm"][d],
                                    GANGUE_LEVELS["va_mps"][v], GANGUE_LEVELS["pa_mpa"][p], None, None)
                             for i, (a, d, v, p) in enumerate(L16)])


def parity_plot(path: Path, rows: list[dict], loo: list[dict] | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
    for ax, key, unit in ((axes[0], "pbr", "breakage rate (%)"), (axes[1], "dp", "pressure drop (kPa)")):
        meas = np.array([r[f"{key}_pct" if key == "pbr" else "dp_kpa"] for r in rows], dtype=float)
        pred = np.array([r[f"pred_{key}_pct" if key == "pbr" else "pred_dp_kpa"] for r in rows], dtype=float)
        ratio = np.array([np.nan if r.get("u_over_pickup") is None else r["u_over_pickup"] for r in rows], dtype=float)
        near = ratio < PICKUP_DESIGN_MARGIN
        ax.plot(meas[~near], pred[~near], "o", label=f"calibrated on all {len(rows)}"
                + (f", gas > {PICKUP_DESIGN_MARGIN:g} x pick-up velocity" if near.any() else ""))
        if near.any():  # within Mills' 20 % design margin above pick-up: the dilute-phase model's edge
            ax.plot(meas[near], pred[near], "o", mfc="none", color="C0",
                    label=f"calibrated on all {len(rows)}, gas < {PICKUP_DESIGN_MARGIN:g} x pick-up velocity")
        if key == "dp":
            for r, x, y in zip(rows, meas, pred):
                ax.annotate(str(r["scheme"]), (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
        if loo:
            m2 = np.array([r["pbr_pct" if key == "pbr" else "dp_kpa"] for r in loo], dtype=float)
            p2 = np.array([r["pred_pbr_pct" if key == "pbr" else "pred_dp_kpa"] for r in loo], dtype=float)
            ax.plot(m2, p2, "x", color="C3", label="leave-one-out")
        lim = [0, 1.15 * np.nanmax(np.r_[meas, pred])]
        ax.plot(lim, lim, "k-", lw=0.8)
        from workflows.targets import VALIDATION_AIMS

        aim = next(lim for _, _, lim, k in VALIDATION_AIMS if k == key)   # the aim's band (targets.py)
        for f in (1.0 - aim / 100.0, 1.0 + aim / 100.0):
            ax.plot(lim, [f * lim[0], f * lim[1]], "k:", lw=0.6)
        ax.set_xlim(lim)
        ax.set_ylim(lim)
        ax.set_xlabel(f"measured {unit}")
        ax.set_ylabel(f"predicted {unit}")
        ax.legend()
    fig.suptitle("Gangue elbow rig (Zhang, Chen & Ji 2025): predictor against the 12 published schemes")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(REPO / "docs"))
    ap.add_argument("--bench", default=str(REPO / "bench/results"))
    ap.add_argument("--particles", type=int, default=16000,
                    help="particles per scheme and seed (2 seeds); Monte Carlo error of the mean deviation ~0.2 %%-points")
    ap.add_argument("--seed", type=int, default=10, help="first of the 2 seeds (apart from the calibration seeds 0-2)")
    a = ap.parse_args(argv)

    from predictor.calibrate import _mrd, _row, predict_scheme, scheme_seeds
    from predictor.forecast import map_threads
    from predictor.machine_functions import load_machine_functions
    from predictor.material import load_material
    from predictor.provenance import provenance, write_json_atomic, write_text_atomic
    from predictor.rigs import read_schemes, rig_toml

    t0 = time.perf_counter()
    val = REPO / "data/validation/gangue_elbow"
    mat_path = REPO / "data/materials/gangue.toml"
    mf_path = REPO / "data/machine_functions/gangue_elbow.json"
    if not mf_path.exists():
        mf_path = REPO / "data/machine_functions/demo_synthetic.json"
    material, mf = load_material(mat_path), load_machine_functions(mf_path)
    schemes = read_schemes(val / "schemes.csv")
    rows = map_threads(lambda s: _row(s, predict_scheme("gangue_elbow", s, material, mf, n_particles=a.particles,
                                                        seeds=scheme_seeds(s, [a.seed, a.seed + 1]),
                                                        solids_friction_factor=material.solids_friction_factor)),
                       schemes)
    cal_file = val / "calibration" / "calibration.json"
    cal = json.loads(cal_file.read_text()) if cal_file.exists() else None
    loo = cal.get("loo") if cal else None
    l16 = gangue_l16(material, mf, a.particles, a.seed)
    ra_b, ra_p = range_analysis(l16, "pred_pbr_pct"), range_analysis(l16, "pred_dp_kpa")

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    parity_plot(out / "validation_gangue.png", rows, loo)
    yard = {"breakage": regression_yardstick(rows, "pbr_pct"), "pressure_drop": regression_yardstick(rows, "dp_kpa")}
    result = {"format_version": 1, "kind": "validation", "set": "gangue_elbow", "machine_functions": mf_path.name,
              "machine_functions_synthetic": mf.synthetic, "material": mat_path.name,
              "entry_length_m": mf.entry_length_m(), "post_bend_particle_length_m": mf.post_bend_particle_length_m(),
              "wall_roughness_deg": float(mf.wall_roughness_deg),
              "wall_roughness_relative": float(getattr(mf, "wall_roughness_relative", 0.0)),
              "n_particles": a.particles, "rows": rows,
              "mean_rel_dev_pbr_pct": _mrd(rows, "pbr"), "mean_rel_dev_dp_pct": _mrd(rows, "dp"),
              "loo_mean_rel_dev_pbr_pct": cal.get("loo_mean_rel_dev_pbr_pct") if cal else None,
              "loo_mean_rel_dev_dp_pct": cal.get("loo_mean_rel_dev_dp_pct") if cal else None,
              "regression_yardstick": yard,
              "range_analysis": {"breakage": ra_b, "pressure_drop": ra_p}, "l16": l16,
              "measured_ranges": {k: measured_ranges(v) for k, v in yard.items()},
              "pickup_deviation": pickup_deviation(rows), "terminal_velocity": terminal_velocity(material, rows),
              "fitted_size_range_mm": ([1e3 * v for v in mf.fitted_range["d_m"]] if "d_m" in mf.fitted_range else None),
              "pickup_deviation_loo": pickup_deviation(_with_pickup_ratio(loo, rows)) if loo else None,
              "runtime_s": time.perf_counter() - t0,
              "provenance": provenance("workflows.validate", inputs={"schemes": val / "schemes.csv",
                                       "material": mat_path, "machine_functions": mf_path,
                                       "rig": rig_toml("gangue_elbow")}, seed=a.seed)}
    from workflows.targets import update_readme, validation_targets

    result["targets"] = validation_targets(result)   # goal, value, met of each aim, from the figures above
    write_json_atomic(Path(a.bench) / "validation.json", result)
    write_text_atomic(out / "validation.md", render_markdown(result, cal))
    from workflows.flow_validation import run_all as run_flow_validation

    run_flow_validation(out, Path(a.bench))   # the 1D flow on published flow data: docs/flow_validation.md (issue 19)
    if Path(a.bench).resolve() == (REPO / "bench/results").resolve():   # the README quotes the committed results
        update_readme(REPO / "README.md", Path(a.bench))
    print(f"breakage MRD {result['mean_rel_dev_pbr_pct']:.2f} %, pressure drop MRD {result['mean_rel_dev_dp_pct']:.2f} %; "
          f"wrote {out / 'validation.md'}")
    return 0


# Earlier findings that this run does not recompute: named here without their figures, which
# describe those runs, not the present calibration (they are in the committed page of that time).
EARLIER_RECORD = "decf01a"


def _target(r: dict, key: str) -> dict:
    """The validation target `key`, judged from the numbers in ``r`` (workflows/targets.py holds the aims)."""
    from workflows.targets import validation_targets

    return next(t for t in validation_targets(r) if t["key"] == key)


def _judged(t: dict) -> str:
    """The figure, its basis and the aim, then the verdict ('met', 'missed' or 'not measured') judged from them."""
    from workflows.targets import verdict

    if t["value"] is None:
        return f"aim {t['goal']}, not measured"
    return f"{t['value']:.2f} % ({t['basis'].split(' (')[0]}) against the aim {t['goal']}: {verdict(t)}"


def _aims_sentence(r: dict) -> str:
    tb, tp = _target(r, "validation_breakage_rate"), _target(r, "validation_pressure_drop")
    missed = [n for n, t in (("breakage rate", tb), ("pressure drop", tp)) if t["met"] is False]
    return (f"Aims (`targets` in validation.json), judged on schemes the calibration did not see: breakage rate "
            f"{_judged(tb)}; pressure drop {_judged(tp)}. "
            + (f"Missed: {' and '.join(missed)}." if missed else "Both aims met." if tb["met"] and tp["met"] else ""))


def terminal_velocity(material, rows: list[dict]) -> dict | None:
    """Terminal velocity of the largest size class's mid size with the material's density and sphericity,
    in air at 20 C and 1 atm (a denser line gas gives a lower one): to set beside the gas velocity."""
    from predictor.drag import terminal_velocity_mps
    from predictor.layout import R_AIR_JPKGK, air_viscosity_Pas

    if not rows:
        return None
    d_mm = max(0.5 * (x["d_lo_mm"] + x["d_hi_mm"]) for x in rows)
    rho_g = 101325.0 / (R_AIR_JPKGK * 293.15)
    return {"d_mm": d_mm, "rho_g_kgpm3": rho_g, "sphericity": material.sphericity,
            "u_t_mps": terminal_velocity_mps(d_mm * 1e-3, material.density_kgpm3, rho_g, air_viscosity_Pas(293.15),
                                             material.sphericity)}


def _pressure_drop_gap(r: dict, yp: dict | None) -> list[str]:
    """Known-gap lines on the pressure drop, each figure from the rows: where it misses, what was tried,
    whether the data's own scatter allows the aim."""
    rows = r["rows"]
    t = _target(r, "validation_pressure_drop")
    from workflows.targets import verdict

    v = verdict(t)
    out = [f"- Pressure drop: {_judged(t)}" + (". What is known:" if v != "met" else ". Where it deviates most:")]
    out.append("  - Reading of the air pressure: Pa is taken as a supply pressure of which a calibrated fraction beta "
               "acts in the line (`line_gauge_fraction_of_pa`); reading it as the line pressure itself (beta = 1) was "
               f"tried earlier and gave the larger deviation (figure: `git show {EARLIER_RECORD}:docs/validation.md`; "
               "not recomputed here).")
    dev = [x for x in rows if x.get("dev_dp_pct") is not None]
    worst = sorted(dev, key=lambda x: -abs(x["dev_dp_pct"]))[:3]
    if worst:
        margin = PICKUP_DESIGN_MARGIN
        near = [x for x in worst if x.get("u_over_pickup") is not None and x["u_over_pickup"] < margin]
        desc = "; ".join(f"{x['scheme']} ({x['d_lo_mm']:g}-{x['d_hi_mm']:g} mm, {x['va_mps']:g} m/s: "
                         f"{x['dev_dp_pct']:+.0f} %" + (f", u / U_pu {x['u_over_pickup']:.2f}" if x.get("u_over_pickup")
                                                        is not None else "") + ")" for x in worst)
        line = (f"  - Where it misses most: schemes {desc}. {len(near)} of these {len(worst)} have the gas within "
                f"{100 * (margin - 1):.0f} % of pick-up somewhere on the line (column u / U_pu)")
        tv = r.get("terminal_velocity")
        if tv:
            slower = [x for x in worst if x["va_mps"] < tv["u_t_mps"]]
            line += (f"; the terminal velocity of {tv['d_mm']:g} mm particles (the largest class; sphericity "
                     f"{tv['sphericity']:g}, air at {tv['rho_g_kgpm3']:.2f} kg/m3) is {tv['u_t_mps']:.1f} m/s, "
                     + (f"above the air velocity of {len(slower)} of them" if slower else
                        "below the air velocity of each of them"))
        line += "."
        if near and len(near) == len(worst):
            line += (" Near pick-up the particles are no longer fully suspended (they bounce and slide along the pipe "
                     "bottom), a regime the dilute 1D model does not contain.")
        out.append(line)
    out.append("  - Tried earlier and not adopted (each refitting the pressure-drop values, with the earlier fitted "
               "solids friction multiplier): a Coulomb sliding friction and Siegel's suspension work, a pick-up length "
               "upstream of the first transmitter instead of a fixed feed velocity ratio, the unpublished elbow "
               "position (rig README, \"Elbow position\"), a solids friction with a fitted terminal-velocity term, a "
               "robust soft-L1 loss, the feed as a fraction of the friction-limited velocity. Their figures describe "
               f"those runs, not this one, and are not recomputed here (`git show {EARLIER_RECORD}:docs/validation.md`).")
    meas = [x for x in rows if x.get("dp_kpa") is not None]
    pairs = [(max(a["dp_kpa"], b["dp_kpa"]) / min(a["dp_kpa"], b["dp_kpa"]), a, b)
             for i, a in enumerate(meas) for b in meas[i + 1:] if a["va_mps"] == b["va_mps"]]
    scatter = []
    if pairs:
        q, a, b = max(pairs, key=lambda p: p[0])
        scatter.append(f"at equal air velocity the measured pressure drops differ by up to {100 * (q - 1):.0f} % "
                       f"(schemes {a['scheme']} and {b['scheme']}, {a['va_mps']:g} m/s: {a['d_lo_mm']:g}-{a['d_hi_mm']:g} "
                       f"against {b['d_lo_mm']:g}-{b['d_hi_mm']:g} mm, {a['pa_mpa']:g} against {b['pa_mpa']:g} MPa, "
                       f"{a['dp_kpa']:.2f} against {b['dp_kpa']:.2f} kPa)")
    if yp:
        c = yp["coefficients"]
        res = [(100.0 * ((c[0] + c[1] * x["alpha_deg"] + c[2] * 0.5 * (x["d_lo_mm"] + x["d_hi_mm"]) + c[3] * x["va_mps"]
                          + c[4] * x["pa_mpa"]) / x["dp_kpa"] - 1.0), x["scheme"]) for x in meas]
        hi, lo = max(res), min(res)
        scatter.append(f"the regression yardstick, fitted on all {len(meas)}, misses scheme {hi[1]} by {hi[0]:+.0f} % and "
                       f"scheme {lo[1]} by {lo[0]:+.0f} %, and predicts unseen schemes to {yp['loo_mean_rel_dev_pct']:.1f} % "
                       f"(fitted: {yp['mean_rel_dev_pct']:.1f} %)")
    if scatter:
        reach = None
        if yp and t["limit"] is not None:
            gap = (t["value"] is not None and t["value"] > yp["loo_mean_rel_dev_pct"])
            reach = (f"a linear description of the four factors does not reach {t['goal']} on unseen schemes from "
                     "these data either; "
                     + ("the physics model's gap to the yardstick is the part better flow physics could still close"
                        if gap else "the predictor is within the yardstick's figure")
                     if yp["loo_mean_rel_dev_pct"] > t["limit"] else
                     f"a linear description of the four factors reaches {t['goal']} on unseen schemes, so the data's "
                     "scatter does not explain the predictor's miss")
        out.append("  - The data's own scatter: " + "; ".join(scatter) + (f": {reach}." if reach else "."))
    if v != "met":
        out.append("  - What would settle it: the rig's transmitter and elbow positions, its bend radius, or more "
                   "schemes near pick-up; a model of non-suspended (strand or sliding-bed) flow with a measured "
                   "switch-over.")
    return out


def _loo_sentence(cal: dict | None) -> str | None:
    """What the leave-one-out folds did, from the fold results in calibration.json: the starts and whether
    each fold's optimiser moved (``loo_folds``, when recorded), and how far each fold's parameters lie from
    the all-schemes values (``loo``'s per-fold ``calibrated``). None when the file holds neither."""
    if not cal:
        return None
    vals = cal.get("values") or {}
    parts = []
    folds = cal.get("loo_folds") or []
    if folds:
        starts = sorted({f["n_starts"] for f in folds if f.get("n_starts") is not None})
        moved = [f for f in folds if f.get("moved") is True]
        unmoved = [str(f.get("scheme")) for f in folds if f.get("moved") is False]
        if starts:
            parts.append(f"each of the {len(folds)} folds searched from {' or '.join(str(s) for s in starts)} "
                         f"start{'s' if starts != [1] else ''}")
        if any("moved" in f for f in folds):
            parts.append(f"the optimiser moved off its start in {len(moved)} of {len(folds)} folds"
                         + (f" (not in scheme{'s' if len(unmoved) > 1 else ''} {', '.join(unmoved)}: those folds give "
                            "in-sample values)" if unmoved else ""))
    loo = cal.get("loo") or []
    moves = []
    for name, label in (("strength_F50_N", "the strength F50"), ("outlet_impact_velocity_ratio", "the cyclone ratio")):
        if vals.get(name):
            rel = [100.0 * (x["calibrated"][name] / vals[name] - 1.0) for x in loo if name in (x.get("calibrated") or {})]
            if rel:
                moves.append(f"{label} {min(rel):+.0f} % to {max(rel):+.0f} %")
    if moves:
        parts.append("the folds' values lie from the all-schemes ones by " + " and ".join(moves))
    if not parts:
        return None
    return "  - Leave-one-out (calibration.json): " + "; ".join(parts) + "."


def _roughness_sentence(r: dict) -> str:
    """Where the sweep's wall roughness comes from, read off the machine functions' record: with a
    part proportional to the incidence angle it is the particle shape's (measured on clumps), a
    constant alone is the effective value chosen on the schemes."""
    s0, k = r.get("wall_roughness_deg") or 0.0, r.get("wall_roughness_relative") or 0.0
    if k > 0.0:
        return (f"The CFD-DEM wall roughness ({s0:g} deg + {k:g} x the incidence angle) is measured from the particle "
                "shape (LIGGGHTS clumps of the material's sphericity: bench/results/shape_roughness.json, "
                "shape_travel.json), not chosen on the schemes. Reasons and figures: "
                "data/validation/gangue_elbow/README.md, \"Wall roughness\".")
    if s0 > 0.0:
        return (f"The CFD-DEM wall roughness of the sweep ({s0:g} deg, an effective value for the irregular gangue) was "
                "chosen on them too. Reasons and figures: data/validation/gangue_elbow/README.md, \"Wall roughness\".")
    return "The CFD-DEM walls are smooth (no roughness)."


def _breakage_gap(cal: dict | None, r: dict) -> list[str]:
    """Known-gap lines on the breakage model: cyclone, straight laws, unpublished choices, refits, sizes."""
    rows, entry_m, pb_pp_m = r["rows"], r.get("entry_length_m"), r.get("post_bend_particle_length_m")
    vals = (cal or {}).get("values") or {}
    ratio = vals.get("outlet_impact_velocity_ratio")
    t = _target(r, "validation_breakage_rate")
    out = [f"- Breakage: {_judged(t)}; what the figure rests on:"]
    if ratio:
        out.append(f"  - Cyclone: the calibrated impact on its body is {ratio:.2f} of the outlet particle speed (a "
                   "glancing hit, as in a tangential inlet).")
    else:
        out.append("  - Cyclone: the line ends in one; its body impact is left out (`outlet_impact_velocity_ratio` = 0; "
                   "why, and what other ratios did: the rig's README).")
    laws = ""
    if entry_m:
        laws += (f"The first {entry_m:g} m of the line (in the feed straight before the elbow) follows the entry laws "
                 "of the machine functions (format 5: the sweep's feed straights), the rest of the straights the "
                 "developed straight laws. ")
    laws += ("Wall impacts in the straight after the elbow follow the fitted post-bend law (impacts decaying with "
             "the distance from the bend exit, over and above the straight rate); ")
    if pb_pp_m:
        laws += (f"its particle-particle impacts over the first {pb_pp_m:g} m follow the post-bend pp laws (segment kind "
                 "post_bend; why these laws: the rig's README, \"Straight laws\").")
    else:
        laws += "its particle-particle impacts follow the straight's own pp law (see the rig's README)."
    out.append("  - Straight laws: " + laws)
    gentle = [x["dev_pbr_pct"] for x in rows if x.get("alpha_deg") == max(x_["alpha_deg"] for x_ in rows)
              and x.get("dev_pbr_pct") is not None]
    if gentle:
        out.append(f"  - Choices made on these {len(rows)} schemes, outside the leave-one-out figure: the bend radius, not "
                   "published (R/D 1; the elbow angle's effect rests on it, and the "
                   f"{max(x_['alpha_deg'] for x_ in rows):g} deg schemes deviate by {min(gentle):+.0f} % to "
                   f"{max(gentle):+.0f} %)" + (", and the post-bend particle-particle laws (the best-calibrating of the "
                   "straight-law variants on these schemes; the rig's README, \"Straight laws\")" if pb_pp_m else "")
                   + ". " + _roughness_sentence(r))
    loo_line = _loo_sentence(cal)
    if loo_line:
        out.append(loo_line)
    fr = r.get("fitted_size_range_mm")
    if fr:
        above = [x["scheme"] for x in rows if x["d_hi_mm"] > fr[1] + 1e-9]
        if above:
            out.append(f"  - Sizes above {fr[1]:g} mm ({len(above)} of the {len(rows)} schemes) are outside the fitted "
                       f"CFD-DEM range ({fr[0]:g}-{fr[1]:g} mm: larger particles cannot meet the unresolved-coupling cell "
                       "rule in the bend of the rig's pipe) and are extrapolated.")
        else:
            out.append(f"  - Every scheme's sizes lie inside the fitted CFD-DEM range ({fr[0]:g}-{fr[1]:g} mm).")
    return out


def pickup_deviation(rows: list[dict], below: float = PICKUP_DESIGN_MARGIN) -> dict | None:
    """Pressure-drop deviations of the schemes whose gas velocity comes within ``below`` times the
    pick-up velocity somewhere on the line (the last 20 % above it: Mills' design margin above the
    minimum conveying velocity for suspension flow) and of the others: is the misfit where the dilute-phase model reaches its edge?"""
    data = [x for x in rows if x.get("u_over_pickup") is not None and x.get("dev_dp_pct") is not None]
    if not data:
        return None
    near = [x for x in data if x["u_over_pickup"] < below]
    far = [x for x in data if x["u_over_pickup"] >= below]

    def mrd(xs):
        return float(np.mean([abs(x["dev_dp_pct"]) for x in xs])) if xs else None
    return {"margin": below, "near_schemes": [x["scheme"] for x in near], "near_mean_rel_dev_dp_pct": mrd(near),
            "far_schemes": [x["scheme"] for x in far], "far_mean_rel_dev_dp_pct": mrd(far)}


def _with_pickup_ratio(loo: list[dict], rows: list[dict]) -> list[dict]:
    """Leave-one-out rows with the all-schemes calibration's pick-up ratio of the same scheme (the split
    stays the same; the held-out calibrations move beta, hence the ratio, a little)."""
    ratio = {x["scheme"]: x.get("u_over_pickup") for x in rows}
    return [{**x, "u_over_pickup": ratio.get(x["scheme"])} for x in loo]


def _pickup_paragraph(rows: list[dict], pdv: dict | None, pdv_loo: dict | None = None) -> list[str]:
    if not pdv:
        return []
    text = ("`u / U_pu`: the smallest ratio along the line of the gas velocity to the pick-up velocity of the "
            "scheme's particles (the predictor's regime check: Kalman et al. 2005 with the rig's sphericity, at the "
            "calibrated line pressure; in brackets the checks that fail, listed also in the `regime` column of "
            "`predictor validate`'s predictions.csv).")
    if pdv["near_schemes"] and pdv["far_schemes"]:
        more = pdv["near_mean_rel_dev_dp_pct"] > pdv["far_mean_rel_dev_dp_pct"]
        text += (f" The pressure drop deviates {'more' if more else 'less'} where the gas comes within "
                 f"{100 * (pdv['margin'] - 1):.0f} % of pick-up "
                 f"(Mills' design margin of about 20 % above the minimum conveying velocity, here the pick-up velocity): schemes {', '.join(pdv['near_schemes'])} deviate by "
                 f"{pdv['near_mean_rel_dev_dp_pct']:.1f} % on average, the other {len(pdv['far_schemes'])} by "
                 f"{pdv['far_mean_rel_dev_dp_pct']:.1f} %"
                 + (f" (leave-one-out: {pdv_loo['near_mean_rel_dev_dp_pct']:.1f} % and {pdv_loo['far_mean_rel_dev_dp_pct']:.1f} %)"
                    if pdv_loo and pdv_loo["near_schemes"] == pdv["near_schemes"] else "")
                 + (". Near pick-up the particles are no longer fully suspended, the edge of the dilute-phase model."
                    if more else ".")
                 + " The figures are for reading, not a calibration rule: the pick-up "
                 "ratio rises with the gas density, i.e. with the unpublished line pressure (beta) that the pressure "
                 "drops calibrate, so which schemes are near pick-up moves with the calibration itself (one-off fits without them: "
                 "data/validation/gangue_elbow/README.md, \"Pressure drop near pick-up\").")
    return [text, ""]


def _interval_verdict(r: dict, mr: dict, names: dict) -> list[str]:
    """Which predicted ranges lie inside the data's 95 % intervals, and which measured effects differ from none."""
    out, dof = [], None
    for key, label in (("breakage", "breakage"), ("pressure_drop", "pressure drop")):
        m = mr.get(key)
        if not m or "ci95" not in next(iter(m["factors"].values())):
            continue
        dof = (r.get("regression_yardstick") or {}).get(key, {}).get("dof")
        inside, outside, clear = [], [], []
        for f in names:                    # the design's factor order, not the file's key order
            lo, hi = m["factors"][f]["ci95"]
            pred = r["range_analysis"][key]["factors"][f]["range"]
            (inside if lo <= pred <= hi else outside).append(f"{names[f]} ({pred:.2f})")
            if lo > 0:
                clear.append(names[f])
        out.append(f"{label.capitalize()}: predicted ranges inside the data's 95 % intervals: "
                   f"{', '.join(inside) or 'none'}; outside: {', '.join(outside) or 'none'}. Effects the measured schemes "
                   f"tell from none at 95 %: {', '.join(clear) or 'none'}.")
    if out:
        out += [f"(Intervals: Student t on the regression's {dof} degrees of freedom; with {dof + 5} schemes an order "
                "of two ranges whose intervals overlap is not established by the data.)", ""]
    return out


# What the paper reports (Zhang, Chen & Ji 2025): the full breakage order, and only the first factor of the
# pressure drop's; the predicted and the measured (regression) rankings are compared with these.
PAPER_RANKING = {"breakage": (["va_mps", "alpha_deg", "d_lo_mm", "pa_mpa"],
                              "air velocity > elbow angle > particle size, air pressure small"),
                 "pressure_drop": (["pa_mpa"], "air pressure largest")}


def _ranking_verdicts(r: dict, mr: dict, names: dict) -> list[str]:
    """The predicted ranking against the paper's and the regression's, each verdict from the rankings."""
    out = []
    for key, label in (("breakage", "breakage"), ("pressure_drop", "pressure drop")):
        pred = r["range_analysis"][key]["ranking"]
        meas = mr[key]["ranking"] if mr.get(key) else None
        paper, paper_text = PAPER_RANKING[key]
        same_paper = pred[:len(paper)] == paper
        line = (f"Predicted ranking for {label}: {' > '.join(names[k] for k in pred)}. Measured (regression): "
                + (" > ".join(names[k] for k in meas) if meas else "-") + f". Paper: {paper_text}. ")
        if len(paper) == 1:
            line += (f"The predictor ranks the {names[paper[0]]} first, as the paper" if same_paper else
                     f"The predictor does not reproduce the paper's order: it ranks the {names[paper[0]]} "
                     f"{_ordinal(pred.index(paper[0]) + 1)}, the {names[pred[0]]} first")
        else:
            line += ("The predictor reproduces the paper's order" if same_paper else
                     "The predictor does not reproduce the paper's order")
        line += "."
        if meas:
            line += (" The regression of the measured schemes ranks them the same way." if pred == meas else
                     " The regression of the measured schemes ranks them otherwise.")
        if not same_paper or (meas and pred != meas):
            f0 = {k: (r["range_analysis"][key]["factors"][k]["range"], mr[key]["factors"][k]["range"] if meas else None)
                  for k in pred}
            diff = [k for k in pred if meas and pred.index(k) != meas.index(k)]
            if diff:
                line += (" Ranges of the factors ranked differently, predictor against regression: "
                         + "; ".join(f"{names[k]} {f0[k][0]:.2f} against {f0[k][1]:.2f}" for k in diff)
                         + " (which of them the data contradict: the interval lines above).")
        out.append(line)
    return out


def _l16_label(r: dict) -> str:
    """How many of the L16 design's schemes are measured ones (closure) and how many lie between them."""
    key = ("alpha_deg", "d_lo_mm", "va_mps", "pa_mpa")
    seen = {tuple(float(x[k]) for k in key) for x in r["rows"]}
    l16 = r.get("l16") or []
    n_in = sum(1 for x in l16 if tuple(float(x[k]) for k in key) in seen)
    return (f"The design's {len(l16)} schemes: {n_in} are measured schemes the calibration saw (closure), "
            f"{len(l16) - n_in} combine the same levels otherwise (interpolation between calibrated conditions).")


def _ordinal(n: int) -> str:
    return {1: "first", 2: "second", 3: "third", 4: "fourth"}.get(n, f"{n}th")


def render_markdown(r: dict, cal: dict | None) -> str:
    names = {"alpha_deg": "elbow angle", "d_lo_mm": "particle size", "va_mps": "air velocity", "pa_mpa": "air pressure"}
    lines = ["# Validation", "", "Generated by `make validate` (workflows/validate.py); do not edit by hand.", "",
             "## Gangue elbow rig (Zhang, Chen & Ji 2025)", "",
             f"Machine functions: `{r['machine_functions']}`"
             + (" (**synthetic**: illustrative, not fitted)" if r["machine_functions_synthetic"] else " (fitted from CFD-DEM)")
             + f"; material `{r['material']}`; {r['n_particles']} particles x 2 seeds per scheme.", "",
             "Assumptions (bend radius, air pressure): `data/validation/gangue_elbow/README.md`.", "",
             "| scheme | alpha (deg) | d (mm) | va (m/s) | Pa (MPa) | P_br meas (%) | P_br pred (%) | dev (%) | dP meas (kPa) | dP pred (kPa) | dev (%) | u / U_pu |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in r["rows"]:
        up = x.get("u_over_pickup")
        lines.append(f"| {x['scheme']} | {x['alpha_deg']:g} | {x['d_lo_mm']:g}-{x['d_hi_mm']:g} | {x['va_mps']:g} | {x['pa_mpa']:g} | "
                     f"{x['pbr_pct']:.2f} | {x['pred_pbr_pct']:.2f} | {x['dev_pbr_pct']:+.1f} | {x['dp_kpa']:.2f} | "
                     f"{x['pred_dp_kpa']:.2f} | {x['dev_dp_pct']:+.1f} | "
                     + ("-" if up is None else f"{up:.2f}" + (f" ({x['regime']})" if x.get("regime") else "")) + " |")
    lines += ["", f"Mean relative deviation, calibrated on all {len(r['rows'])} schemes and compared on the same ones "
              f"(closure: the schemes the calibration saw): breakage rate **{r['mean_rel_dev_pbr_pct']:.2f} %**, pressure "
              f"drop **{r['mean_rel_dev_dp_pct']:.2f} %**.", "", _aims_sentence(r), ""]
    lines += _pickup_paragraph(r["rows"], r.get("pickup_deviation"), r.get("pickup_deviation_loo"))
    if cal:
        vals = cal.get("values") or {**cal.get("params", {}), "solids_friction_factor": cal.get("solids_friction_factor")}
        lines += ["Calibrated values (`make calibrate`): pressure drops first (flow model only), then breakage rates:", "",
                  f"| value | calibrated on all {len(r['rows'])} |", "|---|---|"]
        lines += [f"| `{k}` | {v:.4g} |" for k, v in vals.items() if v is not None]
        if "solids_friction_factor" not in vals and cal.get("solids_friction_factor") is not None:
            lines += [f"| `solids_friction_factor` | {cal['solids_friction_factor']:.4g} (not fitted: the published "
                      "Konno-Saito friction, which gives the CFD-DEM particle speed; rig README, \"Solids friction\") |"]
        lines += [""]
        if cal.get("loo_mean_rel_dev_pbr_pct") is not None:
            dp_loo = cal.get("loo_mean_rel_dev_dp_pct")
            lines += [f"Leave-one-out cross-validated mean relative deviation (generalization to schemes of the same rig: "
                      f"each scheme predicted by a calibration that did not see it; the figure the aims are judged on): breakage rate **{cal['loo_mean_rel_dev_pbr_pct']:.2f} %**"
                      + (f", pressure drop **{dp_loo:.2f} %**." if dp_loo is not None else "."), ""]
        else:
            lines += ["Leave-one-out: not run.", ""]
    else:
        lines += ["Calibration: not run yet (`make calibrate`).", ""]
    yb, yp = (r.get("regression_yardstick") or {}).get("breakage"), (r.get("regression_yardstick") or {}).get("pressure_drop")
    if yb and yp:
        lines += ["Yardstick: a linear regression of the measured values on the four factors (5 coefficients, "
                  "`regression_yardstick` in validation.json) shows how well a linear description of the four factors "
                  f"predicts an unseen scheme from these {len(r['rows'])}: a measure of the data's scatter, not a model of ours:", "",
                  "| mean relative deviation | predictor, calibrated (closure) | predictor, leave-one-out (generalization) | regression, fitted (closure) | regression, leave-one-out (generalization) |",
                  "|---|---|---|---|---|"]
        for label, y_, k in (("breakage rate", yb, "pbr"), ("pressure drop", yp, "dp")):
            loo_k = r.get(f"loo_mean_rel_dev_{k}_pct")
            lines.append(f"| {label} | {r[f'mean_rel_dev_{k}_pct']:.2f} % | "
                         + (f"{loo_k:.2f} %" if loo_k is not None else "not run")
                         + f" | {y_['mean_rel_dev_pct']:.2f} % | {y_['loo_mean_rel_dev_pct']:.2f} % |")
        lines += [""]
    lines += ["![parity](validation_gangue.png)", "", "## Range analysis (predictor runs of a full L16 design)", "",
              _l16_label(r), "",
              "Beside it, the same ranges from the measured schemes: the regression yardstick's main effects over "
              "the design's levels (`measured_ranges` in validation.json; the design's schemes are not all measured, "
              "so the data's own range analysis needs this regression).", "",
              "| factor | range of mean P_br (%), predictor | measured (regression) [95 % interval] | range of mean dP (kPa), "
              "predictor | measured (regression) [95 % interval] |", "|---|---|---|---|---|"]
    mr = r.get("measured_ranges") or {}

    def meas(k, f):
        m = mr.get(k)
        if not m:
            return "-"
        ci = m["factors"][f].get("ci95")
        return f"{m['factors'][f]['range']:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")
    for f in ("alpha_deg", "d_lo_mm", "va_mps", "pa_mpa"):
        lines.append(f"| {names[f]} | {r['range_analysis']['breakage']['factors'][f]['range']:.2f} | {meas('breakage', f)} | "
                     f"{r['range_analysis']['pressure_drop']['factors'][f]['range']:.2f} | {meas('pressure_drop', f)} |")
    lines += ["", *_interval_verdict(r, mr, names),
              *_ranking_verdicts(r, mr, names), "",
              *identifiability_section(), "",
              "## Known gaps", "",
              *_pressure_drop_gap(r, yp),
              *_breakage_gap(cal, r), ""]
    return "\n".join(lines)


IDENT = REPO / "bench" / "results" / "identifiability.json"
CAL_FILE = REPO / "data" / "validation" / "gangue_elbow" / "calibration" / "calibration.json"


def identifiability_section(ident: Path = IDENT, cal_file: Path = CAL_FILE) -> list[str]:
    """What the 12 breakage rates identify (workflows/identifiability.py), if it was computed for the
    shipped calibration (the hash of calibration.json it records); otherwise a line that says so."""
    from predictor.provenance import sha256_file

    head = ["## What the 12 breakage rates identify", ""]
    if not ident.is_file() or not cal_file.is_file():
        return head + ["Not computed (`python -m workflows.identifiability`)."]
    res = json.loads(ident.read_text())
    if (res.get("provenance") or {}).get("inputs_sha256", {}).get("calibration") != sha256_file(cal_file):
        return head + ["Not computed for the shipped calibration: `bench/results/identifiability.json` belongs to "
                       "another calibration.json (run `python -m workflows.identifiability`)."]
    names = res["names"]
    lines = head + [f"Local (Gauss-Newton) 95 % intervals of the calibrated strength parameters from the Jacobian of the "
                    f"calibration's own residuals ({res['n_residuals']} schemes, {res['n_particles']} particles, seed "
                    f"{res['seed']}; residual s.d. {100 * res['residual_sd']:.1f} %, which holds the Monte Carlo noise "
                    "and the model's misfit; `predictor/identifiability.py`, `bench/results/identifiability.json`). "
                    f"Rule: {res['rule']}.", "",
                    "| parameter | calibrated | 95 % interval | identified |", "|---|---|---|---|"]
    for n in names:
        q = res["params"][n]
        lines.append(f"| {n} | {q['value']:.4g} | {q['ci95'][0]:.4g}-{q['ci95'][1]:.4g} | "
                     f"{'yes' if q['identified'] else '**no**'} |")
    corr = np.array(res["correlation"])
    pairs = sorted(((abs(corr[i, j]), names[i], names[j], corr[i, j]) for i in range(len(names))
                    for j in range(i + 1, len(names))), reverse=True)
    w = res["weakest_combination"]
    lines += ["", f"Strongest correlation: {pairs[0][1]} and {pairs[0][2]}, {pairs[0][3]:+.2f}"
              + (" (the data fix mainly one combination of the two)" if pairs[0][0] > 0.9 else "")
              + f". Condition number of J^T J: {res['condition']:.3g}; the least determined direction in log-parameters: "
              + ", ".join(f"{k} {v:+.2f}" for k, v in w.items()) + ".",
              "Conditional profiles (one parameter moved in log by the offsets, the others held; sum of squared "
              "relative deviations, optimum " + f"{res['objective_at_optimum']:.4f}):", "",
              "| parameter | " + " | ".join(f"{o:+g}" for o in res["profiles"][names[0]]["offsets_log"]) + " |",
              "|---|" + "---|" * len(res["profiles"][names[0]]["offsets_log"])]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(f"{v:.3f}" for v in res["profiles"][n]["sum_sq"]) + " |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
