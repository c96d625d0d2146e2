"""Generalization by segment: where along a layout the predictor and the CFD-DEM part.

The bench part ``generalization`` compares whole-line statistics. This takes kept CFD-DEM runs of
its layouts (``python -m workflows.bench --only generalization --keep-runs DIR`` writes
``DIR/<layout>/run`` and ``DIR/<layout>/pred_layout.toml``) and compares, per segment and size
class: wall and particle-particle impacts per particle passing, their mean normal velocity, and the
solids fraction (CFD-DEM: particle volume x residence per metre over the logging window; predictor:
its 1D flow's). Impacts are counted at the fitting censor thresholds (bench.cfd_dem.log_statistics);
a pp contact counts for both particles. Writes ``bench/results/generalization_segments.json``:

    python -m bench.segments DIR [--machine-functions FILE] [--particles N]
"""
from __future__ import annotations

import argparse
import json
import tomllib
import warnings
from pathlib import Path

import numpy as np

from .cfd_dem import MATERIAL, REPO, _class_of, log_statistics

RESULT = REPO / "bench" / "results" / "generalization_segments.json"
MF_PATH = REPO / "data" / "machine_functions" / "gangue_elbow.json"


def _cfd_dem_segments(run: Path, edges: np.ndarray) -> tuple[list, dict]:
    """Per segment and class of one CFD-DEM run: impacts per passage, mean vn, solids fraction."""
    import pandas as pd

    from fitting.logs import read_log

    thr = log_statistics(run, edges)["censor_thresholds_mps"]
    log = read_log(run / "collisions.parquet")
    t0, t1 = log.t_start_s, log.t_end_s
    ev = pd.read_parquet(run / "collisions.parquet")
    ev = ev[(ev.t_s >= t0) & (ev.t_s <= t1)]
    pp = ev[ev.kind == "particle"].assign(a=lambda x: np.minimum(x.id_i, x.id_j), b=lambda x: np.maximum(x.id_i, x.id_j))
    pp = pp.drop_duplicates(subset=["a", "b", "t_s"])
    res = pd.read_parquet(run / "residence.parquet")
    te, tx = res.t_enter_s.to_numpy(), np.where(np.isfinite(res.t_exit_s), res.t_exit_s, t1)
    expo = np.clip(np.minimum(tx, t1) - np.maximum(te, t0), 0, None)
    L = np.diff(log.segment_s_edges_m)
    A = np.pi / 4 * log.pipe_diameter_m ** 2
    vol = np.bincount(res.segment_index, weights=np.pi / 6 * res.d_m ** 3 * expo, minlength=L.size)
    phi = vol / (A * L * (t1 - t0))
    cls_r, entered = _class_of(res.d_m.to_numpy(), edges), (te >= t0) & (te <= t1)
    out = []
    for i in range(L.size):
        kind = "bend" if log.deflection_by_segment.get(i, 0) > 0 else "straight"
        for k in range(edges.size - 1):
            n_pass = max(int((entered & (res.segment_index == i) & (cls_r == k)).sum()), 1)
            w = ev[(ev.segment_index == i) & (ev.kind == "wall")]
            w = w[(_class_of(w.d_i_m.to_numpy(), edges) == k) & (w.vn_mps >= thr[f"wall_{kind}_{k}"])]
            p = pp[pp.segment_index == i]
            d2, v2 = np.r_[p.d_i_m, p.d_j_m], np.r_[p.vn_mps, p.vn_mps]
            n_pp = int(((_class_of(d2, edges) == k) & (v2 >= thr[f"particle_{k}"])).sum())
            out.append({"segment": i, "kind": kind, "length_m": float(L[i]), "class": k,
                        "solids_fraction": float(phi[i]), "wall_per_particle": len(w) / n_pass,
                        "particle_per_particle": n_pp / n_pass,
                        "mean_vn_wall_mps": float(w.vn_mps.mean()) if len(w) else None})
    return out, {"pipe_diameter_m": log.pipe_diameter_m}


def _predictor_segments(layout_table: dict, edges: np.ndarray, mf_path: Path, n: int) -> list:
    """The same per segment and class from the predictor (one forecast per class, 2 seeds, no breakage)."""
    from predictor.forecast import forecast
    from predictor.layout import parse_layout
    from predictor.machine_functions import load_machine_functions
    from predictor.material import load_material

    mf, material = load_machine_functions(mf_path), load_material(MATERIAL)
    out = []
    for k in range(edges.size - 1):
        t = json.loads(json.dumps(layout_table))
        t["solids"]["psd"] = {"edges_m": [float(edges[k]), float(edges[k + 1])], "mass_fractions": [1.0]}
        layout = parse_layout(t, "segments", base_dir=REPO)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fc = forecast(layout, material, mf, n_particles=n, seeds=[0, 1], breakage=False, override_regime=True)
        st, se = fc.stations, layout.centreline().s_edges_m
        si = st["segment_index"].to_numpy().astype(int)
        for i in range(len(layout.segments)):
            m = si == i
            m[0] = False
            nw, vw = st["impacts_wall"].to_numpy()[m], st["mean_impact_velocity_wall_mps"].to_numpy()[m]
            ok = np.isfinite(vw) & (nw > 0)
            out.append({"segment": i, "class": k,
                        "solids_fraction": float(np.mean(fc.flow.solids_fraction(np.linspace(se[i], se[i + 1], 50)))),
                        "wall_per_particle": float(nw.sum()) / n,
                        "particle_per_particle": float(st["impacts_particle"].to_numpy()[m].sum()) / n,
                        "mean_vn_wall_mps": float((vw[ok] * nw[ok]).sum() / nw[ok].sum()) if ok.any() else None})
    return out


def segment_comparison(layout_dir: Path, mf_path: Path = MF_PATH, n_particles: int = 6000) -> list[dict]:
    """Rows per segment and class of one kept layout: the CFD-DEM's and the predictor's side by side."""
    table = tomllib.loads((layout_dir / "pred_layout.toml").read_text())
    edges = np.asarray(table["solids"]["psd"]["edges_m"], float)
    cfd, _ = _cfd_dem_segments(layout_dir / "run", edges)
    pred = {(r["segment"], r["class"]): r for r in _predictor_segments(table, edges, mf_path, n_particles)}
    rows = []
    for c in cfd:
        p = pred[(c["segment"], c["class"])]
        rows.append({**{k: c[k] for k in ("segment", "kind", "length_m", "class")},
                     **{f"cfd_dem_{k}": c[k] for k in ("solids_fraction", "wall_per_particle", "particle_per_particle",
                                                      "mean_vn_wall_mps")},
                     **{f"predictor_{k}": p[k] for k in ("solids_fraction", "wall_per_particle", "particle_per_particle",
                                                        "mean_vn_wall_mps")}})
    return rows


def main(argv=None) -> int:
    from predictor.provenance import provenance

    ap = argparse.ArgumentParser(prog="python -m bench.segments", description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", help="folder of kept generalization runs (<layout>/run, <layout>/pred_layout.toml)")
    ap.add_argument("--machine-functions", default=str(MF_PATH))
    ap.add_argument("--particles", type=int, default=6000, help="predictor particles per class and seed")
    ap.add_argument("--out", default=str(RESULT))
    a = ap.parse_args(argv)
    layouts = {d.name: segment_comparison(d, Path(a.machine_functions), a.particles)
               for d in sorted(Path(a.runs).iterdir()) if (d / "run" / "collisions.parquet").exists()}
    doc = {"format_version": 1, "comparison": "generalization by segment (CFD-DEM the reference)",
           "layouts": layouts, "provenance": provenance("bench.segments", inputs={"machine_functions": a.machine_functions})}
    out = Path(a.out)
    out.write_text(json.dumps(doc, indent=1, default=float))
    print(f"bench.segments: wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
