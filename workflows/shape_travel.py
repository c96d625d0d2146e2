"""The constant part S0 of the sweep's virtual-wall roughness from the material's particle shape:
grazing travel along a pipe floor (issue #17: "if a roughness stays, its value comes from the
shape, with the reason").

    .venv/bin/python -m workflows.shape_travel [--bodies 100] [--duration 0.3] [--work DIR]

The impact experiment (``python -m workflows.shape_roughness``) gives the part of the tilt s.d.
that grows with the incidence angle, K alpha_in, from single impacts of non-spinning clumps. With
K alone the spheres of a long straight come to slide. Here clumps of the material's sphericity and
spheres with the roughness S0 + K alpha_in (K from the impact experiment) travel along a floor
under gravity, a pipe diameter below a ceiling (cfd_dem_cases.shape_channel); S0 minimises the
misfit of the contact rates per metre, their mean normal speed and the axial speed kept.
Writes bench/results/shape_travel.json and docs/shape_travel.png.
"""
from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

from .shape_roughness import new_work_folder, parabola_minimum

REPO = Path(__file__).resolve().parent.parent
RESULT = REPO / "bench" / "results" / "shape_travel.json"
IMPACTS = REPO / "bench" / "results" / "shape_roughness.json"
FIGURE = REPO / "docs" / "shape_travel.png"
MATERIAL = REPO / "data" / "materials" / "gangue.toml"
SPEED_MPS = 15.0                      # as the impact experiment: a mid-range particle speed of the sweep
D_V_M = 0.008                         # the sweep's 7-9 mm class
HEIGHT_M = 0.05                       # the gangue rig's pipe diameter
S0_GRID_DEG = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)


def run(work: Path, n_bodies: int, duration_s: float) -> dict:
    from cfd_dem_cases.particle_shape import SHAPES, clump_for_sphericity
    from cfd_dem_cases.shape_channel import clump_travel, sphere_travel, time_step, travel_misfit, travel_stats
    from predictor.provenance import provenance


    psi = float(tomllib.loads(MATERIAL.read_text())["sphericity"])
    k_rel = float(json.loads(IMPACTS.read_text())["relative_eff"])
    clumps = {s: clump_for_sphericity(psi, D_V_M, s) for s in SHAPES}
    # the smallest sphere of any clump sets one time step for every run
    dt_s, _ = time_step(min(float(c.radii_m.min()) for c in clumps.values()), duration_s)
    shapes = {}
    for shape, clump in clumps.items():
        shapes[shape] = {"n_spheres": clump.n_spheres, "stats": travel_stats(clump_travel(
            work / shape, clump, SPEED_MPS, duration_s, n_bodies=n_bodies, height_m=HEIGHT_M, dt_s=dt_s))}
        print(f"{shape} clumps: {shapes[shape]['stats']}", file=sys.stderr)
    spheres = {}
    for s0 in S0_GRID_DEG:
        spheres[f"{s0:g}"] = travel_stats(sphere_travel(work / f"sphere_S{s0:g}", D_V_M, SPEED_MPS, duration_s,
                                                        roughness_deg=s0, roughness_relative=k_rel, n=n_bodies,
                                                        height_m=HEIGHT_M, dt_s=dt_s))
        print(f"spheres S0 = {s0:g} deg, K = {k_rel:.3f}: {spheres[f'{s0:g}']}", file=sys.stderr)
    for v in shapes.values():
        v["misfit_profile"] = [travel_misfit(v["stats"], spheres[f"{s:g}"]) for s in S0_GRID_DEG]
        v["s0_eff_deg"] = parabola_minimum(S0_GRID_DEG, v["misfit_profile"])
    s0 = [v["s0_eff_deg"] for v in shapes.values()]
    return {"format_version": 1, "what": "constant part S0 of the virtual-wall tilt s.d. S0 + K alpha_in that gives "
            "spheres the grazing travel of randomly oriented clumps of the material's sphericity along a floor "
            "under gravity (LIGGGHTS, same contact law as the cases; K from the impact experiment)",
            "material": str(MATERIAL.relative_to(REPO)), "sphericity": psi, "d_v_m": D_V_M, "speed_mps": SPEED_MPS,
            "channel_height_m": HEIGHT_M, "duration_s": duration_s, "dt_s": dt_s, "bodies_per_run": n_bodies,
            "roughness_relative": k_rel, "s0_grid_deg": list(S0_GRID_DEG), "spheres": spheres, "shapes": shapes,
            "s0_eff_deg": float(np.mean(s0)), "s0_range_deg": [min(s0), max(s0)],
            "provenance": provenance("workflows.shape_travel", {"material": MATERIAL, "impacts": IMPACTS}, seed=1)}


def plot(res: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14, 3.8))
    FigureCanvasAgg(fig)
    ax0, ax1, ax2 = fig.subplots(1, 3)
    grid = res["s0_grid_deg"]
    sph = [res["spheres"][f"{s:g}"] for s in grid]
    for i, t in enumerate((0.05, 0.15, 0.5)):
        key = f"contacts_per_m_ge_{t:g}"
        ax1.plot(grid, [s[key] for s in sph], "o-", color=f"C{i}", label=f"spheres, v_n >= {t:g} m/s")
        for ls, (shape, v) in zip(("--", ":"), res["shapes"].items()):
            ax1.axhline(v["stats"][key], color=f"C{i}", ls=ls, lw=1, label=f"{shape} clumps" if i == 0 else None)
    ax2.plot(grid, [s["vn_mean_ge_0.15_mps"] for s in sph], "ko-", label="spheres")
    for ls, (shape, v) in zip(("--", ":"), res["shapes"].items()):
        ax0.plot(grid, v["misfit_profile"], "o" + ls, label=f"{shape} clump: S0_eff {v['s0_eff_deg']:.1f} deg")
        ax2.axhline(v["stats"]["vn_mean_ge_0.15_mps"], color="k", ls=ls, lw=1, label=f"{shape} clumps")
    ax0.set(xlabel="S0 (deg)", ylabel="misfit (sum of squared relative errors)", yscale="log",
            title=f"tilt s.d. S0 + {res['roughness_relative']:.2f} alpha_in; {res['speed_mps']:g} m/s")
    ax1.set(xlabel="S0 (deg)", ylabel="floor and ceiling contacts per m", yscale="log", title="contacts per metre travelled")
    ax2.set(xlabel="S0 (deg)", ylabel="mean normal speed, contacts >= 0.15 m/s (m/s)", title="impact speed")
    for ax in (ax0, ax1, ax2):
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    from predictor.provenance import write_json_atomic

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bodies", type=int, default=100, help="bodies per run (default 100)")
    ap.add_argument("--duration", type=float, default=0.3, help="simulated travel time, s (default 0.3)")
    ap.add_argument("--work", type=Path, default=None,
                    help="new work folder for the LIGGGHTS runs (must not exist or be empty; default: a new temporary one)")
    a = ap.parse_args(argv)
    if a.bodies < 4 or not 0.02 <= a.duration <= 2.0:
        print("shape_travel: --bodies must be >= 4 and --duration in [0.02, 2] s", file=sys.stderr)
        return 2
    a.work = new_work_folder(a.work, "shape_travel")
    if a.work is None:
        return 2
    res = run(a.work, a.bodies, a.duration)
    write_json_atomic(RESULT, res)
    plot(res, FIGURE)
    print(f"S0_eff = {res['s0_eff_deg']:.2f} deg (shapes {res['s0_range_deg']}) with K = {res['roughness_relative']:.3f}; {RESULT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
