"""The sweep's virtual-wall roughness from the material's particle shape (issue #17: "if a roughness
stays, its value comes from the shape, with the reason").

    .venv/bin/python -m workflows.shape_roughness [--bodies 100] [--quick]

Randomly oriented LIGGGHTS multisphere clumps of the material's sphericity hit a flat wall at the
speed and the incidence angles of pipe-wall impacts; spheres of the same volume hit the same wall
with virtual roughness S (cfd_dem_cases.shape_rebound). S_eff minimises the misfit of the rebound
statistics; its profile over S and the spread between the two shape families (elongated and
flattened clumps of the same sphericity) are what the experiment can say about S.
Writes bench/results/shape_roughness.json and docs/shape_roughness.png.
"""
from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
RESULT = REPO / "bench" / "results" / "shape_roughness.json"
FIGURE = REPO / "docs" / "shape_roughness.png"
MATERIAL = REPO / "data" / "materials" / "gangue.toml"
SPEED_MPS = 15.0                      # a mid-range particle speed of the gangue sweep (20-35 m/s gas)
ALPHAS_DEG = (1.0, 1.5, 3.0, 6.0, 12.0, 24.0)   # grazing straight-wall impacts up to bend impacts
ROUGHNESS_GRID_DEG = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)
RELATIVE_GRID = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 1.0)   # tilt s.d. per unit incidence angle
D_V_M = 0.008                         # the sweep's 7-9 mm class (volume-equivalent diameter)


def parabola_minimum(grid, misfit) -> float:
    """The minimum of a parabola through the best grid point and its neighbours (the grid value at
    an end of the grid)."""
    i = int(np.argmin(misfit))
    if i in (0, len(grid) - 1):
        return float(grid[i])
    x, y = np.asarray(grid[i - 1:i + 2], float), np.asarray(misfit[i - 1:i + 2], float)
    a, b, _ = np.polyfit(x, y, 2)
    return float(np.clip(-b / (2 * a), x[0], x[-1])) if a > 0 else float(grid[i])


def run(work: Path, n_bodies: int, quick: bool) -> dict:
    from cfd_dem_cases.particle_shape import SHAPES, clump_for_sphericity, sphericity
    from cfd_dem_cases.shape_rebound import clump_rebounds, rebound_stats, roughness_misfit, sphere_rebounds
    from predictor.provenance import provenance

    psi = float(tomllib.loads(MATERIAL.read_text())["sphericity"])
    alphas = ALPHAS_DEG[::2] if quick else ALPHAS_DEG
    grid = ROUGHNESS_GRID_DEG[::2] if quick else ROUGHNESS_GRID_DEG
    kgrid = RELATIVE_GRID[::2] if quick else RELATIVE_GRID
    spheres, relative = {}, {}
    for s in grid:
        spheres[s] = [rebound_stats(sphere_rebounds(work / f"sphere_S{s:g}_a{a:g}", D_V_M, SPEED_MPS, a, s, n_bodies))
                      for a in alphas]
        print(f"spheres S = {s:g} deg done", file=sys.stderr)
    for k in kgrid:
        relative[k] = [rebound_stats(sphere_rebounds(work / f"sphere_K{k:g}_a{a:g}", D_V_M, SPEED_MPS, a, 0.0, n_bodies,
                                                     roughness_relative=k)) for a in alphas]
        print(f"spheres K = {k:g} done", file=sys.stderr)
    shapes = {}
    for shape in SHAPES:
        clump = clump_for_sphericity(psi, D_V_M, shape)
        stats = [rebound_stats(clump_rebounds(work / f"{shape}_a{a:g}", clump, SPEED_MPS, a, n_bodies)) for a in alphas]
        misfit = [roughness_misfit(stats, spheres[s]) for s in grid]
        kmisfit = [roughness_misfit(stats, relative[k]) for k in kgrid]
        shapes[shape] = {"n_spheres": clump.n_spheres, "sphericity": sphericity(clump.centres_m, clump.radii_m),
                         "spheres_m": np.column_stack([clump.centres_m, clump.radii_m]).tolist(),
                         "stats": stats, "misfit_profile": misfit, "roughness_eff_deg": parabola_minimum(grid, misfit),
                         "misfit_min_constant": min(misfit), "relative_misfit_profile": kmisfit,
                         "relative_eff": parabola_minimum(kgrid, kmisfit), "misfit_min_relative": min(kmisfit)}
        print(f"{shape} clumps done: S_eff = {shapes[shape]['roughness_eff_deg']:.2f} deg (misfit {min(misfit):.2f}), "
              f"K_eff = {shapes[shape]['relative_eff']:.3f} (misfit {min(kmisfit):.2f})", file=sys.stderr)
    s_eff = [v["roughness_eff_deg"] for v in shapes.values()]
    k_eff = [v["relative_eff"] for v in shapes.values()]
    return {"format_version": 1, "what": "virtual-wall roughness S that gives spheres the rebound statistics of "
            "randomly oriented clumps of the material's sphericity (LIGGGHTS, same contact law as the cases)",
            "material": str(MATERIAL.relative_to(REPO)), "sphericity": psi, "d_v_m": D_V_M, "speed_mps": SPEED_MPS,
            "incidence_deg": list(alphas), "bodies_per_run": n_bodies, "quick": quick,
            "roughness_grid_deg": list(grid), "spheres": {f"{s:g}": v for s, v in spheres.items()},
            "relative_grid": list(kgrid), "spheres_relative": {f"{k:g}": v for k, v in relative.items()}, "shapes": shapes,
            "roughness_eff_deg": float(np.mean(s_eff)), "roughness_range_deg": [min(s_eff), max(s_eff)],
            "relative_eff": float(np.mean(k_eff)), "relative_range": [min(k_eff), max(k_eff)],
            "provenance": provenance("workflows.shape_roughness", {"material": MATERIAL}, seed=1)}


def plot(res: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14, 3.8))
    FigureCanvasAgg(fig)
    ax0, ax2, ax1 = fig.subplots(1, 3)
    grid = res["roughness_grid_deg"]
    for shape, v in res["shapes"].items():
        ax0.plot(grid, v["misfit_profile"], "o-", label=f"{shape} clump ({v['n_spheres']} spheres): S_eff {v['roughness_eff_deg']:.1f} deg")
        ax1.plot(res["incidence_deg"], [s["rebound_angle_sd_deg"] for s in v["stats"]], "o-", label=f"{shape} clump")
        ax2.plot(res["relative_grid"], v["relative_misfit_profile"], "o-",
                 label=f"{shape}: K_eff {v['relative_eff']:.2f} (misfit {v['misfit_min_relative']:.2f})")
    k = res["relative_eff"]
    ax1.plot(res["incidence_deg"], [x["rebound_angle_sd_deg"] for x in res["spheres_relative"][min(
        res["spheres_relative"], key=lambda s: abs(float(s) - k))]], "k--", label="spheres, K nearest K_eff")
    for s in grid:
        ax1.plot(res["incidence_deg"], [x["rebound_angle_sd_deg"] for x in res["spheres"][f"{s:g}"]], ":", color="grey", lw=0.8)
    ax0.set(xlabel="sphere roughness S (deg), constant", ylabel="misfit (sum of squared relative errors)", yscale="log",
            title=f"constant tilt s.d.; sphericity {res['sphericity']:g}, {res['speed_mps']:g} m/s")
    ax2.set(xlabel="K: tilt s.d. per unit incidence angle", ylabel="misfit", yscale="log", title="tilt s.d. K x incidence angle")
    ax2.legend(fontsize=7)
    ax1.set(xlabel="incidence angle (deg)", ylabel="s.d. of rebound angle (deg)", title="clumps; spheres at each S (grey)")
    ax0.legend(fontsize=7)
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def new_work_folder(work: Path | None, tool: str) -> Path | None:
    """The LIGGGHTS runs' work folder: ``work`` if it is new or empty, a new temporary one if not
    given; None (after saying why on stderr) if it holds files, which the runs would replace."""
    if work is None:
        import tempfile

        return Path(tempfile.mkdtemp(prefix=f"{tool}_"))
    if work.exists() and (not work.is_dir() or any(work.iterdir())):
        print(f"{tool}: --work {work}: exists and is not an empty folder; give a new one "
              "(the runs write and replace their subfolders there)", file=sys.stderr)
        return None
    return work


def main(argv=None) -> int:
    from predictor.provenance import write_json_atomic

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bodies", type=int, default=100, help="bodies per run (default 100)")
    ap.add_argument("--quick", action="store_true", help="half the incidence angles and roughness grid")
    ap.add_argument("--work", type=Path, default=None,
                    help="new work folder for the LIGGGHTS runs (must not exist or be empty; default: a new temporary one)")
    a = ap.parse_args(argv)
    a.work = new_work_folder(a.work, "shape_roughness")
    if a.work is None:
        return 2
    res = run(a.work, a.bodies, a.quick)
    write_json_atomic(RESULT, res)
    plot(res, FIGURE)
    print(f"S_eff = {res['roughness_eff_deg']:.2f} deg (shapes {res['roughness_range_deg']}), "
          f"K_eff = {res['relative_eff']:.3f} (shapes {res['relative_range']}); {RESULT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
