"""CFD-DEM benchmarks for ``make bench`` (``workflows/bench.py``): speed of the particle stage
against plain DEM and OpenFOAM's DPMFoam, runtime against machine-function accuracy, and
CFD-DEM against the predictor on a layout not used for fitting.

Every function measures all its numbers in the same call, side by side, on this machine (2
cores shared with other jobs, every run -np 1) and returns a JSON-serialisable dict; timings
are reported, never asserted. Standalone: ``python -m bench.cfd_dem --quick
[--only cfd_dem,resolution,unseen]``.

1. :func:`bench_cfd_dem` - ``cfd_dem_cases/cases/smoke.toml`` (0.3 m + 90 deg bend + 0.3 m, D = 50 mm,
   2-3 mm gangue, 20 m/s) at the full layout feed (``feed_fraction`` 1, 50 g/s) for a short
   simulated time, the case's own softening (``dem.extra.softening``, the same for DPMFoam),
   logging from t = 0. One ``cfd-dem gas``
   solve; its ``gas_field.npz`` drives three LIGGGHTS runs of identical steps: *plain DEM*
   (``DemSettings(gas_drag=False, log_collisions=False)``: gravity, feed velocity and
   contacts only), *coupled* (``fix gas/drag``, no ``fix attrition/log``) and *coupled +
   logging* (production). DPMFoam runs the same case (same mesh, particles, feed and DEM
   step; :func:`bench.dpmfoam.run_dpmfoam`, started from the same steady gas
   solution). Particle-steps of the unlogged runs are the trapezoidal sum of the thermo atom
   counts (1000 samples; for the logged run the exact count of ``fix attrition/log`` is used
   and the thermo estimate is reported beside it). Without drag the particles are not carried
   by the gas, so the particle numbers differ: the cost ratios are per particle-step *and*
   per run (same steps). VTK dumps are reduced to the start and end of every run.
2. :func:`bench_resolution` - the gangue elbow sweep case ``u20_defl90`` of
   ``workflows/config/gangue_elbow.yaml`` (1 m + 90 deg bend + 1 m, its size classes and R/D, 0.7 MPa,
   20 m/s, feed fraction 0.2), one gas solve, DEM runs of increasing simulated duration
   (log window = duration - 0.3 s); the longest is the reference (returned apart, as
   ``reference``; ``points`` are the shorter runs). Accuracy: relative errors
   of direct log statistics against the reference (impacts above the censor threshold of
   :mod:`fitting.censoring`, as ``fitting fit`` counts them): mean wall normal impact
   velocity per class in straights and in the bend, wall impacts per second of residence
   per class and segment kind, bend wall impacts per complete bend passage per class;
   ``error`` = RMS of these relative errors (particle-particle rates are reported, not in the
   RMS: a few dozen impacts per run); ``sampling_error`` = RMS of the same statistics' own
   relative standard errors (s / sqrt(n) / mean; 1 / sqrt(impacts)), the noise floor.
   ``runtime_s`` = gas solve + DEM run. ``timestep_series``: the same statistics at the second
   duration for the default DEM step (15 % of the Rayleigh time), a half and a quarter of it
   (the reference); different steps give different trajectories, so these errors include the
   sampling noise of both runs.
3. :func:`bench_unseen_layout` - 0.8 m + 60 deg bend (left) + 0.6 m + 60 deg bend (right) +
   0.6 m, horizontal, D = 50 mm, R/D of the sweep config, 25 m/s, 0.7 MPa, gangue in the sweep's size classes, mesh and
   gas numerics of gangue_elbow.yaml, feed fraction 0.2 of 1 kg/s; ``cfd-dem run`` (through
   :func:`cfd_dem_cases.cli.main`) against :func:`predictor.forecast.forecast` with
   ``data/machine_functions/gangue_elbow.json`` (``breakage=False``; the layout given to the
   predictor carries the mass flow actually inserted, 0.2 kg/s, and the DEM feed velocity
   ratio 0.5; one forecast per size class). CFD-DEM impacts count only at or above the
   censor threshold of ``fitting.censoring`` (bend walls: v^2/R with the median particle
   speed of the class's bend contacts), the same threshold below which the fitted machine
   functions, hence the predictor, see no impact. Collisions per particle: impacts of the
   particles whose whole transit (feed to outlet) lies in the log window, divided by their
   number (particle-particle contacts count for both partners, as in ``fitting``). The
   predictor runs twice: with the shipped file and with the sweep's logs refitted with no
   fitting options (a plain fit: one straight law from all straights, no entry, developed or
   post-bend particle-particle laws; keys ``predictor_plain_fit_*``; skipped without
   ``work/<rig>/runs``): what the sweep's ``fit_arguments`` buy.

4. :func:`bench_closure` - the predictor re-run on the layouts of the fitting cases themselves
   (``work/<rig>/cases/*/layout.toml`` at the inserted mass flow), against the statistics of
   their own logs (``work/<rig>/runs``, from ``make machine-functions``): what the fit and the
   1D predictor lose before any generalization to a new layout; with the shipped machine
   functions and with the same logs in a plain fit (no fitting options).
5. :func:`bench_straight_development` - a 4 m straight without bends (formats.md section 3).
6. :func:`bench_interpolation` - the sweep's layout at conditions between the fitted ones
   (25 m/s with 90 deg; 25 m/s with 60 deg), CFD-DEM against the predictor.

Results: ``make bench`` writes the measurements of one run to ``bench/results/cfd_dem.json``,
``cfd_dem_resolution.json`` and ``predictor_vs_cfd_dem.json`` (with the machine they ran on);
README.md and docs/speed_accuracy.png quote them. No figures are kept here, so none go stale.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "cfd_dem_cases" / "cases" / "smoke.toml"
SWEEP_CONFIG = REPO / "workflows" / "config" / "gangue_elbow.yaml"
MACHINE_FUNCTIONS = REPO / "data" / "machine_functions" / "gangue_elbow.json"
MATERIAL = REPO / "data" / "materials" / "gangue.toml"


# --------------------------------------------------------------------------- helpers
def _cli(args: list[str]) -> None:
    from cfd_dem_cases.cli import main

    rc = main(args)
    if rc != 0:
        raise RuntimeError(f"cfd-dem {' '.join(map(str, args))} failed with exit code {rc}")


def _gas(case_path: Path, out: Path) -> float:
    """``cfd-dem gas CASE --out OUT --np 1``; returns its wall time."""
    t = time.perf_counter()
    _cli(["gas", str(case_path), "--out", str(out), "--np", "1", "--no-progress"])
    return time.perf_counter() - t


def _stls(gas_dir: Path) -> list[Path]:
    return sorted((gas_dir / "stl").glob("wall_*.stl"), key=lambda p: int(p.stem.split("_")[1]))


def _with_dem(case, **dem):
    return dataclasses.replace(case, dem=dataclasses.replace(case.dem, **dem))


def _dem_run(case, gas_dir: Path, out: Path, **settings) -> dict:
    """One particle run through the frozen gas field of ``gas_dir`` with DemSettings overrides."""
    from cfd_dem_cases.dem import DemSettings, loop_time_s, run_particles, thermo_atom_counts

    s = dataclasses.replace(DemSettings.from_case(case), **settings)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    t0 = time.perf_counter()
    summ = run_particles(case, gas_dir / "gas_field.npz", _stls(gas_dir), out, progress=False, settings=s)
    t_stage = time.perf_counter() - t0
    log = out / "liggghts" / "log.liggghts"
    rows = thermo_atom_counts(log)
    ps_thermo = float(np.sum(0.5 * (rows[1:, 1] + rows[:-1, 1]) * np.diff(rows[:, 0]))) if len(rows) > 1 else 0.0
    wall = float(summ["wall_time_s"])
    loop = loop_time_s(log)
    ps = float(summ["particle_steps"])
    return {"gas_drag": s.gas_drag, "log_collisions": s.log_collisions, "wall_time_s": wall,
            "loop_time_s": loop, "particle_stage_wall_time_s": t_stage,
            "steps": int(summ["steps"]), "dt_s": float(summ["dt_s"]),
            "particle_steps": ps, "particle_steps_thermo": ps_thermo,
            "particle_steps_source": "fix attrition/log count" if s.log_collisions else "thermo atom counts",
            "particle_steps_per_s": ps / wall if wall > 0 else None,
            "particle_steps_per_s_loop": ps / loop if loop else None,
            "particles_in_domain_end": int(rows[-1, 1]) if len(rows) else None,
            "particles_inserted": summ.get("particles_inserted"),
            "events_wall": summ.get("events_wall"), "events_particle": summ.get("events_particle"),
            "out_dir": str(out)}


# --------------------------------------------------------------------------- 1. speed
def bench_cfd_dem(quick: bool = False) -> dict:
    """Particle-steps per second and wall time of plain DEM, coupled, coupled + logging and
    DPMFoam on ``cfd_dem_cases/cases/smoke.toml`` (full feed, short run); ratios and the two goals."""
    from cfd_dem_cases.case import load_case
    from cfd_dem_cases.dem import DemSettings

    from bench.dpmfoam import run_dpmfoam

    duration = 0.12 if quick else 0.25
    work = Path(tempfile.mkdtemp(prefix="bench_cfd_dem_"))
    try:
        t_gas = _gas(SMOKE, work / "gas")
        case = dataclasses.replace(load_case(SMOKE), feed_fraction=1.0)
        case = _with_dem(case, duration_s=duration, log_start_s=0.0)
        common = {"dump_interval_s": duration}
        runs = {
            "plain_dem": _dem_run(case, work / "gas", work / "plain", gas_drag=False, log_collisions=False, **common),
            "coupled": _dem_run(case, work / "gas", work / "coupled", gas_drag=True, log_collisions=False, **common),
            "coupled_logging": _dem_run(case, work / "gas", work / "logged", gas_drag=True, log_collisions=True,
                                        **common),
        }
        t = time.perf_counter()
        dpm = run_dpmfoam(case, work / "dpmfoam", end_time_s=duration, n_procs=1,
                          gas_field_npz=work / "gas" / "gas_field.npz")
        t_dpm = time.perf_counter() - t
        runs["dpmfoam"] = {k: dpm.get(k) for k in (
            "wall_time_s", "particle_steps", "particle_steps_per_s", "fluid_steps",
            "collision_subcycles_per_fluid_step", "particles_injected", "particles_in_domain_end",
            "particles_escaped", "dem_dt_s", "dem_dt_target_s", "fluid_dt_s", "cells", "t_end_s")}
        runs["dpmfoam"]["wall_time_incl_mesh_s"] = t_dpm
        runs["gas_solve"] = {"wall_time_s": t_gas}
    finally:
        shutil.rmtree(work, ignore_errors=True)

    def cost(r):  # LIGGGHTS loop seconds per particle-step (run_deck's wall time polls every 0.5 s)
        return r["loop_time_s"] / r["particle_steps"] if r["particle_steps"] and r["loop_time_s"] else float("nan")

    p, c, lg, d = runs["plain_dem"], runs["coupled"], runs["coupled_logging"], runs["dpmfoam"]
    ratios = {
        "coupled_over_plain_per_particle_step": cost(c) / cost(p),
        "coupled_logging_over_plain_per_particle_step": cost(lg) / cost(p),
        "logging_over_coupled_per_particle_step": cost(lg) / cost(c),
        "coupled_over_plain_loop_time": c["loop_time_s"] / p["loop_time_s"],
        "coupled_logging_over_plain_loop_time": lg["loop_time_s"] / p["loop_time_s"],
        "coupled_logging_over_plain_particle_stage_wall_time": lg["particle_stage_wall_time_s"]
        / p["particle_stage_wall_time_s"],
        "ours_over_dpmfoam_particle_steps_per_s": (lg["particle_steps"] / lg["wall_time_s"])
        / d["particle_steps_per_s"] if d.get("particle_steps_per_s") else None,
        "ours_loop_over_dpmfoam_particle_steps_per_s": lg["particle_steps_per_s_loop"] / d["particle_steps_per_s"]
        if d.get("particle_steps_per_s") and lg["particle_steps_per_s_loop"] else None,
        "dpmfoam_over_ours_wall_time_liggghts": d["wall_time_s"] / lg["wall_time_s"],
        "dpmfoam_over_ours_wall_time_particle_stage": d["wall_time_s"] / lg["particle_stage_wall_time_s"],
        "dpmfoam_incl_mesh_over_ours_incl_gas_solve": d["wall_time_incl_mesh_s"]
        / (lg["particle_stage_wall_time_s"] + t_gas),
    }
    r13 = ratios["coupled_logging_over_plain_per_particle_step"]
    r10 = ratios["ours_over_dpmfoam_particle_steps_per_s"]
    goals = {
        "coupling_plus_logging_at_most_1.3x_plain_dem": {
            "target": 1.3, "measured": r13, "met": bool(r13 <= 1.3),
            "measure": "LIGGGHTS loop time per particle-step, coupled + logging / plain DEM"},
        "ours_at_least_10x_dpmfoam": {
            "target": 10.0, "measured": r10, "met": bool(r10 is not None and r10 >= 10.0),
            "measure": "particle-steps per second of the solver process (LIGGGHTS run incl. start-up, "
                       "0.5 s resolution / DPMFoam run), ours coupled + logging, equal DEM step"},
    }
    return {"case": SMOKE.name, "quick": quick,
            "settings": {"feed_fraction": 1.0, "duration_s": duration, "log_start_s": 0.0,
                         "softening": DemSettings.from_case(load_case(SMOKE)).softening,
                         "n_procs": 1, "dem_dt_s": lg["dt_s"], "dpmfoam_dem_dt_target_s": d.get("dem_dt_target_s")},
            "runs": runs, "ratios": ratios, "goals": goals,
            "note": "wall-clock on a shared 2-core machine; the plain-DEM particles are not carried by the gas, "
                    "so they pile up in the first straight: compare per particle-step and per run"}


# --------------------------------------------------------------------------- log statistics
def _class_of(d: np.ndarray, edges: np.ndarray) -> np.ndarray:
    k = np.searchsorted(edges, d, side="right") - 1
    return np.where((k >= 0) & (k < len(edges) - 1), k, -1)


def log_statistics(run_dir: Path, edges_m) -> dict:
    """Direct statistics of one ``cfd-dem run`` log (impacts at or above the censor threshold
    of :mod:`fitting.censoring`, log window only): per size class and segment kind the wall
    impact count, mean normal velocity and rate per second of residence, bend wall impacts
    per complete bend passage, particle-particle rate, and per-particle collision counts over
    complete transits (feed to outlet inside the window)."""
    import pandas as pd

    from fitting.censoring import G_MPS2, group_threshold_mps, pressing_acceleration_mps2
    from fitting.logs import read_log

    run_dir = Path(run_dir)
    edges = np.asarray(edges_m, float)
    d_geo = np.sqrt(edges[:-1] * edges[1:])
    log = read_log(run_dir / "collisions.parquet")
    t0, t1 = log.t_start_s, log.t_end_s
    ev = pd.read_parquet(run_dir / "collisions.parquet")
    ev = ev[(ev["t_s"] >= t0) & (ev["t_s"] <= t1)]
    res = pd.read_parquet(run_dir / "residence.parquet")
    speed = np.sqrt(ev["vx_mps"] ** 2 + ev["vy_mps"] ** 2 + ev["vz_mps"] ** 2)
    ev = ev.assign(speed=speed.to_numpy())
    n_seg = int(res["segment_index"].max()) + 1 if len(res) else 0
    last_seg = n_seg - 1
    radii = [r for r in log.bend_radius_by_segment.values() if r]
    r_bend = min(radii) if radii else None

    wall = ev[ev["kind"] == "wall"].copy()
    wall["cls"] = _class_of(wall["d_i_m"].to_numpy(), edges)
    # particle-particle: one row per contact (merge duplicates), then one per partner
    pp = ev[ev["kind"] == "particle"]
    a = np.minimum(pp["id_i"], pp["id_j"]).to_numpy()
    b = np.maximum(pp["id_i"], pp["id_j"]).to_numpy()
    pp = pp.assign(a=a, b=b).drop_duplicates(subset=["a", "b", "t_s"])
    pp_both = pd.concat([
        pd.DataFrame({"id": pp["id_i"].to_numpy(), "d": pp["d_i_m"].to_numpy(), "vn": pp["vn_mps"].to_numpy(),
                      "sk": pp["segment_kind"].to_numpy(), "t": pp["t_s"].to_numpy()}),
        pd.DataFrame({"id": pp["id_j"].to_numpy(), "d": pp["d_j_m"].to_numpy(), "vn": pp["vn_mps"].to_numpy(),
                      "sk": pp["segment_kind"].to_numpy(), "t": pp["t_s"].to_numpy()})])
    pp_both["cls"] = _class_of(pp_both["d"].to_numpy(), edges)

    # residence exposure in the window
    te = res["t_enter_s"].to_numpy(float)
    tx = res["t_exit_s"].to_numpy(float)
    start = np.maximum(te, t0)
    end = np.minimum(np.where(np.isfinite(tx), tx, t1), t1)
    res = res.assign(cls=_class_of(res["d_m"].to_numpy(float), edges), expo=np.clip(end - start, 0, None),
                     complete=(te >= t0) & np.isfinite(tx) & (tx <= t1))

    thresholds: dict = {}
    keep_wall = np.zeros(len(wall), bool)
    for k in range(len(edges) - 1):
        for sk in ("straight", "bend"):
            m = ((wall["cls"] == k) & (wall["segment_kind"] == sk)).to_numpy()
            accel = G_MPS2
            if sk == "bend" and m.any():
                sp = wall["speed"].to_numpy()[m]
                sp = sp[np.isfinite(sp)]
                if sp.size and r_bend:
                    accel = pressing_acceleration_mps2(float(np.median(sp)), r_bend)
            thr, _ = group_threshold_mps(log.material, "wall", float(d_geo[k]), accel)
            thresholds[f"wall_{sk}_{k}"] = thr
            keep_wall |= m & (wall["vn_mps"].to_numpy() >= thr)
    wall_imp = wall[keep_wall]
    pp_thr = {k: group_threshold_mps(log.material, "particle", float(d_geo[k]))[0] for k in range(len(edges) - 1)}
    thresholds.update({f"particle_{k}": v for k, v in pp_thr.items()})
    pp_cls = pp_both["cls"].to_numpy()
    pp_keep = (pp_cls >= 0) & (pp_both["vn"].to_numpy() >= np.array([pp_thr.get(int(c), np.inf) for c in pp_cls]))
    pp_imp = pp_both[pp_keep]

    classes = []
    for k in range(len(edges) - 1):
        row = {"label": f"{edges[k] * 1e3:.3g}-{edges[k + 1] * 1e3:.3g} mm", "d_lo_m": float(edges[k]),
               "d_hi_m": float(edges[k + 1])}
        for sk in ("straight", "bend"):
            w = wall_imp[(wall_imp["cls"] == k) & (wall_imp["segment_kind"] == sk)]
            expo = float(res.loc[(res["cls"] == k) & (res["segment_kind"] == sk), "expo"].sum())
            row[f"wall_impacts_{sk}"] = int(len(w))
            row[f"mean_vn_wall_{sk}_mps"] = float(w["vn_mps"].mean()) if len(w) else None
            row[f"std_vn_wall_{sk}_mps"] = float(w["vn_mps"].std(ddof=1)) if len(w) > 1 else None
            row[f"wall_rate_{sk}_per_s"] = len(w) / expo if expo > 0 else None
            q = pp_imp[(pp_imp["cls"] == k) & (pp_imp["sk"] == sk)]
            row[f"particle_impacts_{sk}"] = int(len(q))
            row[f"mean_vn_particle_{sk}_mps"] = float(q["vn"].mean()) if len(q) else None
            row[f"particle_rate_{sk}_per_s"] = len(q) / expo if expo > 0 else None
            row[f"residence_{sk}_s"] = expo
        # bend impacts per complete passage
        bp = res[(res["cls"] == k) & (res["segment_kind"] == "bend") & res["complete"]]
        if len(bp):
            wb = wall_imp[(wall_imp["cls"] == k) & (wall_imp["segment_kind"] == "bend")]
            mm = wb.merge(bp[["id", "segment_index", "t_enter_s", "t_exit_s"]], left_on=["id_i", "segment_index"],
                          right_on=["id", "segment_index"])
            n_in = int(((mm["t_s"] >= mm["t_enter_s"]) & (mm["t_s"] <= mm["t_exit_s"])).sum())
            row["bend_wall_impacts_per_passage"] = n_in / len(bp)
            row["bend_wall_impacts_in_passages"] = n_in
        else:
            row["bend_wall_impacts_per_passage"] = None
            row["bend_wall_impacts_in_passages"] = 0
        row["bend_passages_complete"] = int(len(bp))
        # complete transits: entered segment 0 and left the last segment inside the window
        first = res[(res["segment_index"] == 0) & (res["cls"] == k) & (res["t_enter_s"] >= t0)]
        lastp = res[(res["segment_index"] == last_seg) & np.isfinite(res["t_exit_s"]) & (res["t_exit_s"] <= t1)]
        ids = np.intersect1d(first["id"].to_numpy(), lastp["id"].to_numpy())
        row["transits"] = int(ids.size)
        if ids.size:
            row["wall_collisions_per_particle"] = float(np.isin(wall_imp["id_i"].to_numpy(), ids).sum() / ids.size)
            row["particle_collisions_per_particle"] = float(np.isin(pp_imp["id"].to_numpy(), ids).sum() / ids.size)
        else:
            row["wall_collisions_per_particle"] = row["particle_collisions_per_particle"] = None
        classes.append(row)
    return {"classes": classes, "censor_thresholds_mps": thresholds, "t_log_s": [t0, t1],
            "solids_fraction_mean": log.solids_fraction,
            "material_source": "log metadata" if log.material else "reference"}


# --------------------------------------------------------------------------- 2. resolution
def _sweep_case(name: str, work: Path, **overrides) -> Path:
    """Write one gangue_elbow sweep case (workflows.cases) into ``work/name``."""
    import yaml

    from workflows.cases import write_case

    cfg = yaml.safe_load(SWEEP_CONFIG.read_text())
    cfg.update(overrides)
    return write_case(cfg, name, work / name)


ACCURACY_KEYS = ("mean_vn_wall_straight_mps", "mean_vn_wall_bend_mps", "wall_rate_straight_per_s",
                 "wall_rate_bend_per_s", "bend_wall_impacts_per_passage")


def _rel_errors(stats: dict, ref: dict, keys) -> dict:
    out = {}
    for c, r in zip(stats["classes"], ref["classes"]):
        for key in keys:
            a, b = c.get(key), r.get(key)
            if a is not None and b is not None and b != 0:
                out[f"{key}[{c['label']}]"] = a / b - 1.0
    return out


def sampling_errors(stats: dict) -> dict:
    """Relative standard errors of the accuracy statistics of one run (its own noise): mean
    v_n s / (sqrt(n) mean); rates and impacts per passage 1 / sqrt(impacts) (Poisson)."""
    out = {}
    for c in stats["classes"]:
        for sk in ("straight", "bend"):
            n, m, sd = c[f"wall_impacts_{sk}"], c[f"mean_vn_wall_{sk}_mps"], c[f"std_vn_wall_{sk}_mps"]
            if n > 1 and m and sd is not None:
                out[f"mean_vn_wall_{sk}_mps[{c['label']}]"] = sd / math.sqrt(n) / m
            if n > 0:
                out[f"wall_rate_{sk}_per_s[{c['label']}]"] = 1.0 / math.sqrt(n)
        if c.get("bend_wall_impacts_in_passages"):
            out[f"bend_wall_impacts_per_passage[{c['label']}]"] = 1.0 / math.sqrt(c["bend_wall_impacts_in_passages"])
    return out


def _rms(values) -> float | None:
    v = list(values)
    return float(np.sqrt(np.mean(np.square(v)))) if v else None


def bench_resolution(quick: bool = False) -> dict:
    """Runtime against accuracy of the CFD-DEM statistics for several simulated durations of
    the gangue elbow case u20_defl90 (the longest is the reference)."""
    from cfd_dem_cases.case import load_case

    durations = [0.4, 0.5, 0.65, 0.9] if quick else [0.45, 0.6, 1.2, 2.4]   # the last: reference
    log_start = 0.3
    work = Path(tempfile.mkdtemp(prefix="bench_resolution_"))
    try:
        case_path = _sweep_case("u20_defl90", work)
        t_gas = _gas(case_path, work / "gas")
        base = load_case(case_path)
        edges = [float(e) for e in base.layout.solids.psd.edges_m]
        pts = []
        for dur in durations:
            case = _with_dem(base, duration_s=dur, log_start_s=log_start)
            r = _dem_run(case, work / "gas", work / f"d{dur:g}")
            st = log_statistics(work / f"d{dur:g}", edges)
            pts.append({"label": f"{dur:g} s", "duration_s": dur, "log_window_s": dur - log_start,
                        "runtime_s": t_gas + r["wall_time_s"], "dem_wall_time_s": r["wall_time_s"],
                        "gas_wall_time_s": t_gas, "particle_steps": r["particle_steps"], "stats": st})
            shutil.rmtree(work / f"d{dur:g}", ignore_errors=True)
        # DEM time step: the default (75 % of the safe limit, 15 % of the Rayleigh time) against a half
        # and a quarter of it (the reference), at one duration; unlike the nested windows above, every
        # step size gives other trajectories, so these errors carry the full sampling noise of both runs
        from cfd_dem_cases.dem import case_time_step

        dt_dur = durations[1]
        case = _with_dem(base, duration_s=dt_dur, log_start_s=log_start)
        dt0, limits, _ = case_time_step(case)
        dt_pts = []
        for k in (1, 2, 4):
            if k == 1:
                same = next(p for p in pts if p["duration_s"] == dt_dur)
                st, r = same["stats"], {"wall_time_s": same["dem_wall_time_s"], "particle_steps": same["particle_steps"]}
            else:
                r = _dem_run(case, work / "gas", work / f"dt{k}", dt_s=dt0 / k)
                st = log_statistics(work / f"dt{k}", edges)
                shutil.rmtree(work / f"dt{k}", ignore_errors=True)
            dt_pts.append({"label": "default dt" if k == 1 else f"dt / {k}", "dt_s": dt0 / k,
                           "dt_over_rayleigh": dt0 / k / limits["rayleigh_dt_s"], "duration_s": dt_dur,
                           "runtime_s": t_gas + r["wall_time_s"], "dem_wall_time_s": r["wall_time_s"],
                           "particle_steps": r["particle_steps"], "stats": st})
    finally:
        shutil.rmtree(work, ignore_errors=True)
    ref_dt = dt_pts[-1]["stats"]
    se_ref = sampling_errors(ref_dt)
    for p in dt_pts:
        errs = _rel_errors(p["stats"], ref_dt, ACCURACY_KEYS)
        p["relative_errors"] = errs
        p["error"] = _rms(errs.values())
        se = sampling_errors(p["stats"])
        p["sampling_error"] = _rms(se[k] for k in errs if k in se)
        # what the error would be from sampling noise alone: two independent runs, so the noise of
        # each relative difference is sqrt(se_run^2 + se_ref^2)
        p["noise_of_difference"] = _rms(math.hypot(se[k], se_ref[k]) for k in errs if k in se and k in se_ref)
    ref = pts[-1]["stats"]
    for p in pts:
        errs = _rel_errors(p["stats"], ref, ACCURACY_KEYS)
        pp = _rel_errors(p["stats"], ref, ("particle_rate_straight_per_s", "particle_rate_bend_per_s"))
        p["relative_errors"] = errs
        p["particle_rate_relative_errors"] = pp
        p["error"] = _rms(errs.values())
        p["max_abs_error"] = float(np.max(np.abs(list(errs.values())))) if errs else None
        se = sampling_errors(p["stats"])
        p["sampling_error"] = _rms(se[k] for k in errs if k in se)   # its own noise, same statistics
    # the reference (error 0 by definition) is kept apart, so that the plotted points are real errors;
    # its sampling_error is the noise floor of every point's error
    reference = pts.pop()
    import yaml

    cfg = yaml.safe_load(SWEEP_CONFIG.read_text())
    case_label = (f"gangue_elbow u20_defl90 ({cfg['straight_before_m']:g} m + 90 deg bend R/D "
                  f"{cfg['bend_radius_over_D']:g} + {cfg['straight_after_m']:g} m, 20 m/s, "
                  f"{cfg['edges_m'][0] * 1e3:g}-{cfg['edges_m'][-1] * 1e3:g} mm)")
    return {"case": case_label, "quick": quick,
            "resolution_parameter": "simulated duration (log window = duration - 0.3 s)",
            "reference": reference, "points": pts,
            "timestep_series": {"reference": dt_pts.pop(), "points": dt_pts,
                                "resolution_parameter": f"DEM time step at {dt_dur:g} s simulated (smallest = reference)",
                                "note": "independent realizations: each error includes the sampling noise of the run "
                                        "and of the reference (sampling_error: the run's own; noise_of_difference: "
                                        "the error expected from sampling noise alone)"},
            "error_label": "RMS rel. error vs longest run",
            "error_definition": "RMS over size classes of the relative errors of: mean wall v_n (straight, "
                                "bend), wall impacts per s of residence (straight, bend), bend wall impacts per "
                                "passage; impacts above the fitting.censoring threshold",
            "note": "impacts above the fitting.censoring threshold; the reference's own sampling noise is "
                    "part of every error; wall-clock on a shared 2-core machine"}


# --------------------------------------------------------------------------- 3. unseen layout
UNSEEN_U_MPS = 25.0


def _sweep_case_tables(cfg: dict, name: str, title: str, u_mps: float, segments: list, mass_flow_kgps: float,
                       duration: float, feed_velocity_ratio: float | None = None) -> tuple[dict, dict]:
    """Layout and case tables of a bench case with the material, pipe, pressure, size classes, mesh and
    gas numerics of the sweep config ``cfg`` (workflows/config/gangue_elbow.yaml)."""
    solids = {"mass_flow_kgps": mass_flow_kgps,
              **({"feed_velocity_ratio": feed_velocity_ratio} if feed_velocity_ratio is not None else {}),
              "psd": {"edges_m": list(cfg["edges_m"]), "mass_fractions": list(cfg["mass_fractions"])}}
    layout = {
        "format_version": 1, "name": title, "material": str(MATERIAL),
        "pipe": {"diameter_m": cfg["diameter_m"], "roughness_m": 1.0e-6},
        "gas": {"superficial_velocity_mps": u_mps, "pressure_Pa": cfg["pressure_Pa"],
                "pressure_at": "outlet", "temperature_K": 293.15},
        "solids": solids, "segments": segments,
    }
    case = {"format_version": 1, "name": name, "layout": "layout.toml", "material": str(MATERIAL),
            "feed_fraction": cfg["feed_fraction"], "mesh": dict(cfg.get("mesh", {})),
            "dem": {**dict(cfg.get("dem", {})), "duration_s": duration}}
    if "gas" in cfg:
        case["gas"] = dict(cfg["gas"])
    return layout, case


def _unseen_tables(cfg: dict, mass_flow_kgps: float, duration: float) -> tuple[dict, dict]:
    rd = cfg["bend_radius_over_D"]
    segments = [
        {"kind": "straight", "length_m": 0.8, "inclination_deg": 0.0},
        {"kind": "bend", "deflection_deg": 60.0, "radius_over_D": rd, "plane": "horizontal", "turn": "left"},
        {"kind": "straight", "length_m": 0.6},
        {"kind": "bend", "deflection_deg": 60.0, "radius_over_D": rd, "plane": "horizontal", "turn": "right"},
        {"kind": "straight", "length_m": 0.6},
    ]
    return _sweep_case_tables(cfg, "unseen_s_line", "unseen S-line: 0.8 m + 60 deg + 0.6 m + 60 deg + 0.6 m, horizontal",
                              UNSEEN_U_MPS, segments, mass_flow_kgps, duration, feed_velocity_ratio=0.5)


def _inserted_layout(layout_path: Path, cfg: dict) -> dict:
    """A sweep case's layout table as the predictor is given it: the mass flow actually inserted
    in the CFD-DEM (``feed_fraction`` of the layout's) and the DEM feed velocity ratio 0.5."""
    import tomllib

    lay = tomllib.loads(Path(layout_path).read_text())
    lay["solids"]["mass_flow_kgps"] *= cfg["feed_fraction"]
    lay["solids"].setdefault("feed_velocity_ratio", 0.5)
    return lay


def bench_closure(quick: bool = False) -> dict:
    """Collisions per particle and mean wall impact velocity per class: the fitting cases' logs against
    the predictor on the same layouts (item 4 of the module docstring)."""
    import yaml

    from workflows.cases import case_names

    cfg = yaml.safe_load(SWEEP_CONFIG.read_text())
    work = REPO / "work" / cfg["rig"]
    names = case_names(cfg)
    missing = [n for n in names if not (work / "runs" / n / "collisions.parquet").is_file()]
    if missing:
        raise FileNotFoundError(f"no fitting-case logs for {', '.join(missing)} in {work / 'runs'}: "
                                "run `make machine-functions` first")
    edges = cfg["edges_m"]
    n_particles, seeds = (1000, [0]) if quick else (4000, [0, 1])
    stats = {name: log_statistics(work / "runs" / name, edges) for name in names}

    def closure(mf_path: Path) -> dict:
        rows = []
        for name in names:
            lay = _inserted_layout(work / "cases" / name / "layout.toml", cfg)
            for c, lo, hi in zip(stats[name]["classes"], edges[:-1], edges[1:]):
                p = _predictor_class_stats(lay, mf_path, lo, hi, n_particles, seeds)
                row = {"case": name, "label": c["label"]}
                for q in ("wall_collisions_per_particle", "particle_collisions_per_particle"):
                    row[f"cfd_dem_{q}"], row[f"predictor_{q}"] = c[q], p[q]
                    row[f"{q}_rel_dev"] = p[q] / c[q] - 1.0 if c[q] else None
                for key in ("straight", "bend"):
                    row[f"cfd_dem_mean_vn_wall_{key}_mps"] = c[f"mean_vn_wall_{key}_mps"]
                    row[f"predictor_mean_vn_wall_{key}_mps"] = p[f"mean_vn_wall_{key}_mps"]
                rows.append(row)

        def span(q):
            v = [r[f"{q}_rel_dev"] for r in rows if r[f"{q}_rel_dev"] is not None]
            return [min(v), max(v)] if v else None
        return {"rows": rows, "wall_collisions_rel_dev_range": span("wall_collisions_per_particle"),
                "particle_collisions_rel_dev_range": span("particle_collisions_per_particle")}

    out = {"cases": names, "predictor_particles": n_particles, "quick": quick, "machine_functions": "shipped",
           **closure(MACHINE_FUNCTIONS)}
    # the same logs in a plain fit (no --developed-from-m, no --post-bend-particle)
    tmp = Path(tempfile.mkdtemp(prefix="bench_closure_"))
    try:
        out["plain_fit"] = closure(_plain_fit_file(tmp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _plain_fit_file(tmp: Path) -> Path:
    """The sweep's logs (work/<rig>/runs, from ``make machine-functions``) fitted with no
    fitting options into ``tmp``: every straight (feed, after a bend, the straight cases) gives
    one straight law, the particle-particle contacts after a bend are pooled into it."""
    import yaml

    from fitting.machine_functions import FitOptions, fit_logs
    from predictor.provenance import write_json_atomic
    from workflows.cases import case_names

    cfg = yaml.safe_load(SWEEP_CONFIG.read_text())
    runs = REPO / "work" / cfg["rig"] / "runs"
    logs = [runs / n / "collisions.parquet" for n in case_names(cfg)]
    missing = [p.parent.name for p in logs if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"no fitting-case logs for {', '.join(missing)} in {runs}: run `make machine-functions` first")
    doc = fit_logs(logs, options=FitOptions(), warn=lambda m: None)
    path = tmp / "mf_plain_fit.json"
    write_json_atomic(path, doc)
    return path


INTERPOLATION_CASES = ("u25_defl90", "u25_defl60")
# the sweep variant with a third deflection (workflows/config/gangue_elbow_3defl.yaml), if generated
MF_THREE_DEFLECTIONS = REPO / "data" / "machine_functions" / "gangue_elbow_3defl.json"
TAIL_VN_MPS = 4.0


def bench_interpolation(quick: bool = False) -> dict:
    """The predictor between the fitted conditions: CFD-DEM cases of the sweep's own layout
    (1 m + bend + 1 m, its mesh, sizes and numerics) at a gas velocity between the fitted 20 and
    35 m/s (25 m/s, 90 deg: velocity interpolation) and also at a deflection between the fitted
    30 and 90 deg (25 m/s, 60 deg: both), not used for fitting, against the predictor with the
    shipped machine functions on the same layouts (as in :func:`bench_closure`). Beside the
    means, the CFD-DEM tail that breaks particles: bend wall impacts at or above
    ``TAIL_VN_MPS`` per bend passage (that fraction of the counted bend impacts times the
    impacts per complete passage), and straight wall impacts at or above 2 m/s per transit.
    With ``data/machine_functions/gangue_elbow_3defl.json`` (``make machine-functions
    RIG=gangue_elbow_3defl``: the sweep with a third deflection, 60 deg) the predictor also
    runs with it (keys ``predictor_3defl_*``; the 60 deg case is then inside its fitted set)."""
    import pandas as pd
    import yaml

    cfg = yaml.safe_load(SWEEP_CONFIG.read_text())
    edges = cfg["edges_m"]
    over = {"dem": {**cfg["dem"], "duration_s": 0.8}} if quick else {}
    n_particles, seeds = (1000, [0]) if quick else (4000, [0, 1])
    work = Path(tempfile.mkdtemp(prefix="bench_interpolation_"))
    rows, runtimes, pred_runtimes = [], {}, {}
    try:
        for name in INTERPOLATION_CASES:
            case_path = _sweep_case(name, work / "cases", **over)
            t = time.perf_counter()
            _cli(["run", str(case_path), "--out", str(work / "runs" / name), "--np", "1", "--no-progress"])
            runtimes[name] = time.perf_counter() - t
            st = log_statistics(work / "runs" / name, edges)
            ev = pd.read_parquet(work / "runs" / name / "collisions.parquet",
                                 columns=["t_s", "kind", "segment_kind", "d_i_m", "vn_mps"])
            t0, t1 = st["t_log_s"]
            ev = ev[(ev["t_s"] >= t0) & (ev["t_s"] <= t1) & (ev["kind"] == "wall")]
            cls = _class_of(ev["d_i_m"].to_numpy(), np.asarray(edges, float))
            lay = _inserted_layout(case_path.with_name("layout.toml"), cfg)
            if not pred_runtimes:  # warm-up (imports, JIT) outside the timings
                _predictor_class_stats(lay, MACHINE_FUNCTIONS, edges[0], edges[1], 100, [0])
            for k, (c, lo, hi) in enumerate(zip(st["classes"], edges[:-1], edges[1:])):
                p = _predictor_class_stats(lay, MACHINE_FUNCTIONS, lo, hi, n_particles, seeds)
                pred_runtimes[name] = pred_runtimes.get(name, 0.0) + p["runtime_s"]
                p_plain = (_predictor_class_stats(lay, MF_THREE_DEFLECTIONS, lo, hi, n_particles, seeds)
                      if MF_THREE_DEFLECTIONS.is_file() else None)
                row = {"case": name, "label": c["label"]}
                for q in ("wall_collisions_per_particle", "particle_collisions_per_particle", "mean_vn_wall_straight_mps",
                          "mean_vn_wall_bend_mps", "mean_vn_particle_straight_mps"):
                    a, b = c[q], p[q]
                    row[f"cfd_dem_{q}"], row[f"predictor_{q}"] = a, b
                    row[f"{q}_rel_dev"] = b / a - 1.0 if a and b is not None else None
                    if p_plain is not None:
                        row[f"predictor_3defl_{q}"] = p_plain[q]
                        row[f"{q}_rel_dev_3defl"] = p_plain[q] / a - 1.0 if a and p_plain[q] is not None else None
                bend_vn = ev["vn_mps"].to_numpy()[(cls == k) & (ev["segment_kind"] == "bend").to_numpy()]
                thr = st["censor_thresholds_mps"][f"wall_bend_{k}"]
                counted = bend_vn[bend_vn >= thr]
                frac = float(np.mean(counted >= TAIL_VN_MPS)) if counted.size else None
                per = c["bend_wall_impacts_per_passage"]
                row[f"cfd_dem_bend_wall_impacts_above_{TAIL_VN_MPS:g}mps_per_passage"] = (
                    frac * per if frac is not None and per is not None else None)
                strt = ev["vn_mps"].to_numpy()[(cls == k) & (ev["segment_kind"] == "straight").to_numpy()]
                row["cfd_dem_straight_wall_impacts_above_2mps_per_transit"] = (
                    float(np.sum(strt >= 2.0)) / c["transits"] if c["transits"] else None)
                row["cfd_dem_transits"] = c["transits"]
                rows.append(row)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    def span(case, q, suffix=""):
        v = [r[f"{q}_rel_dev{suffix}"] for r in rows if r["case"] == case and r.get(f"{q}_rel_dev{suffix}") is not None]
        return [min(v), max(v)] if v else None
    keys = ("wall_collisions_per_particle", "particle_collisions_per_particle", "mean_vn_wall_bend_mps",
            "mean_vn_particle_straight_mps")
    summary = {case: {q: span(case, q) for q in keys} for case in INTERPOLATION_CASES}
    if any("wall_collisions_per_particle_rel_dev_3defl" in r for r in rows):
        summary_3 = {case: {q: span(case, q, "_3defl") for q in keys} for case in INTERPOLATION_CASES}
    else:
        summary_3 = {"skipped": f"{MF_THREE_DEFLECTIONS.relative_to(REPO)} missing: make machine-functions RIG=gangue_elbow_3defl"}
    return {"cases": list(INTERPOLATION_CASES), "quick": quick, "rows": rows, "rel_dev_ranges": summary,
            "rel_dev_ranges_3defl": summary_3,
            "cfd_dem_runtime_s": runtimes, "predictor_runtime_s": pred_runtimes, "predictor_particles": n_particles,
            "predictor_seeds": seeds,
            "machine_functions": str(MACHINE_FUNCTIONS.relative_to(REPO)),
            "note": "fitted sweep: 20 and 35 m/s, 30 and 90 deg; these cases lie between (not used for fitting); "
                    "counts above the fitting censor thresholds, collisions per particle over complete transits"}


STRAIGHT_LENGTH_M = 4.0
STRAIGHT_BAND_M = 0.4


def bench_straight_development(quick: bool = False) -> dict:
    """A 4 m straight without bends (two 2 m segments), gangue of the sweep at 20 and 35 m/s: wall
    contacts, impacts above 0.1 m/s and their mean normal velocity per 0.4 m band from the feed,
    per particle passage, against the uniform wall rate of the fitted machine functions (from the
    sweep's developed straights with format 5, else its feed straights). Shows whether the
    CFD-DEM straight rate is a developed one, and how the fitted rate compares with it."""
    import pandas as pd
    import tomli_w
    import yaml

    from predictor.machine_functions import load_machine_functions

    cfg = yaml.safe_load(SWEEP_CONFIG.read_text())
    velocities = [20.0] if quick else [20.0, 35.0]
    duration = 0.8 if quick else 1.2
    edges = np.arange(0.0, STRAIGHT_LENGTH_M + 1e-9, STRAIGHT_BAND_M)
    work = Path(tempfile.mkdtemp(prefix="bench_straight_"))
    out = {"layout": f"{STRAIGHT_LENGTH_M:g} m horizontal straight (2 x {STRAIGHT_LENGTH_M / 2:g} m), D = "
                     f"{cfg['diameter_m']:g} m, {cfg['pressure_Pa']:g} Pa, sizes {cfg['edges_m']} m",
           "quick": quick, "band_m": STRAIGHT_BAND_M, "band_start_m": edges[:-1].tolist(), "velocities": []}
    try:
        mf_path, mf_source = _machine_functions_file(work)
        mf = load_machine_functions(mf_path)
        for u in velocities:
            layout, case = _sweep_case_tables(
                cfg, f"straight_u{u:g}", f"straight development, u = {u:g} m/s", u,
                [{"kind": "straight", "length_m": STRAIGHT_LENGTH_M / 2, "inclination_deg": 0.0},
                 {"kind": "straight", "length_m": STRAIGHT_LENGTH_M / 2}], cfg["solids_mass_flow_kgps"], duration)
            cdir = work / f"case_u{u:g}"
            cdir.mkdir()
            (cdir / "layout.toml").write_text(tomli_w.dumps(layout))
            (cdir / "case.toml").write_text(tomli_w.dumps(case))
            t = time.perf_counter()
            _cli(["run", str(cdir / "case.toml"), "--out", str(work / f"run_u{u:g}"), "--np", "1", "--no-progress"])
            t_run = time.perf_counter() - t
            ev = pd.read_parquet(work / f"run_u{u:g}" / "collisions.parquet")
            res = pd.read_parquet(work / f"run_u{u:g}" / "residence.parquet")
            wall = ev[ev["kind"] == "wall"]
            n_pass = int(((res["segment_index"] == 0) & np.isfinite(res["t_exit_s"])).sum())
            band = np.digitize(wall["s_m"].to_numpy(), edges) - 1
            vn = wall["vn_mps"].to_numpy()
            per = lambda m: (np.bincount(band[m], minlength=edges.size - 1)[:edges.size - 1] / max(n_pass, 1)).tolist()
            mean_vn = [float(vn[band == b].mean()) if np.any(band == b) else None for b in range(edges.size - 1)]
            # the predictor's uniform straight rate x residence in a band (mass-median class, CFD-DEM particle speed)
            d_mid = float(np.sqrt(cfg["edges_m"][0] * cfg["edges_m"][-1]))
            v_p = float(np.nanmean(STRAIGHT_LENGTH_M / 2 / (res["t_exit_s"] - res["t_enter_s"])))
            rate = float(mf.collision_rate_per_s("straight", "wall", d_mid, u))
            # the fitted rate against the CFD-DEM bands past the developed length (1.2 m without one)
            dev_from = mf.straight_developed_from_m or 1.2
            dev_bands = edges[:-1] >= dev_from - 1e-9
            contacts = np.asarray(per(np.ones(vn.size, bool)))
            entry = (float(mf.collision_rate_per_s("entry", "wall", d_mid, u)) * STRAIGHT_BAND_M / v_p
                     if mf.entry_length_m() is not None else None)
            out["velocities"].append({
                "developed_from_m": dev_from,
                "predictor_entry_wall_impacts_per_passage": entry,   # per band, over the entry length
                "cfd_dem_entry_wall_contacts_per_passage": float(contacts[~dev_bands].mean()),
                "predictor_over_cfd_dem_developed": rate * STRAIGHT_BAND_M / v_p / float(contacts[dev_bands].mean()),
                "u_gas_mps": u, "cfd_dem_runtime_s": t_run, "passages": n_pass,
                "wall_contacts_per_passage": per(np.ones(vn.size, bool)),
                "wall_impacts_above_0.1mps_per_passage": per(vn > 0.1), "mean_vn_mps": mean_vn,
                "predictor_wall_impacts_per_passage": rate * STRAIGHT_BAND_M / v_p,
                "mean_particle_speed_mps": v_p})
        out["machine_functions"] = mf_source
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def _machine_functions_file(tmp: Path) -> tuple[Path, str]:
    """The fitted gangue elbow machine functions; if the working copy lacks the file (being
    refitted), the committed version (git HEAD)."""
    if MACHINE_FUNCTIONS.is_file():
        return MACHINE_FUNCTIONS, "working copy"
    rel = MACHINE_FUNCTIONS.relative_to(REPO).as_posix()
    txt = subprocess.run(["git", "show", f"HEAD:{rel}"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    f = tmp / MACHINE_FUNCTIONS.name
    f.write_text(txt)
    return f, "git HEAD (working copy missing)"


def _predictor_class_stats(layout_table: dict, mf_path: Path, lo: float, hi: float, n_particles: int,
                           seeds: list[int], bend_model: str = "auto") -> dict:
    from predictor.forecast import NoisyForecastWarning, OutOfRangeWarning, forecast
    from predictor.layout import Bend, parse_layout
    from predictor.machine_functions import load_machine_functions
    from predictor.material import load_material

    t = json.loads(json.dumps(layout_table))
    t["solids"]["psd"] = {"edges_m": [lo, hi], "mass_fractions": [1.0]}
    layout = parse_layout(t, "unseen layout (one size class)", base_dir=REPO)
    material = load_material(MATERIAL)
    mf = load_machine_functions(mf_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)
        warnings.simplefilter("ignore", NoisyForecastWarning)
        t0 = time.perf_counter()
        fc = forecast(layout, material, mf, n_particles=n_particles, seeds=seeds, breakage=False,
                      override_regime=True, bend_model=bend_model)
        dt = time.perf_counter() - t0
    st = fc.stations
    kinds = ["bend" if isinstance(s, Bend) else "straight" for s in layout.segments]
    seg = st["segment_index"].to_numpy().astype(int)
    out = {"runtime_s": dt, "out_of_range": fc.summary["machine_functions"]["out_of_range"],
           "regime_ok": all(c["ok"] for c in fc.summary["regime"])}
    for sk in ("straight", "bend", "all"):
        m = np.array([sk in (kinds[i], "all") for i in seg]) & np.arange(len(seg)).astype(bool)  # station 0: no interval
        for coll in ("wall", "particle"):
            n = st[f"impacts_{coll}"].to_numpy()[m]
            v = st[f"mean_impact_velocity_{coll}_mps"].to_numpy()[m]
            ok = np.isfinite(v) & (n > 0)
            out[f"mean_vn_{coll}_{sk}_mps"] = float(np.sum(n[ok] * v[ok]) / np.sum(n[ok])) if ok.any() else None
    bends = np.array([kinds[i] == "bend" for i in seg]) & np.arange(len(seg)).astype(bool)
    out["bend_wall_impacts_per_particle"] = float(st["impacts_wall"].to_numpy()[bends].sum()) / n_particles
    cp = fc.summary["result"]["collisions_per_particle"]
    out["wall_collisions_per_particle"] = float(cp["wall"])
    out["particle_collisions_per_particle"] = float(cp["particle"])
    return out


def compare_on_layout(cfg: dict, tables, duration: float, quick: bool, plain_fit: bool = True,
                      keep_dir: Path | None = None) -> dict:
    """Run one CFD-DEM case of a layout no fit used and the predictor on the same layout (at the
    mass flow the CFD-DEM inserted), per size class. ``tables(cfg, mass_flow_kgps, duration)`` gives
    the (layout, case) tables. Returns the class rows and the costs (see :func:`bench_unseen_layout`).
    ``keep_dir``: the CFD-DEM run is kept there (``run/``, with the predictor's ``pred_layout.toml``:
    bench.segments compares them segment by segment)."""
    import tomli_w

    edges = cfg["edges_m"]
    work = Path(tempfile.mkdtemp(prefix="bench_layout_"))
    try:
        layout, case = tables(cfg, cfg["solids_mass_flow_kgps"], duration)
        (work / "case").mkdir()
        (work / "case" / "layout.toml").write_text(tomli_w.dumps(layout))
        (work / "case" / "case.toml").write_text(tomli_w.dumps(case))
        t = time.perf_counter()
        _cli(["run", str(work / "case" / "case.toml"), "--out", str(work / "run"), "--np", "1", "--no-progress"])
        t_cfd = time.perf_counter() - t
        stats = log_statistics(work / "run", edges)
        dem_meta = json.loads((work / "run" / "dem_meta.json").read_text())["summary"]
        gas_meta = json.loads((work / "run" / "gas_summary.json").read_text())
        mf_path, mf_source = _machine_functions_file(work)
        pred_layout, _ = tables(cfg, cfg["feed_fraction"] * cfg["solids_mass_flow_kgps"], duration)
        if keep_dir is not None:
            Path(keep_dir).mkdir(parents=True, exist_ok=False)
            shutil.copytree(work / "run", Path(keep_dir) / "run")
            (Path(keep_dir) / "pred_layout.toml").write_text(tomli_w.dumps(pred_layout))
        n_particles, seeds = (2000, [0, 1]) if quick else (10000, [0, 1, 2, 3, 4])
        t = time.perf_counter()
        _predictor_class_stats(pred_layout, mf_path, edges[0], edges[1], 100, [0])  # warm-up (imports, JIT)
        t_warm = time.perf_counter() - t
        t = time.perf_counter()
        pred = [_predictor_class_stats(pred_layout, mf_path, lo, hi, n_particles, seeds)
                for lo, hi in zip(edges[:-1], edges[1:])]
        t_pred = time.perf_counter() - t
        pred_plain, plain_skipped = [None] * len(pred), "not asked for"
        if plain_fit:          # the same sweep logs in a plain fit (no fitting options)
            try:
                mf_plain = _plain_fit_file(work)
                pred_plain = [_predictor_class_stats(pred_layout, mf_plain, lo, hi, n_particles, seeds)
                              for lo, hi in zip(edges[:-1], edges[1:])]
                plain_skipped = None
            except FileNotFoundError as exc:
                plain_skipped = str(exc)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"classes": [_class_row(c, p, pp) for c, p, pp in zip(stats["classes"], pred, pred_plain)],
            "quick": quick, "cfd_dem_runtime_s": t_cfd, "cfd_dem_gas_runtime_s": gas_meta.get("runtime_s"),
            "cfd_dem_particle_wall_time_s": dem_meta.get("wall_time_s"),
            "cfd_dem_duration_s": duration, "cfd_dem_log_window_s": stats["t_log_s"],
            "cfd_dem_solids_fraction_mean": stats["solids_fraction_mean"],
            "censor_thresholds_mps": stats["censor_thresholds_mps"],
            "predictor_runtime_s": t_pred, "predictor_warm_up_s": t_warm, "predictor_particles": n_particles,
            "predictor_seeds": seeds, "machine_functions": {"file": str(MACHINE_FUNCTIONS.relative_to(REPO)),
                                                           "source": mf_source},
            "plain_fit": ("predictor_plain_fit_*: the sweep's logs fitted with no fitting options (one straight "
                          "law, no entry, developed or post-bend pp laws)") if plain_skipped is None
            else {"skipped": plain_skipped},
            "note": "CFD-DEM counts impacts at or above the fitting censor threshold (fitting.censoring), as the "
                    "machine functions do; collisions per particle over complete feed-to-outlet transits in the "
                    "log window; predictor: one forecast per size class at the inserted mass flow, no breakage"}


def _class_row(c: dict, p: dict, p_plain: dict | None) -> dict:
    """One size class: CFD-DEM statistics beside the predictor's."""
    row = {"label": c["label"]}
    # headline (plotted by workflows/bench.py): wall impacts over the whole line
    n_s, n_b = c["wall_impacts_straight"], c["wall_impacts_bend"]
    vs, vb = c["mean_vn_wall_straight_mps"], c["mean_vn_wall_bend_mps"]
    row["cfd_dem_mean_vn_mps"] = ((n_s * (vs or 0) + n_b * (vb or 0)) / (n_s + n_b)) if n_s + n_b else None
    for key in ("straight", "bend"):
        for coll in ("wall", "particle"):
            row[f"cfd_dem_mean_vn_{coll}_{key}_mps"] = c[f"mean_vn_{coll}_{key}_mps"]
            row[f"predictor_mean_vn_{coll}_{key}_mps"] = p[f"mean_vn_{coll}_{key}_mps"]
    row["predictor_mean_vn_mps"] = p["mean_vn_wall_all_mps"]
    for q in ("wall_collisions_per_particle", "particle_collisions_per_particle"):
        row[f"cfd_dem_{q}"] = c[q]
        row[f"predictor_{q}"] = p[q]
    row["cfd_dem_transits"] = c["transits"]
    row["cfd_dem_bend_wall_impacts_per_passage"] = c["bend_wall_impacts_per_passage"]
    if p_plain is not None:
        for q in ("wall_collisions_per_particle", "particle_collisions_per_particle", "mean_vn_wall_all_mps",
                  "mean_vn_particle_straight_mps"):
            row[f"predictor_plain_fit_{q}"] = p_plain[q]
    row["predictor_runtime_s"] = p["runtime_s"]
    row["predictor_out_of_range"] = p["out_of_range"]
    row["predictor_regime_ok"] = p["regime_ok"]
    return row


def bench_unseen_layout(quick: bool = False) -> dict:
    """CFD-DEM against the predictor on a layout not used for fitting, per size class."""
    import yaml

    cfg = yaml.safe_load(SWEEP_CONFIG.read_text())
    out = compare_on_layout(cfg, _unseen_tables, 0.8 if quick else 1.6, quick)
    return {"layout": "0.8 m + 60 deg bend (left) + 0.6 m + 60 deg bend (right) + 0.6 m, horizontal, D = 50 mm, "
                      f"R/D = {cfg['bend_radius_over_D']}, u = {UNSEEN_U_MPS:g} m/s, {cfg['pressure_Pa']:g} Pa",
            **out}


# --------------------------------------------------------------------------- CLI
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="cfd_dem,resolution,unseen")
    ap.add_argument("--out", default=None, help="write the results as JSON to this file")
    a = ap.parse_args(argv)
    fns = {"cfd_dem": bench_cfd_dem, "resolution": bench_resolution, "unseen": bench_unseen_layout,
           "interpolation": bench_interpolation}
    out = {}
    for name in a.only.split(","):
        t = time.perf_counter()
        out[name] = fns[name](quick=a.quick)
        out[name]["bench_wall_s"] = time.perf_counter() - t
        print(json.dumps({name: out[name]}, indent=1, default=str)[:6000], flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
