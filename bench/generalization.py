"""Generalization: the predictor against CFD-DEM on layouts no fit used (issue 17's figure of merit).

Seven layouts at the gangue sweep's settings (workflows/config/gangue_elbow.yaml: material, size
classes, mesh, DEM), each leaving the fitted cases in one direction:

* deflections between the fitted 30 and 90 deg: 45 and 75 deg;
* wider bends: R/D 3 and 5 (the sweep has R/D 1);
* a riser: a bend up, a vertical straight, a bend down;
* a 100 mm pipe (the sweep has 50 mm);
* the gangue rig's gas density (2.1 bar, against the sweep's 8 bar).

Per layout and size class: wall and particle-particle collisions per particle and the mean
normal wall impact velocity, the predictor's relative error against the CFD-DEM; the goal is
10 % on each (``summary``: ``goal``/``value``/``met`` per quantity, the largest error over layouts
and classes; workflows.targets turns it into the README's targets).
The CFD-DEM is the reference, and no layout here is used by any fit or calibration.
"""
from __future__ import annotations

import math
from pathlib import Path

from .cfd_dem import REPO, SWEEP_CONFIG, _predictor_class_stats, _sweep_case_tables, compare_on_layout

RESULT = REPO / "bench" / "results" / "generalization.json"
MF_PATH = REPO / "data" / "machine_functions" / "gangue_elbow.json"

GOAL = 0.10
U_MPS = 25.0
QUANTITIES = {"wall_collisions_per_particle": "wall collisions per particle",
              "particle_collisions_per_particle": "particle-particle collisions per particle",
              "mean_vn_mps": "mean normal wall impact velocity"}


def _bend(defl: float, rd: float, plane: str = "horizontal") -> dict:
    return {"kind": "bend", "deflection_deg": defl, "radius_over_D": rd, "plane": plane}


def _elbow(defl: float, rd: float) -> list[dict]:
    return [{"kind": "straight", "length_m": 1.0, "inclination_deg": 0.0}, _bend(defl, rd),
            {"kind": "straight", "length_m": 1.0}]


LAYOUTS = [
    ("defl45", "1 m + 45 deg bend (R/D 1) + 1 m", _elbow(45.0, 1.0), {}),
    ("defl75", "1 m + 75 deg bend (R/D 1) + 1 m", _elbow(75.0, 1.0), {}),
    ("rd3", "1 m + 90 deg bend (R/D 3) + 1 m", _elbow(90.0, 3.0), {}),
    ("rd5", "1 m + 90 deg bend (R/D 5) + 1 m", _elbow(90.0, 5.0), {}),
    ("riser", "1 m + 90 deg bend up (R/D 3) + 1.5 m vertical + 90 deg bend down (R/D 3) + 1 m",
     [{"kind": "straight", "length_m": 1.0, "inclination_deg": 0.0}, _bend(90.0, 3.0, "up"),
      {"kind": "straight", "length_m": 1.5}, _bend(90.0, 3.0, "down"), {"kind": "straight", "length_m": 1.0}], {}),
    # y+ of the first cell centre doubles with D: the sweep's wall-function limit, doubled (formats.md section 4)
    ("d100", "D = 100 mm: 1 m + 90 deg bend (R/D 1) + 1 m", _elbow(90.0, 1.0), {"diameter_m": 0.1, "mesh_y_plus_max": 12000.0}),
    ("rig_density", "gas at 2.1 bar (the rig's): 1 m + 90 deg bend (R/D 1) + 1 m", _elbow(90.0, 1.0),
     {"pressure_Pa": 210000.0}),
]


def _tables_of(name: str, title: str, segments: list):
    def tables(cfg, mass_flow_kgps, duration):
        return _sweep_case_tables(cfg, f"gen_{name}", f"generalization {name}: {title}", U_MPS, segments,
                                  mass_flow_kgps, duration, feed_velocity_ratio=0.5)
    return tables


def _errors(classes: list[dict]) -> dict:
    """Relative error of the predictor per quantity and size class (None where the CFD-DEM has none)."""
    out = {}
    for q in QUANTITIES:
        errs = []
        for c in classes:
            ref, pred = c.get(f"cfd_dem_{q}"), c.get(f"predictor_{q}")
            errs.append((pred - ref) / ref if ref and pred is not None and math.isfinite(pred) else None)
        out[q] = errs
    return out


def _targets(layouts: list[dict]) -> dict:
    targets = {}
    for q, what in QUANTITIES.items():
        errs = [abs(e) for lay in layouts for e in lay["relative_errors"][q] if e is not None]
        worst = max(errs) if errs else None
        targets[q] = {"goal": f"{what} within {100 * GOAL:g} % of CFD-DEM on every layout and size class",
                      "what": what, "limit": GOAL, "value": worst, "met": (worst is not None and worst <= GOAL),
                      "n_compared": len(errs)}
    return targets


def _config(base: dict, overrides: dict) -> dict:
    cfg = {**base, **{k: v for k, v in overrides.items() if not k.startswith("mesh_")}}
    if "mesh_y_plus_max" in overrides:
        cfg["mesh"] = {**cfg.get("mesh", {}), "y_plus_max": overrides["mesh_y_plus_max"]}
    return cfg


def rerun_predictor(ref: dict, quick: bool = False) -> dict:
    """The predictor side again, against the CFD-DEM statistics stored in ``ref`` (an earlier result of
    this part): for a change of the predictor or its machine functions, the CFD-DEM (unchanged inputs,
    deterministic for its seed) need not run again. Each layout keeps its CFD-DEM rows and costs and
    gets the predictor's anew; ``cfd_dem_reference`` names the run they come from."""
    import time

    import yaml

    base = yaml.safe_load(SWEEP_CONFIG.read_text())
    n, seeds = (2000, [0, 1]) if quick else (10000, [0, 1, 2, 3, 4])
    spec = {name: (title, segs, ov) for name, title, segs, ov in LAYOUTS}
    layouts = []
    for lay in ref["layouts"]:
        title, segments, overrides = spec[lay["name"]]
        cfg = _config(base, overrides)
        table, _ = _tables_of(lay["name"], title, segments)(cfg, cfg["feed_fraction"] * cfg["solids_mass_flow_kgps"], 1.6)
        t = time.perf_counter()
        classes = []
        for c, lo, hi in zip(lay["classes"], cfg["edges_m"][:-1], cfg["edges_m"][1:]):
            p = _predictor_class_stats(table, MF_PATH, lo, hi, n, seeds)
            row = {k: v for k, v in c.items() if not k.startswith("predictor_")}
            for key in ("straight", "bend"):
                for coll in ("wall", "particle"):
                    row[f"predictor_mean_vn_{coll}_{key}_mps"] = p[f"mean_vn_{coll}_{key}_mps"]
            row["predictor_mean_vn_mps"] = p["mean_vn_wall_all_mps"]
            for q in ("wall_collisions_per_particle", "particle_collisions_per_particle"):
                row[f"predictor_{q}"] = p[q]
            row.update(predictor_runtime_s=p["runtime_s"], predictor_out_of_range=p["out_of_range"],
                       predictor_regime_ok=p["regime_ok"])
            classes.append(row)
        layouts.append({**{k: v for k, v in lay.items() if k not in ("classes", "relative_errors")},
                        "classes": classes, "relative_errors": _errors(classes), "predictor_particles": n,
                        "predictor_seeds": seeds, "predictor_runtime_s": time.perf_counter() - t})
    return {"comparison": ref.get("comparison"), "quick": quick, "goal_relative_error": GOAL, "layouts": layouts,
            "summary": _targets(layouts),
            "cfd_dem_reference": ref.get("cfd_dem_reference") or {
                "file": str(RESULT.relative_to(REPO)), "provenance": ref.get("provenance"), "quick": ref.get("quick"),
                "note": "CFD-DEM rows kept from this run; predictor rerun"}}


def bench_generalization(quick: bool = False, only: list[str] | None = None, reuse_cfd_dem: bool = False,
                         keep_runs: str | None = None) -> dict:
    """Every layout of :data:`LAYOUTS` (or those named in ``only``): CFD-DEM, predictor, errors.
    ``reuse_cfd_dem``: the CFD-DEM statistics of the stored result, the predictor rerun
    (:func:`rerun_predictor`). ``keep_runs``: a new folder where each layout's CFD-DEM run is kept
    (``<name>/run``, ``<name>/pred_layout.toml``; for bench.segments)."""
    import json

    import yaml

    if reuse_cfd_dem:
        ref = json.loads(RESULT.read_text())
        return rerun_predictor(ref, quick)
    base = yaml.safe_load(SWEEP_CONFIG.read_text())
    duration = 0.8 if quick else 1.6
    layouts = []
    for name, title, segments, overrides in LAYOUTS:
        if only and name not in only:
            continue
        cfg = _config(base, overrides)
        keep = None if keep_runs is None else Path(keep_runs) / name
        res = compare_on_layout(cfg, _tables_of(name, title, segments), duration, quick, plain_fit=False, keep_dir=keep)
        layouts.append({"name": name, "layout": title, "u_gas_mps": U_MPS, "overrides": overrides,
                        "relative_errors": _errors(res["classes"]), **res})
    return {"comparison": "generalization (layouts no fit used; CFD-DEM the reference)", "quick": quick,
            "goal_relative_error": GOAL, "layouts": layouts, "summary": _targets(layouts)}
